"""End to end with a real womd-tiny pair: Table 2 and its figure, the scene figure, the
planner API snippet of docs/womd-eval.md, `rap forecast`, and the checkpoint errors."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from models.womd.forecast_api import (
    forecast_batch_frame,
    forecast_world,
    load_forecaster,
    load_scene,
    make_generator,
)
from preprocess.data.loader import load_samples
from rapcli.main import app
from tests.conftest import REPO_ROOT
from tests.models.womd_eval.stub import write_futures_file

runner = CliRunner()


@pytest.fixture(scope="module")
def futures_file(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("e2e_futures") / "futures.parquet"
    write_futures_file(path, load_samples(fixture_shards), [-2.0, 0.0, 2.0, 4.0])
    return path


def test_eval_and_plot(tiny_pair: tuple[Path, Path], fixture_shards: Path, futures_file: Path,
                       tmp_path: Path) -> None:
    cvae, biaser = tiny_pair
    out = tmp_path / "eval"
    result = runner.invoke(app, [
        "eval", "--cvae", str(cvae), "--biaser", str(biaser), "--data", str(fixture_shards),
        "--sigma", "0", "0.5", "0.95", "1", "--out", str(out), "--reference-samples", "32",
        "--futures", str(futures_file), "--plot", "--no-progress"])
    assert result.exit_code == 0, result.output
    with open(out / "table2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["model"] for r in rows] == (["constant velocity", "unbiased CVAE"] + ["RAP"] * 4
                                         + ["re-simulated futures"])
    for row in rows:
        for key in ("min_fde_mean", "fde_mean"):
            assert math.isfinite(float(row[key])), (row["model"], key)
    for row in rows[2:-1]:
        for key in ("risk_error_mean", "risk_abs_error_stderr", "true_cvar_mean",
                    "rap_true_error_mean", "cvae_true_abs_error_ci95_hi"):
            assert math.isfinite(float(row[key])), (row["sigma"], key)
        assert float(row["min_fde_mean"]) <= float(row["fde_mean"]) + 1e-9
    payload = json.loads((out / "table2.json").read_text())
    assert payload["counts"]["excluded_no_final_step"] >= 1  # an agent leaves early
    # the curves draw from their own stream: without --plot every cell is the same
    plain = tmp_path / "eval-no-plot"
    again = runner.invoke(app, [
        "eval", "--cvae", str(cvae), "--biaser", str(biaser), "--data", str(fixture_shards),
        "--sigma", "0", "0.5", "0.95", "1", "--out", str(plain), "--reference-samples", "32",
        "--futures", str(futures_file), "--no-progress"])
    assert again.exit_code == 0, again.output
    with open(plain / "table2.csv") as fh:
        assert list(csv.DictReader(fh)) == rows
    assert set(payload["truth_comparison"]) == {"0", "0.5", "0.95", "1"}
    assert (out / "risk_vs_samples.png").stat().st_size > 10_000
    scene_png = tmp_path / "scene.png"
    result = runner.invoke(app, [
        "plot", "forecast", "--cvae", str(cvae), "--biaser", str(biaser), "--data",
        str(fixture_shards), "--index", "0", "--sigma", "0.95", "--samples", "8",
        "--futures", str(futures_file), "--out", str(scene_png)])
    assert result.exit_code == 0, result.output
    assert len(json.loads(scene_png.with_suffix(".json").read_text())["panels"]) == 3


def test_docs_snippet_runs(tiny_pair: tuple[Path, Path], fixture_shards: Path) -> None:
    text = (REPO_ROOT / "docs" / "womd-eval.md").read_text()
    snippet = re.search(r"```python\n(.*?)```", text, re.S)
    assert snippet is not None
    code = re.sub(r'^CVAE_DIR, BIASER_DIR, SHARDS = .*$',
                  f"CVAE_DIR, BIASER_DIR, SHARDS = {str(tiny_pair[0])!r}, "
                  f"{str(tiny_pair[1])!r}, {str(fixture_shards)!r}",
                  snippet.group(1), flags=re.M)
    namespace: dict[str, object] = {}
    exec(compile(code, "docs/womd-eval.md", "exec"), namespace)  # noqa: S102
    biased = namespace["biased"]
    assert biased.xy_m.shape == (1, 16, 80, 2)  # type: ignore[attr-defined]


def test_world_forecasts_match_batch_frame(tiny_pair: tuple[Path, Path],
                                           fixture_shards: Path) -> None:
    forecaster = load_forecaster(*tiny_pair, device="cpu")
    scene = load_scene(fixture_shards, 2)
    world = forecast_world(forecaster, scene, num_samples=5, sigma=0.8, seed=3)
    local, costs = forecast_batch_frame(forecaster, scene.to("cpu"), 5, 0.8,
                                        make_generator(forecaster.device, 3))
    np.testing.assert_allclose(world.xy_m, scene.to_world(local.numpy()), atol=1e-4)
    np.testing.assert_allclose(world.cost, costs.double().numpy(), atol=1e-6)
    again = forecast_world(forecaster, scene, num_samples=5, sigma=0.8, seed=3)
    np.testing.assert_array_equal(world.xy_m, again.xy_m)  # same seed, same forecasts


def test_forecast_command(tiny_pair: tuple[Path, Path], fixture_shards: Path,
                          tmp_path: Path) -> None:
    out = tmp_path / "f.parquet"
    result = runner.invoke(app, ["forecast", "--cvae", str(tiny_pair[0]), "--biaser",
                                 str(tiny_pair[1]), "--data", str(fixture_shards), "--index",
                                 "1", "--sigma", "0.95", "--samples", "4", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file()


def test_biaser_given_as_cvae(tiny_pair: tuple[Path, Path], fixture_shards: Path,
                              tmp_path: Path) -> None:
    out = tmp_path / "eval"
    result = runner.invoke(app, ["eval", "--cvae", str(tiny_pair[1]), "--biaser",
                                 str(tiny_pair[1]), "--data", str(fixture_shards), "--out",
                                 str(out), "--no-progress"])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--cvae" in lines[0] and "biaser" in lines[0]
    assert not out.exists()


def test_bench_untrained_preset(fixture_shards: Path) -> None:
    result = runner.invoke(app, ["bench", "forecast", "--preset", "womd-tiny", "--data",
                                 str(fixture_shards), "--sigma", "0.95", "--repeats", "1",
                                 "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert "16 / 1 samples" in result.output
    both = runner.invoke(app, ["bench", "forecast", "--preset", "womd-tiny", "--cvae", "x",
                               "--data", str(fixture_shards)])
    assert both.exit_code == 2 and "--preset" in both.output


def test_eval_through_the_registry(tiny_pair: tuple[Path, Path], fixture_shards: Path,
                                   tmp_path: Path) -> None:
    # `--preset womd-*` routes through models.registry -> family.py -> evaluate_womd.
    out = tmp_path / "eval"
    result = runner.invoke(app, ["eval", "--preset", "womd-tiny", "--cvae", str(tiny_pair[0]),
                                 "--biaser", str(tiny_pair[1]), "--data", str(fixture_shards),
                                 "--sigma", "0.95", "--reference-samples", "8", "--out",
                                 str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "Table 2" in result.output and (out / "table2.csv").is_file()
