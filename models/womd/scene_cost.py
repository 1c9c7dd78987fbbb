"""TTC cost on WOMD: the ego's ground-truth future (the robot's plan) against each forecast.

DESIGN.md sections 1 and 3 and docs/womd.md "Cost". Per future step t (80 steps, 0.1 s):
- ego: its recorded position and velocity (vx, vy) at step t (row 1 of the batch);
- forecast: its position at t and the backward finite-difference velocity (the first step
  differences against the predicted agent's current position), as for every forecast source
  (model samples, ground truth, baselines), so all are costed alike;
- the per-step cost of `models.cost.ttc_cost_per_step` (min relative speed 0.1 m/s, scale 10
  by default on WOMD);
- steps where the ego's future is invalid are left out: the trajectory cost is the mean over
  the valid ego steps (or their time-discounted mean), and 0 when the ego has no valid future
  step (nothing to collide with is known).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from models.cost import CostReduction, TTCCostConfig, finite_difference_velocity, ttc_cost_per_step
from models.womd.config import DT_S, PAST_STEPS
from preprocess.data.loader import EGO_ROW, PREDICTED_ROW, TorchSampleBatch

WOMD_COST_DEFAULTS: dict[str, Any] = {"min_relative_speed_mps": 0.1, "scale": 10.0}
"""The reference's WOMD cost settings over `TTCCostConfig`'s didactic defaults."""


def womd_cost_config(overrides: dict[str, Any]) -> TTCCostConfig:
    """TTC cost parameters: WOMD defaults, then a preset's ``cost`` section.

    Raises:
        ValueError: an unknown or invalid field, naming it.
    """
    try:
        return TTCCostConfig(**{**WOMD_COST_DEFAULTS, **overrides})
    except TypeError as exc:
        raise ValueError(f"cost: {exc}") from exc


def masked_time_mean(per_step: Tensor, valid: Tensor, config: TTCCostConfig) -> Tensor:
    """Reduce (..., T) per-step costs over the valid steps (mean, or time-discounted mean).

    Args:
        per_step: (..., T) costs.
        valid: (..., T) bool (broadcast with ``per_step``).
        config: the reduction and, for the discounted mean, discount_per_s and dt_s.

    Returns:
        (...) costs; 0 where no step is valid.
    """
    weight = valid.to(per_step.dtype)
    if config.reduction is CostReduction.DISCOUNTED:
        steps = torch.arange(per_step.shape[-1], dtype=per_step.dtype, device=per_step.device)
        weight = weight * torch.pow(torch.tensor(config.discount_per_s, dtype=per_step.dtype),
                                    steps * config.dt_s).to(per_step.device)
    elif config.reduction is not CostReduction.MEAN:
        raise ValueError(f"cost.reduction: unknown reduction {config.reduction!r}")
    weight = weight.expand_as(per_step)
    total = weight.sum(-1)
    return (per_step * weight).sum(-1) / total.clamp(min=1e-12) * (total > 0).to(per_step.dtype)


def forecast_costs(batch: TorchSampleBatch, forecasts_m: Tensor, config: TTCCostConfig) -> Tensor:
    """TTC cost of each forecast of the predicted agent against the ego's ground-truth future.

    Args:
        batch: loader batch (row 0 predicted agent, row 1 ego), on the forecasts' device.
        forecasts_m: (B, S, 80, 2) forecast positions in the batch frame.
        config: TTC cost parameters.

    Returns:
        (B, S) costs.
    """
    forecasts = forecasts_m.float()
    current = batch.agent_states[:, PREDICTED_ROW, PAST_STEPS - 1, 0:2].float()
    first_vel = (forecasts[:, :, 0] - current[:, None]) / DT_S
    vel = finite_difference_velocity(forecasts, DT_S, first_velocity=first_vel)
    ego = batch.agent_states[:, EGO_ROW, PAST_STEPS:].float()  # (B, 80, 7)
    ego_valid = batch.agent_valid[:, EGO_ROW, PAST_STEPS:].bool()
    per_step = ttc_cost_per_step(ego[:, None, :, 0:2], ego[:, None, :, 3:5], forecasts, vel,
                                 config)
    return masked_time_mean(per_step, ego_valid[:, None], config)
