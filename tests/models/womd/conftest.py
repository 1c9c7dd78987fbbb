"""Shared fixtures of the WOMD family tests: the committed fixtures preprocessed once."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from models.womd.config import WomdPreset
from models.womd.presets import load_preset
from preprocess.config import PairMode, PreprocessConfig
from preprocess.pipeline import run_preprocess


@pytest.fixture(scope="session")
def womd_shards(tmp_path_factory: pytest.TempPathFactory, fixtures_dir: Path) -> Path:
    """Shards of the committed fixtures, SDC pairs (21 samples over two non-empty shards)."""
    out = tmp_path_factory.mktemp("womd-shards") / "sdc"
    summary = run_preprocess([fixtures_dir], out, PreprocessConfig(pairs=PairMode.SDC),
                             show_progress=False)
    assert summary.exit_code == 0
    return out


@pytest.fixture(scope="session")
def tiny_preset() -> WomdPreset:
    """womd-tiny with one epoch per phase."""
    preset = load_preset("womd-tiny")
    return dataclasses.replace(preset, cvae=dataclasses.replace(preset.cvae, epochs=1),
                               biaser=dataclasses.replace(preset.biaser, epochs=1))
