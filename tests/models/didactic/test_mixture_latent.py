"""The didactic family with the mixture latent: training, the biased mixture, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from models.didactic.adapter import DidacticAdapter, SceneBatch
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import DataConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TensorData
from models.didactic.presets import load_preset
from models.didactic.train_biaser import train_biaser
from models.didactic.train_cvae import train_cvae
from models.latent.mixture import GaussianMixture
from models.training.checkpoint import ConfigMismatchError


@pytest.fixture(scope="module")
def data() -> tuple[TensorData, TensorData]:
    from sim.dataset import generate

    train, val = generate(400, seed=21), generate(100, seed=22)
    return tuple(TensorData(d.agent_past, d.agent_future, d.robot_past, d.robot_future)
                 for d in (train, val))  # type: ignore[return-value]


def _preset(name: str):  # type: ignore[no-untyped-def]
    base = load_preset(name)
    return dataclasses.replace(
        base, data=DataConfig(train_size=None, val_size=None),
        cvae=dataclasses.replace(base.cvae, epochs=1, batch_size=100),
        biaser=dataclasses.replace(base.biaser, epochs=1, batch_size=100,
                                   algorithm1=dataclasses.replace(base.biaser.algorithm1,
                                                                  k1=32, k2=6)))


def test_presets_name_their_latent() -> None:
    for name in ("didactic", "didactic-tiny", "didactic-reference"):
        assert load_preset(name).model.latent == "gaussian"
    assert load_preset("didactic-mixture").model.components == 3


def test_mixture_cvae_and_biased_encoder(data) -> None:  # type: ignore[no-untyped-def]
    preset = _preset("didactic-tiny-mixture")
    torch.manual_seed(0)
    cvae = DidacticCVAE(preset.model)
    train, _ = data
    loss, parts = cvae.elbo_loss(train.agent_past[:50], train.agent_future[:50], 0.3, 0.1,
                                 torch.Generator().manual_seed(0))
    assert torch.isfinite(loss) and float(parts["kl"]) >= 0
    ctx = cvae.encode_context(train.agent_past[:8])
    assert isinstance(ctx.prior, GaussianMixture) and ctx.prior.mu.shape == (8, 3, 2)
    samples = cvae.sample_prior(ctx, 5, torch.Generator().manual_seed(1))
    assert samples.shape == (8, 5, 45, 2)
    biaser = BiasedEncoder(preset.model)
    adapter = DidacticAdapter(cvae, biaser, preset.cost)
    batch = SceneBatch.take(train, slice(0, 8))
    same = adapter.biased(ctx, batch, torch.full((8,), 0.7))
    assert isinstance(same, GaussianMixture)  # zero-initialised offsets: the prior itself
    torch.testing.assert_close(same.weights(), ctx.prior.weights())


def test_biaser_refuses_a_cvae_of_the_other_latent(tmp_path: Path, data) -> None:  # type: ignore[no-untyped-def]
    mixture, gaussian = _preset("didactic-tiny-mixture"), _preset("didactic-tiny")
    train_cvae(mixture, tmp_path / "mix", progress=False, data=data)
    train_biaser(mixture, tmp_path / "mix", tmp_path / "mix-biaser", progress=False, data=data)
    assert (tmp_path / "mix-biaser" / "best.pt").is_file()
    with pytest.raises(ConfigMismatchError, match="model.components"):
        train_biaser(gaussian, tmp_path / "mix", tmp_path / "b", progress=False, data=data)
    assert not (tmp_path / "b").exists()
