"""Energy distance and energy score against hand computations (models.latent.energy)."""

from __future__ import annotations

import pytest
import torch

from models.latent.energy import (
    energy_distance,
    energy_score,
    pairwise_distance,
    split_half_energy_distance,
)


def _pts(*xs: float) -> torch.Tensor:
    """Final positions on the x axis: (1, N, 1, 2)."""
    return torch.tensor([[[[x, 0.0]] for x in xs]], dtype=torch.float64)


def test_pairwise_distance_is_rms_over_steps() -> None:
    a = torch.zeros(1, 1, 2, 2, dtype=torch.float64)
    b = torch.tensor([[[[3.0, 4.0], [0.0, 0.0]]]], dtype=torch.float64)  # |.| = 5 then 0
    assert float(pairwise_distance(a, b)) == pytest.approx((25.0 / 2) ** 0.5)


def test_energy_distance_hand_computed() -> None:
    # X = {0, 2}, Y = {1, 5}: cross mean (1 + 5 + 1 + 3) / 4 = 2.5; within X 2, within Y 4
    # (pairs i != j): D = 2 * 2.5 - 2 - 4 = -1 (the unbiased estimate can be negative).
    assert float(energy_distance(_pts(0, 2), _pts(1, 5))) == pytest.approx(-1.0)
    # X = {0, 0}, Y = {10, 10}: 2 * 10 - 0 - 0.
    assert float(energy_distance(_pts(0, 0), _pts(10, 10))) == pytest.approx(20.0)
    # a point mass against {1, 3}: 2 * 2 - 0 - 2
    assert float(energy_distance(_pts(0), _pts(1, 3))) == pytest.approx(2.0)


def test_energy_score_hand_computed() -> None:
    y = torch.tensor([[[1.0, 0.0]]], dtype=torch.float64)  # (1, 1, 2)
    # X = {0, 4}: mean |X - y| = (1 + 3) / 2 = 2; fair spread 1/2 * 4 = 2 -> ES 0
    assert float(energy_score(_pts(0, 4), y)) == pytest.approx(0.0)
    # one deterministic forecast: its distance
    assert float(energy_score(_pts(4), y)) == pytest.approx(3.0)


def test_samples_of_the_truth_score_at_the_floor() -> None:
    """A forecast that samples the true distribution: energy distance 0 on average, as the
    truth's own split halves; a shifted one is far above."""
    g = torch.Generator().manual_seed(0)
    b, t = 400, 5
    truth = torch.randn(b, 64, t, 2, generator=g, dtype=torch.float64)
    same = torch.randn(b, 16, t, 2, generator=g, dtype=torch.float64)
    shifted = same + 1.0
    d_same = energy_distance(same, truth)
    d_floor = split_half_energy_distance(truth)
    d_shift = energy_distance(shifted, truth)
    se = float(d_same.std() / b ** 0.5)
    assert abs(float(d_same.mean())) < 3 * se
    assert abs(float(d_floor.mean())) < 3 * float(d_floor.std() / b ** 0.5)
    assert float(d_shift.mean()) > 20 * se


def test_energy_score_is_proper_on_average() -> None:
    """The true distribution's expected score is below a too-wide and a too-narrow one's."""
    g = torch.Generator().manual_seed(1)
    b = 4000
    y = torch.randn(b, 1, 2, generator=g, dtype=torch.float64)
    base = torch.randn(b, 16, 1, 2, generator=g, dtype=torch.float64)
    scores = {scale: float(energy_score(scale * base, y).mean()) for scale in (0.3, 1.0, 3.0)}
    assert scores[1.0] < scores[0.3] and scores[1.0] < scores[3.0]
