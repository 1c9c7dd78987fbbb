"""Double-integrator robot dynamics of the planner (paper supplement: CEM planner).

Semi-implicit Euler, the same integration as the simulated training trajectories
(sim/robot.py): v_k = v_{k-1} + a_k dt, p_k = p_{k-1} + v_k dt, so the backward finite
differences of the positions are exactly the velocities.
"""

from __future__ import annotations

import torch
from torch import Tensor


def rollout(
    position_m: Tensor, velocity_mps: Tensor, accel_mps2: Tensor, dt_s: float
) -> tuple[Tensor, Tensor]:
    """Integrate accelerations from the current state.

    Args:
        position_m: (..., 2) current position (broadcast against the controls' leading dims).
        velocity_mps: (..., 2) current velocity.
        accel_mps2: (..., T, 2) accelerations of the T future steps.
        dt_s: step duration.

    Returns:
        positions (..., T, 2) and velocities (..., T, 2) of the future steps.
    """
    velocity = velocity_mps.unsqueeze(-2) + dt_s * torch.cumsum(accel_mps2, dim=-2)
    position = position_m.unsqueeze(-2) + dt_s * torch.cumsum(velocity, dim=-2)
    return position, velocity


def current_state(robot_past_m: Tensor, dt_s: float) -> tuple[Tensor, Tensor]:
    """Return the current position and velocity from the robot's past positions.

    Args:
        robot_past_m: (..., P, 2) past positions, P >= 2 (the last is now).
        dt_s: step duration.

    Returns:
        position (..., 2) and velocity (..., 2) (backward difference, exact for this model).
    """
    if robot_past_m.shape[-2] < 2:
        raise ValueError(f"robot_past_m: need >= 2 past steps, got {robot_past_m.shape[-2]}")
    position = robot_past_m[..., -1, :]
    velocity = (robot_past_m[..., -1, :] - robot_past_m[..., -2, :]) / dt_s
    return position, velocity
