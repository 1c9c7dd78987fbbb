"""Road layouts drawn from ranges: a four-arm junction and a straight or curved corridor.

Right-hand traffic. Lanes are numbered from the centre line outwards (lane 0 is next to the
centre line). Each layout adds its lanes, road lines, road edges and crosswalks to a `Layout`
(the map that is written) and keeps the `Path`s that agents follow.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from preprocess.womd.scenario import MapType
from synth.paths import Path, arc, line, turn_path
from synth.scene import Layout

EDGE_SPACING_M = 2.0
"""Point spacing of road lines and edges (they are straight or gently curved)."""
SIDEWALK_OFFSET_M = 2.0
"""Walkway centre beyond the kerb."""


def _unit(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), math.sin(angle_rad)])


@dataclass
class Route:
    """A path through the layout and where its stop line and controlled lane are.

    Attributes:
        path: the route (incoming lane + connector + outgoing lane, or one lane), built on
            first use (a junction has a dozen routes for its map; a scene drives a few).
        stop_s_m: arc length of the stop line (the end of the incoming lane), or inf.
        lane_feature: map feature index of the incoming lane (signals refer to it), or -1.
        exit_arm: the arm it leaves by (-1 for the incoming lane alone).
        connector_xy_m: (N, 2) the connector through the junction at map spacing (or empty).
    """

    build: Callable[[], Path] = field(repr=False)
    stop_s_m: float
    lane_feature: int
    exit_arm: int = -1
    connector_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _path: Path | None = field(default=None, repr=False)

    @property
    def path(self) -> Path:
        """The route's path (built once)."""
        if self._path is None:
            self._path = self.build()
        return self._path


@dataclass
class Junction:
    """A four-arm junction; arm k points outwards at `arm_angles_rad[k]` (counter-clockwise).

    From arm k a right turn exits at arm k + 1, straight at k + 2, left at k + 3 (mod 4).

    Attributes:
        lanes: lanes per direction (1 or 2).
        lane_width_m: lane width.
        arm_angles_rad: (4,) outward direction of each arm.
        stop_m: distance of the stop lines (lane ends) from the centre.
        arm_length_m: (4,) length of each arm beyond its stop line.
        layout: the map.
    """

    lanes: int
    lane_width_m: float
    arm_angles_rad: list[float]
    stop_m: float
    arm_length_m: list[float]
    layout: Layout = field(default_factory=Layout)
    _incoming: dict[tuple[int, int], tuple[np.ndarray, int]] = field(default_factory=dict)
    _outgoing: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    _routes: dict[tuple[int, str, int], Route] = field(default_factory=dict)

    def inward_offset(self, arm: int, lateral_m: float) -> np.ndarray:
        """Offset of a point `lateral_m` to the right of the inward direction of `arm`."""
        u = _unit(self.arm_angles_rad[arm])
        return lateral_m * np.array([-u[1], u[0]])

    def point(self, arm: int, r_m: float, lateral_m: float) -> np.ndarray:
        """Point at distance r along `arm`, `lateral_m` right of the inward direction."""
        a = self.arm_angles_rad[arm]
        c, s = math.cos(a), math.sin(a)
        return np.array([r_m * c - lateral_m * s, r_m * s + lateral_m * c])

    def route(self, arm: int, movement: str, lane: int = 0) -> Route:
        """Return the route from incoming `lane` of `arm`.

        Movement: "straight", "left", "right", or "stop" (the incoming lane only).
        """
        key = (arm, movement, lane)
        if key in self._routes:
            return self._routes[key]
        self._routes[key] = route = self._route(arm, movement, lane)
        return route

    def _route(self, arm: int, movement: str, lane: int) -> Route:
        pts_in, feature = self._incoming[(arm, lane)]
        stop_s = float(np.hypot(*(pts_in[-1] - pts_in[0])))  # the incoming lane is straight
        if movement == "stop":
            return Route(lambda: Path.from_points(pts_in), stop_s, feature)
        exit_arm = {"right": arm + 1, "straight": arm + 2, "left": arm + 3}[movement] % 4
        exit_lane = {"right": self.lanes - 1, "straight": lane, "left": 0}[movement]
        pts_out = self._outgoing[(exit_arm, exit_lane)]
        h_in = self.arm_angles_rad[arm] + math.pi
        h_out = self.arm_angles_rad[exit_arm]
        a, b = tuple(pts_in[-1]), tuple(pts_out[0])
        if movement == "straight" and abs(math.remainder(h_in - h_out, 2 * math.pi)) < 1e-6:
            coarse = line(a, b)

            def build() -> Path:
                return Path.from_points(np.concatenate([pts_in, coarse[1:-1], pts_out]))
        else:
            coarse = turn_path(a, h_in, b, h_out)

            def build() -> Path:
                # Agents follow a finely sampled connector: on a 1 m polyline a car's
                # positions would kink at every vertex (lateral acceleration spikes); the map
                # keeps 1 m.
                mid = turn_path(a, h_in, b, h_out, spacing_m=0.2)
                return Path.from_points(np.concatenate([pts_in, mid[1:-1], pts_out]))

        return Route(build, stop_s, feature, exit_arm, coarse)

    def walkway(self, arm: int, side: int, inward: bool, shift_m: float = 0.0) -> Path:
        """Return a sidewalk line along `arm`.

        Side +1: right of the inward direction, -1: left; shifted outwards by `shift_m`
        (walkers sharing a sidewalk keep to their own line).
        """
        lat = side * (self.lanes * self.lane_width_m + SIDEWALK_OFFSET_M + shift_m)
        a = self.point(arm, self.stop_m + 1.0, lat)
        b = self.point(arm, self.stop_m + min(self.arm_length_m[arm], 45.0), lat)
        return Path.from_points(line(tuple(b), tuple(a)) if inward else line(tuple(a), tuple(b)))


