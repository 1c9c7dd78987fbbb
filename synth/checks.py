"""Realism checks of generated scenes (vectorised; used by the tests and `rap synth stats`).

Each check takes a decoded `Scenario` and returns the violations it found (empty: passed).
"""

from __future__ import annotations

from typing import Final

import numpy as np

from preprocess.womd.scenario import WOMD_DT_S, MapType, ObjectType, Scenario

VEHICLE_ACCEL_RANGE_MPS2: Final[tuple[float, float]] = (-8.0, 4.0)
"""Accelerations a vehicle's positions may show (docs/sources.md section 1c: emergency braking)."""
MAX_LATERAL_ACCEL_MPS2: Final[float] = 4.0
"""Yaw rate x speed a car can hold (tyres give about 0.8 g; the generator caps curves at
2.5 m/s^2)."""
MIN_TURN_RADIUS_M: Final[float] = 4.5
"""A passenger car's minimum turning radius (about 5 m at the outer wheel)."""


def box_corners(
    xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray
) -> np.ndarray:
    """(..., 4, 2) corners of boxes with centres (..., 2), headings, lengths, widths (...)."""
    c, s = np.cos(heading), np.sin(heading)
    d = np.stack([c, s], axis=-1)
    n = np.stack([-s, c], axis=-1)
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)
    half_l = (0.5 * length)[..., None, None] * signs[:, 0:1]
    half_w = (0.5 * width)[..., None, None] * signs[:, 1:2]
    return xy[..., None, :] + half_l * d[..., None, :] + half_w * n[..., None, :]


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) separating-axis test of two sets of rectangles given as (..., 4, 2) corners."""
    overlap = np.ones(a.shape[:-2], dtype=bool)
    for box in (a, b):
        for e in (box[..., 1, :] - box[..., 0, :], box[..., 3, :] - box[..., 0, :]):
            axis = np.stack([-e[..., 1], e[..., 0]], axis=-1)[..., None, :]
            pa = (a * axis).sum(-1)
            pb = (b * axis).sum(-1)
            separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
            overlap &= ~separated
    return overlap


def overlaps(scenario: Scenario) -> list[str]:
    """Pairs of agents whose boxes overlap at a step where both are valid."""
    tr = scenario.tracks
    corners = box_corners(
        tr.xyz_m[..., :2],
        tr.heading_rad.astype(np.float64),
        tr.size_m[..., 0].astype(np.float64),
        tr.size_m[..., 1].astype(np.float64),
    )
    num = tr.ids.shape[0]
    i, j = np.triu_indices(num, k=1)
    centre = tr.xyz_m[..., :2]
    # Only pairs that come within 8 m at some step can overlap.
    near = (np.linalg.norm(centre[i] - centre[j], axis=-1) < 8.0) & tr.valid[i] & tr.valid[j]
    pair, step = np.nonzero(near)
    if pair.size == 0:
        return []
    hit = boxes_overlap(corners[i[pair], step], corners[j[pair], step])
    return [
        f"{scenario.scenario_id}: tracks {int(tr.ids[i[p]])} and {int(tr.ids[j[p]])} overlap "
        f"at step {int(t)}"
        for p, t in zip(pair[hit], step[hit], strict=True)
    ]


def _runs(valid: np.ndarray) -> np.ndarray:
    """(T,) True where steps t-1, t, t+1 are all valid."""
    out = np.zeros_like(valid)
    out[1:-1] = valid[:-2] & valid[1:-1] & valid[2:]
    return out


def kinematics(scenario: Scenario) -> list[str]:
    """Check vehicle kinematics.

    Accelerations along the path within [-8, 4] m/s^2, lateral acceleration and curvature
    feasible for the speed, stored velocities consistent with the positions.
    """
    tr = scenario.tracks
    out = []
    for a in np.flatnonzero(tr.types == ObjectType.VEHICLE):
        valid = tr.valid[a]
        inner = _runs(valid)
        if not inner.any():
            continue
        xy = tr.xyz_m[a, :, :2]
        vel = (xy[2:] - xy[:-2]) / (2 * WOMD_DT_S)
        acc = (xy[2:] - 2 * xy[1:-1] + xy[:-2]) / WOMD_DT_S**2
        speed = np.linalg.norm(vel, axis=-1)
        unit = vel / np.maximum(speed, 1e-6)[:, None]
        along = (acc * unit).sum(-1)
        lateral = np.abs(acc[:, 0] * unit[:, 1] - acc[:, 1] * unit[:, 0])
        m = inner[1:-1] & (speed > 0.5)
        lo, hi = VEHICLE_ACCEL_RANGE_MPS2
        bad_acc = inner[1:-1] & ((along < lo - 0.3) | (along > hi + 0.3))
        bad_lat = m & (lateral > MAX_LATERAL_ACCEL_MPS2)
        curvature = np.where(m, lateral / np.maximum(speed, 1e-6) ** 2, 0.0)
        bad_curv = m & (speed > 1.5) & (curvature > 1.0 / MIN_TURN_RADIUS_M)
        stored = np.linalg.norm(tr.velocity_mps[a, 1:-1].astype(np.float64), axis=-1)
        bad_vel = inner[1:-1] & (np.abs(stored - speed) > 0.05)
        for name, bad in (
            ("acceleration", bad_acc),
            ("lateral acceleration", bad_lat),
            ("curvature", bad_curv),
            ("velocity", bad_vel),
        ):
            if bad.any():
                t = int(np.flatnonzero(bad)[0]) + 1
                out.append(f"{scenario.scenario_id}: track {int(tr.ids[a])} {name} off at step {t}")
    return out


def off_road(scenario: Scenario, tolerance_m: float = 1.5) -> list[str]:
    """Check that agents keep to their lanes and sidewalks.

    Vehicles and cyclists stay within `tolerance_m` + 1 m of a lane centre point (lanes are
    sampled at 1 m; half-way through a lane change a car is half a lane width, under 1.9 m,
    from both lanes). Pedestrians stay over 1 m from every lane centre except on a crosswalk
    (grown by 1 m: the kerb where they wait).
    """
    tr, mp = scenario.tracks, scenario.map
    lane = np.isin(mp.types, [MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY, MapType.LANE_BIKE])
    owner = np.repeat(np.arange(mp.num_features), np.diff(mp.point_offsets))
    lane_pts = mp.points_m[lane[owner], :2]
    walk_zones = [
        mp.points_m[mp.point_offsets[f] : mp.point_offsets[f + 1], :2]
        for f in np.flatnonzero(mp.types == MapType.CROSSWALK)
    ]
    out = []
    for a in range(tr.ids.shape[0]):
        pts = tr.xyz_m[a, tr.valid[a], :2]
        if pts.shape[0] == 0:
            continue
        d = np.sqrt(((pts[:, None, :] - lane_pts[None, :, :]) ** 2).sum(-1)).min(axis=1)
        if tr.types[a] in (ObjectType.VEHICLE, ObjectType.CYCLIST):
            if (d > tolerance_m + 1.0).any():
                out.append(
                    f"{scenario.scenario_id}: track {int(tr.ids[a])} off its lane "
                    f"by {float(d.max()):.2f} m"
                )
        elif tr.types[a] == ObjectType.PEDESTRIAN:
            on_lane = d < 1.0
            inside = np.zeros(pts.shape[0], dtype=bool)
            for poly in walk_zones:
                inside |= _in_polygon(pts, poly, margin_m=1.0)
            if (on_lane & ~inside).any():
                out.append(
                    f"{scenario.scenario_id}: pedestrian {int(tr.ids[a])} on a lane "
                    "outside a crosswalk"
                )
    return out


def _in_polygon(pts: np.ndarray, poly: np.ndarray, margin_m: float) -> np.ndarray:
    """(N,) points inside a convex polygon grown by `margin_m` (edge-normal test)."""
    centre = poly.mean(axis=0)
    inside = np.ones(pts.shape[0], dtype=bool)
    for k in range(poly.shape[0]):
        a, b = poly[k], poly[(k + 1) % poly.shape[0]]
        e = b - a
        normal = np.array([e[1], -e[0]]) / max(float(np.linalg.norm(e)), 1e-9)
        if (centre - a) @ normal > 0:
            normal = -normal  # outward
        inside &= (pts - a) @ normal <= margin_m
    return inside


def validity(scenario: Scenario) -> list[str]:
    """Check the valid masks.

    The pair, the SDC and the tracks to predict are valid at every step, each track over one
    contiguous run, and invalid states are zeroed as WOMD writes them.
    """
    tr = scenario.tracks
    out = []
    pair = np.flatnonzero(np.isin(tr.ids, scenario.objects_of_interest))
    for idx in [*pair.tolist(), scenario.sdc_index, *scenario.tracks_to_predict.tolist()]:
        if not tr.valid[idx].all():
            out.append(f"{scenario.scenario_id}: track {int(tr.ids[idx])} not valid throughout")
    for a in range(tr.ids.shape[0]):
        v = tr.valid[a].astype(np.int8)
        if np.count_nonzero(np.diff(v) != 0) > 2 or not v.any():
            out.append(f"{scenario.scenario_id}: track {int(tr.ids[a])} valid mask not one run")
        if np.any(tr.xyz_m[a, ~tr.valid[a], :2] != 0.0):
            out.append(f"{scenario.scenario_id}: track {int(tr.ids[a])} invalid states not zeroed")
    return out


def all_checks(scenario: Scenario) -> list[str]:
    """Every check above."""
    return overlaps(scenario) + kinematics(scenario) + off_road(scenario) + validity(scenario)
