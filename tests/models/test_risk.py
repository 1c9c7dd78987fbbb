"""Known-answer tests of the risk measures (models/risk.py)."""

from __future__ import annotations

import math
from statistics import NormalDist

import pytest
import torch

from models.risk import RiskMeasure, compute_risk, cvar, entropic_risk

COSTS_1234 = torch.tensor([3.0, 1.0, 4.0, 2.0], dtype=torch.float64)  # unsorted on purpose


@pytest.mark.parametrize(
    ("sigma", "expected"),
    [
        (0.0, 2.5),  # the mean
        (0.25, 3.0),  # drop the lowest quarter: mean(2, 3, 4)
        (0.5, 3.5),  # mean(3, 4)
        (0.6, 3.625),  # tail of mass 0.4: 0.15 at 3 and 0.25 at 4 -> (0.45 + 1) / 0.4
        (0.75, 4.0),  # tail of mass 0.25: all at 4
        (0.9995, 4.0),  # above 1 - eps: the maximum
        (1.0, 4.0),
    ],
    ids=[
        "sigma0-mean",
        "sigma0.25",
        "sigma0.5",
        "sigma0.6-split-atom",
        "sigma0.75",
        "near1-max",
        "sigma1-max",
    ],
)
def test_cvar_hand_computed(sigma: float, expected: float) -> None:
    assert cvar(COSTS_1234, sigma).item() == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("weights", "sigma", "expected"),
    [
        ([0.9, 0.1], 0.0, 1.0),  # weighted mean 0.1 * 10
        ([0.9, 0.1], 0.5, 2.0),  # worst half: 0.4 at 0, 0.1 at 10 -> 1 / 0.5
        ([0.9, 0.1], 0.9, 10.0),  # worst 0.1 is the atom at 10
        ([9.0, 1.0], 0.5, 2.0),  # unnormalised weights give the same answer
        ([0.5, 0.5], 0.5, 10.0),
    ],
    ids=["w-mean", "w-sigma0.5", "w-sigma0.9", "w-unnormalised", "w-uniform"],
)
def test_cvar_weighted(weights: list[float], sigma: float, expected: float) -> None:
    costs = torch.tensor([0.0, 10.0], dtype=torch.float64)
    w = torch.tensor(weights, dtype=torch.float64)
    assert cvar(costs, sigma, w).item() == pytest.approx(expected, abs=1e-12)


def test_cvar_batched_with_per_row_sigma() -> None:
    costs = COSTS_1234.expand(2, 3, 4)
    sigma = torch.tensor([[0.0, 0.5, 1.0], [0.25, 0.6, 0.75]], dtype=torch.float64)
    out = cvar(costs, sigma)
    expected = torch.tensor([[2.5, 3.5, 4.0], [3.0, 3.625, 4.0]], dtype=torch.float64)
    assert out.shape == (2, 3)
    torch.testing.assert_close(out, expected)


def test_cvar_monotone_in_sigma_between_mean_and_max() -> None:
    gen = torch.Generator().manual_seed(0)
    costs = torch.rand(8, 37, generator=gen, dtype=torch.float64)
    weights = torch.rand(8, 37, generator=gen, dtype=torch.float64)
    levels = torch.linspace(0.0, 1.0, 41, dtype=torch.float64)
    values = torch.stack([cvar(costs, float(s), weights) for s in levels], dim=-1)
    assert bool((values[..., 1:] >= values[..., :-1] - 1e-12).all())
    mean = (costs * weights).sum(-1) / weights.sum(-1)
    torch.testing.assert_close(values[..., 0], mean)
    torch.testing.assert_close(values[..., -1], costs.max(-1).values)


@pytest.mark.parametrize("sigma", [0.3, 0.8, 0.95], ids=["s0.3", "s0.8", "s0.95"])
def test_cvar_gaussian_closed_form(sigma: float) -> None:
    mu, s, n = 1.0, 2.0, 400_000
    gen = torch.Generator().manual_seed(1)
    costs = mu + s * torch.randn(n, generator=gen, dtype=torch.float64)
    std_normal = NormalDist()
    expected = mu + s * std_normal.pdf(std_normal.inv_cdf(sigma)) / (1 - sigma)
    # Monte-Carlo standard error of the tail mean: s_tail / sqrt(n (1 - sigma)), s_tail <= s.
    tol = 5 * s / math.sqrt(n * (1 - sigma))
    assert cvar(costs, sigma).item() == pytest.approx(expected, abs=tol)


def test_cvar_gradient_is_tail_weights() -> None:
    costs = torch.tensor([3.0, 1.0, 4.0, 2.0], dtype=torch.float64, requires_grad=True)
    cvar(costs, 0.5).backward()
    assert costs.grad is not None
    # d/dc of mean(3, 4): 1/2 on the two tail samples, 0 elsewhere.
    torch.testing.assert_close(costs.grad, torch.tensor([0.5, 0.0, 0.5, 0.0], dtype=torch.float64))


def test_entropic_hand_computed() -> None:
    costs = torch.tensor([0.0, 1.0], dtype=torch.float64)
    assert entropic_risk(costs, 1.0).item() == pytest.approx(math.log((1 + math.e) / 2), abs=1e-12)
    weights = torch.tensor([0.75, 0.25], dtype=torch.float64)
    expected = 0.5 * math.log(0.75 + 0.25 * math.exp(2.0))
    assert entropic_risk(costs, 2.0, weights).item() == pytest.approx(expected, abs=1e-12)


def test_entropic_limits() -> None:
    costs = torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64)
    assert entropic_risk(costs, 0.0).item() == pytest.approx(1.0, abs=1e-12)
    assert entropic_risk(costs, 1e-9).item() == pytest.approx(1.0, abs=1e-8)
    # Small sigma: mean + sigma Var / 2 (second order), Var = 2/3.
    assert entropic_risk(costs, 1e-3).item() == pytest.approx(1.0 + 1e-3 / 3, abs=1e-6)
    # Large sigma: 2 - log(3) / sigma (the max minus the log of its probability mass).
    assert entropic_risk(costs, 1e4).item() == pytest.approx(2.0 - math.log(3.0) / 1e4, abs=1e-9)


def test_entropic_gaussian_closed_form() -> None:
    mu, s, sigma, n = 0.5, 0.4, 1.5, 400_000
    gen = torch.Generator().manual_seed(2)
    costs = mu + s * torch.randn(n, generator=gen, dtype=torch.float64)
    expected = mu + sigma * s**2 / 2
    assert entropic_risk(costs, sigma).item() == pytest.approx(expected, abs=5e-3)


def test_compute_risk_dispatch() -> None:
    assert compute_risk(COSTS_1234, 0.5, RiskMeasure.MEAN).item() == pytest.approx(2.5)
    assert compute_risk(COSTS_1234, 0.5, RiskMeasure.CVAR).item() == pytest.approx(3.5)
    assert compute_risk(COSTS_1234, 0.5, RiskMeasure("entropic")).item() == pytest.approx(
        entropic_risk(COSTS_1234, 0.5).item()
    )
    with pytest.raises(ValueError, match="not a valid RiskMeasure"):
        compute_risk(COSTS_1234, 0.5, RiskMeasure("var"))


@pytest.mark.parametrize("bad_sigma", [-0.1, 1.5], ids=["negative", "above1"])
def test_cvar_rejects_bad_sigma(bad_sigma: float) -> None:
    with pytest.raises(ValueError, match="sigma"):
        cvar(COSTS_1234, bad_sigma)


def test_rejects_bad_weights() -> None:
    with pytest.raises(ValueError, match="weights"):
        cvar(COSTS_1234, 0.5, torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
