"""TTC cost of predicted pedestrian futures against the robot's trajectory in a scene.

Velocities follow the simulator's one rule (``sim.kinematics``): backward finite
differences of positions, the first future step differencing against the last past
position, for ground truth, predictions and the robot alike.
"""

from __future__ import annotations

from torch import Tensor

from models.cost import TTCCostConfig
from sim.config import DT_S
from sim.kinematics import scene_ttc_cost


def forecast_costs(
    agent_past_m: Tensor,
    agent_futures_m: Tensor,
    robot_past_m: Tensor,
    robot_future_m: Tensor,
    config: TTCCostConfig,
) -> Tensor:
    """TTC cost of each forecast sample against the scene's robot trajectory.

    Args:
        agent_past_m: (B, P, 2) pedestrian past.
        agent_futures_m: (B, S, T, 2) forecast samples (or ground truth with S = 1).
        robot_past_m: (B, P, 2) robot past.
        robot_future_m: (B, T, 2) robot future (its plan).
        config: TTC cost parameters.

    Returns:
        (B, S) trajectory costs.
    """
    return scene_ttc_cost(robot_past_m.unsqueeze(1), robot_future_m.unsqueeze(1),
                          agent_past_m.unsqueeze(1), agent_futures_m, DT_S, config)
