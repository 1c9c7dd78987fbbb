"""Model-free forecasting baselines on WOMD-style batches (the bar a learned model must clear).

Works on numpy arrays (`preprocess.data.loader.SampleBatch`) and on torch tensors
(`TorchSampleBatch`) alike: only indexing and arithmetic are used.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from preprocess.data.loader import PREDICTED_ROW
from preprocess.womd.scenario import WOMD_CURRENT_INDEX, WOMD_DT_S, WOMD_NUM_FUTURE_STEPS

# Column indices of the stored agent state (docs/schema.md).
_X, _Y, _VX, _VY = 0, 1, 3, 4


def constant_velocity(
    past_states: Any,
    past_valid: Any,
    num_future_steps: int = WOMD_NUM_FUTURE_STEPS,
    dt_s: float = WOMD_DT_S,
) -> Any:
    """Extrapolate each agent's current position with its current velocity.

    Args:
        past_states: (B, P, 7) past states (x, y, heading, vx, vy, length, width), the last
            step being the current one, in any frame (positions m, velocities m/s).
        past_valid: (B, P) validity of the past steps.
        num_future_steps: future steps to produce (80 in WOMD).
        dt_s: step length (0.1 s in WOMD).

    Returns:
        (B, num_future_steps, 2) positions at t = dt, 2 dt, ... after the current step.
        Where the current step is invalid its (zero) position is held still: such agents
        have no current state to extrapolate and are excluded by the metrics anyway.
    """
    cur = past_states[:, -1]
    vel = cur[:, _VX : _VY + 1]
    pos = cur[:, _X : _Y + 1]
    steps = _arange_like(past_states, num_future_steps) * dt_s + dt_s  # (T,)
    valid_now = past_valid[:, -1]
    # Invalid current step: hold the position still (velocity zero).
    vel = vel * _as_float(valid_now, vel)[:, None]
    return pos[:, None, :] + vel[:, None, :] * steps[None, :, None]


def constant_velocity_batch(batch: Any) -> Any:
    """`constant_velocity` of a loader batch's predicted agent.

    Args:
        batch: `SampleBatch` or `TorchSampleBatch` (predicted agent in row 0).

    Returns:
        (B, 80, 2) forecast of the predicted agent in the batch frame.
    """
    past = batch.agent_states[:, PREDICTED_ROW, : WOMD_CURRENT_INDEX + 1]
    valid = batch.agent_valid[:, PREDICTED_ROW, : WOMD_CURRENT_INDEX + 1]
    return constant_velocity(past, valid)


def _arange_like(ref: Any, n: int) -> Any:
    if isinstance(ref, np.ndarray):
        return np.arange(n, dtype=ref.dtype)
    import torch

    return torch.arange(n, dtype=ref.dtype, device=ref.device)


def _as_float(mask: Any, like: Any) -> Any:
    if isinstance(like, np.ndarray):
        return np.asarray(mask, dtype=like.dtype)
    return mask.to(like.dtype)
