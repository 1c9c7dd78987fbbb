"""`cvar_from_sorted`: the CVaR of equally weighted sorted samples, by hand and against `cvar`.

Equal weights of N samples; a sample repeated m times carries weight m / N, which is how the
weighted cases below are written (0 nine times and 10 once: weights 0.9 and 0.1).
"""

from __future__ import annotations

import pytest
import torch

from models.risk import cvar, cvar_from_sorted

SORTED_1234 = [1.0, 2.0, 3.0, 4.0]
NINE_ZEROS_A_TEN = [0.0] * 9 + [10.0]


@pytest.mark.parametrize(
    ("costs", "sigma", "expected"),
    [
        (SORTED_1234, 0.0, 2.5),  # the mean
        (SORTED_1234, 0.25, 3.0),  # mean(2, 3, 4)
        (SORTED_1234, 0.5, 3.5),  # mean(3, 4)
        (SORTED_1234, 0.6, 3.625),  # VaR 3, tail 0.4: (0.15 x 3 + 0.25 x 4) / 0.4
        (SORTED_1234, 0.75, 4.0),
        (SORTED_1234, 0.9995, 4.0),  # above 1 - eps: the maximum
        (SORTED_1234, 1.0, 4.0),
        (NINE_ZEROS_A_TEN, 0.0, 1.0),  # weighted mean 0.1 x 10
        (NINE_ZEROS_A_TEN, 0.5, 2.0),  # worst half: 0.4 at 0 and 0.1 at 10, / 0.5
        (NINE_ZEROS_A_TEN, 0.8, 5.0),  # worst 0.2: 0.1 at 0 and 0.1 at 10, / 0.2
        (NINE_ZEROS_A_TEN, 0.9, 10.0),  # worst 0.1: the atom at 10
        ([2.0, 2.0, 2.0], 0.7, 2.0),  # a constant: itself at any level
    ],
    ids=["mean", "s0.25", "s0.5", "s0.6-split-atom", "s0.75", "near1-max", "s1-max",
         "w-mean", "w-s0.5", "w-s0.8", "w-s0.9-atom", "constant"],
)
def test_cvar_from_sorted_hand_computed(costs: list[float], sigma: float,
                                        expected: float) -> None:
    got = cvar_from_sorted(torch.tensor([costs], dtype=torch.float64),
                           torch.tensor([sigma], dtype=torch.float64))
    assert got.shape == (1,)
    assert float(got) == pytest.approx(expected, abs=1e-12)


def test_rows_take_their_own_sigma() -> None:
    rows = torch.tensor([SORTED_1234, [0.0, 0.0, 0.0, 8.0], [-4.0, -3.0, -2.0, -1.0]],
                        dtype=torch.float64)
    sigma = torch.tensor([0.5, 0.75, 0.0], dtype=torch.float64)
    got = cvar_from_sorted(rows, sigma)
    torch.testing.assert_close(got, torch.tensor([3.5, 8.0, -2.5], dtype=torch.float64))


def test_equals_the_weighted_cvar_of_the_distinct_values() -> None:
    """Sorted samples with repeats against `cvar` of the distinct values with their counts."""
    gen = torch.Generator().manual_seed(0)
    values = torch.sort(torch.randn(6, generator=gen, dtype=torch.float64)).values
    counts = torch.tensor([3, 1, 4, 1, 5, 2])
    repeated = torch.repeat_interleave(values, counts).unsqueeze(0)
    for sigma in (0.0, 0.1, 0.3, 0.5, 0.77, 0.95, 1.0):
        s = torch.tensor([sigma], dtype=torch.float64)
        want = cvar(values, sigma, counts.to(torch.float64))
        assert float(cvar_from_sorted(repeated, s)) == pytest.approx(float(want), abs=1e-12)
