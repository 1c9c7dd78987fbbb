"""Known answers of the categorical-Gaussian latent (models.latent.mixture)."""

from __future__ import annotations

import math

import pytest
import torch

from models.latent.gaussian import LatentSampling, kl_diag_gaussians
from models.latent.mixture import (
    GaussianMixture,
    check_components,
    draw,
    draw_mixture,
    draw_per_component,
    draw_weighted,
    kl_joint,
    kl_joint_total,
    log_density,
    shift_mixture,
    split_head,
)


def _mix(b: int = 2, k: int = 3, d: int = 2, seed: int = 0) -> GaussianMixture:
    g = torch.Generator().manual_seed(seed)
    return GaussianMixture(torch.randn(b, k, generator=g, dtype=torch.float64),
                           2.0 * torch.randn(b, k, d, generator=g, dtype=torch.float64),
                           0.5 * torch.randn(b, k, d, generator=g, dtype=torch.float64))


def test_log_density_of_one_component_is_the_gaussian() -> None:
    mix = _mix(k=1)
    z = torch.randn(2, 5, 2, dtype=torch.float64)
    var = mix.logvar.exp()
    expected = (-0.5 * ((z - mix.mu) ** 2 / var + mix.logvar + math.log(2 * math.pi))).sum(-1)
    torch.testing.assert_close(log_density(mix, z), expected)


def test_log_density_integrates_to_one() -> None:
    mix = _mix(b=1, k=3, d=1)
    grid = torch.linspace(-30, 30, 60001, dtype=torch.float64).view(1, -1, 1)
    mass = log_density(mix, grid).exp().sum() * (grid[0, 1, 0] - grid[0, 0, 0])
    assert float(mass) == pytest.approx(1.0, abs=1e-6)


def test_joint_kl_matches_monte_carlo_and_bounds_the_marginal_kl() -> None:
    q, p = _mix(seed=1), _mix(seed=2)
    n = 200_000
    g = torch.Generator().manual_seed(3)
    lat = draw_mixture(q, n, g)  # (B, n, D + K)
    z, comp = lat[..., :2], lat[..., 2:].argmax(-1)
    log_q_c = q.log_weights().gather(1, comp)
    log_p_c = p.log_weights().gather(1, comp)

    def log_comp(m: GaussianMixture) -> torch.Tensor:
        idx = comp.unsqueeze(-1).expand(-1, -1, 2)
        mu, lv = m.mu.gather(1, idx), m.logvar.gather(1, idx)
        return (-0.5 * ((z - mu) ** 2 / lv.exp() + lv + math.log(2 * math.pi))).sum(-1)

    mc_joint = (log_q_c + log_comp(q) - log_p_c - log_comp(p)).mean(-1)
    exact = kl_joint_total(q, p)
    torch.testing.assert_close(mc_joint.float(), exact.float(), rtol=0.02, atol=0.02)
    mc_marginal = (log_density(q, z) - log_density(p, z)).mean(-1)
    assert bool((mc_marginal <= exact + 0.02).all())


def test_kl_parts_and_zero_for_equal_mixtures() -> None:
    q = _mix()
    kl_cat, kl_cont = kl_joint(q, q)
    assert float(kl_cat.abs().max()) < 1e-12 and float(kl_cont.abs().max()) < 1e-12
    # one component each: the KL is the Gaussians' closed form
    a, b = _mix(k=1, seed=4), _mix(k=1, seed=5)
    expected = kl_diag_gaussians(a.mu[:, 0], a.logvar[:, 0], b.mu[:, 0], b.logvar[:, 0]).sum(-1)
    torch.testing.assert_close(kl_joint_total(a, b), expected)


@pytest.mark.parametrize("sampling", [LatentSampling.IID, LatentSampling.RQMC])
def test_ancestral_samples_have_the_mixture_weights_and_means(sampling: LatentSampling) -> None:
    mix = GaussianMixture(torch.log(torch.tensor([[0.2, 0.5, 0.3]])),
                          torch.tensor([[[-5.0], [0.0], [5.0]]]), torch.zeros(1, 3, 1) - 2.0)
    lat = draw_mixture(mix, 4096, torch.Generator().manual_seed(0), sampling)
    assert lat.shape == (1, 4096, 1 + 3)
    onehot = lat[0, :, 1:]
    assert bool(((onehot == 0) | (onehot == 1)).all()) and bool((onehot.sum(-1) == 1).all())
    freq = onehot.mean(0)
    torch.testing.assert_close(freq, torch.tensor([0.2, 0.5, 0.3]), atol=0.03, rtol=0)
    comp = onehot.argmax(-1)
    for c, mean in enumerate((-5.0, 0.0, 5.0)):
        assert float(lat[0, comp == c, 0].mean()) == pytest.approx(mean, abs=0.05)


