"""The time-discounted trajectory cost with steps other than 1 s (models/cost.py).

The discount is per *second*: step k, at time k * dt_s, weighs discount_per_s ** (k * dt_s).
A test with dt_s = 1 cannot tell that from discount_per_s ** k (one weight per step).
"""

from __future__ import annotations

import pytest
import torch

from models.cost import CostReduction, TTCCostConfig, reduce_over_time


def _discounted(discount_per_s: float, dt_s: float) -> TTCCostConfig:
    return TTCCostConfig(
        reduction=CostReduction.DISCOUNTED, discount_per_s=discount_per_s, dt_s=dt_s
    )


def test_half_second_steps_known_answer() -> None:
    # Steps at 0, 0.5, 1.0 s with 0.25 per second: weights 1, 0.5, 0.25.
    per_step = torch.tensor([4.0, 2.0, 8.0], dtype=torch.float64)
    got = reduce_over_time(per_step, _discounted(0.25, 0.5))
    assert got.item() == pytest.approx((4.0 + 0.5 * 2.0 + 0.25 * 8.0) / 1.75)  # = 4.0
    assert got.item() == pytest.approx(4.0)


def test_didactic_step_closed_form() -> None:
    # 45 steps of 0.1 s, 0.6 per second, a cost of 1 at the last step only: the weight of
    # step 44 (t = 4.4 s) over the geometric sum of ratio 0.6 ** 0.1.
    per_step = torch.zeros(45, dtype=torch.float64)
    per_step[-1] = 1.0
    ratio = 0.6**0.1
    expected = 0.6**4.4 / ((1 - ratio**45) / (1 - ratio))
    got = reduce_over_time(per_step, _discounted(0.6, 0.1))
    assert got.item() == pytest.approx(expected, rel=1e-12)


def test_same_horizon_at_two_rates_weighs_time_alike() -> None:
    # A cost of 1 during the first second only, sampled at 1 s and at 0.25 s steps over 4 s:
    # a discount over time gives (nearly) the same weight share to that first second.
    coarse = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    fine = torch.zeros(16, dtype=torch.float64)
    fine[:4] = 1.0
    a = reduce_over_time(coarse, _discounted(0.5, 1.0)).item()
    b = reduce_over_time(fine, _discounted(0.5, 0.25)).item()
    share_coarse = 1.0 / (1 + 0.5 + 0.25 + 0.125)
    w = [0.5 ** (0.25 * k) for k in range(16)]
    share_fine = sum(w[:4]) / sum(w)
    assert a == pytest.approx(share_coarse) and b == pytest.approx(share_fine)
    assert abs(a - b) < 0.06  # per-step weights (0.5 ** k) would give b = 0.94 instead
