"""Rigid 2-D frames: world <-> local (centred on an agent, x axis along its heading).

A local frame is given by its origin (world metres) and yaw (world radians). A world point p
maps to R(-yaw) (p - origin); a world vector v to R(-yaw) v; a world heading h to h - yaw.
Computations run in float64 (world coordinates reach 1e4 m; float32 would lose centimetres).
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi): `(angle + pi) % (2 pi) - pi`, bit for bit.

    Args:
        angle_rad: (...) angles, radians (float64 or float32; the result keeps the type).

    Returns:
        (...) the same angles in [-pi, pi).
    """
    a = np.asarray(angle_rad) + np.pi
    if a.ndim == 0:
        return (a % (2.0 * np.pi)) - np.pi
    # numpy's float % is fmod plus a sign fix, ~30 ns a value. For a = angle + pi in
    # (-2 pi, 4 pi) (every angle of a real scene) the same result is a (+0.0 for -0.0),
    # a - 2 pi (exact: Sterbenz) or fl(a + 2 pi) (numpy's own fix-up), computed here without
    # branches; anything else (huge, inf, NaN) goes through `%`. Tested bit for bit.
    two_pi = 2.0 * np.pi
    out = a + 0.0
    out -= (a >= two_pi).astype(a.dtype) * two_pi
    out += (a < 0).astype(a.dtype) * two_pi
    with np.errstate(invalid="ignore"):
        odd = ~((a > -two_pi) & (a < 2.0 * two_pi))
    if odd.any():
        out[odd] = a[odd] % two_pi
    out -= np.pi
    return out


def rotation_matrix(yaw_rad: float) -> np.ndarray:
    """(2, 2) matrix rotating a vector by `yaw_rad` counter-clockwise."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


def points_to_local(points_xy_m: np.ndarray, origin_xy_m: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Express world points in the local frame.

    Args:
        points_xy_m: (..., 2) world points, metres.
        origin_xy_m: (2,) frame origin in world coordinates, metres.
        yaw_rad: frame yaw in world coordinates, radians.

    Returns:
        (..., 2) float64 local coordinates.
    """
    rot = rotation_matrix(yaw_rad)
    # p_local = R(-yaw) (p - o) = (p - o) @ R(yaw) for row vectors.
    return (np.asarray(points_xy_m, dtype=np.float64) - origin_xy_m) @ rot


def vectors_to_local(vectors_xy: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Rotate world vectors (velocities) into the local frame: (..., 2) -> (..., 2)."""
    return np.asarray(vectors_xy, dtype=np.float64) @ rotation_matrix(yaw_rad)


def points_to_world(points_xy_m: np.ndarray, origin_xy_m: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Inverse of `points_to_local`: (..., 2) local -> (..., 2) world, metres."""
    return np.asarray(points_xy_m, dtype=np.float64) @ rotation_matrix(yaw_rad).T + origin_xy_m


def vectors_to_world(vectors_xy: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Inverse of `vectors_to_local`: (..., 2) -> (..., 2)."""
    return np.asarray(vectors_xy, dtype=np.float64) @ rotation_matrix(yaw_rad).T


def compose_to_world(
    origin_xy_m: np.ndarray,
    yaw_rad: float,
    sub_origin_local_m: np.ndarray,
    sub_yaw_local_rad: float,
) -> tuple[np.ndarray, float]:
    """World pose of a frame given in local coordinates of another frame.

    Args:
        origin_xy_m: (2,) world origin of the outer frame.
        yaw_rad: world yaw of the outer frame.
        sub_origin_local_m: (2,) origin of the inner frame in outer-frame coordinates.
        sub_yaw_local_rad: yaw of the inner frame in the outer frame.

    Returns:
        ((2,) world origin, world yaw wrapped to [-pi, pi)) of the inner frame.
    """
    world_origin = points_to_world(sub_origin_local_m, origin_xy_m, yaw_rad)
    world_yaw = float(wrap_angle(np.asarray(yaw_rad + sub_yaw_local_rad)))
    return world_origin, world_yaw
