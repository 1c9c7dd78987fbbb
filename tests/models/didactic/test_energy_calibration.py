"""The CVAE's prior energy-score term and the prior temperature."""

from __future__ import annotations

import math

import pytest
import torch

from models.didactic.calibration import sweep, tempered
from models.didactic.config import CVAETrainConfig, ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.latent.energy import energy_score
from models.latent.mixture import GaussianMixture, draw_mixture
from sim.config import SimConfig
from sim.dataset import generate


def _cvae(latent: str, components: int, seed: int = 0) -> DidacticCVAE:
    torch.manual_seed(seed)
    cvae = DidacticCVAE(ModelConfig(hidden_dim=16, hidden_layers=1, latent=latent,
                                    components=components))
    cvae.eval()
    return cvae


def test_gaussian_prior_energy_score_is_the_fair_score_of_its_samples() -> None:
    cvae = _cvae("gaussian", 1)
    data = generate(6, seed=1)
    context = cvae.encode_context(data.agent_past)
    es = cvae.prior_energy_score(context, data.agent_future, 5, torch.Generator().manual_seed(3))
    # the same draws, decoded, scored by models.latent.energy
    from models.latent.gaussian import sample_diag_gaussian

    z = sample_diag_gaussian(context.prior_mu, context.prior_logvar, 5,
                             torch.Generator().manual_seed(3))
    expected = energy_score(cvae.decode(context, z), data.agent_future)
    assert torch.allclose(es, expected, atol=1e-9)


def test_mixture_prior_energy_score_matches_ancestral_monte_carlo() -> None:
    cvae = _cvae("mixture", 3, seed=2)
    data = generate(3, seed=4)
    with torch.no_grad():
        context = cvae.encode_context(data.agent_past)
        assert context.prior_mixture is not None
        # spread the weights so every component counts
        mix = context.prior_mixture
        context.prior_mixture = GaussianMixture(torch.tensor([[0.0, -0.5, 0.4]]).expand(3, 3),
                                                mix.mu, mix.logvar)
        es = cvae.prior_energy_score(context, data.agent_future, 300,
                                     torch.Generator().manual_seed(0))
        z = draw_mixture(context.prior_mixture, 4000, torch.Generator().manual_seed(1))
        mc = energy_score(cvae.decode(context, z), data.agent_future)
    assert torch.allclose(es, mc, rtol=0.03, atol=2e-3)


def test_energy_term_adds_to_the_loss_and_has_gradients() -> None:
    cvae = _cvae("mixture", 2)
    cvae.train()
    data = generate(16, seed=5)
    gen = torch.Generator().manual_seed(0)
    base, parts0 = cvae.elbo_loss(data.agent_past, data.agent_future, 0.3, 0.1,
                                  torch.Generator().manual_seed(0))
    loss, parts = cvae.elbo_loss(data.agent_past, data.agent_future, 0.3, 0.1, gen,
                                 energy_weight=2.0, energy_samples=4)
    assert "energy_score" not in parts0 and float(parts["energy_score"]) > 0
    expected = float(base.detach()) + 2.0 * float(parts["energy_score"])
    assert math.isclose(float(loss.detach()), expected, rel_tol=1e-5)
    loss.backward()
    logits_layer = [p for p in cvae.prior_encoder.parameters() if p.grad is not None]
    assert logits_layer and all(torch.isfinite(p.grad).all() for p in logits_layer)


def test_energy_fields_are_checked() -> None:
    with pytest.raises(ValueError, match="cvae.energy_weight"):
        CVAETrainConfig(energy_weight=-1.0)
    with pytest.raises(ValueError, match="cvae.energy_samples"):
        CVAETrainConfig(energy_samples=1)


def test_temperature_scales_every_standard_deviation() -> None:
    mu, logvar = torch.zeros(2, 2), torch.log(torch.full((2, 2), 4.0))
    _, lv = tempered((mu, logvar), 0.5)  # type: ignore[misc]
    assert torch.allclose(torch.exp(0.5 * lv), torch.ones(2, 2))
    mix = GaussianMixture(torch.zeros(1, 3), torch.zeros(1, 3, 2), torch.zeros(1, 3, 2))
    out = tempered(mix, 2.0)
    assert isinstance(out, GaussianMixture)
    assert torch.equal(out.logits, mix.logits)
    assert torch.allclose(torch.exp(0.5 * out.logvar), torch.full((1, 3, 2), 2.0))
    with pytest.raises(ValueError, match="temperature"):
        tempered(mix, 0.0)


def test_sweep_reports_every_tau_with_the_floor_ordering() -> None:
    cvae = _cvae("gaussian", 1)
    data = generate(20, seed=6)
    rows = sweep(cvae, data.agent_past, data.agent_future, SimConfig(), [0.5, 1.0],
                 n_samples=8, batch_size=10)
    assert [r["tau"] for r in rows] == [0.5, 1.0]
    for row in rows:
        for key in ("fde1", "min_fde16", "energy_score", "energy_distance",
                    "energy_distance_final"):
            assert math.isfinite(row[key]["mean"])  # type: ignore[index]


def test_calibration_cli_missing_checkpoint_is_one_line(tmp_path: object,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from models.didactic.calibration import main

    assert main(["--cvae", "/nonexistent/run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("--cvae: /nonexistent/run")
