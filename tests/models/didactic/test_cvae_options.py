"""CVAE training options: the trainer's cosine lr schedule and the displacement encoding of
the past; old checkpoints (written before these fields existed) still load."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.checkpoints import load_cvae
from models.didactic.config import CVAETrainConfig, DataConfig, ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TensorData
from models.didactic.presets import load_preset
from models.didactic.train_cvae import train_cvae
from models.latent.networks import count_parameters
from models.training.checkpoint import ConfigMismatchError, load_checkpoint, save_checkpoint
from models.training.config_io import dataclass_from_dict
from models.training.trainer import LRSchedule, Trainer, TrainerConfig


@pytest.fixture(scope="module")
def data() -> tuple[TensorData, TensorData]:
    from sim.dataset import generate

    train, val = generate(300, seed=21), generate(60, seed=22)
    return (TensorData(train.agent_past, train.agent_future, train.robot_past, train.robot_future),
            TensorData(val.agent_past, val.agent_future, val.robot_past, val.robot_future))


def _preset(epochs: int, schedule: str = "constant", encoding: str = "positions"):
    base = load_preset("didactic-tiny")
    return dataclasses.replace(
        base,
        data=DataConfig(train_size=None, val_size=None),
        model=dataclasses.replace(base.model, past_encoding=encoding),
        cvae=dataclasses.replace(base.cvae, epochs=epochs, batch_size=100, lr=0.01,
                                 lr_schedule=schedule, lr_min_factor=0.1),
    )


def test_lr_schedule_factor_known_values() -> None:
    assert LRSchedule.CONSTANT.factor(0.7, 0.1) == 1.0
    assert LRSchedule.COSINE.factor(0.0, 0.1) == pytest.approx(1.0)
    assert LRSchedule.COSINE.factor(0.5, 0.1) == pytest.approx(0.55)
    assert LRSchedule.COSINE.factor(1.0, 0.1) == pytest.approx(0.1)
    assert LRSchedule.COSINE.factor(0.25, 0.0) == pytest.approx((1 + math.sqrt(0.5)) / 2)


def test_cosine_lr_of_the_last_step_and_exact_resume(
    tmp_path: Path, data, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 300 scenes / batch 100 = 3 steps per epoch; 2 epochs = 6 steps; the last step (index 5)
    # ran at progress 5/6: lr = 0.01 * (0.1 + 0.9 * (1 + cos(5 pi / 6)) / 2).
    straight, crashed = tmp_path / "straight", tmp_path / "crashed"
    train_cvae(_preset(2, "cosine"), straight, progress=False, data=data)
    lr = load_checkpoint(straight / "last.pt")["optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(0.01 * (0.1 + 0.9 * (1 + math.cos(5 * math.pi / 6)) / 2))

    # the same 2-epoch run interrupted during epoch 2, then resumed: bit-identical weights
    original = Trainer._run_epoch

    def crash_in_epoch_2(self: Trainer, epoch: int) -> dict[str, object]:
        if epoch == 2:
            raise KeyboardInterrupt
        return original(self, epoch)

    monkeypatch.setattr(Trainer, "_run_epoch", crash_in_epoch_2)
    with pytest.raises(KeyboardInterrupt):
        train_cvae(_preset(2, "cosine"), crashed, progress=False, data=data)
    monkeypatch.setattr(Trainer, "_run_epoch", original)
    after_1 = load_checkpoint(crashed / "last.pt")["optimizer"]["param_groups"][0]["lr"]
    assert after_1 == pytest.approx(0.01 * (0.1 + 0.9 * (1 + math.cos(2 * math.pi / 6)) / 2))
    with pytest.raises(ConfigMismatchError, match="cvae.lr_schedule"):
        train_cvae(_preset(2, "constant"), crashed, resume=True, progress=False, data=data)
    train_cvae(_preset(2, "cosine"), crashed, resume=True, progress=False, data=data)
    a = load_checkpoint(straight / "last.pt")["modules"]["cvae"]
    b = load_checkpoint(crashed / "last.pt")["modules"]["cvae"]
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)


def test_constant_schedule_keeps_the_base_lr(tmp_path: Path, data) -> None:
    train_cvae(_preset(1), tmp_path, progress=False, data=data)
    assert load_checkpoint(tmp_path / "last.pt")["optimizer"]["param_groups"][0]["lr"] == 0.01


def test_displacement_encoding_hand_computed() -> None:
    cvae = DidacticCVAE(ModelConfig(past_encoding="displacements", step_scale_m=0.2))
    xs = torch.tensor([0.0, 0.1, 0.3, 0.4, 0.6])
    past = torch.stack([xs + 5.0, torch.full_like(xs, -2.0)], dim=-1).unsqueeze(0)  # (1, 5, 2)
    features = cvae.past_encoding(past)
    expected = torch.tensor([[0.5, 0.0, 1.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.75, 0.0]])
    torch.testing.assert_close(features, expected, atol=1e-5, rtol=0)
    positions = DidacticCVAE(ModelConfig()).past_encoding(past)  # default: relative / 2 m
    torch.testing.assert_close(positions[0, :2], torch.tensor([-0.3, 0.0]), atol=1e-5, rtol=0)
    torch.testing.assert_close(positions[0, -2:], torch.zeros(2))


def test_displacement_encoding_keeps_sizes_and_translation_invariance() -> None:
    config = ModelConfig(past_encoding="displacements")
    torch.manual_seed(0)
    cvae, biaser = DidacticCVAE(config).eval(), BiasedEncoder(config)
    assert count_parameters(cvae) + count_parameters(biaser) == 54438
    g = torch.Generator().manual_seed(1)
    past = torch.cumsum(torch.randn(3, 5, 2, generator=g) * 0.1, dim=1)
    z = torch.randn(3, 4, 2, generator=g)
    shift = torch.tensor([30.0, 4.0])
    with torch.no_grad():
        a = cvae.decode(cvae.encode_context(past), z)
        b = cvae.decode(cvae.encode_context(past + shift), z)
    torch.testing.assert_close(b, a + shift, atol=1e-4, rtol=0)


def test_config_errors_name_the_new_fields() -> None:
    with pytest.raises(ValueError, match="cvae.lr_schedule"):
        CVAETrainConfig(lr_schedule="step")
    with pytest.raises(ValueError, match="cvae.lr_min_factor"):
        CVAETrainConfig(lr_min_factor=1.5)
    with pytest.raises(ValueError, match="model.past_encoding"):
        ModelConfig(past_encoding="velocity")
    with pytest.raises(ValueError, match="model.past_steps"):
        ModelConfig(past_encoding="displacements", past_steps=1)
    with pytest.raises(ValueError, match="lr_min_factor"):
        TrainerConfig(out_dir=Path("x"), epochs=1, seed=0, selection_metric="m",
                      lr_min_factor=-0.1)


def test_checkpoint_without_the_new_model_fields_still_loads(tmp_path: Path, data) -> None:
    train_cvae(_preset(1), tmp_path, progress=False, data=data)
    payload = load_checkpoint(tmp_path / "best.pt")
    for name in ("past_encoding", "step_scale_m"):  # as written before the fields existed
        del payload["config"]["model"][name]
    save_checkpoint(tmp_path / "best.pt", payload)
    cvae, _, _ = load_cvae(tmp_path, expect_model=_preset(1).model)
    assert cvae.config.past_encoding == "positions"
    with pytest.raises(ConfigMismatchError, match="model.past_encoding"):
        load_cvae(tmp_path, expect_model=_preset(1, encoding="displacements").model)


def test_didactic_preset_cvae_is_the_one_the_fde_study_chose() -> None:
    # batch 512 for 25 epochs left the CVAE under-trained (FDE(1) 1.29, minFDE(16) 0.48 on
    # the validation set); batch 128 (4x the steps) gave 1.15 / 0.41. Positions as input,
    # constant lr: the displacement encoding and the cosine decay did not help clearly.
    preset = load_preset("didactic")
    assert (preset.cvae.batch_size, preset.cvae.epochs, preset.cvae.lr) == (128, 25, 1e-3)
    assert (preset.cvae.lr_schedule, preset.model.past_encoding) == ("constant", "positions")
    assert (preset.cvae.kl_weight, preset.cvae.free_bits) == (0.3, 0.1)
    # with that CVAE the biaser's best.pt by mean per-scene |error| over sigma 0..1 was
    # +0.023 at sigma 0.8 on Table 3; selected by the largest |mean error| over sigma <= 0.95
    # (sigma 1's finite-K1 target is biased low) it is +0.013
    assert preset.biaser.algorithm1.selection == "max_abs_mean_error"
    assert preset.biaser.algorithm1.val_sigmas == (0.0, 0.5, 0.8, 0.95)
    assert preset.eval.sigmas == (0.0, 0.3, 0.5, 0.8, 0.95, 1.0)


def test_biaser_cosine_lr_of_the_last_step(tmp_path: Path, data) -> None:
    from models.didactic.config import BiaserTrainConfig
    from models.didactic.train_biaser import train_biaser

    preset = _preset(1)
    train_cvae(preset, tmp_path / "cvae", progress=False, data=data)
    preset = dataclasses.replace(preset, biaser=dataclasses.replace(
        preset.biaser, epochs=1, batch_size=100, lr=0.004, train_size=None,
        val_size=None, lr_schedule="cosine", lr_min_factor=0.1,
        algorithm1=dataclasses.replace(preset.biaser.algorithm1, k1=32, k2=4)))
    train_biaser(preset, tmp_path / "cvae", tmp_path / "biaser", progress=False, data=data)
    # 300 scenes / batch 100 = 3 steps; the last ran at progress 2/3: 0.1 + 0.9 * 0.25
    lr = load_checkpoint(tmp_path / "biaser" / "last.pt")["optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(0.004 * 0.325)
    with pytest.raises(ValueError, match="biaser.lr_schedule"):
        BiaserTrainConfig(lr_schedule="step")
    with pytest.raises(ValueError, match="biaser.lr_min_factor"):
        BiaserTrainConfig(lr_min_factor=2.0)


def test_biaser_selection_by_the_largest_mean_risk_error(tmp_path: Path, data) -> None:
    import json

    from models.didactic.config import BiaserTrainConfig
    from models.didactic.train_biaser import train_biaser

    preset = _preset(1)
    train_cvae(preset, tmp_path / "cvae", progress=False, data=data)
    preset = dataclasses.replace(preset, biaser=dataclasses.replace(
        preset.biaser, epochs=3, batch_size=100, train_size=None, val_size=None,
        algorithm1=dataclasses.replace(preset.biaser.algorithm1, k1=32, k2=4,
                                       val_sigmas=(0.0, 0.8), selection="max_abs_mean_error")))
    result = train_biaser(preset, tmp_path / "cvae", tmp_path / "biaser", progress=False,
                          data=data)
    rows = [json.loads(line)
            for line in (tmp_path / "biaser" / "metrics.jsonl").read_text().splitlines()]
    worst = [max(abs(r["val_risk_error_0"]), abs(r["val_risk_error_0.8"])) for r in rows]
    for row, value in zip(rows, worst, strict=True):
        assert row["val_risk_max_abs_mean_error"] == pytest.approx(value)
    assert result.best_epoch == 1 + worst.index(min(worst))
    assert load_checkpoint(tmp_path / "biaser" / "best.pt")["epoch"] == result.best_epoch
    with pytest.raises(ValueError, match="biaser.selection"):
        dataclass_from_dict(BiaserTrainConfig, {"selection": "median"}, "biaser")
