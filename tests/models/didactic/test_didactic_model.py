"""The didactic CVAE and biased encoder: size, frames, KL, sampling and the reference risk."""

from __future__ import annotations

import pytest
import torch

from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import BiaserTrainConfig, ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.predictor import CVAEPredictor
from models.latent.gaussian import (
    kl_diag_gaussians,
    sample_diag_gaussian,
    sample_diag_gaussian_rqmc,
)
from models.latent.networks import count_parameters
from models.risk import cvar, cvar_from_sorted
from models.training.config_io import dataclass_from_dict


def _past(batch: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.cumsum(torch.randn(batch, 5, 2, generator=g) * 0.1, dim=1) + 10.0


def test_parameter_count_matches_the_paper() -> None:
    # Paper supplement: "The overall model is defined with 54.4K parameters" (3 MLP encoders
    # + 1 MLP decoder, hidden 64, latent 2). With 3 hidden layers per MLP:
    # prior 10->64->64->64->4 = 9284, posterior 100->...->4 = 15044,
    # biased 101->...->4 = 15108, decoder 12->...->90 = 15002.
    config = ModelConfig()
    cvae, biaser = DidacticCVAE(config), BiasedEncoder(config)
    assert count_parameters(cvae.prior_encoder) == 9284
    assert count_parameters(cvae.posterior_encoder) == 15044
    assert count_parameters(biaser) == 15108
    assert count_parameters(cvae.decoder) == 15002
    total = count_parameters(cvae) + count_parameters(biaser)
    print(f"didactic model parameters: {total}")
    assert total == 54438


def test_kl_closed_form_matches_monte_carlo() -> None:
    g = torch.Generator().manual_seed(3)
    mu_q, logvar_q = torch.tensor([[0.5, -1.0]]), torch.tensor([[-0.5, 0.3]])
    mu_p, logvar_p = torch.tensor([[0.0, 0.2]]), torch.tensor([[0.4, -0.2]])
    closed = kl_diag_gaussians(mu_q, logvar_q, mu_p, logvar_p).sum(-1)
    z = sample_diag_gaussian(mu_q, logvar_q, 400_000, g)[0]
    log_q = torch.distributions.Normal(mu_q[0], torch.exp(0.5 * logvar_q[0])).log_prob(z).sum(-1)
    log_p = torch.distributions.Normal(mu_p[0], torch.exp(0.5 * logvar_p[0])).log_prob(z).sum(-1)
    mc = (log_q - log_p).mean()
    stderr = (log_q - log_p).std() / 400_000**0.5
    assert abs(float(mc - closed[0])) < 4 * float(stderr)
    # Identical distributions: zero.
    assert float(kl_diag_gaussians(mu_q, logvar_q, mu_q, logvar_q).abs().max()) == 0.0


@pytest.mark.parametrize("draw", [sample_diag_gaussian, sample_diag_gaussian_rqmc],
                         ids=["iid", "rqmc"])
def test_samples_have_the_requested_moments(draw) -> None:
    g = torch.Generator().manual_seed(0)
    mu = torch.tensor([[1.0, -2.0]]).expand(4000, 2)
    logvar = torch.tensor([[0.0, 2.0]]).expand(4000, 2)
    z = draw(mu, logvar, 16, g).reshape(-1, 2)
    torch.testing.assert_close(z.mean(0), torch.tensor([1.0, -2.0]), atol=0.05, rtol=0)
    torch.testing.assert_close(z.std(0), torch.tensor([1.0, 2.718281828**1.0]), atol=0.05,
                               rtol=0)


def test_translation_invariance_of_the_agent_frame() -> None:
    """Shifting the pedestrian's past shifts its decoded futures by the same vector."""
    torch.manual_seed(0)
    cvae = DidacticCVAE(ModelConfig()).eval()
    past = _past(3)
    z = torch.randn(3, 5, 2)
    shift = torch.tensor([12.5, -3.0])
    with torch.no_grad():
        a = cvae.decode(cvae.encode_context(past), z)
        b = cvae.decode(cvae.encode_context(past + shift), z)
    assert a.shape == (3, 5, 45, 2)
    torch.testing.assert_close(b, a + shift, atol=1e-4, rtol=0)


def test_residual_biaser_starts_at_the_prior() -> None:
    torch.manual_seed(0)
    config = ModelConfig()
    cvae, biaser = DidacticCVAE(config), BiasedEncoder(config, residual=True)
    context = cvae.encode_context(_past(4))
    mu, logvar = biaser(context, torch.rand(4), torch.randn(4, 45, 2))
    torch.testing.assert_close(mu, context.prior_mu)
    torch.testing.assert_close(logvar, context.prior_logvar)
    free = BiasedEncoder(config, residual=False)
    assert not torch.allclose(free(context, torch.rand(4), torch.randn(4, 45, 2))[0],
                              context.prior_mu)


@pytest.mark.parametrize("sigma", [0.0, 0.3, 0.5, 0.8, 0.95, 0.9995, 1.0])
def test_cvar_from_sorted_equals_the_risk_module(sigma: float) -> None:
    g = torch.Generator().manual_seed(1)
    costs = torch.rand(6, 37, generator=g) ** 3
    sorted_costs = torch.sort(costs, dim=-1).values
    sig = torch.full((6,), sigma)
    torch.testing.assert_close(cvar_from_sorted(sorted_costs, sig), cvar(costs, sig))


def test_cvar_from_sorted_hand_computed() -> None:
    # 4 samples 0, 1, 2, 3 at sigma 0.5: VaR = 1 (cumulative weight 0.5), tail
    # (1 + 2) / 4 / 0.5 = 1.5 -> CVaR 2.5 = mean of the two largest.
    out = cvar_from_sorted(torch.tensor([[0.0, 1.0, 2.0, 3.0]]), torch.tensor([0.5]))
    assert float(out) == pytest.approx(2.5)


def test_predictor_protocol_shapes_and_errors() -> None:
    torch.manual_seed(0)
    config = ModelConfig()
    predictor = CVAEPredictor(DidacticCVAE(config), BiasedEncoder(config), seed=0)
    past, robot_past, plan = _past(2), torch.zeros(2, 5, 2), torch.zeros(2, 45, 2)
    assert predictor.sample(past, robot_past, plan, 7, None).shape == (2, 7, 45, 2)
    assert predictor.sample(past, robot_past, plan, 1, 0.95).shape == (2, 1, 45, 2)
    with pytest.raises(ValueError, match="no biaser"):
        CVAEPredictor(DidacticCVAE(config)).sample(past, robot_past, plan, 1, 0.5)
    with pytest.raises(ValueError, match="sigma"):
        predictor.sample(past, robot_past, plan, 1, 1.5)


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="model.hidden_dim"):
        ModelConfig(hidden_dim=0)
    with pytest.raises(ValueError, match="biaser.sigma_sampler"):
        dataclass_from_dict(BiaserTrainConfig, {"sigma_sampler": "gaussian"}, "biaser")
    with pytest.raises(ValueError, match="biaser.ratio_max"):
        dataclass_from_dict(BiaserTrainConfig, {"ratio_start": 10.0, "ratio_max": 1.0}, "biaser")
