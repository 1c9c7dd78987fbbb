"""Old checkpoints: a field missing from a saved config takes today's default (one legacy
exception, ``sigma_gate``), both when loading and when resuming."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from models.didactic.checkpoints import load_biaser, load_cvae, with_todays_defaults
from models.didactic.config import BiaserTrainConfig, DataConfig
from models.didactic.data import TensorData
from models.didactic.presets import load_preset
from models.didactic.train_biaser import train_biaser
from models.didactic.train_cvae import train_cvae
from models.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def data() -> tuple[TensorData, TensorData]:
    from sim.dataset import generate

    train, val = generate(200, seed=31), generate(50, seed=32)
    return (TensorData(train.agent_past, train.agent_future, train.robot_past, train.robot_future),
            TensorData(val.agent_past, val.agent_future, val.robot_past, val.robot_future))


def _preset(epochs: int):
    base = load_preset("didactic-tiny")
    return dataclasses.replace(
        base, data=DataConfig(train_size=None, val_size=None),
        cvae=dataclasses.replace(base.cvae, epochs=epochs, batch_size=100),
        biaser=dataclasses.replace(base.biaser, epochs=epochs, batch_size=100,
                                   algorithm1=dataclasses.replace(base.biaser.algorithm1,
                                                                  k1=16, k2=4)))


def _drop(path: Path, section: str, *names: str) -> None:
    payload = load_checkpoint(path)
    for name in names:
        del payload["config"][section][name]
    save_checkpoint(path, payload)


def test_resume_of_a_run_saved_before_new_fields_existed(tmp_path: Path, data) -> None:
    train_cvae(_preset(1), tmp_path, progress=False, data=data)
    _drop(tmp_path / "last.pt", "cvae", "lr_schedule", "lr_min_factor")
    result = train_cvae(_preset(2), tmp_path, resume=True, progress=False, data=data)
    assert result.epochs_run == 1
    assert load_checkpoint(tmp_path / "last.pt")["epoch"] == 2


def test_biaser_checkpoint_without_new_fields_loads_with_todays_defaults(
        tmp_path: Path, data) -> None:
    preset = _preset(1)
    train_cvae(preset, tmp_path / "cvae", progress=False, data=data)
    train_biaser(preset, tmp_path / "cvae", tmp_path / "b", progress=False, data=data)
    _drop(tmp_path / "b" / "best.pt", "biaser", "selection", "lr_schedule", "sigma_gate")
    biaser, config, _ = load_biaser(tmp_path / "b")
    defaults = BiaserTrainConfig()
    assert config["biaser"]["selection"] == defaults.algorithm1.selection.value
    assert config["biaser"]["lr_schedule"] == defaults.lr_schedule.value
    # the one legacy default: biasers saved before the gate existed were ungated
    assert defaults.sigma_gate is True and biaser.sigma_gate is False
    assert config["biaser"]["sigma_gate"] is False
    # the weights are the saved ones whatever the config
    saved = load_checkpoint(tmp_path / "b" / "best.pt")["modules"]["biaser"]
    for name, value in biaser.state_dict().items():
        torch.testing.assert_close(value, saved[name], rtol=0, atol=0)
    cvae, cvae_config, _ = load_cvae(tmp_path / "cvae")
    assert cvae_config["model"] == config["cvae_config"]["model"]


def test_an_invalid_saved_section_is_a_checkpoint_error_naming_it() -> None:
    with pytest.raises(CheckpointError, match=r"run/best.pt: saved config section 'biaser'.*k2"):
        with_todays_defaults({"biaser": {"k2": 0}}, "run/best.pt")


def test_a_checkpoint_of_another_family_or_phase_is_refused_by_name(tmp_path: Path,
                                                                    data) -> None:
    train_cvae(_preset(1), tmp_path / "cvae", progress=False, data=data)
    with pytest.raises(CheckpointError, match="not a biaser checkpoint"):
        load_biaser(tmp_path / "cvae")
    payload = load_checkpoint(tmp_path / "cvae" / "best.pt")
    payload["config"]["family"] = "womd"
    save_checkpoint(tmp_path / "other" / "best.pt", payload)
    with pytest.raises(CheckpointError, match=r"other/best.pt: a 'womd' checkpoint, not a"):
        load_cvae(tmp_path / "other")
