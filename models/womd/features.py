"""Network inputs from a loader batch: normalised agent steps, map points, futures.

Everything is already in the predicted agent's frame (the loader re-centres on agent row 0 at
the current step), so the networks see translation- and rotation-normalised scenes. Invalid
entries are zeroed and carry a validity feature; the masks go to the masked max pools.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from models.womd.config import (
    NUM_AGENT_TYPES,
    NUM_MAP_TYPES,
    NUM_SIGNAL_CLASSES,
    PAST_STEPS,
    WomdModelConfig,
)
from preprocess.data.loader import EGO_ROW, PREDICTED_ROW, TorchSampleBatch

AGENT_STEP_FEATURES = 10
"""x, y, cos h, sin h, vx, vy, length, width, valid, time offset (s) of one past step."""
POINT_FEATURES = 5
"""x, y, unit direction to the next point (2), valid of one map point."""
CHUNK_FEATURES = NUM_MAP_TYPES + PAST_STEPS * NUM_SIGNAL_CLASSES
"""Map-type one-hot and the traffic-light one-hot of every past step of one chunk."""
FUTURE_FEATURES = 3
"""x, y, valid of one future step (posterior encoder and ego plan)."""


@dataclass
class SceneInputs:
    """Normalised network inputs of a batch (B scenes, A agents, M chunks, K points).

    Attributes:
        agent_steps: (B, A, 11, 10) per-step agent features.
        agent_step_valid: (B, A, 11) bool.
        agent_types: (B, A, 4) type one-hot.
        agent_mask: (B, A) bool, agents with at least one valid past step.
        map_points: (B, M, K, 5) per-point features.
        map_point_valid: (B, M, K) bool.
        map_chunks: (B, M, 130) chunk features.
        map_mask: (B, M) bool, chunks with at least one valid point.
        current_pos_m: (B, 2) predicted agent's current position (frame metres, ~0).
        current_vel_mps: (B, 2) its current velocity in the frame.
    """

    agent_steps: Tensor
    agent_step_valid: Tensor
    agent_types: Tensor
    agent_mask: Tensor
    map_points: Tensor
    map_point_valid: Tensor
    map_chunks: Tensor
    map_mask: Tensor
    current_pos_m: Tensor
    current_vel_mps: Tensor


def agent_step_features(states: Tensor, valid: Tensor, config: WomdModelConfig) -> Tensor:
    """Per-step features of agents' pasts.

    Args:
        states: (..., 11, 7) x, y, heading, vx, vy, length, width (frame units).
        valid: (..., 11) bool.
        config: the scales.

    Returns:
        (..., 11, 10) features, zero where invalid (except the time offset).
    """
    pos = states[..., 0:2] / config.position_scale_m
    heading = states[..., 2]
    vel = states[..., 3:5] / config.velocity_scale_mps
    size = states[..., 5:7] / config.size_scale_m
    v = valid.to(states.dtype).unsqueeze(-1)
    feats = torch.cat([pos, torch.cos(heading).unsqueeze(-1), torch.sin(heading).unsqueeze(-1),
                       vel, size], dim=-1) * v
    steps = states.shape[-2]
    time_s = (torch.arange(steps, dtype=states.dtype, device=states.device) - (steps - 1)) * 0.1
    time_s = time_s.expand(*states.shape[:-1]).unsqueeze(-1)
    return torch.cat([feats, v, time_s], dim=-1)


def future_features(future_xy_m: Tensor, valid: Tensor, config: WomdModelConfig) -> Tensor:
    """Flattened future of one agent row.

    Args:
        future_xy_m: (B, 80, 2) positions in the frame.
        valid: (B, 80) bool.
        config: the scales.

    Returns:
        (B, 240) x / scale, y / scale, valid per step (0 where invalid).
    """
    v = valid.to(future_xy_m.dtype).unsqueeze(-1)
    return torch.cat([future_xy_m / config.position_scale_m * v, v], dim=-1).flatten(1)


def _type_one_hot(types: Tensor) -> Tensor:
    """(B, A) int `ObjectType` (-1 padding) -> (B, A, 4): vehicle, pedestrian, cyclist, other."""
    t = types.long()
    index = torch.where((t >= 1) & (t <= 3), t - 1, torch.full_like(t, 3))
    out = torch.nn.functional.one_hot(index, NUM_AGENT_TYPES).float()
    return out * (t >= 0).unsqueeze(-1).float()


def scene_inputs(batch: TorchSampleBatch, config: WomdModelConfig) -> SceneInputs:
    """Normalised inputs of a batch, truncated to ``max_agents`` rows and ``max_map_chunks``.

    Args:
        batch: a loader batch (rows 0 predicted, 1 ego, 2.. nearest neighbours first).
        config: model config.
    """
    a, m = config.max_agents, config.max_map_chunks
    states = batch.agent_states[:, :a, :PAST_STEPS].float()
    valid = batch.agent_valid[:, :a, :PAST_STEPS].bool()
    steps = agent_step_features(states, valid, config)

    points = batch.map_points[:, :m].float()
    point_valid = batch.map_valid[:, :m].bool()
    direction = torch.zeros_like(points)
    seg = points[:, :, 1:] - points[:, :, :-1]
    seg_valid = point_valid[:, :, 1:] & point_valid[:, :, :-1]
    norm = seg.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    direction[:, :, :-1] = seg / norm * seg_valid.unsqueeze(-1)
    pv = point_valid.float().unsqueeze(-1)
    point_feats = torch.cat([points / config.position_scale_m * pv, direction, pv], dim=-1)

    map_types = batch.map_types[:, :m].long()
    type_hot = torch.nn.functional.one_hot(map_types.clamp(0, NUM_MAP_TYPES - 1),
                                           NUM_MAP_TYPES).float()
    type_hot = type_hot * (map_types >= 0).unsqueeze(-1).float()
    tl = batch.map_tl_state[:, :m].long() + 1  # -1 (no signal) -> class 0
    tl_hot = torch.nn.functional.one_hot(tl.clamp(0, NUM_SIGNAL_CLASSES - 1),
                                         NUM_SIGNAL_CLASSES).float().flatten(2)
    current = batch.agent_states[:, PREDICTED_ROW, PAST_STEPS - 1].float()
    return SceneInputs(
        agent_steps=steps,
        agent_step_valid=valid,
        agent_types=_type_one_hot(batch.agent_types[:, :a]),
        agent_mask=valid.any(-1),
        map_points=point_feats,
        map_point_valid=point_valid,
        map_chunks=torch.cat([type_hot, tl_hot], dim=-1),
        map_mask=point_valid.any(-1),
        current_pos_m=current[:, 0:2],
        current_vel_mps=current[:, 3:5],
    )


def ego_past_features(batch: TorchSampleBatch, config: WomdModelConfig) -> Tensor:
    """(B, 110) the ego's flattened past step features (row 1), for the biased encoder."""
    states = batch.agent_states[:, EGO_ROW, :PAST_STEPS].float()
    valid = batch.agent_valid[:, EGO_ROW, :PAST_STEPS].bool()
    return agent_step_features(states, valid, config).flatten(1)


def row_future(batch: TorchSampleBatch, row: int) -> tuple[Tensor, Tensor]:
    """(B, 80, 2) future positions and (B, 80) validity of agent ``row``."""
    return (batch.agent_states[:, row, PAST_STEPS:, 0:2].float(),
            batch.agent_valid[:, row, PAST_STEPS:].bool())
