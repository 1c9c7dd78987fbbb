"""Fixtures of the viewer tests: the fixture records as shards, an untrained didactic pair."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import FIXTURES_DIR


@pytest.fixture(scope="session")
def shards_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The committed fixture records preprocessed into shards (with their manifest)."""
    from preprocess.config import PreprocessConfig
    from preprocess.pipeline import run_preprocess

    out = tmp_path_factory.mktemp("shards")
    run_preprocess([FIXTURES_DIR], out, PreprocessConfig(), show_progress=False)
    return out


def write_run(folder: Path, phase: str, family: str | None = None) -> Path:
    """A folder that looks like a finished training folder (config.json + best.pt)."""
    folder.mkdir(parents=True)
    config = {"phase": phase} | ({"family": family} if family else {})
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "best.pt").write_bytes(b"not read by the source checks")
    return folder


@pytest.fixture
def random_predictor():  # type: ignore[no-untyped-def]
    """An untrained, seeded didactic CVAE + biased encoder (known weights, no training)."""
    import torch

    from models.didactic.biased_encoder import BiasedEncoder
    from models.didactic.config import ModelConfig
    from models.didactic.cvae import DidacticCVAE
    from models.didactic.predictor import CVAEPredictor

    torch.manual_seed(0)
    config = ModelConfig()
    biaser = BiasedEncoder(config)
    with torch.no_grad():  # its output layer starts at zero (biased = prior): make sigma matter
        for p in biaser.parameters():
            p.normal_(0.0, 0.3)
    return CVAEPredictor(DidacticCVAE(config), biaser)
