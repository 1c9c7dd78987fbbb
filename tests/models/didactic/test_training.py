"""The generic trainer through the didactic tasks: files, resume, config checks, and the
biaser's risk error moving toward zero."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from models.didactic.config import BiaserTrainConfig, CVAETrainConfig, DataConfig
from models.didactic.data import TensorData
from models.didactic.presets import load_preset
from models.didactic.train_biaser import train_biaser
from models.didactic.train_cvae import train_cvae
from models.training.checkpoint import CheckpointError, ConfigMismatchError, load_checkpoint


def _tiny_data() -> tuple[TensorData, TensorData]:
    from sim.dataset import generate

    train, val = generate(600, seed=11), generate(120, seed=12)
    as_tensors = [TensorData(d.agent_past, d.agent_future, d.robot_past, d.robot_future)
                  for d in (train, val)]
    return as_tensors[0], as_tensors[1]


@pytest.fixture(scope="module")
def data() -> tuple[TensorData, TensorData]:
    return _tiny_data()


def _preset(epochs: int = 2):
    base = load_preset("didactic-tiny")
    return dataclasses.replace(
        base,
        data=DataConfig(train_size=None, val_size=None),
        cvae=dataclasses.replace(base.cvae, epochs=epochs, batch_size=100),
        biaser=dataclasses.replace(base.biaser, epochs=epochs, batch_size=100,
                                   algorithm1=dataclasses.replace(base.biaser.algorithm1,
                                                                  k1=64, k2=8)),
    )


def _state(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["modules"]["cvae"]


def test_cvae_training_writes_the_expected_files(tmp_path: Path, data) -> None:
    result = train_cvae(_preset(2), tmp_path, progress=False, data=data)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "best.pt", "config.json", "last.pt", "metrics.csv", "metrics.jsonl"]
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert {"train_loss", "val_min_fde_16", "val_fde_1", "best_epoch"} <= set(rows[0])
    fde = [r["val_min_fde_16"] for r in rows]
    assert result.best_epoch == 1 + fde.index(min(fde))
    assert [r["best_epoch"] for r in rows] == [1, result.best_epoch]
    assert load_checkpoint(tmp_path / "best.pt")["epoch"] == result.best_epoch
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["phase"] == "cvae" and config["cvae"]["epochs"] == 2
    assert (tmp_path / "metrics.csv").read_text().splitlines()[0].startswith("epoch,")


def test_resume_continues_exactly(tmp_path: Path, data) -> None:
    straight, split = tmp_path / "straight", tmp_path / "split"
    train_cvae(_preset(3), straight, progress=False, data=data)
    train_cvae(_preset(1), split, progress=False, data=data)
    train_cvae(_preset(3), split, resume=True, progress=False, data=data)
    a, b = _state(straight / "last.pt"), _state(split / "last.pt")
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)
    lines = (split / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2, 3]
    straight_lines = (straight / "metrics.jsonl").read_text().splitlines()
    ra = [json.loads(x)["val_min_fde_16"] for x in straight_lines]
    rb = [json.loads(x)["val_min_fde_16"] for x in lines]
    assert ra == rb


def test_config_mismatch_is_refused_naming_the_field(tmp_path: Path, data) -> None:
    train_cvae(_preset(1), tmp_path, progress=False, data=data)
    other = _preset(2)
    other = dataclasses.replace(other, cvae=dataclasses.replace(other.cvae, lr=0.123))
    with pytest.raises(ConfigMismatchError, match="'cvae.lr'") as info:
        train_cvae(other, tmp_path, resume=True, progress=False, data=data)
    assert info.value.field == "cvae.lr"
    with pytest.raises(CheckpointError, match="already exists"):
        train_cvae(_preset(1), tmp_path, progress=False, data=data)
    with pytest.raises(CheckpointError, match="not found"):
        train_cvae(_preset(1), tmp_path / "nothing", resume=True, progress=False, data=data)


def test_biaser_refuses_a_cvae_of_another_architecture(tmp_path: Path, data) -> None:
    train_cvae(_preset(1), tmp_path / "cvae", progress=False, data=data)
    wide = _preset(1)
    wide = dataclasses.replace(wide, model=dataclasses.replace(wide.model, hidden_dim=32))
    with pytest.raises(ConfigMismatchError, match="model.hidden_dim"):
        train_biaser(wide, tmp_path / "cvae", tmp_path / "b", progress=False, data=data)


def test_biaser_training_moves_the_risk_error_toward_zero(tmp_path: Path) -> None:
    """Signed risk error(4) at sigma 0.95 on validation: untrained biaser (= the prior, so
    mean cost < CVaR_0.95) against the trained one, fixed seeds."""
    from sim.dataset import generate

    train = generate(1500, seed=21)
    val = generate(300, seed=22)
    pair = (TensorData(train.agent_past, train.agent_future, train.robot_past, train.robot_future),
            TensorData(val.agent_past, val.agent_future, val.robot_past, val.robot_future))
    base = load_preset("didactic-tiny")
    preset = dataclasses.replace(
        base, data=DataConfig(),
        cvae=CVAETrainConfig(epochs=6, batch_size=100, lr=3e-3),
        biaser=BiaserTrainConfig(epochs=6, batch_size=100, lr=5e-3, algorithm1=dataclasses.replace(
            BiaserTrainConfig().algorithm1, k1=128, k2=16, val_sigmas=(0.95,))),
    )
    train_cvae(preset, tmp_path / "cvae", progress=False, data=pair)
    # lr ~ 0: the residual biaser stays at its initial state, the inferred prior.
    untrained = dataclasses.replace(
        preset, biaser=dataclasses.replace(preset.biaser, lr=1e-12, epochs=1))
    train_biaser(untrained, tmp_path / "cvae", tmp_path / "b0", progress=False, data=pair)
    train_biaser(preset, tmp_path / "cvae", tmp_path / "b1", progress=False, data=pair)

    def error(folder: Path) -> float:
        rows = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
        return rows[-1]["val_risk_error_0.95"]

    before, after = error(tmp_path / "b0"), error(tmp_path / "b1")
    print(f"risk error(4) at sigma 0.95: untrained {before:.4f}, trained {after:.4f}")
    assert before < 0.0  # the prior's mean cost under-estimates CVaR_0.95
    assert abs(after) < 0.5 * abs(before)
