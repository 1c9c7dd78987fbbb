"""Pedestrian at a crosswalk in front of a straight or turning vehicle: waits or crosses.

Two variants, drawn per scene: with probability `TURN_PROB` = 0.5 the ego turns at a junction
(right or left with equal odds) into the leg whose crosswalk the pedestrian is about to
cross; otherwise the crosswalk is on a straight road.

Straight: a two-way road (1-2 lanes per direction, lane width 3.3-3.8 m, straight or a
250-1000 m radius), an unsignalised crosswalk 115-130 m along it, sidewalks on both sides; the
ego drives towards the crosswalk in the lane nearest the pedestrian.

Turning: a four-arm junction (1-2 lanes per direction, lane width 3.2-3.8 m, cross road at
90 +- 15 deg) with a crosswalk on every leg. The ego comes from the south on a protected
green (every other approach is red, its queues wait at their lines) and turns right (east
leg) or left (west leg); the pedestrian walks along the leg's sidewalk on the side of the
ego's exit lanes to the kerb of that leg's crosswalk, to cross the leg.

Each pedestrian is a slow (0.9-1.1 m/s) or a fast (1.6-2.0 m/s) walker, with equal odds
(docs/sources.md section 1d: slow walkers about 0.9 m/s, hurried 1.8-2 m/s); it shows in the past
only while they walk up to the kerb. Decision at the current step, with h = the ego's time to
the crosswalk at its current speed and t_c = (c + 0.8 m) / walking speed + 2 s, c the distance
from the kerb to the far side of the ego's lane (the lane width on the straight road and after
a right turn, which ends in the kerb lane; lanes x lane width after a left turn, which ends
next to the centre line): the time to clear the ego's lane plus a safety margin:
P(cross) = logistic((h - t_c) / 0.8 s). "cross": the pedestrian steps out after 0.3-1.5 s and
every vehicle yields to it (a turning car holds before the crosswalk, in the turn if it must);
"wait": it lets the ego pass, then crosses in the next gap of t_c.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from preprocess.womd.scenario import MapType, SignalState
from synth.layouts import build_corridor, build_junction
from synth.motion import DT_S, Controls, SimState, SpeedProfile
from synth.neighbours import (
    free_walk_line,
    pick_tracks_to_predict,
    queue_behind,
    sensor_range,
    sidewalk_walkers,
    vehicle,
    walker,
)
from synth.paths import Path, line
from synth.rules import (
    Conflict,
    WaitYieldGroup,
    Yielders,
    conflict,
    draw_gap_decision,
    hold,
    logistic,
    reaches_first,
    release_after_gap,
    time_to,
)
from synth.scene import CURRENT, STEPS, AgentSpec, Rollout, ScenePlan

NAME = "pedestrian"
OUTCOMES = ("wait", "cross")
REACT_S = (0.3, 1.5)
"""Reaction time of a pedestrian that steps out (s)."""
SPREAD_S = 0.8
SLOW_MPS = (0.9, 1.1)
FAST_MPS = (1.6, 2.0)
TURN_PROB = 0.5
"""Share of scenes in which the ego turns into the crosswalk's leg (half of them right)."""


def critical_gap_s(clear_m: float, walk_mps: float) -> float:
    """t_c: time to walk from the kerb past the far side of the ego's lane, plus a 2 s margin."""
    return (clear_m + 0.8) / walk_mps + 2.0


