"""Shards of the committed fixtures, shared by the WOMD evaluation tests of a session."""

from __future__ import annotations

from pathlib import Path

import pytest

from preprocess.config import PairMode, PreprocessConfig
from preprocess.pipeline import run_preprocess


@pytest.fixture(scope="session")
def fixture_shards(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    """The Scenario-proto fixtures with SDC pairs: 12 samples, some agents leaving early.

    (The tf.Example fixture repeats the same scenes, so it is left out: one row per scene.)
    """
    out = tmp_path_factory.mktemp("womd_eval_shards") / "shards"
    inputs = sorted(fixtures_dir.glob("*_scenario.tfrecord"))
    summary = run_preprocess(inputs, out, PreprocessConfig(pairs=PairMode.SDC),
                             show_progress=False)
    assert summary.exit_code == 0
    return out


@pytest.fixture(scope="session")
def tiny_pair(fixture_shards: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A womd-tiny CVAE and biaser trained one epoch each on the fixture shards (seconds)."""
    import dataclasses

    from models.womd.presets import load_preset
    from models.womd.train_biaser import train_womd_biaser
    from models.womd.train_cvae import train_womd_cvae

    preset = load_preset("womd-tiny")
    preset = dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1),
                                 biaser=dataclasses.replace(preset.biaser, epochs=1))
    root = tmp_path_factory.mktemp("womd_eval_pair")
    train_womd_cvae(preset, fixture_shards, fixture_shards, root / "cvae", progress=False,
                    device="cpu")
    train_womd_biaser(preset, root / "cvae", fixture_shards, fixture_shards, root / "biaser",
                      progress=False, device="cpu")
    return root / "cvae", root / "biaser"
