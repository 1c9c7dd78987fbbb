"""Known-answer tests of the WOMD evaluation metrics (hand-computed cases)."""

from __future__ import annotations

import math

import pytest
import torch

from models.evaluation import MeanStderr
from models.womd.metrics import (
    Z_95,
    compute_mc_cvar_error,
    has_valid_final_step,
    intervals_apart,
    normal_interval,
    risk_error_curves,
    sample_counts,
    summarise_curve,
)


def test_valid_final_step_rule() -> None:
    valid = torch.ones(3, 80, dtype=torch.bool)
    valid[1, -1] = False  # final step missing: excluded
    valid[2, :40] = False  # early steps missing only: kept
    assert has_valid_final_step(valid).tolist() == [True, False, True]


def test_valid_final_step_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match="future_valid"):
        has_valid_final_step(torch.ones(80, dtype=torch.bool))


@pytest.mark.parametrize(
    ("costs", "sigma", "target", "expected"),
    [
        ([1.0, 2.0, 3.0, 4.0], 0.0, 2.0, 0.5),  # CVaR_0 = mean 2.5
        ([1.0, 2.0, 3.0, 4.0], 0.5, 3.0, 0.5),  # CVaR_0.5 = mean of {3, 4} = 3.5
        ([1.0, 2.0, 3.0, 4.0], 0.75, 4.0, 0.0),  # CVaR_0.75 = 4
        ([1.0, 2.0, 3.0, 4.0], 1.0, 5.0, -1.0),  # max = 4
        ([4.0, 1.0, 3.0, 2.0], 0.5, 0.0, 3.5),  # order of the samples does not matter
    ],
    ids=["mean", "upper-half", "top-quarter", "max", "unsorted"],
)
def test_mc_cvar_error_known_answers(
    costs: list[float], sigma: float, target: float, expected: float
) -> None:
    err = compute_mc_cvar_error(torch.tensor([costs]), sigma, torch.tensor([target]))
    assert err.item() == pytest.approx(expected, abs=1e-6)


def test_mc_cvar_error_rejects_batch_mismatch() -> None:
    with pytest.raises(ValueError, match="batch size"):
        compute_mc_cvar_error(torch.ones(2, 4), 0.5, torch.ones(3))


def test_normal_interval_and_separation() -> None:
    lo, hi = normal_interval(MeanStderr(mean=1.0, stderr=0.5, n=10))
    assert (lo, hi) == pytest.approx((1.0 - 0.5 * Z_95, 1.0 + 0.5 * Z_95))
    assert Z_95 == pytest.approx(1.96, abs=1e-3)
    assert intervals_apart((0.0, 1.0), (1.5, 2.0))
    assert intervals_apart((1.5, 2.0), (0.0, 1.0))
    assert not intervals_apart((0.0, 1.0), (0.9, 2.0))


@pytest.mark.parametrize(
    ("max_samples", "expected"),
    [(1, [1]), (256, [1, 2, 4, 8, 16, 32, 64, 128, 256]), (20, [1, 2, 4, 8, 16, 20])],
    ids=["one", "power-of-two", "other"],
)
def test_sample_counts(max_samples: int, expected: list[int]) -> None:
    assert sample_counts(max_samples) == expected


def test_risk_error_curves_known_answer() -> None:
    # One scene, costs 1..4 for both estimators, reference risk 3.
    costs = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    curves = risk_error_curves(costs, costs, torch.tensor([3.0]), sigma=0.5, counts=[1, 2, 4])
    # RAP: mean of the first n: 1, 1.5, 2.5 -> errors -2, -1.5, -0.5.
    assert curves["biased (RAP)"][:, 0].tolist() == pytest.approx([-2.0, -1.5, -0.5])
    # MC CVaR_0.5 of the first n: {1} -> 1, {1, 2} -> 2, {1..4} -> 3.5.
    assert curves["unbiased (MC CVaR)"][:, 0].tolist() == pytest.approx([-2.0, -1.0, 0.5])
    with pytest.raises(ValueError, match="counts go up to 8"):
        risk_error_curves(costs, costs, torch.tensor([3.0]), 0.5, [8])


def test_summarise_curve() -> None:
    errors = torch.arange(21, dtype=torch.float64)[None]  # one count, 21 scenes 0..20
    out = summarise_curve(errors)
    assert out["mean"] == [10.0]
    assert out["q05"][0] == pytest.approx(1.0) and out["q95"][0] == pytest.approx(19.0)
    assert math.isfinite(out["q95"][0])
