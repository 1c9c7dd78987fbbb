"""Energy distance and energy score: a forecast judged as a distribution of trajectories.

Distance between two trajectories a, b (T, 2): the root mean square over the T steps of the
point distance, d(a, b) = sqrt(mean_t |a_t - b_t|^2) in metres (the Euclidean norm of the
flattened trajectory divided by sqrt(T), so that it reads like a per-step error). Final
positions are the case T = 1 (pass ``x[..., -1:, :]``).

- Energy score of samples X_1..X_n against one observed future y (Gneiting and Raftery,
  2007, "Strictly proper scoring rules, prediction, and estimation", JASA; a strictly proper
  scoring rule for multivariate outcomes): ES = E d(X, y) - 1/2 E d(X, X'). Estimated with
  the unbiased ("fair") form, the second mean over the n (n - 1) pairs i != j. A forecast of
  one deterministic trajectory (n = 1) has no spread term: its score is d(x, y).
- Energy distance between the forecast X (n samples) and a known future distribution Y
  (m samples; Szekely and Rizzo, 2013, "Energy statistics", J. Stat. Plan. Inference):
  D = 2 E d(X, Y) - E d(X, X') - E d(Y, Y'), zero if and only if the two distributions are
  equal. Estimated without bias (U-statistics: within-set means over i != j), so a forecast
  that samples the true distribution scores 0 on average, whatever n and m, and a single
  scene's estimate can be slightly negative. A set of one sample has no within-set term
  (0: a point mass).
"""

from __future__ import annotations

import torch
from torch import Tensor


def pairwise_distance(a: Tensor, b: Tensor) -> Tensor:
    """RMS-over-steps distances (B, N, M) between trajectories a (B, N, T, 2), b (B, M, T, 2)."""
    af, bf = a.double(), b.double()
    steps = af.shape[-2]
    flat_a = af.flatten(-2) / steps ** 0.5
    flat_b = bf.flatten(-2) / steps ** 0.5
    return torch.cdist(flat_a, flat_b, compute_mode="donot_use_mm_for_euclid_dist")


def _within_mean(x: Tensor) -> Tensor:
    """(B,) mean distance over the ordered pairs i != j of x (B, N, T, 2); 0 when N = 1."""
    n = x.shape[1]
    if n < 2:
        return torch.zeros(x.shape[0], dtype=torch.float64, device=x.device)
    return pairwise_distance(x, x).sum((-1, -2)) / (n * (n - 1))


def energy_score(samples: Tensor, observed: Tensor) -> Tensor:
    """(B,) fair energy score of samples (B, N, T, 2) against one future (B, T, 2) (lower wins)."""
    to_obs = pairwise_distance(samples, observed.unsqueeze(1)).squeeze(-1).mean(-1)
    return to_obs - 0.5 * _within_mean(samples)


def energy_distance(samples: Tensor, truth: Tensor) -> Tensor:
    """(B,) unbiased energy distance between samples (B, N, T, 2) and truth samples (B, M, T, 2)."""
    cross = pairwise_distance(samples, truth).mean((-1, -2))
    return 2.0 * cross - _within_mean(samples) - _within_mean(truth)


def split_half_energy_distance(truth: Tensor) -> Tensor:
    """(B,) energy distance between the first and the second half of truth (B, M, T, 2).

    The simulator scored against itself with disjoint samples: what "equal to the truth"
    reads as on this data with this many samples (0 on average, its noise beside it).
    """
    half = truth.shape[1] // 2
    return energy_distance(truth[:, :half], truth[:, half:2 * half])
