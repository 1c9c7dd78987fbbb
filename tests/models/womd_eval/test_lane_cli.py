"""The lane decoder end to end on the fixtures, and its bad input through the CLI.

A lane CVAE trains, a biased encoder trains over it by Algorithm 1 and Table 2 runs; a lane
CVAE given to another preset's biaser (and the reverse) and out-of-range lane options are
refused with one line, exit 2, nothing written.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from models.womd.presets import PRESETS_DIR, load_preset
from models.womd.train_biaser import train_womd_biaser
from models.womd.train_cvae import train_womd_cvae
from rapcli.main import app
from tests.models.womd_eval.cli_checks import one_line_exit_2

runner = CliRunner()


def _lane_preset_file(tmp: Path, **model: object) -> Path:
    data = json.loads((PRESETS_DIR / "womd-tiny.json").read_text())
    data["name"] = "womd-tiny-lane"
    data["model"].update({"decoder_output": "lane", "lane_candidates": 8, **model})
    path = tmp / "lane-preset.json"
    path.write_text(json.dumps(data))
    return path


@pytest.fixture(scope="module")
def lane_cvae(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("lane_cvae")
    preset = load_preset(str(_lane_preset_file(root)))
    preset = dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1))
    out = root / "cvae"
    train_womd_cvae(preset, fixture_shards, fixture_shards, out, progress=False, device="cpu")
    return out




def test_lane_cvae_trains_a_biaser_and_evaluates(lane_cvae: Path, fixture_shards: Path,
                                                 tmp_path: Path) -> None:
    preset = load_preset(str(_lane_preset_file(tmp_path)))
    preset = dataclasses.replace(preset, biaser=dataclasses.replace(preset.biaser, epochs=1))
    metrics = (lane_cvae / "metrics.csv").read_text().splitlines()
    assert "train_lane_ce" in metrics[0] and "train_lane_acc" in metrics[0]
    biaser = tmp_path / "biaser"
    train_womd_biaser(preset, lane_cvae, fixture_shards, fixture_shards, biaser,
                      progress=False, device="cpu")
    assert (biaser / "best.pt").is_file()
    out = tmp_path / "eval"
    result = runner.invoke(app, ["eval", "--cvae", str(lane_cvae), "--biaser", str(biaser),
                                 "--data", str(fixture_shards), "--sigma", "0", "0.95",
                                 "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert (out / "table2.json").is_file()


@pytest.mark.parametrize("which", ["lane", "plain"])
def test_biaser_refuses_a_cvae_of_the_other_decoder(
        which: str, lane_cvae: Path, tiny_pair: tuple[Path, Path], fixture_shards: Path,
        tmp_path: Path) -> None:
    cvae, preset = ((lane_cvae, "womd-tiny") if which == "lane"
                    else (tiny_pair[0], str(_lane_preset_file(tmp_path))))
    out = tmp_path / "biaser"
    result = runner.invoke(app, ["train", "biaser", "--preset", preset, "--cvae", str(cvae),
                                 "--data", str(fixture_shards), "--out", str(out),
                                 "--no-progress"])
    one_line_exit_2(result, "model.decoder_output")
    assert not out.exists()


@pytest.mark.parametrize(("field", "value"), [("lane_candidates", 0),
                                              ("lane_max_offset_m", -2.0)])
def test_preset_with_bad_lane_options_is_refused(field: str, value: float,
                                                 fixture_shards: Path, tmp_path: Path) -> None:
    bad = _lane_preset_file(tmp_path, **{field: value})
    out = tmp_path / "cvae"
    result = runner.invoke(app, ["train", "cvae", "--preset", str(bad), "--data",
                                 str(fixture_shards), "--val-data", str(fixture_shards),
                                 "--out", str(out), "--no-progress"])
    one_line_exit_2(result, f"model.{field}", "lane-preset.json")
    assert not out.exists()
