"""Shard overview page, `rap view` option errors, the page's construction, light imports."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from preprocess.summary import inspect_shards
from rapcli.main import app
from tests.viewer.conftest import write_run
from viewer.app import EXPOSED_WARNING, ServeConfig
from viewer.overview import overview_markdown, shard_overview
from viewer.sources import ViewerSources

runner = CliRunner()


def test_overview_is_what_inspect_and_the_manifest_say(shards_dir: Path) -> None:
    overview = shard_overview(ViewerSources.from_options(shards_dir))
    report = inspect_shards(shards_dir)
    manifest = json.loads((shards_dir / "manifest.json").read_text())
    assert overview["num_samples"] == report.num_samples == 2
    assert overview["skips"] == manifest["skips"]
    assert sum(overview["skips"].values()) == 5  # 7 fixture records, 2 samples kept
    assert overview["agent_types"] == dict(report.agent_types.most_common())
    # every fixture shard skipped at least one scenario
    assert overview["skip_free_shards"] == []
    text = overview_markdown(overview)
    assert "### 3 shards, 2 samples" in text
    for reason, n in manifest["skips"].items():
        assert f"| {reason} | {n} |" in text
    lo, _, hi, _ = overview["ranges"]["agent speed_mps"]
    assert f"| agent speed_mps | {lo:.3g} |" in text and hi >= lo


def test_overview_without_manifest(shards_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "bare"
    copy.mkdir()
    name = "synthetic_interactive_scenario.tfrecord.parquet"
    (copy / name).write_bytes((shards_dir / name).read_bytes())
    overview = shard_overview(ViewerSources.from_options(copy))
    assert not overview["has_manifest"] and overview["skip_free_shards"] == [name]
    assert "skip reasons unknown" in overview_markdown(overview)


@pytest.mark.parametrize("args, option", [
    (["--shards", "/no/such/folder"], "--shards"),
    (["--cvae", "/no/such/run"], "--cvae"),
    (["--port", "0"], "--port"),
], ids=["shards", "cvae", "port"])
def test_bad_options_exit_2_with_one_line(shards_dir: Path, args: list[str], option: str) -> None:
    full = (["--shards", str(shards_dir)] if args[0] != "--shards" else []) + args
    result = runner.invoke(app, ["view", *full])
    assert result.exit_code == 2, result.output
    assert result.output.startswith(f"error: {option}")
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_biaser_given_as_cvae_is_refused(shards_dir: Path, tmp_path: Path) -> None:
    biaser = write_run(tmp_path / "b", "biaser")
    result = runner.invoke(app, ["view", "--shards", str(shards_dir), "--cvae", str(biaser)])
    assert result.exit_code == 2 and "is a biaser folder" in result.output


def test_host_other_than_loopback_is_flagged() -> None:
    assert not ServeConfig().exposed and ServeConfig().host == "127.0.0.1"
    assert ServeConfig(host="0.0.0.0").exposed
    assert "WARNING" in EXPOSED_WARNING.format(host="0.0.0.0", port=1)


def test_page_builds_with_every_tab(shards_dir: Path, random_predictor: object) -> None:
    from tests.viewer.stubs import StubForecaster
    from viewer.app import build_app
    from viewer.callbacks import Callbacks
    from viewer.didactic_tab import DidacticViewer
    from viewer.womd_tab import WomdViewer

    sources = ViewerSources.from_options(shards_dir)
    callbacks = Callbacks(DidacticViewer(None, 32, random_predictor),
                          WomdViewer(sources, StubForecaster()))
    page = build_app(sources, callbacks)
    config = page.get_config_file()
    ids = {c.get("props", {}).get("elem_id") for c in config["components"]}
    assert {"didactic-sigma", "didactic-scene", "womd-sigma", "womd-scene",
            "shard-overview"} <= ids


def test_importing_the_app_loads_no_viewer_libraries() -> None:
    code = ("import sys; from rapcli.main import app; "
            "print(','.join(m for m in ('gradio', 'torch', 'pyarrow', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == ""


def test_a_bad_futures_file_is_explained(shards_dir: Path, tmp_path: Path) -> None:
    from viewer.app import load_futures

    futures = tmp_path / "futures.parquet"
    futures.write_bytes(b"not parquet")
    sources = ViewerSources.from_options(shards_dir)
    sources = ViewerSources(sources.shards_dir, sources.shard_files, (), futures)
    with pytest.raises(ValueError, match=r"^--futures .*futures.parquet: unreadable .*Parquet"):
        load_futures(sources)
    assert load_futures(ViewerSources(sources.shards_dir, sources.shard_files)) is None
