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


def masked_energy_score(samples: Tensor, observed: Tensor, valid: Tensor,
                        pair_weights: Tensor | None = None,
                        obs_weights: Tensor | None = None, eps: float = 1e-6) -> Tensor:
    """(B,) differentiable energy score of samples against one partly observed future.

    The training form of :func:`energy_score`: distances over the observed steps only,
    d(a, b) = sqrt(sum_t v_t |a_t - b_t|^2 / sum_t v_t + eps) (the same mask in both terms,
    so the score stays proper on the observed coordinates), in the samples' dtype, with
    ``eps`` keeping the gradient finite at d = 0. A row with no observed step scores 0.

    Args:
        samples: (B, N, T, 2) forecast samples (N >= 2 without ``pair_weights``).
        observed: (B, T, 2) the recorded future.
        valid: (B, T) which steps are observed.
        pair_weights: (B, N, N) weights of the spread term's pairs (diagonal ignored), or
            None for the fair estimator's 1 / (N (N - 1)).
        obs_weights: (B, N) weights of the samples in the first term, or None for 1 / N.
            Weighted samples (one set per mixture component) keep the expectation exact
            over the components: see ``mixture_energy_weights``.
        eps: added under the square root.
    """
    w = valid.to(samples.dtype)
    count = w.sum(-1).clamp(min=1.0)
    to_obs = (((samples - observed.unsqueeze(1)) ** 2).sum(-1) * w.unsqueeze(1)).sum(-1)
    to_obs = (to_obs / count[:, None] + eps).sqrt()  # (B, N)
    diff = samples.unsqueeze(2) - samples.unsqueeze(1)  # (B, N, N, T, 2)
    within = ((diff ** 2).sum(-1) * w[:, None, None, :]).sum(-1)
    within = (within / count[:, None, None] + eps).sqrt()  # (B, N, N)
    n = samples.shape[1]
    off = 1.0 - torch.eye(n, dtype=samples.dtype, device=samples.device)
    if pair_weights is None:
        if n < 2:
            raise ValueError(f"masked_energy_score: needs at least 2 samples, got {n}")
        pair_weights = off.expand_as(within) / (n * (n - 1))
    first = to_obs.mean(-1) if obs_weights is None else (obs_weights * to_obs).sum(-1)
    score = first - 0.5 * (pair_weights * off * within).sum((-1, -2))
    return score * (valid.any(-1)).to(samples.dtype)


def mixture_energy_weights(weights: Tensor, per_component: int) -> tuple[Tensor, Tensor]:
    """Sample and pair weights for ``per_component`` draws from each of K components.

    With samples ordered component by component (as ``draw_per_component`` returns them),
    E sum_i a_i d(X_i, y) = sum_c pi_c E d(X_c, y) and E sum_{i != j} W_ij d(X_i, X_j) =
    sum_{c, c'} pi_c pi_c' E d(X_c, X'_c'), exactly in the components (Monte-Carlo in z
    only): a_i = pi_c / n, W_ij = pi_c pi_c' / n^2 across components and
    pi_c^2 / (n (n - 1)) for two distinct draws of the same component.

    Args:
        weights: (B, K) component weights pi.
        per_component: n >= 2 draws per component.

    Returns:
        (obs_weights (B, K n), pair_weights (B, K n, K n)).
    """
    n = per_component
    if n < 2:
        raise ValueError(f"mixture_energy_weights: needs at least 2 draws per component, "
                         f"got {n}")
    a = weights.repeat_interleave(n, dim=-1) / n
    pair = a.unsqueeze(-1) * a.unsqueeze(-2)
    k = weights.shape[-1]
    same = torch.block_diag(*[torch.ones(n, n, dtype=weights.dtype,
                                         device=weights.device)] * k).bool()
    pair = torch.where(same, pair * n / (n - 1), pair)
    return a, pair
