"""Unprotected left turn against an oncoming vehicle: the turner yields or goes.

Layout: a signalised four-arm junction (1-2 lanes per direction, lane width 3.2-3.8 m, the
cross road at 90 +- 15 deg). North-south has a permissive green for the whole scene, the cross
road is red and its queues wait at the stop lines. The turner (predicted agent) comes from the
south and waits at its stop line; the ego comes from the north, straight on.

Decision at the current step, with h = the ego's time to the conflict point at its current
speed: P(go) = logistic((h - 4.1 s) / 0.6 s), 4.1 s being the HCM base critical headway of a
left turn from the major street (docs/sources.md section 1a), except that P(go) = 0 when the ego
could not stop in time: when, at its current speed v and after the longest reaction time of
the turner (1.0 s), the ego's front would be d m before its hold point with v^2 / (2 d) above
4 m/s^2 (or d <= 0). A turner does not go in front of a car that cannot stop for it; the rule
reads only the current state, so the stated probabilities stay exactly those drawn from.
"go": the turner leaves after a reaction time of 0.2-1.0 s and the ego slows if it must;
"yield": the turner waits until the ego has cleared the conflict point, then for a gap of
4.1 s in the rest of the oncoming queue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from preprocess.womd.scenario import SignalState
from synth.layouts import build_junction
from synth.motion import DT_S, Controls, SimState
from synth.neighbours import (
    free_walk_line,
    parked,
    pick_tracks_to_predict,
    queue_behind,
    sensor_range,
    spread_on,
    vehicle,
    walker,
)
from synth.rules import (
    HCM_LEFT_FROM_MAJOR_S,
    Conflict,
    WaitYieldGroup,
    Yielders,
    conflict,
    draw_gap_decision,
    hold,
    logistic,
    passed,
    reaches_first,
    redraw_speed,
    release_after_gap,
    time_to,
)
from synth.scene import CURRENT, STEPS, AgentSpec, Rollout, ScenePlan

NAME = "left_turn"
OUTCOMES = ("yield", "go")
SPREAD_S = 0.6
REACT_S = (0.2, 1.0)
EGO_STOP_MPS2 = 4.0
"""Hardest braking the turner counts on from the ego: half the -8 m/s^2 limit, leaving room
for the jerk-limited, IDM-shaped braking that reaches the hold point later than a constant
deceleration would."""


@dataclass
class LeftTurnController:
    """Rules of the left-turn scene (see the module docstring)."""

    turner: int
    ego: int
    stop_s_m: float
    oncoming: list[int]
    conflicts: list[Conflict]  # turner (a) vs each oncoming agent (b)
    turner_followers: list[int]
    follower_release_m: float
    red_queues: list[tuple[int, float]]  # (agent, stop line s): held by the engine
    outcomes: tuple[str, ...] = OUTCOMES
    _yielders: Yielders | None = field(default=None, init=False, repr=False)

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """P(yield), P(go) from the ego's time to the conflict point (0 if it cannot stop)."""
        h = float(time_to(state, self.ego, self.conflicts[0].s_b_m)[0])
        p_go = logistic((h - HCM_LEFT_FROM_MAJOR_S) / SPREAD_S)
        if not self.ego_can_stop(plan, state):
            p_go = 0.0
        return np.array([1.0 - p_go, p_go])

    def ego_can_stop(self, plan: ScenePlan, state: SimState) -> bool:
        """Whether the ego can stop before the conflict for a turner released at the latest.

        The ego holds its front at the conflict's hold point once the turner is released (a
        reaction time after the current step, at most REACT_S[1]); until then it keeps its
        speed. It can stop if the deceleration v^2 / (2 d) over the distance d left then is at
        most EGO_STOP_MPS2. All rollouts share the current state, so rollout 0 decides.
        """
        v = float(state.v_mps[0, self.ego])
        front = float(state.s_m[0, self.ego]) + 0.5 * plan.agents[self.ego].size_m[0]
        d = self.conflicts[0].hold_b_m - front - v * REACT_S[1]
        return d > 0.0 and v * v <= 2.0 * EGO_STOP_MPS2 * d

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """Return (B,) 1 (go) where the turner reaches the conflict point before the ego."""
        return reaches_first(roll.s_m, self.turner, self.ego, self.conflicts[0])

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw go/yield, the reaction time and the future desired speeds."""
        p_go = self.probabilities(plan, state)[1] if p is None else p
        draw_gap_decision(state, rng, p_go, REACT_S)
        state.mem["all_clear"] = np.zeros(state.batch, dtype=bool)
        redraw_speed(state, rng, [self.turner])

    @staticmethod
    def group(
        plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> WaitYieldGroup:
        """Make the rules of several scenes at once (`synth.scene.ControllerGroup`)."""
        ctls: list[LeftTurnController] = []
        for p in plans:
            assert isinstance(p.controller, LeftTurnController)
            ctls.append(p.controller)
        return WaitYieldGroup(
            views,
            offsets,
            [
                (c.turner, c.stop_s_m, p.agents[c.turner].size_m[0])
                for p, c in zip(plans, ctls, strict=True)
            ],
            [c.oncoming for c in ctls],
            [c.conflicts for c in ctls],
            [[p.agents[i].size_m[0] for i in c.oncoming] for p, c in zip(plans, ctls, strict=True)],
            [HCM_LEFT_FROM_MAJOR_S] * len(ctls),
            [
                (c.turner_followers[0], c.follower_release_m) if c.turner_followers else None
                for c in ctls
            ],
        )

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """Signals, the turner's wait and release, the oncoming traffic's yielding."""
        agents = plan.agents
        lt = agents[self.turner].size_m[0]
        if t < CURRENT:
            hold(controls, state, self.turner, self.stop_s_m, lt)
            return
        now = t * DT_S
        mem = state.mem
        if not mem["released"].all():
            # After the ego (yield), the rest of the oncoming queue must leave a critical gap.
            mem["released"] |= release_after_gap(
                state, now, self.ego, self.oncoming, self.conflicts, HCM_LEFT_FROM_MAJOR_S
            )
            hold(controls, state, self.turner, self.stop_s_m, lt, ~mem["released"])
        # Oncoming agents yield to a released turner that has not cleared their path.
        if not mem.get("all_clear", np.zeros(1, dtype=bool)).all():
            if self._yielders is None:
                lengths = [agents[i].size_m[0] for i in self.oncoming]
                self._yielders = Yielders.of(self.oncoming, self.conflicts, lengths)
            mem["all_clear"] = self._yielders.yield_to(
                controls, state, self.turner, mem["released"]
            )
        # The turner's followers (going straight) wait behind it until it has turned away.
        if self.turner_followers:
            gone = passed(state, self.turner, self.follower_release_m)
            if gone.any():
                first = self.turner_followers[0]
                controls.leader[:, first] = np.where(gone, -1, self.turner)


def plan(rng: np.random.Generator) -> ScenePlan:
    """Draw one left-turn scene (geometry, agents, rules) from the past stream."""
    lanes = int(rng.integers(1, 3))
    j = build_junction(rng, lanes, arm_length_m=(110.0, 45.0, 110.0, 45.0))
    agents: list[AgentSpec] = []
    turn = j.route(0, "left", 0)
    straight0 = j.route(0, "straight", 0)
    # Turner: 3-25 m before its stop line at step 0, slow enough to stop comfortably.
    d0 = float(rng.uniform(3.0, 25.0))
    v0 = float(min(rng.uniform(2.0, 8.0), np.sqrt(2 * 1.5 * d0)))
    turner_spec = vehicle(rng, turn.path, 0.0, v0, float(rng.uniform(8.0, 12.0)))
    turner_spec.s0_m = turn.stop_s_m - d0 - 0.5 * turner_spec.size_m[0]
    agents.append(turner_spec)
    ego_route = j.route(2, "straight", 0)
    v_e = float(rng.uniform(8.0, 12.5))
    ego_spec = vehicle(rng, ego_route.path, 0.0, v_e, v_e)
    c0 = conflict(turn.path, turner_spec.size_m, ego_route.path, ego_spec.size_m)
    if c0 is None:  # pragma: no cover - the junction guarantees the crossing
        raise RuntimeError("left-turn route does not cross the oncoming route")
    h = float(rng.uniform(1.8, 7.5))  # the ego's time to the conflict at the current step
    ego_spec.s0_m = c0.s_b_m - h * v_e - CURRENT * DT_S * v_e
    agents.append(ego_spec)
    turner, ego = 0, 1
    oncoming = [ego] + queue_behind(agents, rng, ego, int(rng.integers(0, 3)), cyclist_prob=0.0)
    conflicts = [c0]
    for agent in oncoming[1:]:
        c = conflict(turn.path, turner_spec.size_m, ego_route.path, agents[agent].size_m)
        assert c is not None
        conflicts.append(c)
    followers = queue_behind(agents, rng, turner, int(rng.integers(0, 3)), straight0.path)
    # Cross-road queues at the red light.
    red_queues: list[tuple[int, float]] = []
    for arm in (1, 3):
        r = j.route(arm, "straight", int(rng.integers(0, lanes)))
        n = int(rng.integers(1, 4))
        first = vehicle(rng, r.path, 0.0, float(rng.uniform(0.0, 6.0)), float(rng.uniform(8, 12)))
        first.s0_m = r.stop_s_m - 0.5 * first.size_m[0] - float(rng.uniform(0.5, 20.0))
        # Slow enough to stop its front at the line at 1.5 m/s^2 (a red-light queue that
        # cannot stop would run the red into the junction).
        front_gap = r.stop_s_m - first.s0_m - 0.5 * first.size_m[0]
        first.v0_mps = min(first.v0_mps, float(np.sqrt(2 * 1.5 * front_gap)))
        agents.append(first)
        idx = [len(agents) - 1] + queue_behind(agents, rng, len(agents) - 1, n - 1)
        red_queues += [(i, r.stop_s_m) for i in idx]
        for i in idx:  # they obey the red light for the whole scene
            agents[i].hold_at_m = r.stop_s_m
    if lanes == 2:  # through traffic beside the turner
        r = j.route(0, "straight", 1)
        v = float(rng.uniform(7.0, 12.0))
        lead = vehicle(rng, r.path, float(rng.uniform(-10.0, 40.0)), v, v, cyclist_prob=0.15)
        agents.append(lead)
        queue_behind(agents, rng, len(agents) - 1, int(rng.integers(0, 2)))
    # Parked cars far down the east exit (nobody drives there in this scene).
    out1 = j.route(3, "straight", lanes - 1).path
    for s in spread_on(rng, 30.0, int(rng.integers(0, 3)), 7.0):
        agents.append(parked(rng, out1, out1.length_m - 5.0 - s))
    # Walkers on the sidewalks of the cross road.
    used: dict[object, list[float]] = {}
    for _ in range(int(rng.integers(1, 5))):
        key = (int(rng.choice([1, 3])), int(rng.choice([-1, 1])))
        shift = free_walk_line(rng, used, key)
        if shift is not None:
            path = j.walkway(key[0], key[1], bool(rng.random() < 0.5), shift)
            agents.append(walker(rng, path, float(rng.uniform(0.0, 30.0))))
    for spec in agents[2:]:
        sensor_range(rng, spec)
    signals = np.zeros((4, STEPS), dtype=np.int8)
    signals[[0, 2]] = SignalState.GO
    signals[[1, 3]] = SignalState.STOP
    for arm in range(4):
        for lane in range(lanes):
            r = j.route(arm, "stop", lane)
            j.layout.signals.append((r.lane_feature, r.path.xy_m[-1], signals[arm]))
    controller = LeftTurnController(
        turner=turner,
        ego=ego,
        stop_s_m=turn.stop_s_m,
        oncoming=oncoming,
        conflicts=conflicts,
        turner_followers=followers,
        follower_release_m=turn.stop_s_m + 14.0,
        red_queues=red_queues,
    )
    return ScenePlan(
        NAME,
        j.layout,
        agents,
        turner,
        ego,
        pick_tracks_to_predict(rng, agents, [turner, ego]),
        controller,
        {"gap_s": h, "lanes": lanes, "lane_width_m": j.lane_width_m},
    )
