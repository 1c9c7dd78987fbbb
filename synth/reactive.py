"""Closed-loop stepping of synth scenes: the ego's motion is set from outside, step by step.

The recorded scenes (`synth.scene.rollout_many`) drive every agent, the ego included, by the
family's rules. Here a caller (a planner) moves the ego along its path; every other agent is
stepped by the same engine and the family's own controller, which read the ego's actual state
at every step: leaders follow it, yielders wait until it has cleared, gaps are measured to it.

A scene starts from its recorded past (`run_past`): the same plan and past stream give the
same first `CURRENT + 1` steps as the recorded scene. At the current step `decide` draws the
decision from the scene's future stream, with the family's stated probability given the
actual state (or a shifted one, `decide(p=...)`). Afterwards each step is:

    world.step(ego_s_m, ego_v_mps, ego_a_mps2)   # (S,) the ego's state one step later

Scenes run side by side in one engine state (as the generator does); each draws its noise from
its own stream, one (1, A_k) draw per step, so a scene's rollout does not depend on the others.
Controllers run scene by scene (their own `control`, not the grouped form, whose per-run
memory would not survive stepping one step at a time).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from synth.motion import Controls, SimState
from synth.scene import CURRENT, Rollout, ScenePlan, SceneStreams, _Engine


class ReactiveScenes:
    """S scenes stepped in closed loop with the ego's motion given (see module docs).

    Args:
        plans: the scene plans.
        streams: their random streams (the past stream has already planned the scene).
        max_steps: number of steps kept in the history (at least CURRENT + 1).

    Attributes:
        t: the current step index (CURRENT after `start`).
        history: Rollout (1, A_total, max_steps) of every agent's s, d, v on the shared axis.
    """

    def __init__(
        self, plans: Sequence[ScenePlan], streams: Sequence[SceneStreams], max_steps: int
    ) -> None:
        if max_steps < CURRENT + 1:
            raise ValueError(f"max_steps must be >= {CURRENT + 1}, got {max_steps}")
        self.plans = list(plans)
        self.streams = list(streams)
        self.engine = _Engine(self.plans)
        n = self.engine.num_agents
        self.offsets = self.engine.offsets
        self.ego_g = np.array(
            [int(self.offsets[k]) + p.ego for k, p in enumerate(self.plans)], dtype=np.int64
        )
        self.pred_g = np.array(
            [int(self.offsets[k]) + p.predicted for k, p in enumerate(self.plans)],
            dtype=np.int64,
        )
        self.max_steps = max_steps
        self.history = Rollout(
            s_m=np.zeros((1, n, max_steps)),
            d_m=np.zeros((1, n, max_steps)),
            v_mps=np.zeros((1, n, max_steps)),
            decision=np.zeros(len(self.plans), dtype=np.int8),
        )
        self.accel = np.zeros((1, n, max_steps))
        self.state = self.engine.initial()
        self.mems: list[dict[str, np.ndarray]] = [{} for _ in self.plans]
        self.views = self.engine.views(self.state, self.mems)
        for view in self.views:
            view.lane_changes = True  # exact zeros where no lane change runs
        self.t = 0
        self.probs: list[np.ndarray] = []
        self.ego_v_des_mps = np.zeros(len(self.plans))

    def run_past(self) -> list[np.ndarray]:
        """Run the recorded past to the current step; return each scene's stated (O,) probs."""
        h = self.history
        h.s_m[:, :, 0], h.v_mps[:, :, 0] = self.state.s_m, self.state.v_mps
        self.engine.run(self.state, self.views, 0, CURRENT, [s.past for s in self.streams], h)
        self.ego_v_des_mps = self.state.v_des_mps[0, self.ego_g].copy()
        self.probs = [
            plan.controller.probabilities(plan, view)
            for plan, view in zip(self.plans, self.views, strict=True)
        ]
        self.t = CURRENT
        self.accel[:, :, CURRENT] = self.state.a_mps2
        return self.probs

    def decide(self, p: Sequence[float | None] | None = None) -> None:
        """Draw every scene's decision at the current step from its future stream.

        Args:
            p: per scene the probability of outcome 1 to draw from (a shift), None entries
                (or None) for the family's stated probability given the state now.
        """
        if self.t != CURRENT:
            raise ValueError("decide: run_past first (the decision is drawn at the current step)")
        scenes = zip(self.plans, self.views, self.streams, strict=True)
        for k, (plan, view, st) in enumerate(scenes):
            plan.controller.decide(plan, view, st.future, None if p is None else p[k])

    def decisions(self) -> np.ndarray:
        """(S,) the decision each scene's controller holds now (-1 before `decide`)."""
        return np.array([int(m["decision"][0]) if "decision" in m else -1 for m in self.mems],
                        dtype=np.int8)  # fmt: skip

    def step(self, ego_s_m: np.ndarray, ego_v_mps: np.ndarray, ego_a_mps2: np.ndarray) -> None:
        """Advance every scene one step; the egos end at the given arc lengths and speeds.

        Args:
            ego_s_m: (S,) each ego's arc length along its path at step t + 1.
            ego_v_mps: (S,) its speed there.
            ego_a_mps2: (S,) its acceleration over the step.
        """
        if self.t + 1 >= self.max_steps:
            raise ValueError(f"history full: {self.max_steps} steps")
        state, eng = self.state, self.engine
        n = eng.num_agents
        local = Controls(np.empty((1, n), dtype=np.int64), np.empty((1, n)))
        glob = Controls(local.leader, local.stop_front_m)
        eng.base_controls(state, local)
        eps = np.zeros((1, n))
        scenes = zip(self.plans, self.views, self.streams, strict=True)
        for k, (plan, view, st) in enumerate(scenes):
            a, b = int(self.offsets[k]), int(self.offsets[k + 1])
            ctl = Controls(local.leader[:, a:b], local.stop_front_m[:, a:b])
            plan.controller.control(plan, self.t, view, ctl)
            eps[:, a:b] = st.future.standard_normal((1, b - a))
        eng.advance(state, local, glob, eps)
        state.s_m[0, self.ego_g] = ego_s_m
        state.v_mps[0, self.ego_g] = ego_v_mps
        state.a_mps2[0, self.ego_g] = ego_a_mps2
        self.t += 1
        h = self.history
        h.s_m[:, :, self.t] = state.s_m
        h.v_mps[:, :, self.t] = state.v_mps
        h.d_m[:, :, self.t] = state.lateral_m()
        self.accel[:, :, self.t] = state.a_mps2

    def scene_rollout(self, k: int, t0: int, t1: int) -> Rollout:
        """Scene k's agents over steps [t0, t1) of the history (a view, B = 1)."""
        a, b = int(self.offsets[k]), int(self.offsets[k + 1])
        h = self.history
        return Rollout(
            h.s_m[:, a:b, t0:t1], h.d_m[:, a:b, t0:t1], h.v_mps[:, a:b, t0:t1],
            np.array([self.decisions()[k]], dtype=np.int8),
        )  # fmt: skip

    def view(self, k: int) -> SimState:
        """Scene k's live state (what its controller reads)."""
        return self.views[k]
