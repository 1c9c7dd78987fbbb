"""`rap eval` takes one path for every family: its options reach the family or are refused.

--batch-size and --seed reach Table 2 (they were dropped on the WOMD path); `--preset
didactic --data X` is the didactic family's (which refuses --data) rather than silently the
WOMD one; --val-size is refused by the WOMD family; a re-run into the same folder leaves no
earlier run's figure beside the new table; sample counts beyond the bounds are one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from models.womd import forecast_api
from rapcli.main import app
from tests.models.womd_eval.stub import StubForecaster

runner = CliRunner()


@pytest.fixture()
def stub_loader(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(forecast_api, "load_forecaster",
                        lambda cvae, biaser=None, device=None: StubForecaster(
                            has_biaser=biaser is not None))


def _eval(shards: Path, out: Path, *extra: str) -> object:
    return runner.invoke(app, ["eval", "--cvae", "c", "--biaser", "b", "--data", str(shards),
                               "--out", str(out), "--sigma", "0.95", "--reference-samples",
                               "8", "--no-progress", *extra])


def test_batch_size_and_seed_reach_table_2(stub_loader: None, fixture_shards: Path,
                                           tmp_path: Path) -> None:
    result = _eval(fixture_shards, tmp_path / "a", "--batch-size", "5", "--seed", "7")
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    saved = json.loads((tmp_path / "a" / "config.json").read_text())["eval"]
    assert (saved["batch_size"], saved["seed"]) == (5, 7)
    result = _eval(fixture_shards, tmp_path / "b")
    saved = json.loads((tmp_path / "b" / "config.json").read_text())["eval"]
    assert (saved["batch_size"], saved["seed"]) == (32, 0)  # the defaults


def test_the_didactic_preset_with_data_is_the_didactic_family(
    stub_loader: None, fixture_shards: Path, tmp_path: Path
) -> None:
    result = _eval(fixture_shards, tmp_path / "e", "--preset", "didactic")
    assert result.exit_code == 2, result.output  # type: ignore[attr-defined]
    assert "--data is not used by the 'didactic' family" in result.output  # type: ignore
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize(("extra", "needle"), [
    (["--val-size", "3"], "--val-size is not used by the 'womd' family"),
    (["--reference-samples", "50000"], "at most 16384"),
    (["--batch-size", "100000"], "samples in one forward pass"),
    (["--batch-size", "0"], "must be >= 1"),
])
def test_options_the_womd_path_cannot_honour_are_one_line(
    stub_loader: None, fixture_shards: Path, tmp_path: Path, extra: list[str], needle: str
) -> None:
    result = _eval(fixture_shards, tmp_path / "e", *extra)
    output = result.output  # type: ignore[attr-defined]
    assert result.exit_code == 2, output  # type: ignore[attr-defined]
    assert needle in output and "Traceback" not in output
    assert len([line for line in output.splitlines() if "rror" in line]) == 1, output
    assert not (tmp_path / "e").exists()


def test_a_rerun_leaves_no_figure_of_the_earlier_run(
    stub_loader: None, fixture_shards: Path, tmp_path: Path
) -> None:
    out = tmp_path / "e"
    assert _eval(fixture_shards, out, "--plot").exit_code == 0  # type: ignore[attr-defined]
    assert (out / "risk_vs_samples.png").is_file()
    (out / "notes.txt").write_text("mine")
    assert _eval(fixture_shards, out).exit_code == 0  # type: ignore[attr-defined]
    assert sorted(p.name for p in out.iterdir()) == [
        "config.json", "notes.txt", "table2.csv", "table2.json", "table2.md", "table2.tex"]