def test_draws_are_seeded_and_row_generators_make_rows_independent_of_the_batch() -> None:
    mix = _mix(b=3)
    a = draw(mix, 8, torch.Generator().manual_seed(7))
    b = draw(mix, 8, torch.Generator().manual_seed(7))
    torch.testing.assert_close(a, b)
    rows = draw(mix, 8, [torch.Generator().manual_seed(10 + i) for i in range(3)])
    alone = draw(GaussianMixture(mix.logits[1:2], mix.mu[1:2], mix.logvar[1:2]), 8,
                 [torch.Generator().manual_seed(11)])
    torch.testing.assert_close(rows[1:2], alone)
    gauss = (mix.mu[:, 0], mix.logvar[:, 0])
    g_rows = draw(gauss, 5, [torch.Generator().manual_seed(10 + i) for i in range(3)])
    g_alone = draw((gauss[0][2:], gauss[1][2:]), 5, [torch.Generator().manual_seed(12)])
    torch.testing.assert_close(g_rows[2:], g_alone)
    with pytest.raises(ValueError, match="one per batch row"):
        draw(mix, 2, [torch.Generator()])


def test_per_component_weighted_mean_is_the_exact_sum_over_components() -> None:
    # A cost that depends on the component only: the weighted mean must equal
    # sum_c pi_c cost_c exactly, whatever the noise; ancestral draws only approximate it.
    mix = _mix(b=2, k=4, d=3)
    cost_of = torch.tensor([0.0, 1.0, 10.0, 3.0], dtype=torch.float64)
    lat, w = draw_per_component(mix, 5, torch.Generator().manual_seed(0))
    assert lat.shape == (2, 20, 3 + 4) and w.shape == (2, 20)
    torch.testing.assert_close(w.sum(-1), torch.ones(2, dtype=torch.float64))
    costs = lat[..., 3:] @ cost_of
    exact = mix.weights().double() @ cost_of
    torch.testing.assert_close((w * costs).sum(-1), exact)
    # gradients reach the weights (the biased encoder can move mass between components)
    logits = mix.logits.clone().requires_grad_(True)
    lat, w = draw_weighted(GaussianMixture(logits, mix.mu, mix.logvar), 8)
    (w * (lat[..., 3:] @ cost_of)).sum().backward()
    assert logits.grad is not None and float(logits.grad.abs().sum()) > 0


def test_shift_mixture_gate_zero_is_the_prior_and_moves_weights() -> None:
    prior = _mix()
    delta = GaussianMixture(torch.tensor([[5.0, 0.0, 0.0], [0.0, 0.0, 5.0]], dtype=torch.float64),
                            torch.ones_like(prior.mu), torch.zeros_like(prior.logvar))
    same = shift_mixture(prior, delta, torch.zeros(2, dtype=torch.float64), -10, 5)
    torch.testing.assert_close(same.logits, prior.logits)
    torch.testing.assert_close(same.mu, prior.mu)
    moved = shift_mixture(prior, delta, torch.ones(2, dtype=torch.float64), -10, 5)
    assert float(moved.weights()[0, 0]) > float(prior.weights()[0, 0])
    assert float(moved.weights()[1, 2]) > float(prior.weights()[1, 2])
    torch.testing.assert_close(moved.mu, prior.mu + 1)


def test_split_head_layout_and_config_checks() -> None:
    out = torch.arange(2 + 2 * 2 * 3, dtype=torch.float32).view(1, -1)
    mix = split_head(out, 2, 3, -100, 100)
    assert mix.logits.tolist() == [[0.0, 1.0]]
    assert mix.mu[0, 1].tolist() == [8.0, 9.0, 10.0] and mix.logvar[0, 0].tolist() == [5, 6, 7]
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="model.components must be an integer >= 1"):
            check_components("mixture", bad, "model.components")
    with pytest.raises(ValueError, match="must be 1 with model.latent 'gaussian'"):
        check_components("gaussian", 3, "model.components")
    with pytest.raises(ValueError, match="model.latent must be one of"):
        check_components("flow", 1, "model.components")
