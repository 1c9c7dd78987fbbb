"""Evaluation scenes of the didactic experiment: a fixed pedestrian start, a random pace.

The reference places the pedestrian at relative coordinates (fx, fy) of the scene:
x = robot_length / 2 + fx (road_length - robot_length / 2), y = y_bottom + fy (y_top - y_bottom),
heading 5 pi / 4 (walking down and back, towards the robot's lane). With the defaults:
- "safer slow" (0.8, 1.1): start (64.4, 6.9), above the top sidewalk. When the robot gets
  there (t ~ 4.6 s) a slow pedestrian is still above the robot's lane; a fast one is in it.
- "safer fast" (0.8, 0.6): start (64.4, 2.4), in the far lane. A fast pedestrian has crossed
  the robot's lane by then; a slow one is in it. Slowing pedestrians down (the 25% shift)
  is adversarial here, so this is the scene of the robustness experiment (Table 1).
Episodes differ only in the pedestrian's pace draws and the observation noise; the robot's
past is its reference trajectory (x = 14 t).
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Final

import torch

from sim.config import SimConfig
from sim.dataset import DidacticData
from sim.pedestrian import sample_pedestrians
from sim.robot import reference_trajectory

SCENE_HEADING_RAD: Final[float] = 5 * math.pi / 4


class EvalScene(str, Enum):
    """Named evaluation scene."""

    SAFER_SLOW = "safer-slow"
    SAFER_FAST = "safer-fast"


SCENE_RELATIVE_START: Final[dict[EvalScene, tuple[float, float]]] = {
    EvalScene.SAFER_SLOW: (0.8, 1.1),
    EvalScene.SAFER_FAST: (0.8, 0.6),
}


def scene_start_m(scene: EvalScene, config: SimConfig) -> tuple[float, float]:
    """Pedestrian start (x, y) of a scene from its relative coordinates (fractions)."""
    fx, fy = SCENE_RELATIVE_START[EvalScene(scene)]
    x = config.x_start_low_m + fx * (config.road_length_m - config.x_start_low_m)
    y = config.y_bottom_m + fy * (config.y_top_m - config.y_bottom_m)
    return x, y


def scene_episodes(
    scene: EvalScene, n: int, seed: int, config: SimConfig | None = None
) -> DidacticData:
    """N episodes of an evaluation scene (robot on its reference; pedestrian paces random).

    Args:
        scene: which scene.
        n: number of episodes.
        seed: seed of the torch generator.
        config: simulator parameters, e.g. with pedestrian_speed_scale 0.75 for the shift.

    Returns:
        The episodes (robot_past / robot_future are the reference trajectory).
    """
    cfg = config if config is not None else SimConfig()
    x, y = scene_start_m(scene, cfg)
    return episodes_from(x, y, SCENE_HEADING_RAD, n, seed, cfg)


def episodes_from(
    x_m: float, y_m: float, heading_rad: float, n: int, seed: int, config: SimConfig
) -> DidacticData:
    """N episodes of a pedestrian starting at (x_m, y_m) with `heading_rad`, random pace.

    Args:
        x_m: pedestrian start x.
        y_m: pedestrian start y.
        heading_rad: pedestrian heading.
        n: number of episodes.
        seed: seed of the torch generator.
        config: simulator parameters.

    Returns:
        The episodes (robot_past / robot_future are the reference trajectory).
    """
    cfg = config
    gen = torch.Generator().manual_seed(seed)
    start = torch.tensor([[x_m, y_m]], dtype=torch.float64).expand(n, 2)
    heading = torch.full((n,), heading_rad, dtype=torch.float64)
    peds = sample_pedestrians(start, heading, cfg, gen)
    ref = reference_trajectory(cfg).unsqueeze(0).expand(n, -1, -1)
    p = cfg.num_past
    return DidacticData(
        agent_past=peds.positions_m[:, :p].contiguous(),
        agent_future=peds.positions_m[:, p:].contiguous(),
        robot_past=ref[:, :p].contiguous(),
        robot_future=ref[:, p:].contiguous(),
        agent_is_fast_type=peds.is_fast_type,
        agent_is_fast=peds.is_fast,
        agent_heading=peds.heading_rad,
        agent_start=start.to(torch.float32).contiguous(),
        agent_clean_now=peds.clean_positions_m[:, p - 1].contiguous(),
    )
