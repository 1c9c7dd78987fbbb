"""Cut-in in front of a following vehicle: the neighbour in the next lane cuts in or stays.

Layout: a one-way road of 2-3 lanes (lane width 3.3-3.8 m, straight or a 250-1000 m radius),
sidewalks on both sides. The ego follows its leader; the predicted agent drives in the lane
beside it, a little ahead, behind a slower car of its own.

Decision at the current step, with the lag gap time tau = (gap between the predicted agent's
rear and the ego's front) / ego speed and the incentive dv = own speed - own leader's speed:
P(cut in) = logistic((tau - 0.8 s) / 0.4 s + (dv - 1 m/s) / 1.5 m/s). 0.8 s is about half the
IDM time headway (1.5 s, docs/sources.md section 1b): drivers accept short lag gaps behind them when
the lane they leave is slow. "cut in": after 0.3-1.2 s the agent changes lane over 3-5 s and the
ego follows it once it is a third of the way across; "stay": it keeps its lane behind its leader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synth.layouts import build_corridor
from synth.motion import DT_S, Controls, SimState
from synth.neighbours import (
    pick_tracks_to_predict,
    queue_behind,
    sensor_range,
    sidewalk_walkers,
    vehicle,
)
from synth.rules import logistic
from synth.scene import CURRENT, AgentSpec, Rollout, ScenePlan

NAME = "cut_in"
OUTCOMES = ("stay", "cut_in")


@dataclass
class CutInController:
    """Rules of the cut-in scene (see the module docstring)."""

    cutter: int
    ego: int
    cutter_leader: int
    ego_leader: int
    cutter_follower: int
    shift_m: float  # lateral offset of the ego's lane from the cutter's (left positive)
    outcomes: tuple[str, ...] = OUTCOMES

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """P(stay), P(cut in) from the lag gap time and the speed incentive."""
        a = plan.agents
        s, v = state.s_m[0], state.v_mps[0]
        lag = (
            s[self.cutter] - s[self.ego] - 0.5 * (a[self.cutter].size_m[0] + a[self.ego].size_m[0])
        )
        tau = lag / max(float(v[self.ego]), 1.0)
        dv = float(v[self.cutter] - v[self.cutter_leader])
        p = logistic((tau - 0.8) / 0.4 + (dv - 1.0) / 1.5)
        return np.array([1.0 - p, p])

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """(B,) 1 (cut in) when the agent ends more than half-way into the ego's lane."""
        return (np.abs(roll.d_m[:, self.cutter, -1]) > 0.5 * abs(self.shift_m)).astype(np.int8)

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw cut/stay, reaction and lane-change duration; start the lane changes."""
        if p is None:
            p = self.probabilities(plan, state)[1]
        b = state.batch
        cut = rng.random(b) < p
        state.mem["decision"] = cut.astype(np.int8)
        state.mem["t0"] = CURRENT * DT_S + rng.uniform(0.3, 1.2, b)
        state.mem["dur"] = rng.uniform(3.0, 5.0, b)
        state.mem["started"] = np.zeros(b, dtype=bool)

    @staticmethod
    def group(
        plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> _CutInGroup:
        """Make the rules of several scenes at once (`synth.scene.ControllerGroup`)."""
        return _CutInGroup(plans, views, offsets, t0)

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """Who follows whom as the cutter moves across."""
        if t < CURRENT:
            return
        mem = state.mem
        cut = mem["decision"] == 1
        start = cut & ~mem["started"] & (t * DT_S >= mem["t0"])
        if start.any():
            # 3-5 s at the current speed, as a distance (at least 30 m).
            length = np.maximum(mem["dur"] * state.v_mps[:, self.cutter], 30.0)
            state.start_lane_change(self.cutter, start, length, self.shift_m)
            mem["started"] = mem["started"] | start
        progress = np.where(mem["started"], state.lane_change_progress(self.cutter) + 1e-9, 0.0)
        # The ego reacts as soon as the cutter starts across (indicator, drift).
        controls.leader[:, self.ego] = np.where(progress > 0.0, self.cutter, self.ego_leader)
        # The cutter follows its old leader until half-way across, then the ego's leader.
        controls.leader[:, self.cutter] = np.where(
            progress >= 0.5, self.ego_leader, self.cutter_leader
        )
        if self.cutter_follower >= 0:
            controls.leader[:, self.cutter_follower] = np.where(
                progress >= 0.7, self.cutter_leader, self.cutter
            )


class _CutInGroup:
    """`CutInController.control` for several scenes at once (the same numbers).

    Global agent indices and scene-local leader values as arrays over the scenes S; from the
    current step on, the scenes' mem arrays stacked to (B, S).
    """

    def __init__(
        self, plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> None:
        ctls: list[CutInController] = []
        for p in plans:
            assert isinstance(p.controller, CutInController)
            ctls.append(p.controller)
        off = offsets.astype(np.int64)
        self.cutter_g = off + np.array([c.cutter for c in ctls])
        self.ego_g = off + np.array([c.ego for c in ctls])
        self.cutter_l = np.array([c.cutter for c in ctls])
        self.cutter_leader_l = np.array([c.cutter_leader for c in ctls])
        self.ego_leader_l = np.array([c.ego_leader for c in ctls])
        self.shift = np.array([c.shift_m for c in ctls])
        self.has_f = np.array([c.cutter_follower >= 0 for c in ctls])
        self.follower_g = (off + np.array([c.cutter_follower for c in ctls]))[self.has_f]
        self.views = views
        self.mem: dict[str, np.ndarray] | None = None

    def control(self, t: int, state: SimState, controls: Controls) -> None:
        """Who follows whom as each cutter moves across."""
        if t < CURRENT:
            return
        if self.mem is None:
            keys = ("decision", "t0", "dur", "started")
            self.mem = {k: np.stack([v.mem[k] for v in self.views], axis=1) for k in keys}
        mem = self.mem
        cut = mem["decision"] == 1
        start = cut & ~mem["started"] & (t * DT_S >= mem["t0"])
        if start.any():
            length = np.maximum(mem["dur"] * state.v_mps[:, self.cutter_g], 30.0)
            state.start_lane_changes(self.cutter_g, start, length, self.shift)
            for k in np.flatnonzero(start.any(axis=0)).tolist():
                self.views[k].lane_changes = True
            mem["started"] = mem["started"] | start
        started = mem["started"]
        progress = np.where(started, state.progress_cols(self.cutter_g) + 1e-9, 0.0)
        leader = controls.leader
        leader[:, self.ego_g] = np.where(progress > 0.0, self.cutter_l, self.ego_leader_l)
        leader[:, self.cutter_g] = np.where(
            progress >= 0.5, self.ego_leader_l, self.cutter_leader_l
        )
        if self.follower_g.size:
            leader[:, self.follower_g] = np.where(
                progress[:, self.has_f] >= 0.7,
                self.cutter_leader_l[self.has_f],
                self.cutter_l[self.has_f],
            )


def plan(rng: np.random.Generator) -> ScenePlan:
    """Draw one cut-in scene from the past stream."""
    lanes = int(rng.integers(2, 4))
    road = build_corridor(rng, lanes, length_m=220.0)
    w = road.lane_width_m
    ego_lane = int(rng.integers(0, lanes))
    cut_lane = ego_lane + (
        1 if ego_lane == 0 else -1 if ego_lane == lanes - 1 else int(rng.choice([-1, 1]))
    )
    paths = [road.lane_path(i) for i in range(lanes)]
    agents: list[AgentSpec] = []
    v_e = float(rng.uniform(9.0, 14.0))
    s_e10 = float(rng.uniform(30.0, 45.0))  # the ego's position at the current step
    ego = vehicle(rng, paths[ego_lane], s_e10 - CURRENT * DT_S * v_e, v_e, v_e * 1.05)
    v_c = v_e + float(rng.uniform(-1.0, 2.0))
    cutter = vehicle(rng, paths[cut_lane], 0.0, v_c, v_c * 1.1)
    lead_m = 0.5 * (ego.size_m[0] + cutter.size_m[0]) + float(rng.uniform(2.0, 16.0))
    cutter.s0_m = s_e10 + lead_m - CURRENT * DT_S * v_c
    agents += [cutter, ego]
    # The cutter's slower leader and the ego's leader.
    v_a = max(v_c - float(rng.uniform(0.0, 5.0)), 6.0)
    lead_a = vehicle(rng, paths[cut_lane], 0.0, v_a, v_a)
    lead_a.s0_m = (
        cutter.s0_m
        + 0.5 * (cutter.size_m[0] + lead_a.size_m[0])
        + float(rng.uniform(12.0, 30.0))
        + (v_c - v_a) * 1.0
    )
    agents.append(lead_a)
    v_b = v_e * float(rng.uniform(0.95, 1.1))
    lead_b = vehicle(rng, paths[ego_lane], 0.0, v_b, v_b)
    lead_b.s0_m = cutter.s0_m + float(rng.uniform(25.0, 45.0))
    agents.append(lead_b)
    ego.leader, cutter.leader = 3, 2
    queue_behind(agents, rng, 1, int(rng.integers(0, 3)), cyclist_prob=0.0)
    follower = -1
    if rng.random() < 0.5:
        follower = queue_behind(agents, rng, 0, 1, cyclist_prob=0.0)[0]
        agents[follower].s0_m -= 8.0  # room for the cutter's old lane to stay calm
    for lane in range(lanes):
        if lane in (ego_lane, cut_lane):
            continue
        v = float(rng.uniform(8.0, 14.0))
        agents.append(vehicle(rng, paths[lane], float(rng.uniform(0.0, 80.0)), v, v))
        queue_behind(agents, rng, len(agents) - 1, int(rng.integers(0, 3)), cyclist_prob=0.0)
    sidewalk_walkers(rng, road, agents, 5, lanes * w, 2.5)
    for spec in agents[2:]:
        sensor_range(rng, spec)
    # Lateral offsets are to the left of the travel direction; lanes count to the right.
    shift = (cut_lane - ego_lane) * w
    controller = CutInController(
        cutter=0, ego=1, cutter_leader=2, ego_leader=3, cutter_follower=follower, shift_m=shift
    )
    return ScenePlan(
        NAME,
        road.layout,
        agents,
        0,
        1,
        pick_tracks_to_predict(rng, agents, [0, 1]),
        controller,
        {"lead_m": lead_m, "lanes": lanes, "lane_width_m": w},
    )
