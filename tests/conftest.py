"""Shared pytest fixtures: where the real WOMD samples and the committed fixtures live."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
FIXTURES_DIR = REPO_ROOT / "fixtures"


def _womd_samples_dir() -> Path:
    env = os.environ.get("RAP_WOMD_SAMPLES")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "womd-samples"


@pytest.fixture(scope="session")
def womd_samples() -> Path:
    """Folder of the three real WOMD records (skips the test when it is absent).

    Set RAP_WOMD_SAMPLES to point elsewhere; the records are never committed.
    """
    path = _womd_samples_dir()
    if not (path / "scenario_interactive.tfrecord").is_file():
        pytest.skip(f"real WOMD samples not found in {path} (set RAP_WOMD_SAMPLES)")
    return path


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    """The committed synthetic fixtures folder."""
    return FIXTURES_DIR
