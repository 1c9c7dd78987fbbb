"""Tiny, seeded, plausible synthetic WOMD scenarios, and the fixture files written from them.

The scene: a signalised 4-way intersection of two 2-lane roads (right-hand traffic, 3.5 m
lanes), lane centrelines sampled every 0.5 m like the real data (approaches, and straight,
left and right connectors through the box), a double-yellow centre line on each approach,
kerbs as road edges, a crosswalk on each approach, a speed bump, two driveways with stop
signs, and traffic lights on the four approach lanes whose states cycle over the 9.1 s.

Agents follow lanes with speed profiles: an unprotected left turn yielding to an oncoming
car (interactive scenario 0), a right turn yielding to a crossing pedestrian (interactive
scenario 1), plus the self-driving car and neighbours of mixed types: a parked car, cars
waiting at the red light, a cyclist, a car that appears late and one that leaves early.

Determinism: all geometry uses `math` (libm) and `random.Random` (whose `random()` sequence
Python keeps stable), and every coordinate is rounded to 0.1 mm, so the same code writes the
same bytes on any machine; `rap fixtures check` regenerates and compares byte by byte.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from preprocess.womd.scenario import (
    WOMD_CURRENT_INDEX,
    WOMD_NUM_STEPS,
    MapFeatures,
    MapType,
    ObjectType,
    Scenario,
    SignalState,
    SourceFormat,
    Tracks,
    TrafficLights,
)

LANE_WIDTH_M: Final[float] = 3.5
STOP_LINE_M: Final[float] = 12.0
"""Distance of the stop lines (lane ends) from the intersection centre."""
APPROACH_M: Final[float] = 20.0
"""Length of each approach lane before its stop line."""
KERB_RADIUS_M: Final[float] = 4.0
LANE_SPACING_M: Final[float] = 0.5
"""Point spacing of lane centrelines (as in WOMD)."""
EDGE_SPACING_M: Final[float] = 1.0
"""Point spacing of road lines and road edges (coarser, to keep the fixtures small)."""
DT_S: Final[float] = 0.1
TF_EXAMPLE_AGENT_SLOTS: Final[int] = 12
TF_EXAMPLE_ROADGRAPH_SAMPLES: Final[int] = 1200
TF_EXAMPLE_SIGNAL_SLOTS: Final[int] = 8

Point = tuple[float, float]


def _rot(p: Point, quarter_turns: int) -> Point:
    """Rotate p counter-clockwise by quarter_turns x 90 degrees (exactly, no trig)."""
    x, y = p
    for _ in range(quarter_turns % 4):
        x, y = -y, x
    return x, y


def _line(a: Point, b: Point, spacing_m: float) -> list[Point]:
    n = max(1, round(math.dist(a, b) / spacing_m))
    return [(a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n) for i in range(n + 1)]


def _arc(centre: Point, radius_m: float, a0: float, a1: float, spacing_m: float) -> list[Point]:
    n = max(1, round(abs(a1 - a0) * radius_m / spacing_m))
    return [
        (
            centre[0] + radius_m * math.cos(a0 + (a1 - a0) * i / n),
            centre[1] + radius_m * math.sin(a0 + (a1 - a0) * i / n),
        )
        for i in range(n + 1)
    ]


@dataclass
class _Map:
    """Map in intersection coordinates (metres, centre at 0, approach k rotated k x 90 deg)."""

    ids: list[int]
    types: list[MapType]
    polylines: list[list[Point]]
    lanes: dict[str, int]  # name -> index into the lists, e.g. "in0", "left0", "out1"

    def add(self, name: str, feature_id: int, code: MapType, points: list[Point]) -> None:
        self.lanes[name] = len(self.ids)
        self.ids.append(feature_id)
        self.types.append(code)
        self.polylines.append(points)

    def path(self, *names: str) -> list[Point]:
        """Concatenated centreline of consecutive lanes (shared end points dropped)."""
        out: list[Point] = []
        for name in names:
            pts = self.polylines[self.lanes[name]]
            out.extend(pts[1:] if out else pts)
        return out


def build_intersection_map() -> _Map:
    """Build the 4-way intersection: lanes, connectors, lines, edges, crosswalks, stops.

    Approach k (k = 0 south, 1 east, 2 north, 3 west) is approach 0 rotated by k x 90 deg.
    On approach 0 the incoming lane runs north at x = +1.75 and the outgoing lane south at
    x = -1.75.
    """
    half = LANE_WIDTH_M / 2
    road = LANE_WIDTH_M
    far = STOP_LINE_M + APPROACH_M
    m = _Map([], [], [], {})
    for k in range(4):
        rot = k
        m.add(
            f"in{k}",
            100 + k,
            MapType.LANE_SURFACE_STREET,
            [_rot(p, rot) for p in _line((half, -far), (half, -STOP_LINE_M), LANE_SPACING_M)],
        )
        m.add(
            f"out{k}",
            110 + k,
            MapType.LANE_SURFACE_STREET,
            [_rot(p, rot) for p in _line((-half, -STOP_LINE_M), (-half, -far), LANE_SPACING_M)],
        )
    for k in range(4):
        # From in{k} (end (1.75, -12), heading north in approach-k coordinates):
        straight = _line((half, -STOP_LINE_M), (half, STOP_LINE_M), LANE_SPACING_M)
        left = _arc(
            (-STOP_LINE_M, -STOP_LINE_M), STOP_LINE_M + half, 0.0, math.pi / 2, LANE_SPACING_M
        )
        right = _arc(
            (STOP_LINE_M, -STOP_LINE_M), STOP_LINE_M - half, math.pi, math.pi / 2, LANE_SPACING_M
        )
        m.add(f"straight{k}", 120 + k, MapType.LANE_SURFACE_STREET, [_rot(p, k) for p in straight])
        m.add(f"left{k}", 130 + k, MapType.LANE_SURFACE_STREET, [_rot(p, k) for p in left])
        m.add(f"right{k}", 140 + k, MapType.LANE_SURFACE_STREET, [_rot(p, k) for p in right])
    for k in range(4):
        centre = _line((0.0, -far), (0.0, -STOP_LINE_M), EDGE_SPACING_M)
        m.add(
            f"centre{k}",
            200 + k,
            MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW,
            [_rot(p, k) for p in centre],
        )
        # Kerb of the corner between approach k and approach k+1 (south-east for k = 0).
        corner = STOP_LINE_M - 2 * KERB_RADIUS_M + road  # where the kerb starts to turn
        kerb = (
            _line((road, -far), (road, -corner), EDGE_SPACING_M)[:-1]
            + _arc((corner, -corner), corner - road, math.pi, math.pi / 2, EDGE_SPACING_M)[:-1]
            + _line((corner, -road), (far, -road), EDGE_SPACING_M)
        )
        m.add(f"kerb{k}", 300 + k, MapType.ROAD_EDGE_BOUNDARY, [_rot(p, k) for p in kerb])
        crosswalk = [(-road, -11.0), (road, -11.0), (road, -8.0), (-road, -8.0)]
        m.add(f"crosswalk{k}", 400 + k, MapType.CROSSWALK, [_rot(p, k) for p in crosswalk])
    m.add(
        "median",
        310,
        MapType.ROAD_EDGE_MEDIAN,
        _line((-0.3, -far), (-0.3, -far + 6.0), EDGE_SPACING_M),
    )
    bump = [(-road, -24.0), (0.0, -24.0), (0.0, -23.2), (-road, -23.2)]  # east road, outgoing
    m.add("bump", 500, MapType.SPEED_BUMP, [_rot(p, 1) for p in bump])
    for d, k in enumerate((0, 3)):  # driveways on the south and west roads, east/north side
        drive = [(road, -26.0), (road + 6.0, -26.0), (road + 6.0, -21.0), (road, -21.0)]
        m.add(f"driveway{k}", 600 + d, MapType.DRIVEWAY, [_rot(p, k) for p in drive])
        m.add(f"stop{k}", 700 + d, MapType.STOP_SIGN, [_rot((road + 0.5, -20.5), k)])
    return m


@dataclass
class _Agent:
    """One synthetic track before it is written into arrays."""

    track_id: int
    kind: ObjectType
    size_m: tuple[float, float, float]
    xy: list[Point]  # per step
    heading: list[float]
    valid: list[bool]


def _speed_profile(keys: Sequence[tuple[int, float]]) -> list[float]:
    """Speed per step, linear between (step, m/s) key frames, constant outside them."""
    out = []
    for t in range(WOMD_NUM_STEPS):
        if t <= keys[0][0]:
            out.append(keys[0][1])
            continue
        for (t0, v0), (t1, v1) in zip(keys, keys[1:], strict=False):
            if t0 <= t <= t1:
                out.append(v0 + (v1 - v0) * (t - t0) / (t1 - t0))
                break
        else:
            out.append(keys[-1][1])
    return out


def _follow(path: list[Point], s0_m: float, speeds: list[float]) -> tuple[list[Point], list[float]]:
    """Positions and headings along `path` from arc length s0 with the given speeds."""
    cum = [0.0]
    for a, b in zip(path, path[1:], strict=False):
        cum.append(cum[-1] + math.dist(a, b))
    xy, heading = [], []
    s = s0_m
    seg = 0
    for v in speeds:
        s_clamped = min(max(s, 0.0), cum[-1])
        while seg + 1 < len(cum) - 1 and cum[seg + 1] < s_clamped:
            seg += 1
        while seg > 0 and cum[seg] > s_clamped:
            seg -= 1
        a, b = path[seg], path[seg + 1]
        frac = (s_clamped - cum[seg]) / max(cum[seg + 1] - cum[seg], 1e-9)
        xy.append((a[0] + (b[0] - a[0]) * frac, a[1] + (b[1] - a[1]) * frac))
        heading.append(math.atan2(b[1] - a[1], b[0] - a[0]))
        s += v * DT_S
    return xy, heading


def _driver(
    m: _Map,
    track_id: int,
    lanes: Sequence[str],
    s0_m: float,
    speed_keys: Sequence[tuple[int, float]],
    kind: ObjectType = ObjectType.VEHICLE,
    size_m: tuple[float, float, float] = (4.6, 1.9, 1.6),
    valid_steps: tuple[int, int] = (0, WOMD_NUM_STEPS),
) -> _Agent:
    xy, heading = _follow(m.path(*lanes), s0_m, _speed_profile(speed_keys))
    lo, hi = valid_steps
    return _Agent(
        track_id, kind, size_m, xy, heading, [lo <= t < hi for t in range(WOMD_NUM_STEPS)]
    )


def _walker(track_id: int, a: Point, b: Point, start_step: int, speed_mps: float) -> _Agent:
    """Make a pedestrian that appears at `start_step`, walks from a to b, then stands."""
    xy, heading = _follow([a, b], 0.0, [0.0] * start_step + [speed_mps] * (91 - start_step))
    valid = [t >= start_step for t in range(WOMD_NUM_STEPS)]
    return _Agent(track_id, ObjectType.PEDESTRIAN, (0.8, 0.8, 1.75), xy, heading, valid)


def _parked(track_id: int, xy: Point, heading: float) -> _Agent:
    n = WOMD_NUM_STEPS
    return _Agent(
        track_id, ObjectType.VEHICLE, (4.4, 1.8, 1.5), [xy] * n, [heading] * n, [True] * n
    )


@dataclass(frozen=True)
class _Plan:
    """What one synthetic scenario holds (agents, roles, signal phase, placement)."""

    agents: list[_Agent]
    sdc: int
    objects_of_interest: list[int]  # track indices
    tracks_to_predict: list[int]
    green_ns_until_step: int  # north-south green until this step, then yellow, then red


def _plan_left_turn(m: _Map, rng: random.Random) -> _Plan:
    """Plan an unprotected left turn from the south yielding to an oncoming car."""
    jitter = rng.uniform(-0.5, 0.5)
    turner = _driver(
        m,
        625,
        ["in0", "left0", "out3"],
        6.0 + jitter,
        [(0, 7.0), (18, 2.0), (30, 0.0), (42, 0.0), (60, 6.0), (90, 8.0)],
    )
    oncoming = _driver(
        m,
        2694,
        ["in2", "straight2", "out0"],
        2.0,
        [(0, 10.0), (20, 9.0), (50, 10.0)],
        valid_steps=(0, 62),
    )
    sdc = _driver(
        m,
        77,
        ["in0", "straight0", "out2"],
        0.0,
        [(0, 6.0), (18, 1.5), (28, 0.0), (50, 0.0), (62, 3.0), (75, 0.0)],
    )
    agents = [
        turner,
        oncoming,
        sdc,
        _parked(1501, _rot((2 * LANE_WIDTH_M - 0.9, -28.0), 1), math.pi),
        _driver(
            m, 1502, ["in1", "straight1"], 14.0, [(0, 0.0), (80, 0.0), (90, 3.0)]
        ),  # fmt: skip  # waits for the green light
        _driver(
            m,
            1503,
            ["in3", "straight3", "out1"],
            4.0,
            [(0, 5.0), (12, 0.0), (80, 0.0), (90, 3.0)],
            kind=ObjectType.CYCLIST,
            size_m=(1.9, 0.7, 1.7),
        ),
        _driver(
            m, 1504, ["straight2", "out0"], 10.0, [(0, 11.0)], valid_steps=(0, 30)
        ),  # fmt: skip  # leaves the scene early
        _driver(
            m,
            1505,
            ["in2", "straight2", "out0"],
            0.0,
            [(0, 0.0), (27, 0.0), (28, 6.0), (50, 6.0), (62, 0.0)],
            valid_steps=(27, 91),
        ),  # fmt: skip  # appears late, stops at the amber light
        _walker(1506, _rot((-5.5, -9.5), 1), _rot((5.5, -9.5), 1), 15, 1.3),
        _Agent(
            1507,
            ObjectType.OTHER,
            (0.6, 0.6, 1.0),
            [_rot((5.0, -30.0), 2)] * 91,
            [0.0] * 91,
            [True] * 91,
        ),
    ]
    return _Plan(
        agents,
        sdc=2,
        objects_of_interest=[0, 1],
        tracks_to_predict=[0, 1, 4, 5],
        green_ns_until_step=40,
    )


def _plan_pedestrian(m: _Map, rng: random.Random) -> _Plan:
    """Plan a right turn from the south that yields to a pedestrian on the east crosswalk."""
    start = 20 + rng.randrange(0, 6)
    ped = _walker(31, _rot((-5.5, -9.5), 1), _rot((6.0, -9.5), 1), start, 1.4)
    turner = _driver(
        m,
        32,
        ["in0", "right0", "out1"],
        8.0,
        [(0, 8.0), (25, 3.0), (38, 0.0), (58, 0.0), (75, 5.0), (90, 7.0)],
    )
    sdc = _driver(m, 33, ["in2", "straight2", "out0"], 0.0, [(0, 6.5)])
    agents = [
        sdc,
        ped,
        turner,
        _parked(34, _rot((-2 * LANE_WIDTH_M + 0.9, -27.0), 0), -math.pi / 2),
        _driver(
            m,
            35,
            ["in0", "straight0", "out2"],
            0.0,
            [(0, 6.0), (30, 0.0), (60, 0.0), (80, 6.0)],
            valid_steps=(0, 91),
        ),
        # Appears late, stops at the red light, leaves the sensor range early.
        _driver(m, 36, ["in3"], 2.0, [(0, 5.0), (30, 0.0)], valid_steps=(5, 80)),
        _driver(m, 37, ["in1", "straight1"], 8.0, [(0, 0.0)]),
        _walker(38, _rot((6.5, -20.0), 2), _rot((6.5, 5.0), 2), 0, 1.1),
        _driver(
            m,
            39,
            ["out3"],
            0.0,
            [(0, 5.0), (30, 6.0)],
            kind=ObjectType.CYCLIST,
            size_m=(1.8, 0.6, 1.7),
            valid_steps=(0, 36),
        ),
    ]
    return _Plan(
        agents,
        sdc=0,
        objects_of_interest=[1, 2],
        tracks_to_predict=[1, 2, 4],
        green_ns_until_step=80,
    )


def _plan_free_flow(m: _Map, rng: random.Random) -> _Plan:
    """Plan traffic with no designated interaction (objects_of_interest empty)."""
    offset = rng.uniform(0.0, 3.0)
    agents = [
        _driver(
            m,
            4001,
            ["in1", "straight1", "out3"],
            offset,
            [(0, 9.0), (20, 0.0), (65, 0.0), (80, 6.0)],
        ),
        _driver(
            m, 4002, ["in3", "left3", "out2"], 5.0, [(0, 7.0), (20, 0.0), (65, 0.0), (85, 6.0)]
        ),
        _driver(m, 4003, ["in0"], 10.0, [(0, 4.0), (25, 0.0)]),  # stops at the red light
        _driver(m, 4004, ["in2"], 4.0, [(0, 5.0), (40, 0.0)]),
        _parked(4005, _rot((2 * LANE_WIDTH_M - 0.9, -25.0), 3), math.pi / 2),
        _walker(4006, _rot((-5.5, -9.5), 0), _rot((5.5, -9.5), 0), 30, 1.2),
        _driver(m, 4007, ["straight0", "out2"], 0.0, [(0, 8.0)], valid_steps=(0, 50)),
        # A cyclist leaving eastwards: appears late, leaves early.
        _driver(
            m,
            4008,
            ["out1"],
            0.0,
            [(0, 5.0)],
            kind=ObjectType.CYCLIST,
            size_m=(1.8, 0.6, 1.7),
            valid_steps=(12, 40),
        ),
    ]
    return _Plan(
        agents,
        sdc=0,
        objects_of_interest=[],
        tracks_to_predict=[1, 2, 3, 7],
        green_ns_until_step=25,
    )


@dataclass(frozen=True)
class Placement:
    """Where the intersection lies in world coordinates (metres, radians)."""

    origin_xy_m: tuple[float, float]
    yaw_rad: float
    ground_z_m: float


def _to_world(p: Point, place: Placement) -> tuple[float, float, float]:
    c, s = math.cos(place.yaw_rad), math.sin(place.yaw_rad)
    x = place.origin_xy_m[0] + c * p[0] - s * p[1]
    y = place.origin_xy_m[1] + s * p[0] + c * p[1]
    z = place.ground_z_m + 0.004 * p[0] - 0.002 * p[1]  # a gentle slope
    return round(x, 4), round(y, 4), round(z, 4)


def _signals(m: _Map, plan: _Plan, place: Placement) -> TrafficLights:
    """One signal per approach lane, stop point at its end; N-S and E-W phases alternate."""
    steps = WOMD_NUM_STEPS
    yellow_steps = 30
    lanes = [m.lanes[f"in{k}"] for k in range(4)]
    lane_ids = np.array([[m.ids[i] for i in lanes]] * steps, dtype=np.int64)
    states = np.zeros((steps, 4), dtype=np.int8)
    for t in range(steps):
        g = plan.green_ns_until_step
        ns = (
            SignalState.GO
            if t < g
            else SignalState.CAUTION
            if t < g + yellow_steps
            else SignalState.STOP
        )
        ew = SignalState.STOP if t < g + yellow_steps + 10 else SignalState.GO
        states[t] = [ns, ew, ns, ew]
    stops = np.array([[_to_world(m.polylines[i][-1], place) for i in lanes]] * steps)
    return TrafficLights(lane_ids, states, stops, np.ones((steps, 4), dtype=bool))


def build_scenario(kind: str, seed: int) -> Scenario:
    """One synthetic scenario.

    Args:
        kind: "left_turn" (interactive: left turn vs oncoming car), "pedestrian"
            (interactive: right turn vs crossing pedestrian) or "free_flow" (no objects of
            interest).
        seed: seeds the placement, timestamp jitter and small variations.
    """
    rng = random.Random(seed)
    m = build_intersection_map()
    if kind == "left_turn":
        plan = _plan_left_turn(m, rng)
    elif kind == "pedestrian":
        plan = _plan_pedestrian(m, rng)
    elif kind == "free_flow":
        plan = _plan_free_flow(m, rng)
    else:
        raise ValueError(f"unknown synthetic scenario kind {kind!r}")
    place = Placement(
        origin_xy_m=(round(rng.uniform(-8000, 8000), 2), round(rng.uniform(-8000, 8000), 2)),
        yaw_rad=round(rng.uniform(-math.pi, math.pi), 4),
        ground_z_m=round(rng.uniform(-50, 50), 2),
    )
    micros = [0] + [100_000 * t + rng.randrange(-40, 41) for t in range(1, WOMD_NUM_STEPS)]
    return Scenario(
        scenario_id=f"synthetic-{kind}-{seed:04d}",
        timestamps_s=np.array([u * 1e-6 for u in micros]),
        current_time_index=WOMD_CURRENT_INDEX,
        sdc_index=plan.sdc,
        objects_of_interest=np.array(
            [plan.agents[i].track_id for i in plan.objects_of_interest], dtype=np.int64
        ),
        tracks_to_predict=np.array(plan.tracks_to_predict, dtype=np.int64),
        tracks=_tracks(plan.agents, place),
        map=_map_features(m, place),
        traffic_lights=_signals(m, plan, place),
        source=SourceFormat.SCENARIO,
        extras={"difficulty": np.array([1 + i % 2 for i in range(len(plan.tracks_to_predict))])},
    )


def _tracks(agents: list[_Agent], place: Placement) -> Tracks:
    num, steps = len(agents), WOMD_NUM_STEPS
    xyz = np.zeros((num, steps, 3))
    heading = np.zeros((num, steps), dtype=np.float32)
    velocity = np.zeros((num, steps, 2), dtype=np.float32)
    size = np.zeros((num, steps, 3), dtype=np.float32)
    valid = np.array([a.valid for a in agents], dtype=bool)
    for i, agent in enumerate(agents):
        world = [_to_world(p, place) for p in agent.xy]
        for t in range(steps):
            if not agent.valid[t]:
                # WOMD writes invalid states with only center_z set (and valid: false).
                xyz[i, t, 2] = -1.0
                continue
            x, y, _ = world[t]
            xyz[i, t] = (x, y, round(world[t][2] + agent.size_m[2] / 2, 4))
            heading[i, t] = round(_wrap(agent.heading[t] + place.yaw_rad), 4)
            nxt = world[min(t + 1, steps - 1)]
            prv = world[max(t - 1, 0)]
            span = (min(t + 1, steps - 1) - max(t - 1, 0)) * DT_S
            velocity[i, t] = (
                round((nxt[0] - prv[0]) / span, 3),
                round((nxt[1] - prv[1]) / span, 3),
            )
            size[i, t] = agent.size_m
    return Tracks(
        ids=np.array([a.track_id for a in agents], dtype=np.int64),
        types=np.array([int(a.kind) for a in agents], dtype=np.int8),
        xyz_m=xyz,
        size_m=size,
        heading_rad=heading,
        velocity_mps=velocity,
        valid=valid,
    )


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _map_features(m: _Map, place: Placement) -> MapFeatures:
    counts = [len(p) for p in m.polylines]
    return MapFeatures(
        ids=np.array(m.ids, dtype=np.int64),
        types=np.array([int(t) for t in m.types], dtype=np.int8),
        point_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        points_m=np.array([_to_world(p, place) for poly in m.polylines for p in poly]),
    )


# The committed fixtures: file name -> (format, [(kind, seed), ...]).
FIXTURE_FILES: Final[dict[str, tuple[SourceFormat, list[tuple[str, int]]]]] = {
    "synthetic_interactive_scenario.tfrecord": (
        SourceFormat.SCENARIO,
        [("left_turn", 1), ("free_flow", 2), ("pedestrian", 3)],
    ),
    "synthetic_interactive_tf_example.tfrecord": (
        SourceFormat.TF_EXAMPLE,
        [("left_turn", 1), ("free_flow", 2), ("pedestrian", 3)],
    ),
    "synthetic_regular_scenario.tfrecord": (SourceFormat.SCENARIO, [("free_flow", 4)]),
}


def encode(scenario: Scenario, fmt: SourceFormat) -> bytes:
    """Serialize one scenario in `fmt` with the fixtures' slot counts."""
    from preprocess.womd.scenario_proto import encode_scenario_proto
    from preprocess.womd.tf_example import encode_tf_example

    if fmt == SourceFormat.SCENARIO:
        return encode_scenario_proto(scenario)
    elif fmt == SourceFormat.TF_EXAMPLE:
        return encode_tf_example(
            scenario,
            agent_slots=TF_EXAMPLE_AGENT_SLOTS,
            roadgraph_samples=TF_EXAMPLE_ROADGRAPH_SAMPLES,
            signal_slots=TF_EXAMPLE_SIGNAL_SLOTS,
        )
    else:
        raise ValueError(f"unknown source format {fmt!r}")


def write_fixtures(out_dir: str | Path) -> list[Path]:
    """Write every file of `FIXTURE_FILES` into `out_dir` (atomically); return the paths."""
    from preprocess.womd.tfrecord import write_records

    out = Path(out_dir)
    paths = []
    for name, (fmt, specs) in FIXTURE_FILES.items():
        records = [encode(build_scenario(kind, seed), fmt) for kind, seed in specs]
        write_records(out / name, records)
        paths.append(out / name)
    return paths


def check_fixtures(fixtures_dir: str | Path) -> list[str]:
    """Regenerate the fixtures in a temporary directory and compare them byte by byte.

    Returns:
        One line per file that is missing or differs (empty when all match).
    """
    import tempfile

    problems = []
    with tempfile.TemporaryDirectory(prefix="rap-fixtures-") as tmp:
        for fresh in write_fixtures(tmp):
            committed = Path(fixtures_dir) / fresh.name
            if not committed.is_file():
                problems.append(f"{committed}: missing (run `rap fixtures generate`)")
            elif committed.read_bytes() != fresh.read_bytes():
                problems.append(
                    f"{committed}: differs from the generator's output "
                    f"({committed.stat().st_size} vs {fresh.stat().st_size} bytes)"
                )
    return problems