def build_junction(
    rng: np.random.Generator,
    lanes: int,
    arm_length_m: tuple[float, float, float, float] = (50.0, 50.0, 50.0, 50.0),
    skew_max_rad: float = math.radians(15.0),
) -> Junction:
    """Build a junction with the lane width and arm angles drawn from ranges.

    Args:
        rng: the scene's past stream.
        lanes: lanes per direction.
        arm_length_m: (4,) arm lengths beyond the stop lines.
        skew_max_rad: the cross road meets the main road at 90 deg +- this.
    """
    w = float(rng.uniform(3.2, 3.8))
    skew = float(rng.uniform(-skew_max_rad, skew_max_rad))
    angles = [-math.pi / 2, skew, math.pi / 2, math.pi + skew]
    half = lanes * w
    min_angle = math.pi / 2 - abs(skew)
    # Beyond this distance the road strips of adjacent arms no longer overlap; the crosswalk
    # (4 m) and a margin lie between there and the stop line.
    stop_m = half / math.tan(min_angle / 2) + 5.5
    j = Junction(lanes, w, angles, stop_m, list(arm_length_m))
    m = j.layout
    for k in range(4):
        far = stop_m + arm_length_m[k]
        for lane in range(lanes):
            lat = (lane + 0.5) * w
            p_in = line(tuple(j.point(k, far, lat)), tuple(j.point(k, stop_m, lat)))
            feature = m.add(MapType.LANE_SURFACE_STREET, p_in)
            j._incoming[(k, lane)] = (p_in, feature)
            p_out = line(tuple(j.point(k, stop_m, -lat)), tuple(j.point(k, far, -lat)))
            m.add(MapType.LANE_SURFACE_STREET, p_out)
            j._outgoing[(k, lane)] = p_out
    for k in range(4):
        for movement in ("straight", "left", "right"):
            for lane in (
                range(lanes) if movement == "straight" else [0 if movement == "left" else lanes - 1]
            ):
                m.add(MapType.LANE_SURFACE_STREET, j.route(k, movement, lane).connector_xy_m)
    for k in range(4):
        far = stop_m + arm_length_m[k]
        m.add(
            MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
            line(tuple(j.point(k, stop_m, 0.0)), tuple(j.point(k, far, 0.0)), EDGE_SPACING_M),
        )
        if lanes == 2:
            for side in (-1, 1):
                m.add(
                    MapType.ROAD_LINE_BROKEN_SINGLE_WHITE,
                    line(
                        tuple(j.point(k, stop_m, side * w)),
                        tuple(j.point(k, far, side * w)),
                        EDGE_SPACING_M,
                    ),
                )
        for side in (-1, 1):
            m.add(
                MapType.ROAD_EDGE_BOUNDARY,
                line(
                    tuple(j.point(k, stop_m - 4.0, side * half)),
                    tuple(j.point(k, far, side * half)),
                    EDGE_SPACING_M,
                ),
            )
        # Corner kerb from this arm's right kerb (inward view) to the next arm's left kerb.
        nxt = (k + 1) % 4
        a = j.point(k, stop_m - 4.0, half)
        b = j.point(nxt, stop_m - 4.0, -half)
        m.add(
            MapType.ROAD_EDGE_BOUNDARY,
            turn_path(tuple(a), angles[k] + math.pi, tuple(b), angles[nxt], EDGE_SPACING_M),
        )
        c0, c1 = stop_m - 3.6, stop_m - 0.6
        m.add(
            MapType.CROSSWALK,
            np.array(
                [
                    j.point(k, c0, -half),
                    j.point(k, c0, half),
                    j.point(k, c1, half),
                    j.point(k, c1, -half),
                ]
            ),
        )
    return j


