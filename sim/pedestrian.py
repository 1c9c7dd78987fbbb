"""The bimodal pedestrian of the didactic experiment (paper section 5.1), vectorised.

A pedestrian walks in a straight line from its start position along its heading. It favours
the slow or the fast speed (probability p_fast of fast); at every step, independently, it walks
at its other speed with probability p_change_pace (reference model: the pace of a step is the
favoured one flipped by a Bernoulli draw, not a Markov chain). Both speeds are multiplied by
`pedestrian_speed_scale` (0.75 = the paper's test-time shift). Every observed position carries
Gaussian noise of std position_noise_std_m; the clean path is kept for oracles and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from sim.config import SimConfig


@dataclass
class PedestrianPaths:
    """Sampled pedestrian paths over T steps (t = 0 is the start).

    Attributes:
        positions_m: (N, T, 2) observed (noisy) positions, float32.
        clean_positions_m: (N, T, 2) noise-free positions, float32.
        is_fast_type: (N,) bool, favoured speed is the fast one.
        is_fast: (N, T) bool, pace of the step that ends at t (t = 0: the favoured pace).
        heading_rad: (N,) walking direction.
    """

    positions_m: Tensor
    clean_positions_m: Tensor
    is_fast_type: Tensor
    is_fast: Tensor
    heading_rad: Tensor


def sample_starts(n: int, config: SimConfig, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """Random start positions and headings of the training distribution.

    x ~ U(robot_length / 2, road_length), y ~ U(y_bottom, y_top), heading ~ U(-pi, pi).

    Args:
        n: number of pedestrians.
        config: simulator parameters.
        generator: torch generator (reproducible draws).

    Returns:
        start_m (N, 2) float64 and heading_rad (N,) float64.
    """
    u = torch.rand(n, 3, generator=generator, dtype=torch.float64)
    x = config.x_start_low_m + u[:, 0] * (config.road_length_m - config.x_start_low_m)
    y = config.y_bottom_m + u[:, 1] * (config.y_top_m - config.y_bottom_m)
    heading = (2 * u[:, 2] - 1) * math.pi
    return torch.stack((x, y), dim=-1), heading


def step_speeds_mps(is_fast: Tensor, config: SimConfig) -> Tensor:
    """Speed of each step from its pace.

    Args:
        is_fast: (...) bool pace.
        config: gives both speeds and the speed scale.

    Returns:
        (...) float64 speed in m/s.
    """
    scale = config.pedestrian_speed_scale
    slow, fast = scale * config.slow_speed_mps, scale * config.fast_speed_mps
    return torch.where(is_fast, fast, slow).to(torch.float64)


def sample_paces(
    is_fast_type: Tensor, num_steps: int, config: SimConfig, generator: torch.Generator
) -> Tensor:
    """Per-step pace: the favoured one, flipped independently with probability p_change_pace.

    Args:
        is_fast_type: (N,) bool favoured pace.
        num_steps: number of steps T to draw.
        config: gives p_change_pace.
        generator: torch generator.

    Returns:
        (N, T) bool pace of each step.
    """
    flips = torch.rand(is_fast_type.shape[0], num_steps, generator=generator) < config.p_change_pace
    return is_fast_type.unsqueeze(-1) ^ flips


def walk(start_m: Tensor, heading_rad: Tensor, is_fast: Tensor, config: SimConfig) -> Tensor:
    """Clean positions of straight walks with the given step paces.

    Position t is the start plus the displacements of steps 1..t; the pace at t = 0 is unused.

    Args:
        start_m: (N, 2) positions at t = 0.
        heading_rad: (N,) walking directions.
        is_fast: (N, T) bool pace of each step.
        config: speeds, speed scale and dt.

    Returns:
        (N, T, 2) float64 positions.
    """
    speeds = step_speeds_mps(is_fast, config).clone()
    speeds[:, 0] = 0.0
    distance = torch.cumsum(speeds * config.dt_s, dim=-1)  # (N, T)
    unit = torch.stack((torch.cos(heading_rad), torch.sin(heading_rad)), dim=-1).to(torch.float64)
    return start_m.to(torch.float64).unsqueeze(1) + distance.unsqueeze(-1) * unit.unsqueeze(1)


def sample_pedestrians(
    start_m: Tensor,
    heading_rad: Tensor,
    config: SimConfig,
    generator: torch.Generator,
    num_steps: int | None = None,
    is_fast_type: Tensor | None = None,
) -> PedestrianPaths:
    """Sample pedestrian paths from given starts and headings.

    Args:
        start_m: (N, 2) start positions.
        heading_rad: (N,) headings.
        config: simulator parameters.
        generator: torch generator.
        num_steps: steps T including the start (default: config.num_steps).
        is_fast_type: (N,) bool favoured pace, or None to draw it with probability p_fast.

    Returns:
        The sampled paths.
    """
    n = start_m.shape[0]
    steps = config.num_steps if num_steps is None else num_steps
    if is_fast_type is None:
        is_fast_type = torch.rand(n, generator=generator) < config.p_fast
    is_fast = sample_paces(is_fast_type, steps, config, generator)
    is_fast[:, 0] = is_fast_type
    clean = walk(start_m, heading_rad, is_fast, config)
    noise = torch.randn(clean.shape, generator=generator, dtype=torch.float64)
    noisy = clean + config.position_noise_std_m * noise
    return PedestrianPaths(
        positions_m=noisy.to(torch.float32),
        clean_positions_m=clean.to(torch.float32),
        is_fast_type=is_fast_type,
        is_fast=is_fast,
        heading_rad=heading_rad.to(torch.float32),
    )
