"""What an episode's actual rollout scores: collisions, TTC cost, distance, progress, comfort.

All on the steps after the current one (the episode), in the layout frame:
- collision: the ego's oriented box overlaps the predicted agent's at some step (separating
  axis test on the two rectangles, headings along each path); `collision_any`: with any
  valid agent;
- realised TTC cost: the planner's TTC cost of the ego's actual trajectory against the
  predicted agent's actual one (velocities by backward differences);
- minimum centre distance to the predicted agent;
- progress: distance driven along the route over the desired speed times the duration;
- time to clear: when the ego's rear has passed the point of its path nearest to the
  predicted agent's actual trajectory (only where the two come within 3 m of each other, a
  crossing; else undefined), in seconds after the current step;
- peak deceleration and peak jerk of the ego.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from riskcore.cost import TTCCostConfig, finite_difference_velocity, ttc_cost
from synth.motion import DT_S
from synth.scene import CURRENT, Rollout, ScenePlan, poses

CROSSING_M: float = 3.0
"""Paths nearer than this (centre to centre) count as a conflict for the time to clear."""


@dataclass
class EpisodeMetrics:
    """One episode's scores (see module docs)."""

    collision: bool
    collision_any: bool
    ttc_cost: float
    min_distance_m: float
    progress: float
    time_to_clear_s: float  # nan where there is no crossing or the ego has not cleared
    peak_decel_mps2: float
    peak_jerk_mps3: float

    def to_dict(self) -> dict[str, float]:
        """Plain floats (bools as 0 / 1)."""
        return {k: float(v) for k, v in asdict(self).items()}


def _corners(xy: np.ndarray, heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """(T, 4, 2) corners of boxes centred at xy (T, 2) with headings (T,)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    x = xy[:, None, 0] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    y = xy[:, None, 1] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([x, y], axis=-1)


def boxes_overlap(
    xy_a: np.ndarray,
    heading_a: np.ndarray,
    size_a: tuple[float, float],
    xy_b: np.ndarray,
    heading_b: np.ndarray,
    size_b: tuple[float, float],
) -> np.ndarray:
    """(T,) whether two oriented rectangles overlap at each step (separating axis theorem).

    Args:
        xy_a: (T, 2) centres of box a.
        heading_a: (T,) its yaw.
        size_a: its (length, width).
        xy_b: (T, 2) centres of box b.
        heading_b: (T,) its yaw.
        size_b: its (length, width).
    """
    ca = _corners(xy_a, heading_a, *size_a)
    cb = _corners(xy_b, heading_b, *size_b)
    axes = np.stack(
        [
            np.stack([np.cos(heading_a), np.sin(heading_a)], -1),
            np.stack([-np.sin(heading_a), np.cos(heading_a)], -1),
            np.stack([np.cos(heading_b), np.sin(heading_b)], -1),
            np.stack([-np.sin(heading_b), np.cos(heading_b)], -1),
        ],
        axis=1,
    )  # (T, 4, 2)
    pa = np.einsum("tcd,tkd->tkc", ca, axes)  # (T, axes, corners)
    pb = np.einsum("tcd,tkd->tkc", cb, axes)
    apart = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return np.asarray(~apart.any(axis=-1))


def agent_valid(plan: ScenePlan, roll: Rollout, t0: int) -> np.ndarray:
    """Return (A, T) validity of every agent over the rollout's steps (absolute index from t0)."""
    n, steps = roll.s_m.shape[1], roll.s_m.shape[2]
    idx = t0 + np.arange(steps)
    out = np.zeros((n, steps), dtype=bool)
    for i, a in enumerate(plan.agents):
        s = roll.s_m[0, i]
        out[i] = (idx >= a.valid[0]) & (s >= -1.0) & (s <= a.path.length_m + 1.0)
    return out


def episode_metrics(
    plan: ScenePlan,
    roll: Rollout,
    ego_accel_mps2: np.ndarray,
    ego_accel_now_mps2: float,
    v_ref_mps: float,
    cost: TTCCostConfig,
) -> EpisodeMetrics:
    """Score an episode.

    Args:
        plan: the scene plan.
        roll: its agents over steps CURRENT .. CURRENT + E (B = 1).
        ego_accel_mps2: (E,) the ego's acceleration over each episode step.
        ego_accel_now_mps2: its acceleration at the current step (for the first jerk).
        v_ref_mps: the desired speed.
        cost: the TTC cost settings.
    """
    ego, pred = plan.ego, plan.predicted
    xy, heading = poses(plan, roll)  # (1, A, T, 2), (1, A, T)
    xy, heading = xy[0], heading[0]
    fut = slice(1, None)
    valid = agent_valid(plan, roll, CURRENT)
    e_size = plan.agents[ego].size_m[:2]
    hits = np.zeros(len(plan.agents), dtype=bool)
    for i, a in enumerate(plan.agents):
        if i == ego:
            continue
        ok = valid[i, fut]
        if not ok.any():
            continue
        over = boxes_overlap(
            xy[ego, fut][ok], heading[ego, fut][ok], e_size,
            xy[i, fut][ok], heading[i, fut][ok], a.size_m[:2],
        )  # fmt: skip
        hits[i] = bool(over.any())
    e_xy = torch.from_numpy(xy[ego]).double()
    p_xy = torch.from_numpy(xy[pred]).double()
    e_vel = finite_difference_velocity(e_xy, DT_S)[1:]
    p_vel = finite_difference_velocity(p_xy, DT_S)[1:]
    realised = float(ttc_cost(e_xy[1:], e_vel, p_xy[1:], p_vel, cost))
    dist = np.linalg.norm(xy[ego, fut] - xy[pred, fut], axis=-1)
    duration = (roll.s_m.shape[2] - 1) * DT_S
    progress = float(roll.s_m[0, ego, -1] - roll.s_m[0, ego, 0]) / max(v_ref_mps * duration, 1e-6)
    clear = _time_to_clear(plan, roll, xy)
    acc = np.asarray(ego_accel_mps2, dtype=np.float64)
    jerk = np.diff(np.concatenate([[ego_accel_now_mps2], acc])) / DT_S
    return EpisodeMetrics(
        collision=bool(hits[pred]),
        collision_any=bool(hits.any()),
        ttc_cost=realised,
        min_distance_m=float(dist.min()),
        progress=progress,
        time_to_clear_s=clear,
        peak_decel_mps2=float(max(0.0, -acc.min())),
        peak_jerk_mps3=float(np.abs(jerk).max()),
    )


def _time_to_clear(plan: ScenePlan, roll: Rollout, xy: np.ndarray) -> float:
    ego, pred = plan.ego, plan.predicted
    path = plan.agents[ego].path
    s_now, s_end = roll.s_m[0, ego, 0], roll.s_m[0, ego, -1]
    grid = np.arange(s_now, max(s_end, s_now) + 60.0, 0.5)
    pts = path.xy_at(grid)  # (G, 2)
    d = np.linalg.norm(pts[:, None] - xy[pred][None], axis=-1)  # (G, T)
    g, _ = np.unravel_index(np.argmin(d), d.shape)
    if d[g].min() > CROSSING_M:
        return float("nan")
    rear = roll.s_m[0, ego] - 0.5 * plan.agents[ego].size_m[0]
    past = np.nonzero(rear > grid[g] + 0.5 * plan.agents[pred].size_m[1])[0]
    if past.size == 0:
        return float("nan")
    return float(past[0] * DT_S)
