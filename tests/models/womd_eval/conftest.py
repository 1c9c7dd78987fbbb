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
