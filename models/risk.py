"""Monte-Carlo risk measures of a cost distribution, batched over any leading dimensions.

A risk measure maps the distribution of a cost C to a number between E[C] and sup C, with a
risk-sensitivity level sigma choosing where (paper, Background "Risk Measures"). Samples come
as `costs (..., N)` with optional probability `weights (..., N)` (uniform when omitted); the
level `sigma` is a float or a tensor broadcastable to the leading dimensions `(...)`.

- CVaR: the weighted estimator of Hong et al. (2014) used by the paper (docs/design.md section 1):
  sort the costs, VaR = first sorted cost whose cumulative weight reaches sigma,
  CVaR = VaR + 1 / (1 - sigma) * sum_i w_i relu(c_i - VaR). sigma = 0 gives the mean and
  sigma > 1 - eps the maximum. Differentiable with respect to the costs (the biaser's
  training target goes through it).
- Entropic risk: (1 / sigma) log E[exp(sigma C)], via logsumexp; the mean at sigma -> 0.
- Mean: the risk-neutral expectation.
"""

from __future__ import annotations

from enum import Enum
from typing import Final

import torch
from torch import Tensor

CVAR_MAX_EPS: Final[float] = 1e-3
"""sigma above 1 - CVAR_MAX_EPS returns the maximum (the 1 / (1 - sigma) factor blows up)."""

ENTROPIC_MEAN_EPS: Final[float] = 1e-6
"""sigma below this returns the mean (the limit of the entropic risk at sigma -> 0)."""

_CUMSUM_TOL: Final[float] = 1e-6
"""Tolerance on the cumulative weight so that float round-off (0.1 + 0.2 < 0.3) cannot move
the VaR to the next sample."""


class RiskMeasure(str, Enum):
    """Risk measure chosen by name (CLI and configs)."""

    MEAN = "mean"
    CVAR = "cvar"
    ENTROPIC = "entropic"


def _normalised_weights(costs: Tensor, weights: Tensor | None) -> Tensor:
    """Probability weights of the samples.

    Args:
        costs: (..., N) cost samples.
        weights: (..., N) non-negative weights (broadcastable to costs) or None for uniform.

    Returns:
        (..., N) weights summing to one along the last dimension.
    """
    if costs.shape[-1] == 0:
        raise ValueError("costs: need at least one sample along the last dimension, got 0")
    if weights is None:
        return torch.full_like(costs, 1.0 / costs.shape[-1])
    weights = weights.to(costs.dtype).expand_as(costs)
    if bool((weights < 0).any()):
        raise ValueError("weights: must be non-negative, found a negative weight")
    total = weights.sum(dim=-1, keepdim=True)
    if bool((total <= 0).any()):
        raise ValueError("weights: every row must have a positive total weight")
    return weights / total


def _sigma_tensor(sigma: float | Tensor, costs: Tensor, low: float, high: float | None) -> Tensor:
    """Risk level as a tensor broadcast to the leading dimensions of costs.

    Args:
        sigma: float or tensor broadcastable to costs.shape[:-1].
        costs: (..., N) cost samples (gives dtype, device and leading shape).
        low: smallest allowed sigma.
        high: largest allowed sigma, or None for no upper bound.

    Returns:
        (...) sigma.
    """
    sigma_t = torch.as_tensor(sigma, dtype=costs.dtype, device=costs.device)
    sigma_t = sigma_t.expand(costs.shape[:-1])
    if bool((sigma_t < low).any()) or (high is not None and bool((sigma_t > high).any())):
        bounds = f"[{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"sigma: must lie in {bounds}, got {sigma}")
    return sigma_t


def cvar(costs: Tensor, sigma: float | Tensor, weights: Tensor | None = None) -> Tensor:
    """Conditional value at risk (expected right (1 - sigma)-tail) of weighted cost samples.

    Estimator of Hong et al. (2014), as cited by the paper (section 4 and Algorithm 1).

    Args:
        costs: (..., N) cost samples.
        sigma: risk level in [0, 1], float or (...) tensor; 0 gives the mean, 1 the maximum.
        weights: (..., N) non-negative sample weights, or None for uniform.

    Returns:
        (...) CVaR estimate, differentiable with respect to costs.
    """
    w = _normalised_weights(costs, weights)
    sigma_t = _sigma_tensor(sigma, costs, 0.0, 1.0)
    sorted_costs, order = torch.sort(costs, dim=-1)
    cum_w = torch.cumsum(torch.gather(w, -1, order), dim=-1)
    # Index of the first sorted cost whose cumulative weight reaches sigma.
    below = cum_w < (sigma_t.unsqueeze(-1) - _CUMSUM_TOL)
    var_idx = below.sum(dim=-1, keepdim=True).clamp(max=costs.shape[-1] - 1)
    value_at_risk = torch.gather(sorted_costs, -1, var_idx)
    tail = (w * torch.relu(costs - value_at_risk)).sum(dim=-1)
    near_one = sigma_t > 1.0 - CVAR_MAX_EPS
    # Keep the denominator finite where the maximum is returned, so gradients stay finite.
    denom = torch.where(near_one, torch.ones_like(sigma_t), 1.0 - sigma_t)
    estimate = value_at_risk.squeeze(-1) + tail / denom
    return torch.where(near_one, costs.max(dim=-1).values, estimate)


