"""Velocities of trajectories for the TTC cost, one rule for every trajectory.

The cost needs velocities (paper supplement, TTC cost). Predictions are positions only, so
every velocity -- of the ground-truth pedestrian, of predicted pedestrians and of the robot -- is
the backward finite difference of positions, the first future step differencing against the
last past position: v[k] = (p[k] - p[k-1]) / dt. Ground truth and predictions are thus treated
identically. For the robot this is exact: its trajectories are integrated as
x_k = x_{k-1} + v_k dt (sim/robot.py, planning double integrator). For the pedestrian it
includes the observation noise (about sqrt(2) * 0.05 / 0.1 = 0.7 m/s per step), as in the
reference, which differenced the observed positions too.
"""

from __future__ import annotations

from torch import Tensor

from riskcore.cost import TTCCostConfig, finite_difference_velocity, ttc_cost


def future_velocity(past_m: Tensor, future_m: Tensor, dt_s: float) -> Tensor:
    """Backward finite-difference velocities of a future, continuing from the past.

    Args:
        past_m: (..., P, 2) past positions (only the last one is used; broadcastable).
        future_m: (..., T, 2) future positions.
        dt_s: step duration.

    Returns:
        (..., T, 2) velocities in m/s.
    """
    first = (future_m[..., 0, :] - past_m[..., -1, :]) / dt_s
    return finite_difference_velocity(future_m, dt_s, first_velocity=first)


def scene_ttc_cost(
    robot_past_m: Tensor,
    robot_future_m: Tensor,
    agent_past_m: Tensor,
    agent_future_m: Tensor,
    dt_s: float,
    config: TTCCostConfig | None = None,
) -> Tensor:
    """TTC cost of robot futures against pedestrian futures, velocities by `future_velocity`.

    Typical shapes: robot (B, 1, P/T, 2) against agent samples (B, N, P/T, 2) -> (B, N); any
    leading dimensions that broadcast work.

    Args:
        robot_past_m: (..., P, 2) robot past positions.
        robot_future_m: (..., T, 2) robot future positions.
        agent_past_m: (..., P, 2) pedestrian past positions.
        agent_future_m: (..., T, 2) pedestrian future positions (ground truth or samples).
        dt_s: step duration.
        config: TTC cost parameters (defaults when None).

    Returns:
        (...) trajectory cost.
    """
    robot_vel = future_velocity(robot_past_m, robot_future_m, dt_s)
    agent_vel = future_velocity(agent_past_m, agent_future_m, dt_s)
    return ttc_cost(robot_future_m, robot_vel, agent_future_m, agent_vel, config)
