"""`rap plan-closed-loop`: a tiny closed loop with a womd-tiny pair, and bad input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rapcli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def tiny_pair(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> tuple[Path, Path]:
    """A womd-tiny CVAE and plan-conditioned biaser, one epoch each on the fixture shards."""
    from models.womd.presets import load_preset
    from models.womd.train_biaser import train_womd_biaser
    from models.womd.train_cvae import train_womd_cvae
    from preprocess.config import PairMode, PreprocessConfig
    from preprocess.pipeline import run_preprocess

    root = tmp_path_factory.mktemp("closed_loop_pair")
    shards = root / "shards"
    inputs = sorted(fixtures_dir.glob("*_scenario.tfrecord"))
    summary = run_preprocess(inputs, shards, PreprocessConfig(pairs=PairMode.SDC),
                             show_progress=False)  # fmt: skip
    assert summary.exit_code == 0
    preset = load_preset("womd-tiny")
    preset = dataclasses.replace(
        preset,
        cvae=dataclasses.replace(preset.cvae, epochs=1),
        biaser=dataclasses.replace(preset.biaser, epochs=1, condition_on_ego_plan=True),
    )
    train_womd_cvae(preset, shards, shards, root / "cvae", progress=False, device="cpu")
    train_womd_biaser(preset, root / "cvae", shards, shards, root / "biaser", progress=False,
                      device="cpu")  # fmt: skip
    return root / "cvae", root / "biaser"


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four synth scenes with 4 re-simulated futures each (the oracle's)."""
    from synth.generate import SynthConfig, run_generate

    out = tmp_path_factory.mktemp("closed_loop_synth") / "val"
    run_generate(SynthConfig(scenes=4, seed=0, start=20_000, resample=4), out,
                 show_progress=False)  # fmt: skip
    return out


@pytest.mark.slow  # about 20 s here with the pair's training, most of it the training
def test_a_tiny_closed_loop_writes_its_tables(
    tiny_pair: tuple[Path, Path], synth_dir: Path, tmp_path: Path
) -> None:
    cvae, biaser = tiny_pair
    out = tmp_path / "out"
    args = ["plan-closed-loop", "--scenes", str(synth_dir), "--episodes", "2", "--batch", "2",
            "--cvae", str(cvae), "--biaser", str(biaser), "--rows", "none",
            "--row", "rap,1,risk-neutral,0.95,shifted",
            "--row", "cvae,2,risk-sensitive,0.9,nominal",
            "--row", "oracle,2,risk-neutral,-,shifted", "--row", "route,1,reference,-,shifted",
            "--replan-every", "20", "--out", str(out), "--no-progress"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    names = {p.name for p in out.iterdir()}
    assert {"closed-loop.csv", "closed-loop.json", "closed-loop.md", "closed-loop.tex",
            "closed-loop.config.json", "closed-loop-episode.png"} <= names  # fmt: skip
    payload = json.loads((out / "closed-loop.json").read_text())
    rows = payload["rows"]
    assert [r["row"] for r in rows] == [
        "rap@1 risk-neutral s0.95 shifted", "cvae@2 risk-sensitive s0.9 nominal",
        "oracle@2 risk-neutral shifted", "route-following shifted",
    ]  # fmt: skip
    assert all(r["episodes"] == 2 for r in rows)
    assert all(0.0 <= r["collision"] <= 1.0 for r in rows)
    assert set(rows[0]["families"]) == {"left_turn", "pedestrian"}  # scenes 20000, 20001
    config = payload["config"]
    assert config["cvae"]["best.pt"]["sha256"] and config["biaser"]["best.pt"]["sha256"]
    assert config["closed_loop"]["replan_every_steps"] == 20


def _one_line_exit_2(args: list[str], needle: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert needle in result.output, result.output
    assert len([ln for ln in result.output.splitlines() if ln.startswith("Error")
                or ln.startswith("error")]) == 1, result.output  # fmt: skip


def test_bad_input_ends_in_one_line_exit_2(synth_dir: Path, tmp_path: Path) -> None:
    from models.training.checkpoint import save_checkpoint

    didactic = tmp_path / "didactic-cvae"
    didactic.mkdir()
    save_checkpoint(didactic / "best.pt", {"config": {"family": "didactic", "phase": "cvae"}})
    out = ["--out", str(tmp_path / "o"), "--no-progress", "--episodes", "1"]
    _one_line_exit_2(["plan-closed-loop", "--cvae", str(didactic), "--scenes", str(synth_dir),
                      "--rows", "none", "--row", "cvae,1,risk-neutral,-,nominal", *out],
                     "not a WOMD run")  # fmt: skip
    _one_line_exit_2(["plan-closed-loop", "--families", "roundabout", *out], "roundabout")
    _one_line_exit_2(["plan-closed-loop", "--sigma", "1.5", *out], "--sigma")
    _one_line_exit_2(["plan-closed-loop", "--rows", "none", "--row",
                      "rap,1,risk-neutral,1.2,shifted", *out], "[0, 1]")  # fmt: skip
    _one_line_exit_2(["plan-closed-loop", "--rows", "none", "--row",
                      "oracle,4,risk-neutral,-,nominal", *out], "futures")  # fmt: skip
    _one_line_exit_2(["plan-closed-loop", "--scenes", str(synth_dir), "--futures",
                      str(tmp_path / "missing.parquet"), "--rows", "none", "--row",
                      "oracle,4,risk-neutral,-,nominal", *out], "missing.parquet")  # fmt: skip
    corrupt = tmp_path / "corrupt.parquet"
    corrupt.write_bytes(b"not parquet")
    _one_line_exit_2(["plan-closed-loop", "--scenes", str(synth_dir), "--futures", str(corrupt),
                      "--rows", "none", "--row", "oracle,4,risk-neutral,-,nominal", *out],
                     "corrupt.parquet")  # fmt: skip
    from synth.generate import SynthConfig, run_generate

    other = tmp_path / "other-set"
    run_generate(SynthConfig(scenes=1, seed=1, start=20_000, resample=2), other,
                 show_progress=False)  # fmt: skip
    _one_line_exit_2(["plan-closed-loop", "--scenes", str(synth_dir), "--futures",
                      str(other / "futures.parquet"), "--rows", "none", "--row",
                      "oracle,4,risk-neutral,-,nominal", *out], "another synth set")  # fmt: skip
    assert not (tmp_path / "o").exists()  # nothing was written
