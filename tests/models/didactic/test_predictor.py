"""The didactic predictor samples from the distribution it is asked for (known answers)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.predictor import CVAEPredictor
from models.latent.gaussian import sample_diag_gaussian


def _past(batch: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(4)
    return torch.cumsum(torch.randn(batch, 5, 2, generator=g) * 0.1, dim=1) + 10.0


@pytest.fixture
def models() -> tuple[DidacticCVAE, BiasedEncoder]:
    torch.manual_seed(0)
    config = ModelConfig()
    cvae = DidacticCVAE(config).eval()
    biaser = BiasedEncoder(config, residual=True, sigma_gate=False).eval()
    last = biaser.encoder.mlp[-1]
    assert isinstance(last, nn.Linear)
    with torch.no_grad():  # offset: mean + 3 in every latent dimension, log-variance - 4
        last.bias.copy_(torch.tensor([3.0, 3.0, -4.0, -4.0]))
    return cvae, biaser


def test_biased_samples_come_from_the_biased_encoder(models) -> None:
    cvae, biaser = models
    past, plan = _past(3), torch.zeros(3, 45, 2)
    predictor = CVAEPredictor(cvae, biaser, seed=5)
    got = predictor.sample(past, torch.zeros(3, 5, 2), plan, 32, sigma=0.5)
    with torch.no_grad():
        context = cvae.encode_context(past)
        mu_b, logvar_b = biaser(context, torch.full((3,), 0.5), plan)
        assert float((mu_b - context.prior_mu).abs().min()) > 2.9  # far from the prior
        z = sample_diag_gaussian(mu_b, logvar_b, 32, torch.Generator().manual_seed(5))
        expected = cvae.decode(context, z)
        from_prior = cvae.decode(context, sample_diag_gaussian(
            context.prior_mu, context.prior_logvar, 32, torch.Generator().manual_seed(5)))
    torch.testing.assert_close(got, expected, rtol=0, atol=0)
    assert float((got - from_prior).abs().max()) > 0.1


def test_unbiased_samples_come_from_the_inferred_prior(models) -> None:
    cvae, biaser = models
    past = _past(2)
    got = CVAEPredictor(cvae, biaser, seed=9).sample(past, torch.zeros(2, 5, 2),
                                                     torch.zeros(2, 45, 2), 8, sigma=None)
    with torch.no_grad():
        context = cvae.encode_context(past)
        expected = cvae.decode(context, sample_diag_gaussian(
            context.prior_mu, context.prior_logvar, 8, torch.Generator().manual_seed(9)))
    torch.testing.assert_close(got, expected, rtol=0, atol=0)
