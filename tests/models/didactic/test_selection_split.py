"""The biaser's best.pt picked on the simulator's test split, disjoint from Table 3's scenes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from models.didactic.config import BiaserTrainConfig, DataConfig
from models.didactic.data import load_split
from models.didactic.presets import load_preset
from sim.dataset import SPLIT_SEEDS, Split, generate


def test_default_is_the_validation_split() -> None:
    assert BiaserTrainConfig().val_split == "val"
    for name in ("didactic", "didactic-tiny", "didactic-mixture", "didactic-energy"):
        assert load_preset(name).biaser.val_split == "val"


def test_other_splits_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match=r"biaser\.val_split must be one of \['val', 'test'\]"):
        BiaserTrainConfig(val_split="train")


def test_test_split_is_the_simulators_own_seed_and_not_the_validation_scenes(
        tmp_path: Path) -> None:
    config = DataConfig(cache_dir=str(tmp_path))
    test = load_split(config, "test", 8)
    expected = generate(8, seed=SPLIT_SEEDS[Split.TEST])
    assert torch.equal(test.agent_past, expected.agent_past)
    val = load_split(config, "val", 8)
    assert not torch.equal(test.agent_past, val.agent_past)
    assert any(tmp_path.iterdir())  # cached for the next run
