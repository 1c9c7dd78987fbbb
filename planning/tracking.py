"""Quadratic tracking cost ||y_robot - y_ref||_Q^2 of the planner.

Paper supplement, objective L_plan: Q = R diag(q_long, q_lat) R^T with R aligned with the
reference velocity.
"""

from __future__ import annotations

import torch
from torch import Tensor

from riskcore.cost import finite_difference_velocity


def tracking_cost(
    positions_m: Tensor,
    reference_m: Tensor,
    weight_longitudinal: float,
    weight_lateral: float,
    dt_s: float,
) -> Tensor:
    """Mean over steps of the Q-weighted squared deviation from the reference.

    The longitudinal axis at each step is the direction of the reference's velocity (backward
    differences of the reference); a step with a standing reference counts nothing, as in the
    reference implementation.

    Args:
        positions_m: (..., T, 2) robot positions (leading dims broadcast with the reference).
        reference_m: (..., T, 2) reference positions, T >= 2.
        weight_longitudinal: Q eigenvalue along the reference velocity (1e-2).
        weight_lateral: Q eigenvalue across it (1.0).
        dt_s: step duration.

    Returns:
        (...) cost.
    """
    direction = reference_directions(reference_m, dt_s)
    return tracking_cost_along(
        positions_m, reference_m, direction, weight_longitudinal, weight_lateral
    )


def reference_directions(reference_m: Tensor, dt_s: float) -> Tensor:
    """(..., T, 2) unit direction of the reference's velocity (zero where it stands).

    The longitudinal axis of `tracking_cost`; a planner that scores many candidates against
    one reference computes it once.
    """
    ref_vel = finite_difference_velocity(reference_m, dt_s)
    norm = torch.linalg.vector_norm(ref_vel, dim=-1, keepdim=True)
    direction = ref_vel / norm.clamp(min=1e-8)
    return torch.where(norm > 1e-8, direction, torch.zeros_like(direction))


def tracking_cost_along(
    positions_m: Tensor,
    reference_m: Tensor,
    direction: Tensor,
    weight_longitudinal: float,
    weight_lateral: float,
) -> Tensor:
    """`tracking_cost` given the reference's directions (`reference_directions`)."""
    # Per component, each product and sum as (error * direction).sum(-1) rounds them: a sum
    # over a last axis of two runs as one strided reduction per element, here the slowest
    # part of the planners' tracking term.
    error = positions_m - reference_m
    ex, ey = error[..., 0], error[..., 1]
    dx, dy = direction[..., 0], direction[..., 1]
    longitudinal = ex * dx + ey * dy
    lateral = ey * dx - ex * dy
    per_step = weight_longitudinal * longitudinal**2 + weight_lateral * lateral**2
    return per_step.mean(dim=-1)
