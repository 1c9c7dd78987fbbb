"""Merge at an on-ramp (a lane that ends): the merging vehicle goes ahead of the ego or behind.

Layout: a one-way road of 1-2 through lanes plus an acceleration lane on the right that ends
150-190 m along (lane width 3.3-3.8 m, straight or a 250-1000 m radius). The predicted agent
drives on the acceleration lane; the ego in the lane beside it, close by.

Decision at the current step, with the lead time tau = (predicted position - ego position) /
ego speed (negative when it is behind) and dv = predicted speed - ego speed:
P(ahead) = logistic(tau / 0.5 s + dv / 2 m/s): a merging driver goes in front when already
level or ahead, or faster, and behind otherwise. "ahead": it speeds up and changes lane once
its rear is 0.5-1 s of the ego's speed ahead of the ego's front, the ego following it;
"behind": it slows, drops in behind the ego, and changes lane there. Where the acceleration
lane ends it waits if it could not merge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from preprocess.womd.scenario import MapType
from synth.layouts import build_corridor
from synth.motion import DT_S, Controls, SimState
from synth.neighbours import (
    pick_tracks_to_predict,
    queue_behind,
    sensor_range,
    sidewalk_walkers,
    vehicle,
)
from synth.rules import hold, hold_many, logistic
from synth.scene import CURRENT, AgentSpec, Rollout, ScenePlan

NAME = "merge"
OUTCOMES = ("behind", "ahead")
LANE_CHANGE_S = 3.5


@dataclass
class MergeController:
    """Rules of the on-ramp scene (see the module docstring)."""

    merger: int
    ego: int
    ego_follower: int
    ego_leader: int
    ramp_end_m: float
    shift_m: float
    ramp_others: list[int]
    outcomes: tuple[str, ...] = OUTCOMES

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """P(behind), P(ahead) from the lead time and the speed difference."""
        s, v = state.s_m[0], state.v_mps[0]
        tau = float(s[self.merger] - s[self.ego]) / max(float(v[self.ego]), 1.0)
        dv = float(v[self.merger] - v[self.ego])
        p = logistic(tau / 0.5 + dv / 2.0)
        return np.array([1.0 - p, p])

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """(B,) 1 (ahead) when the merger ends up ahead of the ego."""
        return (roll.s_m[:, self.merger, -1] > roll.s_m[:, self.ego, -1]).astype(np.int8)

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw ahead/behind and the merger's new desired speed."""
        if p is None:
            p = self.probabilities(plan, state)[1]
        b = state.batch
        ahead = rng.random(b) < p
        state.mem["decision"] = ahead.astype(np.int8)
        v_e = state.v_des_mps[:, self.ego]
        state.v_des_mps[:, self.merger] = np.where(
            ahead, v_e + rng.uniform(2.0, 4.0, b), v_e - rng.uniform(1.0, 3.0, b)
        )
        # The ego lets a merger that goes ahead in: it eases off by 10-20 %.
        state.v_des_mps[:, self.ego] = np.where(ahead, v_e * rng.uniform(0.8, 0.9, b), v_e)
        state.mem["started"] = np.zeros(b, dtype=bool)
        state.mem["margin_s"] = rng.uniform(1.0, 2.0, b)

    @staticmethod
    def group(
        plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> _MergeGroup:
        """Make the rules of several scenes at once (`synth.scene.ControllerGroup`)."""
        return _MergeGroup(plans, views, offsets, t0)

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """When the merger moves across, and who follows whom."""
        a = plan.agents
        lm = a[self.merger].size_m[0]
        if t < CURRENT:  # far from the lane end in the past: nothing to decide yet
            return
        mem = state.mem
        if "final_leaders" in mem:  # every rollout is across: who follows whom is settled
            for agent, lead in zip(self._roles(), mem["final_leaders"].T, strict=True):
                controls.leader[:, agent] = lead
            return
        ahead = mem["decision"] == 1
        s, v = state.s_m, state.v_mps
        lag = (s[:, self.ego] - 0.5 * a[self.ego].size_m[0]) - (s[:, self.merger] + 0.5 * lm)
        started = mem["started"]
        if not started.all():  # once every rollout has started across, nothing here acts
            v_e = np.maximum(v[:, self.ego], 1.0)
            lead = (s[:, self.merger] - 0.5 * lm) - (s[:, self.ego] + 0.5 * a[self.ego].size_m[0])
            ok_ahead = ahead & (lead >= 0.5 * v_e * mem["margin_s"])
            ok_behind = ~ahead & (lag >= 0.5 * v_e * mem["margin_s"])
            if self.ego_follower >= 0:
                gap_f = (s[:, self.merger] - 0.5 * lm) - (
                    s[:, self.ego_follower] + 0.5 * a[self.ego_follower].size_m[0]
                )
                ok_behind &= gap_f >= 0.5 * np.maximum(v[:, self.ego_follower], 1.0)
            start = ~started & (ok_ahead | ok_behind)
            # Over 3.5 s of travel at the current speed, at least 30 m (a car's path curvature).
            length = np.maximum(LANE_CHANGE_S * v[:, self.merger], 30.0)
            state.start_lane_change(self.merger, start, length, self.shift_m)
            mem["started"] = started = started | start
            # Not across yet: wait at the end of the acceleration lane, braking for it only
            # once it lies within the comfortable stopping distance plus 10 m (IDM alone would
            # start slowing 60 m before it and never get ahead).
            b = a[self.merger].idm.b_comf_mps2
            reach = s[:, self.merger] + 0.5 * lm + v[:, self.merger] ** 2 / (2 * b) + 10.0
            hold(
                controls,
                state,
                self.merger,
                self.ramp_end_m,
                lm,
                ~started & (reach >= self.ramp_end_m),
            )
        progress = np.where(started, state.lane_change_progress(self.merger) + 1e-9, 0.0)
        # Behind: follow the ego once it is past (before that, slowing lets it pass);
        # ahead: follow the ego's leader.
        behind_lead = np.where(lag >= 0.0, self.ego, -1)
        controls.leader[:, self.merger] = np.where(ahead, self.ego_leader, behind_lead)
        controls.leader[:, self.ego] = np.where(ahead & started, self.merger, self.ego_leader)
        if self.ego_follower >= 0:
            controls.leader[:, self.ego_follower] = np.where(
                ~ahead & (progress > 0.0), self.merger, self.ego
            )
        if started.all() and (progress >= 1.0).all():
            mem["final_leaders"] = np.stack([controls.leader[:, r] for r in self._roles()], 1)

    def _roles(self) -> list[int]:
        return [self.merger, self.ego] + ([self.ego_follower] if self.ego_follower >= 0 else [])


class _MergeGroup:
    """`MergeController.control` for several scenes at once (the same numbers).

    Global agent indices, scene-local leader values and constants as arrays over the scenes
    S; from the current step on, the scenes' mem arrays stacked to (B, S), and per scene
    whether who follows whom is settled (`final_leaders` of the one-scene rules).
    """

    def __init__(
        self, plans: list[ScenePlan], views: list[SimState], offsets: np.ndarray, t0: int
    ) -> None:
        ctls: list[MergeController] = []
        for p in plans:
            assert isinstance(p.controller, MergeController)
            ctls.append(p.controller)
        off = offsets.astype(np.int64)

        def length(p: ScenePlan, i: int) -> float:
            return p.agents[i].size_m[0] if i >= 0 else 0.0

        self.merger_l = np.array([c.merger for c in ctls])
        self.ego_l = np.array([c.ego for c in ctls])
        self.ego_leader_l = np.array([c.ego_leader for c in ctls])
        self.merger_g, self.ego_g = off + self.merger_l, off + self.ego_l
        self.has_f = np.array([c.ego_follower >= 0 for c in ctls])
        self.fol_g = (off + np.array([c.ego_follower for c in ctls]))[self.has_f]
        pairs = list(zip(plans, ctls, strict=True))
        self.lm = np.array([length(p, c.merger) for p, c in pairs])
        self.le = np.array([length(p, c.ego) for p, c in pairs])
        self.lf = np.array([length(p, c.ego_follower) for p, c in pairs])[self.has_f]
        self.half_m = np.array([0.5 * length(p, c.merger) for p, c in pairs])
        self.b2 = np.array([2 * p.agents[c.merger].idm.b_comf_mps2 for p, c in pairs])
        self.ramp_end = np.array([c.ramp_end_m for c in ctls])
        self.shift = np.array([c.shift_m for c in ctls])
        self.views = views
        self.mem: dict[str, np.ndarray] | None = None
        self.settled = np.zeros(len(plans), dtype=bool)
        self.final: dict[str, np.ndarray] = {}

    def control(self, t: int, state: SimState, controls: Controls) -> None:
        """When each merger moves across, and who follows whom."""
        if t < CURRENT:  # far from the lane end in the past: nothing to decide yet
            return
        if self.mem is None:
            keys = ("decision", "started", "margin_s")
            self.mem = {k: np.stack([v.mem[k] for v in self.views], axis=1) for k in keys}
        mem, hf = self.mem, self.has_f
        ahead = mem["decision"] == 1
        s, v = state.s_m, state.v_mps
        s_m, s_e = s[:, self.merger_g], s[:, self.ego_g]
        lag = (s_e - 0.5 * self.le) - (s_m + 0.5 * self.lm)
        started = mem["started"]
        if not started.all():
            v_e = np.maximum(v[:, self.ego_g], 1.0)
            lead = (s_m - 0.5 * self.lm) - (s_e + 0.5 * self.le)
            ok_ahead = ahead & (lead >= 0.5 * v_e * mem["margin_s"])
            ok_behind = ~ahead & (lag >= 0.5 * v_e * mem["margin_s"])
            if self.fol_g.size:
                gap_f = (s_m[:, hf] - 0.5 * self.lm[hf]) - (s[:, self.fol_g] + 0.5 * self.lf)
                ok_behind[:, hf] &= gap_f >= 0.5 * np.maximum(v[:, self.fol_g], 1.0)
            start = ~started & (ok_ahead | ok_behind)
            if start.any():
                length = np.maximum(LANE_CHANGE_S * v[:, self.merger_g], 30.0)
                state.start_lane_changes(self.merger_g, start, length, self.shift)
                for k in np.flatnonzero(start.any(axis=0)).tolist():
                    self.views[k].lane_changes = True
            mem["started"] = started = started | start
            v_m = v[:, self.merger_g]
            reach = s_m + self.half_m + v_m**2 / self.b2 + 10.0
            where = ~started & (reach >= self.ramp_end)
            hold_many(controls, state, self.merger_g, self.ramp_end, self.half_m, where)
        progress = np.where(started, state.progress_cols(self.merger_g) + 1e-9, 0.0)
        leader = controls.leader
        behind_lead = np.where(lag >= 0.0, self.ego_l, -1)
        lead_m = np.where(ahead, self.ego_leader_l, behind_lead)
        lead_e = np.where(ahead & started, self.merger_l, self.ego_leader_l)
        lead_f = np.where(
            ~ahead[:, hf] & (progress[:, hf] > 0.0), self.merger_l[hf], self.ego_l[hf]
        )
        if self.settled.any():  # settled scenes keep the leaders they had when all were across
            done, done_f = self.settled, self.settled[hf]
            lead_m[:, done] = self.final["m"][:, done]
            lead_e[:, done] = self.final["e"][:, done]
            lead_f[:, done_f] = self.final["f"][:, done_f]
        leader[:, self.merger_g], leader[:, self.ego_g] = lead_m, lead_e
        if self.fol_g.size:
            leader[:, self.fol_g] = lead_f
        new = ~self.settled & started.all(axis=0) & (progress >= 1.0).all(axis=0)
        if new.any():
            if not self.final:
                self.final = {"m": lead_m.copy(), "e": lead_e.copy(), "f": lead_f.copy()}
            self.final["m"][:, new] = lead_m[:, new]
            self.final["e"][:, new] = lead_e[:, new]
            self.final["f"][:, new[hf]] = lead_f[:, new[hf]]
            self.settled |= new


def plan(rng: np.random.Generator) -> ScenePlan:
    """Draw one on-ramp scene from the past stream."""
    through = int(rng.integers(1, 3))
    lanes = through + 1
    road = build_corridor(rng, lanes, length_m=260.0, lane_marks=False)
    w = road.lane_width_m
    m = road.layout
    ramp_end = float(rng.uniform(150.0, 190.0))
    # The last lane is the acceleration lane: agents must be across by ramp_end; the lane
    # (a taper) runs on 40 m so that a late lane change stays on it.
    m.features[through] = (
        MapType.LANE_SURFACE_STREET,
        road.centre(road.lane_offset(through))[: int(ramp_end) + 41],
    )
    for lane in range(1, through):
        m.add(MapType.ROAD_LINE_BROKEN_SINGLE_WHITE, road.centre(lane * w, 2.0))
    m.add(
        MapType.ROAD_LINE_SOLID_SINGLE_WHITE, road.centre(through * w, 2.0)[: int(ramp_end / 2) + 1]
    )
    paths = [road.lane_path(i) for i in range(lanes)]
    agents: list[AgentSpec] = []
    v_e = float(rng.uniform(9.0, 14.0))
    s_e10 = float(rng.uniform(45.0, 70.0))
    ego = vehicle(rng, paths[through - 1], s_e10 - CURRENT * DT_S * v_e, v_e, v_e)
    v_m = v_e + float(rng.uniform(-3.0, 2.0))
    tau = float(rng.uniform(-2.0, 2.0))
    merger = vehicle(rng, paths[through], 0.0, v_m, v_m)
    merger.s0_m = s_e10 + tau * v_e - CURRENT * DT_S * v_m
    agents += [merger, ego]
    v_l = v_e * float(rng.uniform(0.95, 1.1))
    lead = vehicle(rng, paths[through - 1], 0.0, v_l, v_l)
    lead.s0_m = ego.s0_m + float(rng.uniform(40.0, 60.0))
    agents.append(lead)
    ego.leader = 2
    follower = -1
    if rng.random() < 0.6:
        f_spec = vehicle(rng, paths[through - 1], 0.0, v_e, v_e * 1.02, leader=1)
        f_spec.s0_m = ego.s0_m - float(rng.uniform(35.0, 50.0))
        agents.append(f_spec)
        follower = len(agents) - 1
    # Traffic behind the merger on the ramp, and on the other through lane.
    ramp_others = []
    if rng.random() < 0.5:
        r_spec = vehicle(rng, paths[through], 0.0, v_m, v_m, leader=0)
        r_spec.s0_m = merger.s0_m - float(rng.uniform(25.0, 40.0))
        agents.append(r_spec)
        ramp_others.append(len(agents) - 1)
        r_spec.hold_at_m = ramp_end  # the rest of the ramp queue waits at the lane end
    for lane in range(through - 1):
        v = float(rng.uniform(9.0, 14.0))
        agents.append(vehicle(rng, paths[lane], float(rng.uniform(0.0, 80.0)), v, v))
        queue_behind(agents, rng, len(agents) - 1, int(rng.integers(0, 3)), cyclist_prob=0.0)
    sidewalk_walkers(rng, road, agents, 5, lanes * w, 2.5)
    for spec in agents[2:]:
        sensor_range(rng, spec)
    controller = MergeController(
        merger=0,
        ego=1,
        ego_follower=follower,
        ego_leader=2,
        ramp_end_m=ramp_end,
        shift_m=w,
        ramp_others=ramp_others,
    )
    return ScenePlan(
        NAME,
        m,
        agents,
        0,
        1,
        pick_tracks_to_predict(rng, agents, [0, 1]),
        controller,
        {"lead_s": tau, "lanes": through, "lane_width_m": w},
    )
