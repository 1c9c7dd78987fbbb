"""All-way stop: two vehicles reach the stop lines of crossing approaches; who goes first.

Layout: a four-arm junction (1-2 lanes per direction, lane width 3.2-3.8 m, the cross road
at 90 +- 15 deg) with a stop sign on every approach and no signals. The predicted agent comes
from the south, the ego from the east (on its right) or the west (on its left), both
straight on; both must stop at their lines. Queues on the other approaches wait their turn.

Decision at the current step, with t_p and t_e = each one's time to its stop line (distance
over current speed, at least 0.5 m/s) and r = +1 when the predicted agent has the ego on its
left (it has the right of way on a tie), -1 otherwise:
P(first) = logistic((t_e - t_p) / 0.7 s + 0.5 r): first come, first served, with a spread
and the right-before-left rule on near ties. Whoever goes first leaves after a full stop of
0.5-1.5 s; the other waits until it has cleared the conflict point, then after a follow-up
gap of 1-2 s (docs/sources.md section 1a: the follow-up headway is 2-3.5 s for a moving stream).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from preprocess.womd.scenario import MapType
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
from synth.rules import Conflict, conflict, hold_many, logistic, passed, time_to
from synth.scene import CURRENT, AgentSpec, Rollout, ScenePlan

NAME = "all_way_stop"
OUTCOMES = ("second", "first")
SPREAD_S = 0.7


@dataclass
class AllWayStopController:
    """Rules of the all-way stop (see the module docstring)."""

    pred: int
    ego: int
    stop_pred_m: float
    stop_ego_m: float
    conflict: Conflict  # predicted (a) vs ego (b)
    right_of_way: float
    waiting: list[tuple[int, float]]  # agents waiting at a line all scene (engine holds)
    outcomes: tuple[str, ...] = OUTCOMES
    _pair: np.ndarray | None = field(default=None, init=False, repr=False)
    _stops: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False)
    _half: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False)

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """P(second), P(first) from the arrival times and the right-of-way rule."""
        a = plan.agents
        t_p = float(time_to(state, self.pred, self.stop_pred_m - 0.5 * a[self.pred].size_m[0])[0])
        t_e = float(time_to(state, self.ego, self.stop_ego_m - 0.5 * a[self.ego].size_m[0])[0])
        p = logistic((t_e - t_p) / SPREAD_S + 0.5 * self.right_of_way)
        return np.array([1.0 - p, p])

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """Return (B,) 1 (first) where the predicted agent ends farther past its line.

        The one going second waits for the first to clear, so it ends less far on.
        """
        past_p = roll.s_m[:, self.pred, -1] - self.stop_pred_m
        past_e = roll.s_m[:, self.ego, -1] - self.stop_ego_m
        return (past_p > past_e).astype(np.int8)

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw the order, the stop durations and the follow-up gap."""
        if p is None:
            p = self.probabilities(plan, state)[1]
        b = state.batch
        state.mem["decision"] = (rng.random(b) < p).astype(np.int8)
        state.mem["dwell_s"] = rng.uniform(0.5, 1.5, (b, 2))
        state.mem["follow_s"] = rng.uniform(1.0, 2.0, b)
        state.mem["stopped_t"] = np.full((b, 2), np.inf)
        state.mem["clear_t"] = np.full(b, np.inf)
        state.mem["released"] = np.zeros((b, 2), dtype=bool)

    @staticmethod
    def group(
        plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> _AllWayStopGroup:
        """Make the rules of several scenes at once (`synth.scene.ControllerGroup`)."""
        return _AllWayStopGroup(plans, views, offsets, t0)

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """Full stops, then the order of the decision (both agents of the pair at once)."""
        if self._pair is None:
            a = plan.agents
            self._pair = np.array([self.pred, self.ego], dtype=np.int64)
            self._stops = np.array([self.stop_pred_m, self.stop_ego_m])
            self._half = 0.5 * np.array([a[self.pred].size_m[0], a[self.ego].size_m[0]])
        pair, stops, half = self._pair, self._stops, self._half
        if t < CURRENT:
            hold_many(controls, state, pair, stops, half)
            return
        mem = state.mem
        if mem["released"].all():
            return
        now = t * DT_S
        near = state.s_m[:, pair] + half >= stops - 3.0  # (B, 2)
        halted = near & (state.v_mps[:, pair] < 0.5)
        st = mem["stopped_t"]
        mem["stopped_t"] = st = np.where(halted & ~np.isfinite(st), now, st)
        first = mem["decision"] == 1  # the predicted agent goes first
        done = np.isfinite(st) & (now >= st + mem["dwell_s"])
        # The second waits for the first to clear the conflict point, plus a follow-up gap.
        leader_clear = np.where(
            first,
            passed(state, self.pred, self.conflict.clear_a_m),
            passed(state, self.ego, self.conflict.clear_b_m),
        )
        ct = mem["clear_t"]
        mem["clear_t"] = ct = np.where(leader_clear & ~np.isfinite(ct), now, ct)
        after = now >= ct + mem["follow_s"]
        # The one going first leaves after its full stop, the other also after the gap.
        goes_first = np.stack([first, ~first], axis=1)
        mem["released"] = released = mem["released"] | (done & (goes_first | after[:, None]))
        hold_many(controls, state, pair, stops, half, ~released)


class _AllWayStopGroup:
    """`AllWayStopController.control` for several scenes at once (the same numbers).

    Arrays over the scenes S and the pair (predicted, ego): global agent indices (S, 2), stop
    lines, half lengths and clear positions; from the current step on, the scenes' mem
    arrays stacked to (B, S) and (B, S, 2).
    """

    def __init__(
        self, plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> None:
        ctls: list[AllWayStopController] = []
        for p in plans:
            assert isinstance(p.controller, AllWayStopController)
            ctls.append(p.controller)
        self.pair = np.array(
            [[o + c.pred, o + c.ego] for c, o in zip(ctls, offsets.tolist(), strict=True)],
            dtype=np.int64,
        )
        self.stops = np.array([[c.stop_pred_m, c.stop_ego_m] for c in ctls])
        self.half = 0.5 * np.array(
            [
                [p.agents[c.pred].size_m[0], p.agents[c.ego].size_m[0]]
                for p, c in zip(plans, ctls, strict=True)
            ]
        )
        self.clear = np.array([[c.conflict.clear_a_m, c.conflict.clear_b_m] for c in ctls])
        self.flat = (self.pair.ravel(), self.stops.ravel(), self.half.ravel())
        self.views = views
        self.mem: dict[str, np.ndarray] | None = None

    def _stack(self) -> dict[str, np.ndarray]:
        keys = ("decision", "dwell_s", "follow_s", "stopped_t", "clear_t", "released")
        return {k: np.stack([v.mem[k] for v in self.views], axis=1) for k in keys}

    def control(self, t: int, state: SimState, controls: Controls) -> None:
        """Full stops, then the order of each scene's decision."""
        pair, stops, half = self.pair, self.stops, self.half
        if t < CURRENT:
            hold_many(controls, state, *self.flat)
            return
        if self.mem is None:
            self.mem = self._stack()
        mem = self.mem
        released = mem["released"]
        if released.all():
            return
        now = t * DT_S
        near = state.s_m[:, pair] + half >= stops - 3.0  # (B, S, 2)
        halted = near & (state.v_mps[:, pair] < 0.5)
        st = mem["stopped_t"]
        mem["stopped_t"] = st = np.where(halted & ~np.isfinite(st), now, st)
        first = mem["decision"] == 1  # (B, S)
        done = np.isfinite(st) & (now >= st + mem["dwell_s"])
        leader_clear = np.where(
            first,
            state.s_m[:, pair[:, 0]] > self.clear[:, 0],
            state.s_m[:, pair[:, 1]] > self.clear[:, 1],
        )
        ct = mem["clear_t"]
        mem["clear_t"] = ct = np.where(leader_clear & ~np.isfinite(ct), now, ct)
        after = now >= ct + mem["follow_s"]
        goes_first = np.stack([first, ~first], axis=-1)
        mem["released"] = released = released | (done & (goes_first | after[..., None]))
        where = ~released.reshape(released.shape[0], -1)
        hold_many(controls, state, *self.flat, where)


def plan(rng: np.random.Generator) -> ScenePlan:
    """Draw one all-way-stop scene from the past stream."""
    lanes = int(rng.integers(1, 3))
    j = build_junction(rng, lanes, arm_length_m=(60.0, 60.0, 70.0, 60.0))
    ego_arm = int(rng.choice([1, 3]))  # east: the ego comes from the predicted agent's right
    r_pred = j.route(0, "straight", lanes - 1)
    r_ego = j.route(ego_arm, "straight", lanes - 1)
    agents: list[AgentSpec] = []
    specs = []
    for r in (r_pred, r_ego):
        # At step 0 1-8 m before the line, slow enough to stop there comfortably.
        d0 = float(rng.uniform(1.0, 8.0))
        v = min(float(rng.uniform(3.0, 8.0)), float(np.sqrt(2 * 1.2 * d0)))
        spec = vehicle(rng, r.path, 0.0, v, float(rng.uniform(9.0, 12.0)))
        spec.s0_m = r.stop_s_m - 0.5 * spec.size_m[0] - d0
        specs.append(spec)
    agents += specs
    c = conflict(r_pred.path, specs[0].size_m, r_ego.path, specs[1].size_m)
    assert c is not None
    waiting: list[tuple[int, float]] = []
    # Followers of the pair wait at the line after them: they queue up behind.
    for leader, r in ((0, r_pred), (1, r_ego)):
        for i in queue_behind(agents, rng, leader, int(rng.integers(0, 3)), cyclist_prob=0.1):
            waiting.append((i, r.stop_s_m - 8.0))
    # Queues waiting at the other stop lines.
    for arm in (2, 4 - ego_arm):
        lane = int(rng.integers(0, lanes))
        r = j.route(arm, "straight", lane)
        n = int(rng.integers(1, 3))
        first = vehicle(rng, r.path, 0.0, float(rng.uniform(0.0, 4.0)), 8.0, cyclist_prob=0.1)
        first.s0_m = r.stop_s_m - 0.5 * first.size_m[0] - float(rng.uniform(0.5, 8.0))
        first.v0_mps = min(first.v0_mps, float(np.sqrt(2 * 1.0 * (r.stop_s_m - first.s0_m))))
        agents.append(first)
        idx = [len(agents) - 1] + queue_behind(agents, rng, len(agents) - 1, n - 1)
        waiting += [(i, r.stop_s_m) for i in idx]
    exit_path = j.route(2, "straight", 0).path  # parked cars far down the south exit
    for s in spread_on(rng, 25.0, int(rng.integers(0, 3)), 7.0):
        agents.append(parked(rng, exit_path, exit_path.length_m - 5.0 - s))
    used: dict[object, list[float]] = {}
    target = len(agents) + int(rng.integers(1, 4))
    for _ in range(12):
        if len(agents) >= max(target, 7):
            break
        key = (int(rng.integers(0, 4)), int(rng.choice([-1, 1])))
        shift = free_walk_line(rng, used, key)
        if shift is not None:
            path = j.walkway(key[0], key[1], bool(rng.random() < 0.5), shift)
            agents.append(walker(rng, path, float(rng.uniform(0.0, 30.0))))
    for spec in agents[2:]:
        sensor_range(rng, spec)
    for arm in range(4):  # one sign per approach, on the kerb at the stop line
        j.layout.add(MapType.STOP_SIGN, j.point(arm, j.stop_m, lanes * j.lane_width_m + 1.0)[None])
    for i, stop in waiting:  # held by the engine for the whole scene
        agents[i].hold_at_m = stop
    controller = AllWayStopController(
        pred=0,
        ego=1,
        stop_pred_m=r_pred.stop_s_m,
        stop_ego_m=r_ego.stop_s_m,
        conflict=c,
        right_of_way=-1.0 if ego_arm == 1 else 1.0,
        waiting=waiting,
    )
    return ScenePlan(
        NAME,
        j.layout,
        agents,
        0,
        1,
        pick_tracks_to_predict(rng, agents, [0, 1]),
        controller,
        {"ego_on_right": float(ego_arm == 1), "lanes": lanes, "lane_width_m": j.lane_width_m},
    )