def entropic_risk(costs: Tensor, sigma: float | Tensor, weights: Tensor | None = None) -> Tensor:
    """Entropic risk (1 / sigma) log E[exp(sigma C)] of weighted cost samples.

    Computed around the weighted mean m as m + (1 / sigma) logsumexp(sigma (c - m) + log w),
    which is exact and keeps the small-sigma limit free of cancellation.

    Args:
        costs: (..., N) cost samples.
        sigma: risk level >= 0, float or (...) tensor; sigma -> 0 gives the mean, large sigma
            tends to the maximum.
        weights: (..., N) non-negative sample weights, or None for uniform.

    Returns:
        (...) entropic risk.
    """
    w = _normalised_weights(costs, weights)
    sigma_t = _sigma_tensor(sigma, costs, 0.0, None)
    mean = (w * costs).sum(dim=-1)
    tiny = sigma_t < ENTROPIC_MEAN_EPS
    safe_sigma = torch.where(tiny, torch.ones_like(sigma_t), sigma_t).unsqueeze(-1)
    centred = costs - mean.unsqueeze(-1)
    lse = torch.logsumexp(safe_sigma * centred + torch.log(w), dim=-1)
    return torch.where(tiny, mean, mean + lse / safe_sigma.squeeze(-1))


def weighted_mean(costs: Tensor, weights: Tensor | None = None) -> Tensor:
    """Risk-neutral expectation of weighted cost samples.

    Args:
        costs: (..., N) cost samples.
        weights: (..., N) non-negative sample weights, or None for uniform.

    Returns:
        (...) weighted mean.
    """
    return (_normalised_weights(costs, weights) * costs).sum(dim=-1)


def compute_risk(
    costs: Tensor,
    sigma: float | Tensor,
    measure: RiskMeasure = RiskMeasure.CVAR,
    weights: Tensor | None = None,
) -> Tensor:
    """Risk of cost samples under the chosen measure.

    Args:
        costs: (..., N) cost samples.
        sigma: risk level, float or (...) tensor (ignored by the mean).
        measure: which risk measure.
        weights: (..., N) non-negative sample weights, or None for uniform.

    Returns:
        (...) risk.
    """
    measure = RiskMeasure(measure)
    if measure is RiskMeasure.MEAN:
        return weighted_mean(costs, weights)
    elif measure is RiskMeasure.CVAR:
        return cvar(costs, sigma, weights)
    elif measure is RiskMeasure.ENTROPIC:
        return entropic_risk(costs, sigma, weights)
    else:
        raise ValueError(f"measure: unknown risk measure {measure!r}")


def cvar_from_sorted(sorted_costs: Tensor, sigma: Tensor) -> Tensor:
    """Hong et al. CVaR of equally weighted samples already sorted ascending.

    Equal to ``cvar(sorted_costs, sigma)`` (tested), without sorting: VaR = c_k with
    k = #{i : (i + 1) / N < sigma}, CVaR = VaR + sum_{i >= k}(c_i - VaR) / (N (1 - sigma));
    sigma > 1 - eps gives the maximum. Algorithm 1 keeps the frozen CVAE's K1 costs per
    scene sorted (``models.algorithm1``), so the reference risk at any sigma is a gather and
    a suffix sum.

    Args:
        sorted_costs: (B, N) costs sorted ascending along the last axis.
        sigma: (B,) risk levels in [0, 1], on the device of ``sorted_costs``.

    Returns:
        (B,) CVaR.
    """
    n = sorted_costs.shape[-1]
    cum_w = torch.arange(1, n + 1, dtype=sorted_costs.dtype, device=sorted_costs.device) / n
    var_idx = (cum_w.unsqueeze(0) < (sigma.unsqueeze(-1) - _CUMSUM_TOL)).sum(-1)
    var_idx = var_idx.clamp(max=n - 1).unsqueeze(-1)
    suffix = torch.flip(torch.cumsum(torch.flip(sorted_costs, [-1]), -1), [-1])
    value_at_risk = torch.gather(sorted_costs, -1, var_idx).squeeze(-1)
    tail_sum = torch.gather(suffix, -1, var_idx).squeeze(-1)
    count = (n - var_idx.squeeze(-1)).to(sorted_costs.dtype)
    near_one = sigma > 1.0 - CVAR_MAX_EPS
    denom = torch.where(near_one, torch.ones_like(sigma), 1.0 - sigma)
    estimate = value_at_risk + (tail_sum - count * value_at_risk) / (n * denom)
    return torch.where(near_one, sorted_costs[:, -1], estimate)
