"""Known-answer tests of the forecast and risk metrics, and of the Table 3 writers."""

from __future__ import annotations

import math

import pytest
import torch

from models.evaluation import (
    compute_fde,
    compute_min_fde,
    compute_risk_error,
    final_displacement,
    mean_and_stderr,
)


def _forecasts(finals: list[list[tuple[float, float]]], steps: int = 3) -> torch.Tensor:
    """(B, K, T, 2) forecasts whose last step is given; earlier steps are junk (ignored)."""
    out = torch.full((len(finals), len(finals[0]), steps, 2), 99.0)
    out[:, :, -1] = torch.tensor(finals)
    return out


def _truth(finals: list[tuple[float, float]], steps: int = 3) -> torch.Tensor:
    out = torch.full((len(finals), steps, 2), -7.0)
    out[:, -1] = torch.tensor(finals)
    return out


# One scene, samples ending 3-4-5 triangle away, on target, and 1 m off in y.
CASES = [
    # finals of samples, final of ground truth, expected minFDE, expected FDE (mean over K)
    ([[(3.0, 4.0), (0.0, 0.0), (0.0, 1.0)]], [(0.0, 0.0)], [0.0], [(5.0 + 0.0 + 1.0) / 3]),
    ([[(1.0, 1.0), (2.0, 2.0)]], [(1.0, 2.0)], [1.0], [1.0]),
    ([[(6.0, 8.0)]], [(0.0, 0.0)], [10.0], [10.0]),
    ([[(0.0, 0.0), (0.0, 2.0)], [(5.0, 5.0), (4.0, 5.0)]], [(0.0, 1.0), (1.0, 1.0)],
     [1.0, 5.0], [1.0, (math.sqrt(32.0) + 5.0) / 2]),
]


@pytest.mark.parametrize(("finals", "truth", "min_fde", "fde"), CASES,
                         ids=["on-target-sample", "two-equidistant", "single-sample",
                              "two-scenes"])
def test_min_fde_and_fde_hand_computed(finals, truth, min_fde, fde) -> None:
    forecasts, gt = _forecasts(finals), _truth(truth)
    torch.testing.assert_close(compute_min_fde(forecasts, gt), torch.tensor(min_fde))
    torch.testing.assert_close(compute_fde(forecasts, gt), torch.tensor(fde))


def test_only_the_final_step_counts() -> None:
    forecasts = _forecasts([[(1.0, 0.0)]])
    gt = _truth([(0.0, 0.0)])
    forecasts[:, :, 0] = 1000.0
    assert float(compute_min_fde(forecasts, gt)) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("costs", "reference", "expected"),
    [([[0.0, 0.0, 1.0, 1.0]], [0.5], [0.0]),
     ([[0.2, 0.4, 0.6, 0.8]], [1.0], [-0.5]),
     ([[2.0, 2.0, 2.0, 2.0], [0.0, 0.0, 0.0, 0.4]], [1.5, 0.0], [0.5, 0.1])],
    ids=["exact", "under-estimate", "two-scenes-over"],
)
def test_risk_error_hand_computed(costs, reference, expected) -> None:
    error = compute_risk_error(torch.tensor(costs), torch.tensor(reference))
    torch.testing.assert_close(error, torch.tensor(expected))


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="disagree"):
        final_displacement(torch.zeros(2, 3, 4, 2), torch.zeros(3, 4, 2))
    with pytest.raises(ValueError, match="batch"):
        compute_risk_error(torch.zeros(2, 4), torch.zeros(3))


def test_mean_and_stderr_hand_computed() -> None:
    stats = mean_and_stderr(torch.tensor([1.0, 2.0, 3.0, 4.0, float("nan")]))
    # mean 2.5, sample std sqrt(5/3), n = 4 (NaN ignored)
    assert stats.n == 4
    assert stats.mean == pytest.approx(2.5)
    assert stats.stderr == pytest.approx(math.sqrt(5.0 / 3.0) / 2.0)
    assert stats.format() == "2.50 +- 0.65"
    with pytest.raises(ValueError):
        mean_and_stderr(torch.tensor([float("nan")]))


def test_one_value_has_no_standard_error_and_its_interval_is_never_apart() -> None:
    from models.womd.metrics import intervals_apart, normal_interval

    one, other = mean_and_stderr(torch.tensor([0.5])), mean_and_stderr(torch.tensor([0.504]))
    assert one.n == 1 and math.isnan(one.stderr) and not one.has_stderr
    assert one.format() == "0.50 (n=1, no stderr)"
    assert not intervals_apart(normal_interval(one), normal_interval(other))
    two = mean_and_stderr(torch.tensor([0.5, 0.7]))
    assert two.has_stderr and two.stderr == pytest.approx(0.1)  # std 0.1414 / sqrt(2)
    assert two.format() == "0.60 +- 0.10"
