"""Candidate lane paths from the map chunks, and the path frame (along-path s, lateral d).

The lane decoder (``model.decoder_output = "lane"``, docs/womd.md "The lane decoder") writes
a forecast as an along-path distance s(t) and a lateral offset d(t) relative to one of a
scene's candidate paths, chosen per latent sample. This module builds the candidates from
the map chunks the model sees and converts between the path frame and the agent frame.

Candidates of a scene: candidate 0 is the straight line through the predicted agent along
its current heading (always there, so a scene without lanes, or a walker, decodes as before);
candidates 1..C are the paths through the C nearest lane chunks. The map carries no lane
connectivity, so a chunk's path is chained by geometry: a chunk's successor is the lane
chunk whose first point lies within ``JOIN_TOL_M`` of its last point with the most aligned
direction (straight ahead preferred), its predecessor the same backwards; the path is
``BACK_CHUNKS`` predecessors, the chunk, then ``AHEAD_CHUNKS`` successors. Because a branch
(a turn connector) is also a chunk with its own path, whose predecessors lead back to the
agent's lane, every branch within the nearest chunks is a candidate even though each chunk
keeps one successor. Beyond its ends a path continues straight along its end segment.

A candidate is usable when the agent lies within ``max_offset_m`` of it (laterally) and the
path's direction there is within 60 degrees of the agent's heading. A pedestrian keeps the
straight line only (lanes are not its paths).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Final

import torch
from torch import Tensor

from models.womd.config import PAST_STEPS
from preprocess.build.polylines import LANE_TYPES
from preprocess.data.loader import PREDICTED_ROW, TorchSampleBatch
from preprocess.womd.scenario import ObjectType

JOIN_TOL_M: Final[float] = 1.0
"""Largest gap between one chunk's last point and the next chunk's first point of a path."""
BACK_CHUNKS: Final[int] = 2
"""Predecessor chunks chained before a candidate chunk."""
AHEAD_CHUNKS: Final[int] = 5
"""Successor chunks chained after it."""
MIN_ALIGN_COS: Final[float] = 0.5
"""cos of the largest heading difference between the agent and a usable path (60 degrees)."""
FEATURE_OFFSETS_M: Final[tuple[float, ...]] = (0.0, 10.0, 20.0, 40.0, 60.0)
"""Along-path distances (from the agent's projection) of the path points in the features."""
LANE_FEATURES: Final[int] = 2 * len(FEATURE_OFFSETS_M) + 4
"""Per candidate: those points (x, y / scale), d0 / scale, the tangent at s0 (2), fallback."""
TARGET_STEPS: Final[tuple[int, ...]] = (9, 19, 29, 39, 49, 59, 69, 79)
"""Future steps whose lateral distance to a path picks the training target."""
FALLBACK_MARGIN_M: Final[float] = 1.0
"""The straight line is the target only if it fits this much better than every lane."""
TARGET_TIE_M: Final[float] = 0.5
"""Candidates whose fit is within this of the best count as the same target (the same lane
reached through neighbouring chunks gives near-identical paths)."""
_EPS = 1e-6


class LaneInputError(ValueError):
    """Path tensors of inconsistent shapes or non-finite values."""


@dataclass
class LanePaths:
    """The candidate paths of B scenes (C candidates, P points each, candidate 0 the line).

    Attributes:
        points: (B, C, P, 2) path points in order (valid ones first, the tail repeats the
            last valid point), frame metres.
        arc: (B, C, P) arc length at each point (non-decreasing; the tail repeats the last).
        count: (B, C) int64 valid points (>= 2 for a usable candidate).
        valid: (B, C) bool, usable candidates (candidate 0 always).
        s0: (B, C) arc length of the agent's current position projected on the path.
        d0: (B, C) its signed lateral offset (positive to the left of the path).
        features: (B, C, LANE_FEATURES) what the networks see of each candidate (0 if unusable).
    """

    points: Tensor
    arc: Tensor
    count: Tensor
    valid: Tensor
    s0: Tensor
    d0: Tensor
    features: Tensor

    def index(self, rows: Tensor | slice) -> LanePaths:
        """Rows of the batch."""
        return LanePaths(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    def detach(self) -> LanePaths:
        """Return a copy with every tensor detached."""
        return LanePaths(**{f.name: getattr(self, f.name).detach() for f in fields(self)})

    def take(self, choice: Tensor) -> LanePaths:
        """Candidates per sample: ``choice`` (B, S) int -> a LanePaths of (B, S) paths."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            idx = choice.reshape(*choice.shape, *([1] * (value.dim() - 2)))
            idx = idx.expand(*choice.shape, *value.shape[2:])
            out[f.name] = torch.gather(value, 1, idx)
        return LanePaths(**out)


def _compact(points: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Move the valid points to the front (order kept); the tail repeats the last valid one.

    Returns (points (..., P, 2), count (...), arc (..., P)).
    """
    order = torch.argsort((~valid).to(torch.int8), dim=-1, stable=True)
    pts = torch.gather(points, -2, order.unsqueeze(-1).expand_as(points))
    count = valid.sum(-1)
    steps = torch.arange(points.shape[-2], device=points.device)
    last = (count - 1).clamp(min=0)
    tail = steps >= count.unsqueeze(-1)
    last_pt = torch.gather(pts, -2, last[..., None, None].expand(*last.shape, 1, 2))
    pts = torch.where(tail.unsqueeze(-1), last_pt, pts)
    seg = (pts[..., 1:, :] - pts[..., :-1, :]).norm(dim=-1)
    arc = torch.cat([torch.zeros_like(seg[..., :1]), torch.cumsum(seg, -1)], dim=-1)
    return pts, count, arc


def _segments(points: Tensor, count: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Return unit tangents (..., P-1, 2), lengths (..., P-1) and the usable-segment mask."""
    seg = points[..., 1:, :] - points[..., :-1, :]
    length = seg.norm(dim=-1)
    index = torch.arange(seg.shape[-2], device=points.device)
    usable = (index < (count - 1).unsqueeze(-1)) & (length > _EPS)
    tangent = seg / length.clamp(min=_EPS).unsqueeze(-1)
    return tangent, length, usable


def path_to_xy(points: Tensor, arc: Tensor, count: Tensor, s: Tensor, d: Tensor
               ) -> tuple[Tensor, Tensor]:
    """Path frame -> frame positions: the point at arc length s, moved d along the normal.

    Args:
        points: (..., P, 2) path points (see :class:`LanePaths`).
        arc: (..., P) their arc lengths.
        count: (...) valid points per path.
        s: (..., T) along-path distance.
        d: (..., T) lateral offset (left positive).

    Returns:
        (..., T, 2) positions and (..., T, 2) the unit tangents there. Beyond its ends the
        path continues straight along its first / last segment.
    """
    if s.shape != d.shape or s.shape[:-1] != count.shape:
        raise LaneInputError(f"path_to_xy: s {tuple(s.shape)}, d {tuple(d.shape)} and paths "
                             f"{tuple(count.shape)} do not match")
    n_seg = points.shape[-2] - 1
    hi = (count - 2).clamp(min=0).unsqueeze(-1)
    i = torch.searchsorted(arc.contiguous(), s.contiguous(), right=True) - 1
    i = torch.minimum(i.clamp(min=0), hi).clamp(max=n_seg - 1)
    tangent, _, _ = _segments(points, count)
    t_i = torch.gather(tangent, -2, i.unsqueeze(-1).expand(*i.shape, 2))
    p_i = torch.gather(points, -2, i.unsqueeze(-1).expand(*i.shape, 2))
    a_i = torch.gather(arc, -1, i)
    normal = torch.stack([-t_i[..., 1], t_i[..., 0]], dim=-1)
    xy = p_i + (s - a_i).unsqueeze(-1) * t_i + d.unsqueeze(-1) * normal
    return xy, t_i


def xy_to_path(points: Tensor, arc: Tensor, count: Tensor, q: Tensor
               ) -> tuple[Tensor, Tensor]:
    """Frame positions -> path frame (the nearest point of the path, its ends extended).

    Args:
        points: (..., P, 2) path points (see :class:`LanePaths`).
        arc: (..., P) their arc lengths.
        count: (...) valid points per path.
        q: (..., T, 2) positions.

    Returns:
        s, d (..., T): arc length of the nearest path point and the signed lateral offset.
    """
    tangent, length, usable = _segments(points, count)
    rel = q.unsqueeze(-2) - points[..., :-1, :].unsqueeze(-3)  # (..., T, P-1, 2)
    tg = tangent.unsqueeze(-3)
    u = (rel * tg).sum(-1)
    n_seg = length.shape[-1]
    index = torch.arange(n_seg, device=q.device)
    first = (index == 0).expand_as(usable)
    last_index = (count - 2).clamp(min=0).unsqueeze(-1)
    last = index == last_index
    lo = torch.where(first, torch.full_like(length, -torch.inf), torch.zeros_like(length))
    hi = torch.where(last, torch.full_like(length, torch.inf), length)
    u_c = torch.maximum(torch.minimum(u, hi.unsqueeze(-2)), lo.unsqueeze(-2))
    foot = rel - u_c.unsqueeze(-1) * tg
    dist = foot.norm(dim=-1).masked_fill(~usable.unsqueeze(-2), torch.inf)
    j = dist.argmin(-1, keepdim=True)
    u_j = torch.gather(u_c, -1, j).squeeze(-1)
    a_j = torch.gather(arc[..., :-1].unsqueeze(-2).expand_as(u_c), -1, j).squeeze(-1)
    cross = rel[..., 0] * tg[..., 1] - rel[..., 1] * tg[..., 0]
    d = -torch.gather(cross, -1, j).squeeze(-1)
    return a_j + u_j, d


def _chunk_ends(points: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Per chunk: compacted points, count, first point, last point, start / end directions."""
    pts, count, _ = _compact(points, valid)
    k = points.shape[-2]

    def idx(v: Tensor) -> Tensor:
        return v.clamp(0, k - 1)[..., None, None].expand(*v.shape, 1, 2)

    first, second = pts[..., 0, :], pts[..., 1, :]
    last = torch.gather(pts, -2, idx(count - 1)).squeeze(-2)
    before = torch.gather(pts, -2, idx(count - 2)).squeeze(-2)

    def unit(v: Tensor) -> Tensor:
        return v / v.norm(dim=-1, keepdim=True).clamp(min=_EPS)

    return pts, count, first, last, torch.stack([unit(second - first), unit(last - before)])


def _links(start: Tensor, end: Tensor, dir_start: Tensor, dir_end: Tensor, lane: Tensor
           ) -> Tensor:
    """Return (B, M) the index of each chunk's successor (-1: none).

    The successor is the lane chunk whose start lies within JOIN_TOL_M of this chunk's end,
    the most aligned first.
    """
    gap = (start.unsqueeze(1) - end.unsqueeze(2)).norm(dim=-1)  # [b, m, j]
    align = (dir_end.unsqueeze(2) * dir_start.unsqueeze(1)).sum(-1)
    m = start.shape[1]
    eye = torch.eye(m, dtype=torch.bool, device=start.device)
    ok = (gap < JOIN_TOL_M) & (align > MIN_ALIGN_COS) & lane.unsqueeze(1) & lane.unsqueeze(2)
    ok = ok & ~eye
    score = torch.where(ok, align - 0.1 * gap, torch.full_like(gap, -torch.inf))
    best = score.argmax(-1)
    return torch.where(ok.any(-1), best, torch.full_like(best, -1))


def build_lane_paths(
    map_points: Tensor,
    map_valid: Tensor,
    map_types: Tensor,
    current_pos_m: Tensor,
    heading_rad: Tensor,
    candidates: int,
    max_offset_m: float,
    position_scale_m: float,
    lanes_allowed: Tensor | None = None,
) -> LanePaths:
    """Candidate paths of B scenes from their M map chunks (see the module docstring).

    Args:
        map_points: (B, M, K, 2) chunk points, frame metres.
        map_valid: (B, M, K) bool.
        map_types: (B, M) int map type (-1 padding).
        current_pos_m: (B, 2) the predicted agent's current position.
        heading_rad: (B,) its current heading.
        candidates: C, lane chunks used (the nearest, i.e. the first lane chunks in order).
        max_offset_m: largest lateral offset of the agent from a usable path.
        position_scale_m: divides positions in the features.
        lanes_allowed: (B,) bool, scenes whose agent may follow lanes (None: all); the others
            keep the straight line only.

    Returns:
        LanePaths with C + 1 candidates (0: the straight line).
    """
    if map_points.dim() != 4 or map_points.shape[-1] != 2:
        raise LaneInputError(f"map_points must be (B, M, K, 2), got {tuple(map_points.shape)}")
    if map_valid.shape != map_points.shape[:3] or map_types.shape != map_points.shape[:2]:
        raise LaneInputError(f"map_valid {tuple(map_valid.shape)} / map_types "
                             f"{tuple(map_types.shape)} do not match map_points "
                             f"{tuple(map_points.shape)}")
    if candidates < 1:
        raise LaneInputError(f"candidates must be >= 1, got {candidates}")
    b, m, k, _ = map_points.shape
    device, dtype = map_points.device, map_points.dtype
    finite = torch.isfinite(map_points).all(-1)
    valid = map_valid.bool() & finite
    points = torch.where(valid.unsqueeze(-1), map_points, torch.zeros_like(map_points))
    pts, count, first, last, dirs = _chunk_ends(points, valid)
    lane_code = torch.zeros_like(map_types, dtype=torch.bool)
    for code in LANE_TYPES:
        lane_code |= map_types == code
    lane = lane_code & (count >= 2)
    succ = _links(first, last, dirs[0], dirs[1], lane)
    pred = _links(last, first, dirs[1], dirs[0], lane)

    # The C nearest lane chunks (the shards store chunks nearest first).
    c = min(candidates, m)
    order = torch.argsort((~lane).to(torch.int8), dim=-1, stable=True)[:, :c]
    cand_ok = torch.gather(lane, 1, order)

    def follow(links: Tensor, start: Tensor, steps: int) -> list[Tensor]:
        out, cur = [], start
        for _ in range(steps):
            nxt = torch.gather(links, 1, cur.clamp(min=0))
            cur = torch.where(cur >= 0, nxt, cur)
            out.append(cur)
        return out

    back = follow(pred, order, BACK_CHUNKS)[::-1]
    ahead = follow(succ, order, AHEAD_CHUNKS)
    slots = torch.stack([*back, order, *ahead], dim=2)  # (B, C, S)
    n_slots = slots.shape[2]
    safe = slots.clamp(min=0)
    gather_idx = safe.reshape(b, c * n_slots)
    slot_pts = torch.gather(pts, 1, gather_idx[..., None, None].expand(-1, -1, k, 2))
    slot_cnt = torch.gather(count, 1, gather_idx).reshape(b, c, n_slots)
    slot_pts = slot_pts.reshape(b, c, n_slots, k, 2)
    steps = torch.arange(k, device=device)
    slot_valid = (steps < slot_cnt.unsqueeze(-1)) & (slots >= 0).unsqueeze(-1)
    # A chained chunk's first point repeats its predecessor's last point: keep one of them.
    has_prev = torch.zeros_like(slots, dtype=torch.bool)
    has_prev[..., 1:] = slots[..., :-1] >= 0
    slot_valid[..., 0] &= ~has_prev
    lane_pts, lane_count, lane_arc = _compact(slot_pts.reshape(b, c, n_slots * k, 2),
                                              slot_valid.reshape(b, c, n_slots * k))

    # Candidate 0: the straight line along the agent's heading.
    p_total = n_slots * k
    heading = torch.stack([torch.cos(heading_rad), torch.sin(heading_rad)], -1).to(dtype)
    line = current_pos_m[:, None, :] + torch.arange(p_total, device=device, dtype=dtype
                                                    )[None, :, None].clamp(max=1) * heading[:, None]
    line_count = torch.full((b, 1), 2, dtype=lane_count.dtype, device=device)
    line_arc = torch.arange(p_total, device=device, dtype=dtype).clamp(max=1).expand(b, 1, -1)
    all_pts = torch.cat([line.unsqueeze(1), lane_pts], 1)
    all_count = torch.cat([line_count, lane_count], 1)
    all_arc = torch.cat([line_arc, lane_arc], 1)

    s0, d0 = xy_to_path(all_pts, all_arc, all_count,
                        current_pos_m[:, None, None, :].expand(b, c + 1, 1, 2))
    s0, d0 = s0[..., 0], d0[..., 0]
    _, tangent0 = path_to_xy(all_pts, all_arc, all_count, s0.unsqueeze(-1),
                                     torch.zeros_like(s0).unsqueeze(-1))
    tangent0 = tangent0[..., 0, :]
    aligned = (tangent0 * heading.unsqueeze(1)).sum(-1) > MIN_ALIGN_COS
    usable = torch.cat([torch.ones_like(cand_ok[:, :1]), cand_ok], 1)
    usable = usable & (all_count >= 2) & aligned & (d0.abs() <= max_offset_m)
    if lanes_allowed is not None:
        usable = usable & lanes_allowed.bool().unsqueeze(-1)
    usable[:, 0] = True

    offsets = torch.tensor(FEATURE_OFFSETS_M, device=device, dtype=dtype)
    s_feat = s0.unsqueeze(-1) + offsets
    ahead_xy, _ = path_to_xy(all_pts, all_arc, all_count, s_feat, torch.zeros_like(s_feat))
    fallback = torch.zeros_like(s0)
    fallback[:, 0] = 1.0
    feats = torch.cat([
        (ahead_xy - current_pos_m[:, None, None, :]).flatten(2) / position_scale_m,
        (d0 / position_scale_m).unsqueeze(-1), tangent0, fallback.unsqueeze(-1)], dim=-1)
    feats = feats * usable.unsqueeze(-1).to(dtype)
    return LanePaths(all_pts, all_arc, all_count, usable, s0, d0, feats)


def batch_lane_paths(batch: TorchSampleBatch, max_map_chunks: int, candidates: int,
                     max_offset_m: float, position_scale_m: float) -> LanePaths:
    """:func:`build_lane_paths` of a loader batch (its first ``max_map_chunks`` chunks).

    A predicted pedestrian keeps the straight line only.
    """
    current = batch.agent_states[:, PREDICTED_ROW, PAST_STEPS - 1].float()
    walker = batch.agent_types[:, PREDICTED_ROW].long() == int(ObjectType.PEDESTRIAN)
    return build_lane_paths(batch.map_points[:, :max_map_chunks].float(),
                            batch.map_valid[:, :max_map_chunks].bool(),
                            batch.map_types[:, :max_map_chunks].long(), current[:, 0:2],
                            current[:, 2], candidates, max_offset_m, position_scale_m,
                            ~walker)


def lane_targets(lanes: LanePaths, future: Tensor, valid: Tensor
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """Return the candidate that fits a recorded future best, for training the choice.

    Mean distance of the valid ``TARGET_STEPS`` of the future to each usable path (to its
    nearest point or, past its end, to its straight continuation for a lane; to the line
    for the straight line, which is charged
    ``FALLBACK_MARGIN_M`` extra, so that a lane wins ties).

    Args:
        lanes: the scenes' candidates.
        future: (B, 80, 2) recorded future, frame metres.
        valid: (B, 80) bool.

    Returns:
        (B,) int64 target candidate, (B, C) bool the candidates that fit within
        ``TARGET_TIE_M`` of it (the target among them), and (B,) bool whether the scene has a
        valid target step.
    """
    steps = torch.tensor(TARGET_STEPS, device=future.device)
    q = future[:, steps]
    v = valid[:, steps].float()
    b, c, p, _ = lanes.points.shape
    # Lanes: distance to the nearest path point (the points are the resampled polyline's,
    # so this is the lateral offset within half a spacing); the line: its exact offset.
    dist = torch.cdist(q.unsqueeze(1).expand(-1, c, -1, -1).reshape(b * c, -1, 2),
                       lanes.points.reshape(b * c, p, 2)).reshape(b, c, len(TARGET_STEPS), p)
    dist = dist.min(-1).values
    # Past a lane's end: the distance to its continuation along the end segment.
    last_i = (lanes.count - 1).clamp(min=1)
    end = torch.gather(lanes.points, 2, last_i[..., None, None].expand(-1, -1, 1, 2))[:, :, 0]
    before = torch.gather(lanes.points, 2, (last_i - 1)[..., None, None].expand(-1, -1, 1, 2)
                          )[:, :, 0]
    t_end = (end - before) / (end - before).norm(dim=-1, keepdim=True).clamp(min=_EPS)
    rel_end = q.unsqueeze(1) - end.unsqueeze(2)  # (B, C, T, 2)
    along = (rel_end * t_end.unsqueeze(2)).sum(-1)
    across = (rel_end[..., 0] * t_end[..., None, 1] - rel_end[..., 1] * t_end[..., None, 0]).abs()
    dist = torch.minimum(dist, torch.where(along > 0, across, torch.full_like(across, torch.inf)))
    origin, ahead = lanes.points[:, 0, 0], lanes.points[:, 0, 1]
    tangent = (ahead - origin) / (ahead - origin).norm(dim=-1, keepdim=True).clamp(min=_EPS)
    rel = q - origin.unsqueeze(1)
    line = (rel[..., 0] * tangent[:, None, 1] - rel[..., 1] * tangent[:, None, 0]).abs()
    dist = torch.cat([line.unsqueeze(1), dist[:, 1:]], dim=1)
    has = v.sum(-1) > 0
    score = (dist * v.unsqueeze(1)).sum(-1) / v.sum(-1).clamp(min=1.0).unsqueeze(1)
    score[:, 0] = score[:, 0] + FALLBACK_MARGIN_M
    score = score.masked_fill(~lanes.valid, torch.inf)
    best = score.min(-1, keepdim=True).values
    return score.argmin(-1), score <= best + TARGET_TIE_M, has
