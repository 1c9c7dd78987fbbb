"""Polyline paths parameterised by arc length: the lanes, connectors and walkways agents follow.

Every scene is laid out in a local frame (metres, the layout's own origin and axes); the
world placement (big offset, random rotation) is applied once when the scenario is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Final

import numpy as np

POINT_SPACING_M: Final[float] = 1.0
"""Spacing of generated path points. WOMD lanes use about 0.5 m; the preprocessing resamples
to 1 m chunks anyway (docs/schema.md), so 1 m halves the record size for no loss."""


@dataclass(frozen=True)
class Path:
    """A polyline with cumulative arc length.

    Attributes:
        xy_m: (N, 2) points in the layout frame, metres, N >= 2.
        s_m: (N,) cumulative arc length, s_m[0] = 0, strictly increasing.
    """

    xy_m: np.ndarray
    s_m: np.ndarray

    @staticmethod
    def from_points(xy_m: np.ndarray) -> Path:
        """Make a path from (N, 2) points; repeated points are dropped.

        Raises:
            ValueError: fewer than two distinct points.
        """
        pts = np.asarray(xy_m, dtype=np.float64)
        d = np.diff(pts, axis=0)
        step = np.hypot(d[:, 0], d[:, 1])
        if not (step > 1e-9).all():
            keep = np.concatenate([[True], step > 1e-9])
            pts = pts[keep]
            step = step[step > 1e-9]
        if pts.shape[0] < 2:
            raise ValueError("a path needs at least two distinct points")
        s = np.zeros(pts.shape[0])
        np.cumsum(step, out=s[1:])
        return Path(pts, s)

    @property
    def length_m(self) -> float:
        """Total arc length, metres."""
        return float(self.s_m[-1])

    def xy_at(self, s_m: np.ndarray) -> np.ndarray:
        """(..., 2) positions at arc lengths `s_m` (...,), extrapolated linearly past both ends."""
        s = np.asarray(s_m, dtype=np.float64)
        x = np.interp(s, self.s_m, self.xy_m[:, 0])
        y = np.interp(s, self.s_m, self.xy_m[:, 1])
        out = np.stack([x, y], axis=-1)
        # Linear extrapolation along the end segments, so an agent may drive off the drawn map.
        for end, (i0, i1) in ((s < 0.0, (0, 1)), (s > self.s_m[-1], (-2, -1))):
            if np.any(end):
                d = self.xy_m[i1] - self.xy_m[i0]
                d = d / np.linalg.norm(d)
                ref = self.xy_m[0] if i0 == 0 else self.xy_m[-1]
                ref_s = 0.0 if i0 == 0 else self.s_m[-1]
                out[end] = ref + (s[end] - ref_s)[:, None] * d
        return out

    @cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-segment tables (N - 1 rows each) for evaluating the path at many arc lengths.

        Start arc length, start point (., 2), change of the point per unit of arc length
        (., 2), unit direction (., 2), heading.

        Linear interpolation in s, as `xy_at` (a corridor lane's s is the reference length, not
        its own). Cached: a scene's conversion evaluates every agent's path at every step at
        once (`segment_of` + these tables), instead of several numpy calls per agent.
        """
        d = np.diff(self.xy_m, axis=0)
        norm = np.hypot(d[:, 0], d[:, 1])
        per_s = d / np.diff(self.s_m)[:, None]
        heading = np.arctan2(d[:, 1], d[:, 0])
        return self.s_m[:-1], self.xy_m[:-1], per_s, d / norm[:, None], heading

    def segment_of(self, s_m: np.ndarray) -> np.ndarray:
        """(...,) index of the segment holding each arc length (end ones reach past the ends)."""
        seg = np.searchsorted(self.s_m, s_m, side="right") - 1
        return np.clip(seg, 0, len(self.s_m) - 2)

    def heading_at(self, s_m: np.ndarray) -> np.ndarray:
        """(...,) tangent heading (rad) at arc lengths `s_m`, of the segment holding each."""
        s = np.asarray(s_m, dtype=np.float64)
        seg = np.clip(np.searchsorted(self.s_m, s, side="right") - 1, 0, len(self.s_m) - 2)
        d = self.xy_m[seg + 1] - self.xy_m[seg]
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self) -> np.ndarray:
        """(N,) unsigned curvature at the points (1/m), from the turning of adjacent segments."""
        d = np.diff(self.xy_m, axis=0)
        h = np.arctan2(d[:, 1], d[:, 0])
        turn = np.abs(np.angle(np.exp(1j * np.diff(h))))
        ds = np.diff(self.s_m)
        k_inner = turn / np.maximum(0.5 * (ds[1:] + ds[:-1]), 1e-6)
        return np.concatenate(
            [[k_inner[0] if k_inner.size else 0.0], k_inner, [k_inner[-1] if k_inner.size else 0.0]]
        )

    def offset(self, lateral_m: float) -> Path:
        """Return the path shifted sideways by `lateral_m` (positive = left of the direction)."""
        normal = _normals(self.xy_m)
        return Path.from_points(self.xy_m + lateral_m * normal)

    def project(self, xy_m: np.ndarray) -> tuple[float, float]:
        """Arc length and signed lateral offset (left positive) of the nearest path point."""
        p = np.asarray(xy_m, dtype=np.float64)
        a, b = self.xy_m[:-1], self.xy_m[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        foot = a + t[:, None] * ab
        dist = np.linalg.norm(p - foot, axis=1)
        i = int(np.argmin(dist))
        cross = ab[i, 0] * (p[1] - a[i, 1]) - ab[i, 1] * (p[0] - a[i, 0])
        return float(self.s_m[i] + t[i] * np.linalg.norm(ab[i])), float(
            math.copysign(dist[i], cross)
        )


def _normals(xy: np.ndarray) -> np.ndarray:
    d = np.gradient(xy, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.stack([-d[:, 1], d[:, 0]], axis=1)


def line(
    a: tuple[float, float], b: tuple[float, float], spacing_m: float = POINT_SPACING_M
) -> np.ndarray:
    """(N, 2) points from a to b, about `spacing_m` apart (both ends included)."""
    n = max(1, round(math.dist(a, b) / spacing_m))
    t = _unit_grid(n)[:, None]
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


def _unit_grid(n: int) -> np.ndarray:
    """(n + 1,) n + 1 evenly spaced values from 0 to 1 (np.linspace without its overhead)."""
    t = np.arange(n + 1, dtype=np.float64)
    t /= n
    return t


def arc(
    centre: tuple[float, float],
    radius_m: float,
    a0_rad: float,
    a1_rad: float,
    spacing_m: float = POINT_SPACING_M,
) -> np.ndarray:
    """(N, 2) points on a circle arc from angle a0 to a1 (counter-clockwise if a1 > a0)."""
    n = max(2, round(abs(a1_rad - a0_rad) * radius_m / spacing_m))
    ang = np.linspace(a0_rad, a1_rad, n + 1)
    return np.stack([centre[0] + radius_m * np.cos(ang), centre[1] + radius_m * np.sin(ang)], 1)


def concat(*parts: np.ndarray) -> np.ndarray:
    """Join point sequences, dropping each part's first point when it repeats the last one."""
    out = [parts[0]]
    for p in parts[1:]:
        out.append(p[1:] if np.allclose(p[0], out[-1][-1], atol=1e-6) else p)
    return np.concatenate(out, axis=0)


def _hermite_basis(samples: int) -> tuple[np.ndarray, ...]:
    t = np.linspace(0.0, 1.0, samples)[:, None]
    t2, t3 = t * t, t * t * t
    return (2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, 3 * t2 - 2 * t3, t3 - t2)


_HERMITE: Final[tuple[np.ndarray, ...]] = _hermite_basis(64)
"""The cubic Hermite basis at 64 points (the same for every connector)."""


def turn_path(
    start_xy: tuple[float, float],
    start_heading_rad: float,
    end_xy: tuple[float, float],
    end_heading_rad: float,
    spacing_m: float = POINT_SPACING_M,
) -> np.ndarray:
    """(N, 2) a smooth connector (cubic Hermite) between two poses, e.g. through a junction.

    Tangent length 2 tan(theta / 4) / sin(theta / 2) x the chord for a heading change theta:
    the cubic that matches a circular arc (the Bezier arc rule, 4/3 tan(theta / 4) x radius
    per control arm), so the curvature stays near that of the arc.
    """
    p0, p1 = np.asarray(start_xy, dtype=float), np.asarray(end_xy, dtype=float)
    chord = float(np.linalg.norm(p1 - p0))
    theta = abs(math.remainder(end_heading_rad - start_heading_rad, 2 * math.pi))
    scale = 1.0 if theta < 1e-3 else 2.0 * math.tan(theta / 4) / math.sin(theta / 2)
    m0 = scale * chord * np.array([math.cos(start_heading_rad), math.sin(start_heading_rad)])
    m1 = scale * chord * np.array([math.cos(end_heading_rad), math.sin(end_heading_rad)])
    # Sample finely, then resample at the spacing by arc length.
    h00, h10, h01, h11 = _HERMITE
    fine = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    d = np.diff(fine, axis=0)
    s = np.zeros(fine.shape[0])
    np.cumsum(np.hypot(d[:, 0], d[:, 1]), out=s[1:])
    n = max(2, round(float(s[-1]) / spacing_m))
    grid = _unit_grid(n) * float(s[-1])
    return np.stack([np.interp(grid, s, fine[:, 0]), np.interp(grid, s, fine[:, 1])], axis=1)


def crossing(a: Path, b: Path) -> tuple[float, float, float] | None:
    """First crossing of two paths: (arc length on a, arc length on b, crossing angle rad).

    Returns None when the polylines do not cross.
    """
    # Only segments whose boxes overlap the other path's box can cross (both ways, so a
    # short walkway against a long lane tests a few segments, not the whole lane).
    b_near = _segments_near(b.xy_m, a.xy_m.min(axis=0), a.xy_m.max(axis=0))
    if b_near.size == 0:
        return None
    ends = np.concatenate([b.xy_m[b_near], b.xy_m[b_near + 1]])
    near = _segments_near(a.xy_m, ends.min(axis=0), ends.max(axis=0))
    if near.size == 0:
        return None
    p, r = a.xy_m[near], a.xy_m[near + 1] - a.xy_m[near]  # (Na, 2)
    q, s = b.xy_m[b_near], b.xy_m[b_near + 1] - b.xy_m[b_near]  # (Nb, 2)
    rxs = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    qp = q[None, :, :] - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / rxs
        u = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / rxs
    hit = (np.abs(rxs) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if not hit.any():
        return None
    i, j = np.argwhere(hit)[0]
    seg_a, seg_b = float(np.linalg.norm(r[i])), float(np.linalg.norm(s[j]))
    cos_angle = abs(float(r[i] @ s[j])) / (seg_a * seg_b)
    angle = math.acos(min(1.0, cos_angle))
    s_a = float(a.s_m[near[i]] + t[i, j] * seg_a)
    return s_a, float(b.s_m[b_near[j]] + u[i, j] * seg_b), angle


def _segments_near(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Return the indices of the segments of `xy` (N, 2) whose box meets [lo, hi] +- 1 m."""
    a, b = xy[:-1], xy[1:]
    seg_lo, seg_hi = np.minimum(a, b), np.maximum(a, b)
    return np.flatnonzero(((seg_hi >= lo - 1.0) & (seg_lo <= hi + 1.0)).all(axis=1))
