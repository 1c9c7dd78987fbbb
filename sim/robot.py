"""Robot trajectories of the didactic experiment: training trajectories and the reference.

Training trajectories (paper section 5.2: "the robot's initial speed and per-timestep
accelerations are sampled randomly" so that the planner's plans stay in distribution):
initial speed U(4, 16) m/s, a mean acceleration U(-1.5, 1.5) m/s^2 per trajectory plus
per-step noise of std 3 m/s^2, x only, integrated like the planner's double integrator
(v_k = v_{k-1} + a_k dt, x_k = x_{k-1} + v_k dt) from x = 0 at t = 0. Speeds are not clipped
(as in the reference), so a rare trajectory may reverse.
The reference trajectory is x = v_ref t, y = 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from sim.config import SimConfig


def sample_robot_trajectories(
    n: int, config: SimConfig, generator: torch.Generator, num_steps: int | None = None
) -> Tensor:
    """Random longitudinal robot trajectories.

    Args:
        n: number of trajectories.
        config: simulator parameters.
        generator: torch generator.
        num_steps: steps T including t = 0 (default: config.num_steps).

    Returns:
        (N, T, 2) float32 positions (y = 0).
    """
    steps = config.num_steps if num_steps is None else num_steps
    u = torch.rand(n, 2, generator=generator, dtype=torch.float64)
    v0 = config.robot_speed_init_low_mps + u[:, 0] * (
        config.robot_speed_init_high_mps - config.robot_speed_init_low_mps
    )
    a_mean = config.robot_accel_mean_low_mps2 + u[:, 1] * (
        config.robot_accel_mean_high_mps2 - config.robot_accel_mean_low_mps2
    )
    noise = torch.randn(n, steps, generator=generator, dtype=torch.float64)
    accel = a_mean.unsqueeze(-1) + config.robot_accel_std_mps2 * noise
    accel[:, 0] = 0.0  # v(t=0) = v0
    speed = v0.unsqueeze(-1) + torch.cumsum(accel * config.dt_s, dim=-1)
    step = speed * config.dt_s
    step[:, 0] = 0.0  # x(t=0) = 0
    x = torch.cumsum(step, dim=-1)
    return torch.stack((x, torch.zeros_like(x)), dim=-1).to(torch.float32)


def reference_trajectory(config: SimConfig, num_steps: int | None = None) -> Tensor:
    """Return the constant-speed reference x = v_ref t, y = 0 at t = k dt.

    Args:
        config: gives the reference speed and dt.
        num_steps: steps T including t = 0 (default: config.num_steps).

    Returns:
        (T, 2) float32 positions.
    """
    steps = config.num_steps if num_steps is None else num_steps
    t = torch.arange(steps, dtype=torch.float64) * config.dt_s
    x = config.robot_ref_speed_mps * t
    return torch.stack((x, torch.zeros_like(x)), dim=-1).to(torch.float32)
