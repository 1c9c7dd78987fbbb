"""WOMD-specific pieces of the Table 2 metrics, as pure functions on tensors.

The displacement and risk-error metrics themselves live in `models.evaluation` and the CVaR
estimator in `models.risk`; this module only adds what the WOMD evaluation needs on top:
which agents count (WOMD's final-step rule), the error of a Monte-Carlo CVaR estimate, 95%
intervals of a mean, and the risk-error-vs-number-of-samples curves of the `--plot` figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

import torch
from torch import Tensor

from models.evaluation import MeanStderr, compute_risk_error
from models.risk import cvar

Z_95: Final[float] = 1.959963984540054
"""Two-sided 95% quantile of the standard normal (the interval mean +- Z_95 * stderr)."""


def has_valid_final_step(future_valid: Tensor) -> Tensor:
    """Which agents have a valid ground-truth position at the last future step.

    WOMD's official motion metrics skip an agent whose final ground-truth step is invalid
    (there is no final position to measure an FDE against); Table 2 follows that rule.

    Args:
        future_valid: (B, T) validity of the predicted agent's future steps.

    Returns:
        (B,) bool, True where the agent is evaluated.
    """
    if future_valid.ndim != 2 or future_valid.shape[-1] == 0:
        shape = tuple(future_valid.shape)
        raise ValueError(f"future_valid: expected (B, T) with T > 0, got {shape}")
    return future_valid[:, -1].bool()


def compute_mc_cvar_error(costs: Tensor, sigma: float | Tensor, target_risk: Tensor) -> Tensor:
    """Error of the Monte-Carlo CVaR estimate of a few unbiased samples against a target.

    This is how an ordinary forecaster estimates risk (sample, then take the empirical CVaR);
    RAP's estimate is instead the plain mean of its biased samples (`compute_risk_error`).

    Args:
        costs: (B, K) costs of K unbiased forecast samples.
        sigma: CVaR level in [0, 1], float or (B,).
        target_risk: (B,) the risk to compare with (reference or true CVaR).

    Returns:
        (B,) signed error, estimate minus target.
    """
    if costs.shape[0] != target_risk.shape[0]:
        raise ValueError(
            f"costs {tuple(costs.shape)} and target_risk {tuple(target_risk.shape)} "
            "disagree on the batch size"
        )
    return cvar(costs, sigma) - target_risk


def normal_interval(stat: MeanStderr, z: float = Z_95) -> tuple[float, float]:
    """Normal-approximation interval of a mean: (mean - z stderr, mean + z stderr)."""
    return (stat.mean - z * stat.stderr, stat.mean + z * stat.stderr)


def intervals_apart(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Tell whether two closed intervals (lo, hi) do not overlap."""
    return a[1] < b[0] or b[1] < a[0]


def sample_counts(max_samples: int) -> list[int]:
    """Numbers of samples of the risk-vs-samples curve: 1, 2, 4, ... up to ``max_samples``.

    ``max_samples`` itself is included even when it is not a power of two.
    """
    if max_samples < 1:
        raise ValueError(f"max_samples: must be >= 1, got {max_samples}")
    counts = [1 << k for k in range(max_samples.bit_length()) if (1 << k) <= max_samples]
    if counts[-1] != max_samples:
        counts.append(max_samples)
    return counts


def risk_error_curves(
    biased_costs: Tensor,
    unbiased_costs: Tensor,
    reference_risk: Tensor,
    sigma: float,
    counts: Sequence[int],
) -> dict[str, Tensor]:
    """Risk-estimation errors of the two estimators for growing numbers of samples.

    "biased (RAP)": mean cost of the first n biased samples; "unbiased (MC CVaR)": empirical
    CVaR of the first n unbiased samples (both against the same reference risk). The samples
    must be in random order (i.i.d. draws as they come), so that "first n" is a fair draw.

    Args:
        biased_costs: (B, N) costs of N biased samples.
        unbiased_costs: (B, N') costs of N' unbiased samples, drawn apart from the reference.
        reference_risk: (B,) reference CVaR at ``sigma``.
        sigma: CVaR level of the unbiased estimator.
        counts: numbers of samples n, each at most N and N'.

    Returns:
        label -> (len(counts), B) signed errors.
    """
    largest = max(counts)
    if largest > biased_costs.shape[-1] or largest > unbiased_costs.shape[-1]:
        raise ValueError(
            f"counts go up to {largest} but only {biased_costs.shape[-1]} biased and "
            f"{unbiased_costs.shape[-1]} unbiased samples were given"
        )
    rap = [compute_risk_error(biased_costs[:, :n], reference_risk) for n in counts]
    mc = [compute_mc_cvar_error(unbiased_costs[:, :n], sigma, reference_risk) for n in counts]
    return {"biased (RAP)": torch.stack(rap), "unbiased (MC CVaR)": torch.stack(mc)}


def summarise_curve(errors: Tensor) -> dict[str, list[float]]:
    """Mean and 5% / 95% quantiles over scenes of each row of a (C, B) error curve."""
    values = errors.detach().double()
    q = torch.quantile(values, torch.tensor([0.05, 0.95], dtype=values.dtype), dim=-1)
    return {"mean": values.mean(-1).tolist(), "q05": q[0].tolist(), "q95": q[1].tolist()}
