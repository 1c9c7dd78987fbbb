"""The WOMD CVAE and biased encoder with the mixture latent: shapes, seeds, gradients."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from models.latent.mixture import GaussianMixture
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.cvae import WomdCVAE
from models.womd.predictor import WomdForecaster
from models.womd.presets import load_preset
from preprocess.data.loader import load_samples
from preprocess.data.stream import IndexedBatch


@pytest.fixture(scope="module")
def batch(womd_shards: Path):  # type: ignore[no-untyped-def]
    return load_samples(womd_shards).to("cpu")


def test_paper_presets_keep_the_gaussian_and_mixture_presets_name_theirs() -> None:
    for name in ("womd", "womd-small", "womd-tiny"):
        model = load_preset(name).model
        assert (model.latent, model.components) == ("gaussian", 1)
    model = load_preset("womd-small-mixture").model
    assert (model.latent, model.components) == ("mixture", 4)
    assert load_preset("womd-small-mixture").cvae.selection == "energy_score"


def test_mixture_cvae_shapes_and_decoder_input(batch) -> None:  # type: ignore[no-untyped-def]
    preset = load_preset("womd-tiny-mixture")
    torch.manual_seed(0)
    cvae = WomdCVAE(preset.model)
    k, d = preset.model.components, preset.model.latent_dim
    enc = cvae.encode(batch)
    prior = cvae.prior(enc)
    assert isinstance(prior, GaussianMixture)
    n = batch.agent_states.shape[0]
    assert prior.logits.shape == (n, k) and prior.mu.shape == (n, k, d)
    assert cvae.latent_size == d + k
    out = cvae.decode(enc, torch.zeros(batch.agent_states.shape[0], 3, d + k))
    assert out.shape == (batch.agent_states.shape[0], 3, 80, 2)
    with pytest.raises(ValueError, match="latents of size"):
        cvae.decode(enc, torch.zeros(batch.agent_states.shape[0], 3, d))


def test_mixture_elbo_is_finite_and_trains_the_weights(batch) -> None:  # type: ignore[no-untyped-def]
    preset = load_preset("womd-tiny-mixture")
    torch.manual_seed(0)
    cvae = WomdCVAE(preset.model)
    loss, parts = cvae.elbo_loss(batch, 1.0, 0.01, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss) and float(parts["kl"]) >= 0.0
    loss.backward()
    last = cvae.posterior_encoder.mlp[-1]
    assert isinstance(last, torch.nn.Linear) and last.weight.grad is not None
    logit_rows = last.weight.grad[: preset.model.components]
    assert float(logit_rows.abs().sum()) > 0  # the posterior's weights get a gradient


def test_forecaster_samples_are_seeded_and_sigma_zero_is_the_prior(batch) -> None:  # type: ignore[no-untyped-def]
    preset = load_preset("womd-tiny-mixture")
    torch.manual_seed(0)
    biaser = WomdBiasedEncoder(preset.model)
    with torch.no_grad():
        for p in biaser.parameters():
            p.add_(0.1)  # non-zero offsets: sigma > 0 moves the distribution
        last = biaser.encoder.mlp[-1]
        assert isinstance(last, torch.nn.Linear)
        last.bias[: preset.model.components] = torch.arange(preset.model.components) * 1.0
    f = WomdForecaster(WomdCVAE(preset.model), preset, biaser, device="cpu")
    ctx = f.encode(batch)
    a = f.sample(ctx, batch, 6, generator=torch.Generator().manual_seed(3))
    b = f.sample(ctx, batch, 6, generator=torch.Generator().manual_seed(3))
    assert a.shape == (batch.agent_states.shape[0], 6, 80, 2) and torch.equal(a, b)
    at_zero = f.sample(ctx, batch, 6, sigma=0.0, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(at_zero, a)
    indexed = IndexedBatch(batch, torch.arange(batch.agent_states.shape[0]))
    biased = f.adapter.biased(ctx, indexed, torch.full((batch.agent_states.shape[0],), 0.9))
    assert isinstance(biased, GaussianMixture) and ctx.prior_mixture is not None
    assert not torch.allclose(biased.weights(), ctx.prior_mixture.weights())
