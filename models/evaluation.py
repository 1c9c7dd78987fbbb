"""Forecast and risk-estimation metrics (Tables 2 and 3) as pure functions, and summaries.

All metrics return one value per scene; :func:`mean_and_stderr` turns them into the
"mean +- standard error" of the paper's tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


def final_displacement(forecasts_m: Tensor, ground_truth_m: Tensor) -> Tensor:
    """Final-step L2 error of every sample.

    Args:
        forecasts_m: (B, K, T, 2) forecast samples.
        ground_truth_m: (B, T, 2) ground truth.

    Returns:
        (B, K) metres.
    """
    same_batch = forecasts_m.shape[0] == ground_truth_m.shape[0]
    if not same_batch or forecasts_m.shape[-2:] != ground_truth_m.shape[-2:]:
        raise ValueError(
            f"forecasts {tuple(forecasts_m.shape)} and ground truth "
            f"{tuple(ground_truth_m.shape)} disagree on batch or (T, 2)"
        )
    return torch.linalg.vector_norm(forecasts_m[:, :, -1] - ground_truth_m[:, None, -1], dim=-1)


def compute_min_fde(forecasts_m: Tensor, ground_truth_m: Tensor) -> Tensor:
    """minFDE(K): the smallest final-step L2 error over the K samples.

    Args:
        forecasts_m: (B, K, T, 2).
        ground_truth_m: (B, T, 2).

    Returns:
        (B,) metres.
    """
    return final_displacement(forecasts_m, ground_truth_m).min(dim=-1).values


def compute_fde(forecasts_m: Tensor, ground_truth_m: Tensor) -> Tensor:
    """FDE(1): the final-step L2 error of a single sample, averaged over the K samples given.

    Args:
        forecasts_m: (B, K, T, 2); K = 1 is the paper's FDE(1), K > 1 averages K such values.
        ground_truth_m: (B, T, 2).

    Returns:
        (B,) metres.
    """
    return final_displacement(forecasts_m, ground_truth_m).mean(dim=-1)


def compute_risk_error(biased_costs: Tensor, reference_risk: Tensor) -> Tensor:
    """Risk error(K): mean cost of K biased samples minus the reference risk.

    Args:
        biased_costs: (B, K) costs of the biased forecast samples.
        reference_risk: (B,) reference risk (CVaR of many unbiased samples).

    Returns:
        (B,) signed error (positive = risk over-estimated); abs() gives risk |error|(K).
    """
    if biased_costs.shape[0] != reference_risk.shape[0]:
        raise ValueError(
            f"biased_costs {tuple(biased_costs.shape)} and reference_risk "
            f"{tuple(reference_risk.shape)} disagree on the batch size"
        )
    return biased_costs.mean(dim=-1) - reference_risk


@dataclass(frozen=True)
class MeanStderr:
    """A mean and its standard error (sample std / sqrt(n)).

    With fewer than two values the standard error is undefined: ``stderr`` is NaN, so any
    interval built from it is NaN too and never counts as apart from another (one agent's
    error says nothing about the spread).
    """

    mean: float
    stderr: float
    n: int

    @property
    def has_stderr(self) -> bool:
        """Whether the standard error is defined (n >= 2)."""
        return self.n >= 2 and not math.isnan(self.stderr)

    def format(self, digits: int = 2) -> str:
        """Like the paper: ``0.45 +- 0.00``; ``0.45 (n=1, no stderr)`` below two values."""
        if not self.has_stderr:
            return f"{self.mean:.{digits}f} (n={self.n}, no stderr)"
        return f"{self.mean:.{digits}f} +- {self.stderr:.{digits}f}"


def mean_and_stderr(values: Tensor) -> MeanStderr:
    """Mean and standard error of per-scene values (B,), ignoring NaN entries.

    The standard error needs two values at least; with one it is NaN (see `MeanStderr`).

    Raises:
        ValueError: when no finite value is left.
    """
    flat = values.detach().double().flatten()
    flat = flat[~torch.isnan(flat)]
    n = int(flat.numel())
    if n == 0:
        raise ValueError("mean_and_stderr: no values")
    std = float(flat.std(unbiased=True)) if n > 1 else math.nan
    return MeanStderr(float(flat.mean()), std / math.sqrt(n), n)
