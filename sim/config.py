"""Configuration of the didactic road-crossing simulator (paper section 5.1, docs/design.md 5).

World frame: x along the road (the robot drives towards +x from x = 0 at t = 0), y across it.
The robot's lane is centred at y = 0; the second lane is above it; sidewalks of 1.5 m border
the road, so y spans [-3, 6]. One episode is 50 steps of 0.1 s: 5 past steps (0.5 s, the
observation) and 45 future steps (4.5 s).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from typing import Any, Final

DT_S: Final[float] = 0.1
"""Time step of the didactic experiment (10 Hz): the simulator's, the models' and the cost's."""
NUM_PAST: Final[int] = 5
"""Observed steps of an episode, the current one included (0.5 s)."""
NUM_FUTURE: Final[int] = 45
"""Predicted steps of an episode (4.5 s)."""


@dataclass
class SimConfig:
    """Didactic scene, pedestrian and training-robot parameters (reference values).

    Attributes:
        road_length_m: length of the simulated road (the reference derives it as
            (robot reference speed + fast speed) * 5 s = 80 m).
        lane_width_m: width of each of the two lanes.
        sidewalk_width_m: width of each sidewalk.
        robot_length_m: robot length (pedestrians start at x >= robot_length_m / 2).
        robot_width_m: robot width.
        robot_ref_speed_mps: reference speed of the robot (reference trajectory x = 14 t).
        dt_s: step duration.
        num_past: observed steps (including the current one).
        num_future: predicted steps.
        slow_speed_mps: speed of the slow mode.
        fast_speed_mps: speed of the fast mode.
        p_fast: probability that a pedestrian favours the fast speed.
        p_change_pace: probability, independently at every step, that the pedestrian walks at
            its other (non-favoured) speed during that step.
        position_noise_std_m: Gaussian noise on every observed position (past and future).
        pedestrian_speed_scale: factor on both speeds; 0.75 is the paper's test-time shift
            ("25% slower"), never used for training data.
        robot_speed_init_low_mps: lowest initial speed of the training robot trajectories.
        robot_speed_init_high_mps: highest initial speed of the training robot trajectories.
        robot_accel_mean_low_mps2: lowest mean longitudinal acceleration (per trajectory).
        robot_accel_mean_high_mps2: highest mean longitudinal acceleration.
        robot_accel_std_mps2: std of the per-step acceleration noise (x only).
    """

    road_length_m: float = 80.0
    lane_width_m: float = 3.0
    sidewalk_width_m: float = 1.5
    robot_length_m: float = 4.0
    robot_width_m: float = 1.75
    robot_ref_speed_mps: float = 14.0
    dt_s: float = DT_S
    num_past: int = NUM_PAST
    num_future: int = NUM_FUTURE
    slow_speed_mps: float = 1.0
    fast_speed_mps: float = 2.0
    p_fast: float = 0.5
    p_change_pace: float = 0.2
    position_noise_std_m: float = 0.05
    pedestrian_speed_scale: float = 1.0
    robot_speed_init_low_mps: float = 4.0
    robot_speed_init_high_mps: float = 16.0
    robot_accel_mean_low_mps2: float = -1.5
    robot_accel_mean_high_mps2: float = 1.5
    robot_accel_std_mps2: float = 3.0

    def __post_init__(self) -> None:
        positive = (
            "road_length_m",
            "lane_width_m",
            "robot_length_m",
            "robot_width_m",
            "dt_s",
            "slow_speed_mps",
            "fast_speed_mps",
            "pedestrian_speed_scale",
        )
        for name in positive:
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"SimConfig.{name} must be > 0, got {value}")
        for name in ("sidewalk_width_m", "position_noise_std_m", "robot_accel_std_mps2"):
            value = getattr(self, name)
            if not value >= 0:
                raise ValueError(f"SimConfig.{name} must be >= 0, got {value}")
        for name in ("p_fast", "p_change_pace"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"SimConfig.{name} must lie in [0, 1], got {value}")
        for name in ("num_past", "num_future"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 2):
                raise ValueError(f"SimConfig.{name} must be an int >= 2, got {value!r}")
        if self.robot_length_m / 2 >= self.road_length_m:
            raise ValueError(
                f"SimConfig.road_length_m ({self.road_length_m}) must exceed half the robot "
                f"length ({self.robot_length_m / 2})"
            )
        if self.robot_speed_init_low_mps > self.robot_speed_init_high_mps:
            raise ValueError(
                "SimConfig.robot_speed_init_low_mps must be <= robot_speed_init_high_mps, got "
                f"{self.robot_speed_init_low_mps} > {self.robot_speed_init_high_mps}"
            )
        if self.robot_accel_mean_low_mps2 > self.robot_accel_mean_high_mps2:
            raise ValueError(
                "SimConfig.robot_accel_mean_low_mps2 must be <= robot_accel_mean_high_mps2, got "
                f"{self.robot_accel_mean_low_mps2} > {self.robot_accel_mean_high_mps2}"
            )

    @property
    def num_steps(self) -> int:
        """Total steps of an episode (past + future)."""
        return self.num_past + self.num_future

    @property
    def y_bottom_m(self) -> float:
        """Lower edge of the bottom sidewalk (-3 m with the defaults)."""
        return -self.lane_width_m / 2 - self.sidewalk_width_m

    @property
    def y_top_m(self) -> float:
        """Upper edge of the top sidewalk (6 m with the defaults)."""
        return 3 * self.lane_width_m / 2 + self.sidewalk_width_m

    @property
    def x_start_low_m(self) -> float:
        """Smallest pedestrian start x (half the robot length, 2 m with the defaults)."""
        return self.robot_length_m / 2

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the fields."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        """Rebuild from `to_dict` output; unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"SimConfig: unknown fields {unknown}")
        return cls(**data)

    def config_hash(self) -> str:
        """Short stable hash of every field (keys cached datasets)."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def shifted(self, pedestrian_speed_scale: float) -> SimConfig:
        """Copy with another pedestrian speed scale (0.75 = the paper's test-time shift)."""
        data = self.to_dict()
        data["pedestrian_speed_scale"] = pedestrian_speed_scale
        return SimConfig.from_dict(data)