@dataclass
class PedestrianController:
    """Rules of the crosswalk scene (see the module docstring)."""

    ped: int
    ego: int
    kerb_s_m: float
    walk_mps: float
    t_c_s: float
    vehicles: list[int]
    conflicts: list[Conflict]  # pedestrian (a) vs each vehicle (b); the ego first
    outcomes: tuple[str, ...] = OUTCOMES
    _yielders: Yielders | None = field(default=None, init=False, repr=False)

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """P(wait), P(cross) from the ego's time to the crosswalk."""
        h = float(time_to(state, self.ego, self.conflicts[0].s_b_m)[0])
        p = logistic((h - self.t_c_s) / SPREAD_S)
        return np.array([1.0 - p, p])

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """(B,) 1 (cross) when the pedestrian reaches the ego's lane before the ego does."""
        return reaches_first(roll.s_m, self.ped, self.ego, self.conflicts[0])

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw cross/wait, the reaction time and the crossing speed."""
        p_go = self.probabilities(plan, state)[1] if p is None else p
        draw_gap_decision(state, rng, p_go, REACT_S)
        state.v_des_mps[:, self.ped] = self.walk_mps * rng.uniform(0.9, 1.1, state.batch)

    @staticmethod
    def group(
        plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> WaitYieldGroup:
        """Make the rules of several scenes at once (`synth.scene.ControllerGroup`)."""
        ctls: list[PedestrianController] = []
        for p in plans:
            assert isinstance(p.controller, PedestrianController)
            ctls.append(p.controller)
        return WaitYieldGroup(
            views,
            offsets,
            [
                (c.ped, c.kerb_s_m, p.agents[c.ped].size_m[0])
                for p, c in zip(plans, ctls, strict=True)
            ],
            [c.vehicles for c in ctls],
            [c.conflicts for c in ctls],
            [[p.agents[i].size_m[0] for i in c.vehicles] for p, c in zip(plans, ctls, strict=True)],
            [c.t_c_s for c in ctls],
            [None] * len(ctls),
        )

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """Hold and release the pedestrian; make vehicles yield to a crossing one."""
        ped_len = plan.agents[self.ped].size_m[0]
        if t < CURRENT:
            hold(controls, state, self.ped, self.kerb_s_m, ped_len)
            return
        mem = state.mem
        now = t * DT_S
        if not mem["released"].all():
            mem["released"] |= release_after_gap(
                state, now, self.ego, self.vehicles, self.conflicts, self.t_c_s
            )
            hold(controls, state, self.ped, self.kerb_s_m, ped_len, ~mem["released"])
        released = mem["released"]
        if released.any() and not mem.get("crossed", np.zeros(1, dtype=bool)).all():
            if self._yielders is None:
                lengths = [plan.agents[i].size_m[0] for i in self.vehicles]
                self._yielders = Yielders.of(self.vehicles, self.conflicts, lengths)
            mem["crossed"] = self._yielders.yield_to(controls, state, self.ped, released)


def plan(rng: np.random.Generator) -> ScenePlan:
    """Draw one crosswalk scene from the past stream (straight or turning, see the module)."""
    if rng.random() < TURN_PROB:
        return _plan_turning(rng, right=bool(rng.random() < 0.5))
    return _plan_straight(rng)


def _plan_straight(rng: np.random.Generator) -> ScenePlan:
    """Plan a crosswalk on a straight or gently curved road."""
    n = int(rng.integers(1, 3))
    u_c = float(rng.uniform(115.0, 130.0))  # the ego's whole trajectory stays on the map
    road = build_corridor(rng, 2 * n, length_m=u_c + 100.0, lane_marks=False)
    w = road.lane_width_m
    half = n * w
    m = road.layout
    m.add(MapType.ROAD_LINE_SOLID_DOUBLE_YELLOW, road.centre(half, 2.0))
    if n == 2:
        for lat in (w, 3 * w):
            m.add(MapType.ROAD_LINE_BROKEN_SINGLE_WHITE, road.centre(lat, 2.0))
    edge = 2 * half
    m.add(
        MapType.CROSSWALK,
        np.array(
            [
                road.at(u_c - 1.5, -0.5),
                road.at(u_c + 1.5, -0.5),
                road.at(u_c + 1.5, edge + 0.5),
                road.at(u_c - 1.5, edge + 0.5),
            ]
        ),
    )
    forward = [road.lane_path(i) for i in range(n, 2 * n)]  # lane n is next to the centre line
    oncoming = [Path.from_points(road.centre(road.lane_offset(i))[::-1]) for i in range(n)]
    agents: list[AgentSpec] = []
    # The pedestrian: a slow or fast walker coming along the right sidewalk to the kerb.
    walk = float(rng.uniform(*(SLOW_MPS if rng.random() < 0.5 else FAST_MPS)))
    from_behind = rng.random() < 0.5
    side = u_c + (-1 if from_behind else 1) * 20.0
    kerb = road.at(u_c, edge + 0.45)
    pts = np.concatenate(
        [
            line(
                tuple(road.at(side, edge + 1.5)),
                tuple(road.at(u_c + (-1.5 if from_behind else 1.5), edge + 1.5)),
            ),
            line(tuple(road.at(u_c, edge + 0.9)), tuple(kerb)),
            line(tuple(kerb), tuple(road.at(u_c, -0.45)))[1:],
            line(
                tuple(road.at(u_c, -1.0)),
                tuple(road.at(u_c + (2.0 if from_behind else -2.0), -1.8)),
            ),
        ]
    )
    ped = _walk_to_kerb(rng, pts, kerb, walk)
    ped_path = ped.path
    kerb_s = ped_path.project(kerb)[0]
    agents.append(ped)
    # The ego in the forward lane nearest the pedestrian.
    v_e = float(rng.uniform(7.0, 12.0))
    ego = vehicle(rng, forward[-1], 0.0, v_e, v_e)
    c_ego = conflict(ped_path, ped.size_m, ego.path, ego.size_m)
    assert c_ego is not None
    h = float(rng.uniform(2.5, 8.0))
    ego.s0_m = c_ego.s_b_m - (h + CURRENT * DT_S) * v_e
    agents.append(ego)
    vehicles = [1] + queue_behind(agents, rng, 1, int(rng.integers(0, 3)), cyclist_prob=0.1)
    # Other traffic, placed where it can still stop comfortably (or has passed).
    lanes = forward[:-1] + oncoming
    for path in lanes:
        count = int(rng.integers(0, 3))
        if count == 0:
            continue
        v = float(rng.uniform(7.0, 12.0))
        lead = vehicle(rng, path, 0.0, v, v, cyclist_prob=0.1)
        c = conflict(ped_path, ped.size_m, path, lead.size_m)
        assert c is not None
        if rng.random() < 0.4:  # already past the crosswalk
            lead.s0_m = c.clear_b_m + float(rng.uniform(2.0, 20.0))
        else:  # 4-10 s away at the current step
            lead.s0_m = c.s_b_m - (float(rng.uniform(4.0, 10.0)) + CURRENT * DT_S) * v
        agents.append(lead)
        vehicles.append(len(agents) - 1)
        vehicles += queue_behind(agents, rng, len(agents) - 1, count - 1, cyclist_prob=0.1)
    conflicts = []
    for agent in vehicles:
        c = conflict(ped_path, ped.size_m, agents[agent].path, agents[agent].size_m)
        assert c is not None
        conflicts.append(c)
    # Walkers along both sidewalks, away from the crossing pedestrian's line.
    sidewalk_walkers(rng, road, agents, 6, edge, 3.0)
    for spec in agents[2:]:
        sensor_range(rng, spec)
    controller = PedestrianController(
        ped=0,
        ego=1,
        kerb_s_m=kerb_s,
        walk_mps=walk,
        t_c_s=critical_gap_s(w, walk),
        vehicles=vehicles,
        conflicts=conflicts,
    )
    return ScenePlan(
        NAME,
        m,
        agents,
        0,
        1,
        pick_tracks_to_predict(rng, agents, [0, 1]),
        controller,
        {"gap_s": h, "walk_mps": walk, "lanes": n, "lane_width_m": w, "turn": 0.0},
    )


def _walk_to_kerb(
    rng: np.random.Generator, pts: np.ndarray, kerb: np.ndarray, walk: float
) -> AgentSpec:
    """Place the crossing pedestrian on walkway `pts`, 0-8 m before the kerb at step 0."""
    ped_path = Path.from_points(pts)
    kerb_s = ped_path.project(kerb)[0]
    d0 = float(rng.uniform(0.0, 8.0))  # distance to the kerb at step 0
    ped = walker(rng, ped_path, kerb_s - 0.3 - d0, walk)
    ped.v0_mps = min(walk, float(np.sqrt(2 * 0.8 * max(d0, 0.01))))
    return ped


def _plan_turning(rng: np.random.Generator, right: bool) -> ScenePlan:
    """Plan a crosswalk on the junction leg the ego turns into (right: east, left: west)."""
    lanes = int(rng.integers(1, 3))
    j = build_junction(rng, lanes, arm_length_m=(110.0, 110.0, 45.0, 110.0))
    w, half = j.lane_width_m, lanes * j.lane_width_m
    exit_arm = 1 if right else 3
    # The crossing line: the middle of the leg's crosswalk (build_junction puts it 0.6-3.6 m
    # inside the stop line), from the kerb beside the ego's exit lanes to the other kerb.
    r_c = j.stop_m - 2.1
    kerb = j.point(exit_arm, r_c, -(half + 0.45))
    walk = float(rng.uniform(*(SLOW_MPS if rng.random() < 0.5 else FAST_MPS)))
    pts = np.concatenate(
        [
            line(
                tuple(j.point(exit_arm, r_c + 20.0, -(half + 2.0))),
                tuple(j.point(exit_arm, r_c + 1.5, -(half + 2.0))),
            ),
            line(tuple(j.point(exit_arm, r_c, -(half + 0.9))), tuple(kerb)),
            line(tuple(kerb), tuple(j.point(exit_arm, r_c, half + 0.45)))[1:],
            line(
                tuple(j.point(exit_arm, r_c, half + 1.0)),
                tuple(j.point(exit_arm, r_c + 2.0, half + 1.8)),
            ),
        ]
    )
    agents: list[AgentSpec] = [_walk_to_kerb(rng, pts, kerb, walk)]
    ped = agents[0]
    # The ego turns from the south: right from the kerb lane, left from the lane by the centre.
    route = j.route(0, "right" if right else "left", lanes - 1 if right else 0)
    v_e = float(rng.uniform(6.0, 10.0))
    ego = vehicle(rng, route.path, 0.0, v_e, float(rng.uniform(8.0, 12.0)))
    c_ego = conflict(ped.path, ped.size_m, ego.path, ego.size_m)
    assert c_ego is not None  # the exit lanes cross the crossing line
    # Placed so that at its approach speed it would reach the crosswalk h s after the current
    # step (it slows for the turn, so the time it shows then is a little longer).
    h = float(rng.uniform(2.5, 8.0))
    ego.s0_m = c_ego.s_b_m - (h + CURRENT * DT_S) * v_e
    cap = SpeedProfile([ego.path], np.array([ego.idm.b_comf_mps2])).at(np.array([[ego.s0_m]]))
    ego.v0_mps = min(v_e, float(cap[0, 0]))
    agents.append(ego)
    vehicles = [1] + queue_behind(agents, rng, 1, int(rng.integers(0, 3)), cyclist_prob=0.1)
    conflicts = []
    for agent in vehicles:
        c = conflict(ped.path, ped.size_m, agents[agent].path, agents[agent].size_m)
        assert c is not None
        conflicts.append(c)
    # Every other approach is red for the whole scene: its queues wait at their lines (the
    # crossing line lies inside the stop line, so the queue on the ego's exit leg is clear).
    for arm in (1, 2, 3):
        r = j.route(arm, "straight", int(rng.integers(0, lanes)))
        first = vehicle(rng, r.path, 0.0, float(rng.uniform(0.0, 6.0)), float(rng.uniform(8, 12)))
        first.s0_m = r.stop_s_m - 0.5 * first.size_m[0] - float(rng.uniform(0.5, 20.0))
        # Slow enough to stop its front at the line at 1.5 m/s^2 (a red-light queue that
        # cannot stop would run the red into the junction).
        front_gap = r.stop_s_m - first.s0_m - 0.5 * first.size_m[0]
        first.v0_mps = min(first.v0_mps, float(np.sqrt(2 * 1.5 * front_gap)))
        agents.append(first)
        idx = [len(agents) - 1] + queue_behind(
            agents, rng, len(agents) - 1, int(rng.integers(0, 3))
        )
        for i in idx:
            agents[i].hold_at_m = r.stop_s_m
    # Walkers on the sidewalks of the other legs (the crossing pedestrian's leg is its own).
    used: dict[object, list[float]] = {}
    for _ in range(int(rng.integers(2, 5))):
        key = (int(rng.choice([a for a in (1, 2, 3) if a != exit_arm])), int(rng.choice([-1, 1])))
        shift = free_walk_line(rng, used, key)
        if shift is not None:
            path = j.walkway(key[0], key[1], bool(rng.random() < 0.5), shift)
            agents.append(walker(rng, path, float(rng.uniform(0.0, 30.0))))
    for spec in agents[2:]:
        sensor_range(rng, spec)
    signals = np.full((4, STEPS), SignalState.STOP, dtype=np.int8)
    signals[0] = SignalState.GO
    for arm in range(4):
        for lane in range(lanes):
            r = j.route(arm, "stop", lane)
            j.layout.signals.append((r.lane_feature, r.path.xy_m[-1], signals[arm]))
    controller = PedestrianController(
        ped=0,
        ego=1,
        kerb_s_m=ped.path.project(kerb)[0],
        walk_mps=walk,
        t_c_s=critical_gap_s(w if right else half, walk),
        vehicles=vehicles,
        conflicts=conflicts,
    )
    return ScenePlan(
        NAME,
        j.layout,
        agents,
        0,
        1,
        pick_tracks_to_predict(rng, agents, [0, 1]),
        controller,
        {
            "gap_s": h,
            "walk_mps": walk,
            "lanes": lanes,
            "lane_width_m": w,
            "turn": 1.0 if right else -1.0,
        },
    )
