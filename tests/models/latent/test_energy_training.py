"""The differentiable, masked energy score used as a training term: known answers."""

from __future__ import annotations

import pytest
import torch

from models.latent.energy import energy_score, masked_energy_score, mixture_energy_weights


def test_all_steps_valid_matches_the_fair_energy_score() -> None:
    gen = torch.Generator().manual_seed(0)
    samples = torch.randn(3, 5, 7, 2, generator=gen, dtype=torch.float64)
    observed = torch.randn(3, 7, 2, generator=gen, dtype=torch.float64)
    valid = torch.ones(3, 7, dtype=torch.bool)
    got = masked_energy_score(samples, observed, valid, eps=0.0)
    assert torch.allclose(got, energy_score(samples, observed), atol=1e-12)


def test_masked_steps_are_ignored_and_an_unobserved_row_scores_zero() -> None:
    gen = torch.Generator().manual_seed(1)
    samples = torch.randn(2, 4, 6, 2, generator=gen, dtype=torch.float64)
    observed = torch.randn(2, 6, 2, generator=gen, dtype=torch.float64)
    valid = torch.tensor([[True, True, True, False, False, False], [False] * 6])
    got = masked_energy_score(samples, observed, valid, eps=0.0)
    expected = energy_score(samples[:1, :, :3], observed[:1, :3])
    assert torch.allclose(got[0], expected[0], atol=1e-12)
    assert float(got[1]) == 0.0
    changed = samples.clone()
    changed[:, :, 3:] += 100.0  # unobserved steps move: the score does not
    assert torch.allclose(masked_energy_score(changed, observed, valid, eps=0.0), got)


def test_hand_computed_two_points_on_a_line() -> None:
    # One step, samples at x = 0 and x = 2, observation at x = 1 (T = 1):
    # E d(X, y) = 1, E d(X, X') over i != j = 2, ES = 1 - 1 = 0.
    samples = torch.tensor([[[[0.0, 0.0]], [[2.0, 0.0]]]], dtype=torch.float64)
    observed = torch.tensor([[[1.0, 0.0]]], dtype=torch.float64)
    got = masked_energy_score(samples, observed, torch.ones(1, 1, dtype=torch.bool), eps=0.0)
    assert float(got) == pytest.approx(0.0, abs=1e-12)


def test_mixture_weights_give_the_exact_sum_over_point_mass_components() -> None:
    # K = 3 point masses at x = a_c with weights pi_c, observation y = 0.5 (T = 1): the
    # energy score is sum_c pi_c |a_c - y| - 1/2 sum_{c, c'} pi_c pi_c' |a_c - a_c'|.
    a = torch.tensor([0.0, 1.0, 3.0], dtype=torch.float64)
    pi = torch.tensor([[0.5, 0.3, 0.2]], dtype=torch.float64)
    y = 0.5
    exact = float((pi[0] * (a - y).abs()).sum()
                  - 0.5 * (pi[0][:, None] * pi[0][None, :] * (a[:, None] - a[None, :]).abs()
                           ).sum())
    n = 4
    xs = a.repeat_interleave(n)
    samples = torch.stack([xs, torch.zeros_like(xs)], -1).view(1, 3 * n, 1, 2)
    obs_w, pair_w = mixture_energy_weights(pi, n)
    assert float(obs_w.sum()) == pytest.approx(1.0)
    got = masked_energy_score(samples, torch.tensor([[[y, 0.0]]], dtype=torch.float64),
                              torch.ones(1, 1, dtype=torch.bool), pair_w, obs_w, eps=0.0)
    assert float(got) == pytest.approx(exact, abs=1e-12)


def test_mixture_weights_are_unbiased_within_a_component() -> None:
    # One component (K = 1) of n draws: the pair weights reduce to the fair 1 / (n (n - 1)).
    obs_w, pair_w = mixture_energy_weights(torch.ones(1, 1, dtype=torch.float64), 5)
    off = 1.0 - torch.eye(5, dtype=torch.float64)
    assert torch.allclose(obs_w, torch.full((1, 5), 0.2, dtype=torch.float64))
    assert torch.allclose(pair_w * off, off / 20.0)


def test_too_few_draws_are_refused() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        mixture_energy_weights(torch.ones(1, 2), 1)
    with pytest.raises(ValueError, match="at least 2"):
        masked_energy_score(torch.zeros(1, 1, 3, 2), torch.zeros(1, 3, 2),
                            torch.ones(1, 3, dtype=torch.bool))


def test_the_true_distribution_minimises_the_expected_score() -> None:
    # Proper scoring rule: outcomes y ~ N(0, 1) (T = 1, 2-d); forecasts N(0, s^2) for several
    # s. The expected score over many outcomes is lowest at s = 1.
    gen = torch.Generator().manual_seed(3)
    y = torch.randn(4000, 1, 2, generator=gen, dtype=torch.float64)
    valid = torch.ones(4000, 1, dtype=torch.bool)
    eps = torch.randn(4000, 16, 1, 2, generator=gen, dtype=torch.float64)  # common noise
    scores = {}
    for s in (0.5, 0.8, 1.0, 1.25, 2.0):
        x = s * eps
        scores[s] = float(masked_energy_score(x, y, valid, eps=0.0).mean())
    assert min(scores, key=scores.__getitem__) == 1.0
