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
    for name in ("didactic", "didactic-tiny", "didactic-mixture", "didactic-reference"):
        assert load_preset(name).biaser.val_split == "val"
    for name in ("didactic-energy", "didactic-mixture-energy"):
        assert load_preset(name).biaser.val_split == "test"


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


def test_biaser_selects_on_the_test_split_also_when_data_is_given(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``rap didactic`` passes its loaded splits: the test split must still be the one used."""
    import dataclasses

    import models.didactic.train_biaser as tb
    from models.didactic.data import TensorData
    from models.didactic.train_cvae import train_cvae

    def tensors(n: int, seed: int) -> TensorData:
        d = generate(n, seed=seed)
        return TensorData(d.agent_past, d.agent_future, d.robot_past, d.robot_future)

    train, val, test = tensors(200, 11), tensors(40, 12), tensors(9, 13)
    calls: list[tuple[str, int | None]] = []

    def fake_split(config: DataConfig, split: str, size: int | None) -> TensorData:
        calls.append((split, size))
        return test

    monkeypatch.setattr(tb, "load_split", fake_split)
    base = load_preset("didactic-tiny")
    preset = dataclasses.replace(
        base, data=DataConfig(train_size=None, val_size=None),
        cvae=dataclasses.replace(base.cvae, epochs=1, batch_size=100),
        biaser=dataclasses.replace(base.biaser, epochs=1, batch_size=100, val_split="test",
                                   val_size=9, algorithm1=dataclasses.replace(
                                       base.biaser.algorithm1, k1=16, k2=4)))
    train_cvae(preset, tmp_path / "cvae", progress=False, data=(train, val))
    tb.train_biaser(preset, tmp_path / "cvae", tmp_path / "b", progress=False,
                    data=(train, val))
    assert calls == [("test", 9)]
    cache = torch.load(tmp_path / "b" / tb.K1_CACHE_NAME, weights_only=True)
    assert cache["tensors"]["val"].shape == (9, 16)


def test_val_split_is_saved_only_when_it_is_not_the_default() -> None:
    from models.training.config_io import dataclass_from_dict, to_jsonable

    assert "val_split" not in to_jsonable(BiaserTrainConfig())
    saved = to_jsonable(BiaserTrainConfig(val_split="test"))
    assert saved["val_split"] == "test"
    assert dataclass_from_dict(BiaserTrainConfig, saved, "biaser").val_split == "test"