@dataclass
class Corridor:
    """A one-way multi-lane road, straight or a gentle arc, along a reference curve.

    Lane i's centre is offset (i + 0.5) x lane width to the right of the reference (the left
    edge of the road). Every lane is parameterised by the reference arc length, so gaps
    between agents on different lanes are differences of `s` (the offset lanes of an arc
    differ in length by at most lane offset x curvature, under 2 % here).

    Attributes:
        length_m: reference length.
        lanes: lane count.
        lane_width_m: lane width.
        curvature_per_m: signed curvature of the reference (0: straight).
        layout: the map.
    """

    length_m: float
    lanes: int
    lane_width_m: float
    curvature_per_m: float
    layout: Layout = field(default_factory=Layout)

    def centre(self, lateral_m: float, spacing_m: float = 1.0) -> np.ndarray:
        """(N, 2) points at `lateral_m` right of the reference, sampled by reference length.

        Sampling by the reference arc length (not the offset curve's own) keeps the path's
        arc length equal to the reference coordinate up to the curvature factor.
        """
        n = max(2, round(self.length_m / spacing_m))
        s = np.linspace(0.0, self.length_m, n + 1)
        k = self.curvature_per_m
        if abs(k) < 1e-9:
            return np.stack([s, np.full_like(s, -lateral_m)], axis=1)
        radius = 1.0 / k  # centre of the arc at (0, radius); turning left when k > 0
        ang = s * k
        r = radius + lateral_m
        return np.stack([r * np.sin(ang), radius - r * np.cos(ang)], axis=1)

    def at(self, s_m: float, lateral_m: float) -> np.ndarray:
        """(2,) the point at reference length `s_m`, `lateral_m` right of the reference."""
        k = self.curvature_per_m
        if abs(k) < 1e-9:
            return np.array([s_m, -lateral_m])
        radius = 1.0 / k
        r = radius + lateral_m
        return np.array([r * math.sin(s_m * k), radius - r * math.cos(s_m * k)])

    def lane_offset(self, lane: float) -> float:
        """Lateral offset of lane `lane` (fractional lanes allowed) from the reference."""
        return (lane + 0.5) * self.lane_width_m

    def lane_path(self, lane: int) -> Path:
        """Return the centre line of `lane` as a path parameterised by the *reference* length.

        So s means the same place along the road in every lane (a gap between agents in two
        lanes is a difference of s); an agent's true speed differs from ds/dt by the factor
        1 + curvature x offset, under 1.5 % on these radii.
        """
        pts = self.centre(self.lane_offset(lane))
        n = pts.shape[0] - 1
        return Path(pts, np.linspace(0.0, self.length_m, n + 1))


def build_corridor(
    rng: np.random.Generator, lanes: int, length_m: float, lane_marks: bool = True
) -> Corridor:
    """Build a corridor (lane width, curvature drawn from ranges) with lanes, lines, edges.

    Curvature: straight half of the time, else a radius of 250-1000 m either way.
    """
    w = float(rng.uniform(3.3, 3.8))
    k = 0.0 if rng.random() < 0.5 else float(rng.choice([-1.0, 1.0]) / rng.uniform(250, 1000))
    c = Corridor(length_m, lanes, w, k)
    m = c.layout
    for lane in range(lanes):
        m.add(MapType.LANE_SURFACE_STREET, c.centre(c.lane_offset(lane)))
    m.add(MapType.ROAD_EDGE_BOUNDARY, c.centre(0.0, EDGE_SPACING_M))
    m.add(MapType.ROAD_EDGE_BOUNDARY, c.centre(lanes * w, EDGE_SPACING_M))
    if lane_marks:
        for lane in range(1, lanes):
            m.add(MapType.ROAD_LINE_BROKEN_SINGLE_WHITE, c.centre(lane * w, EDGE_SPACING_M))
    return c


__all__ = ["Corridor", "Junction", "Route", "arc", "build_corridor", "build_junction"]
