"""Known-answer tests of rho, the penalty schedule and the sigma samplers (models/objectives.py)."""

from __future__ import annotations

import math

import pytest
import torch

from models.objectives import (
    PenaltySchedule,
    RhoForm,
    SigmaSampler,
    asymmetric_risk_loss,
    sample_sigma,
)


@pytest.mark.parametrize(
    ("error", "paper", "continuous"),
    [
        (-0.01, 2.0, 2.0),  # under-estimate: linear s|e|
        (0.001, 0.2, 0.2),  # small over-estimate: linear
        (0.005, 1.0, 1.0),  # s e = 1: still the linear branch
        (0.01, math.log(2.0), 1.0 + math.log(2.0)),  # s e = 2: logarithmic
        (0.5, math.log(100.0), 1.0 + math.log(100.0)),
    ],
    ids=["under", "small-over", "at-kink", "se2", "se100"],
)
def test_rho_values(error: float, paper: float, continuous: float) -> None:
    e = torch.tensor(error, dtype=torch.float64)
    assert asymmetric_risk_loss(e, 200.0, RhoForm.PAPER).item() == pytest.approx(paper)
    assert asymmetric_risk_loss(e, 200.0, RhoForm.CONTINUOUS).item() == pytest.approx(continuous)


def test_rho_paper_jumps_continuous_does_not() -> None:
    e = torch.tensor([0.005, 0.005 + 1e-9], dtype=torch.float64)
    paper = asymmetric_risk_loss(e, 200.0, RhoForm.PAPER)
    cont = asymmetric_risk_loss(e, 200.0, RhoForm.CONTINUOUS)
    assert (paper[0] - paper[1]).item() == pytest.approx(1.0, abs=1e-5)
    assert (cont[1] - cont[0]).item() == pytest.approx(0.0, abs=1e-5)


def test_rho_gradient_finite_both_sides() -> None:
    e = torch.tensor([-0.02, 0.0025, 0.05], dtype=torch.float64, requires_grad=True)
    asymmetric_risk_loss(e, 200.0).sum().backward()
    assert e.grad is not None
    # d/de: -s, +s, then 1/e.
    torch.testing.assert_close(e.grad, torch.tensor([-200.0, 200.0, 20.0], dtype=torch.float64))


def test_penalty_schedule_values() -> None:
    sched = PenaltySchedule(initial_ratio=3.33, growth=1.5, max_ratio=1e5, total=2.0)
    assert sched.alpha(0) == pytest.approx(2.0 * 3.33 / 4.33)
    assert sched.beta(0) == pytest.approx(2.0 / 4.33)
    assert sched.ratio(2) == pytest.approx(3.33 * 2.25)
    assert sched.ratio(100) == pytest.approx(1e5)  # capped
    assert sched.alpha(100) == pytest.approx(2.0 * 1e5 / (1e5 + 1))
    for epoch in (0, 1, 5, 50, 10_000):
        assert sched.alpha(epoch) + sched.beta(epoch) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="growth"):
        PenaltySchedule(growth=0.5)


def test_log_uniform_sampler_matches_closed_form() -> None:
    n = 200_000
    gen = torch.Generator().manual_seed(0)
    sigma = sample_sigma((n,), SigmaSampler.LOG_UNIFORM, gen).double()
    assert float(sigma.min()) >= 0.0 and float(sigma.max()) <= 1.0
    # E[sigma] = (4 - E[4^U]) / 3 with E[4^U] = 3 / ln 4.
    mean = 4.0 / 3.0 - 1.0 / math.log(4.0)
    se = float(sigma.std()) / math.sqrt(n)
    assert float(sigma.mean()) == pytest.approx(mean, abs=5 * se)
    # CDF: P(sigma <= s) = 1 - log_4(4 - 3 s).
    p_half = 1.0 - math.log(2.5, 4.0)
    assert float((sigma <= 0.5).double().mean()) == pytest.approx(p_half, abs=5e-3)


def test_uniform_sampler_and_reproducibility() -> None:
    a = sample_sigma((50_000,), SigmaSampler.UNIFORM, torch.Generator().manual_seed(3))
    b = sample_sigma((50_000,), SigmaSampler.UNIFORM, torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b)
    assert float(a.mean()) == pytest.approx(0.5, abs=5e-3)
    assert sample_sigma((2, 3), SigmaSampler("log-uniform")).shape == (2, 3)
