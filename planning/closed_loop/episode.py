"""Closed-loop episodes: the ego driven by the route planner, the others by their families.

One episode = one synth scene from its recorded past (steps 0..10), then `episode_steps`
steps (8 s) in closed loop. Every `replan_every_steps` (0.5 s) the planner solves again over
its horizon (8 s), warm-started from the previous plan shifted by the steps driven; the ego
drives the first steps of the plan. The predicted agent's decision is drawn at the current
step from the family's stated probability given the actual state (shifted under
`BehaviourShift`); an agent of a gap-acceptance family (left turn, pedestrian) that chose to
wait checks the gap again at every replanning step, with the same probability rule given the
ego's actual state then (`synth.rules.regap`): an ego that slows down gets let go first.

Scenes run in lockstep batches (`ReactiveScenes`), forecasts and solves batched over the
scenes of a batch. Everything is seeded: the scene's own streams drive the humans (common
random numbers across rows: every row meets the same humans' draws), the row's seed the
planner's candidates and the forecaster's latents.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import torch

from planning.cem import PlannerKind
from planning.closed_loop.forecast import ForecastSource, StepView
from planning.closed_loop.metrics import EpisodeMetrics, episode_metrics
from planning.closed_loop.planner import (
    PathTables,
    PlanInputs,
    RoutePlanner,
    RoutePlannerConfig,
    longitudinal_rollout,
)
from planning.closed_loop.scenes import (
    AGGRESSIVE,
    NOMINAL,
    BehaviourShift,
    EpisodeScene,
    shifted_probability,
    speed_up_pedestrian,
)
from synth.families import left_turn, pedestrian
from synth.motion import DT_S
from synth.reactive import ReactiveScenes
from synth.rules import regap
from synth.scene import CURRENT, poses

GAP_FAMILIES: dict[str, tuple[float, float]] = {
    left_turn.NAME: left_turn.REACT_S,
    pedestrian.NAME: pedestrian.REACT_S,
}
"""Families whose waiting agent re-checks the gap, and its reaction time range."""


class LoopPredictor(str, Enum):
    """Where a row's forecasts come from."""

    CVAE = "cvae"  # unbiased samples of the trained CVAE
    RAP = "rap"  # samples of the risk-biased encoder at the row's sigma
    ORACLE = "oracle"  # the simulator's re-simulated futures
    ROUTE = "route"  # none: follow the route at the desired speed, ignoring everyone


class Behaviour(str, Enum):
    """The humans' behaviour of a row."""

    NOMINAL = "nominal"
    SHIFTED = "shifted"


@dataclass(frozen=True)
class LoopRow:
    """One row of the closed-loop table.

    Attributes:
        predictor: forecast source.
        n_samples: forecasts per replanning step.
        planner: risk-neutral or risk-sensitive (reference for the route baseline).
        sigma: RAP's risk level, or the risk-sensitive planner's.
        behaviour: nominal or shifted humans.
    """

    predictor: LoopPredictor
    n_samples: int
    planner: PlannerKind
    sigma: float | None
    behaviour: Behaviour = Behaviour.NOMINAL

    def __post_init__(self) -> None:
        object.__setattr__(self, "predictor", LoopPredictor(self.predictor))
        object.__setattr__(self, "planner", PlannerKind(self.planner))
        object.__setattr__(self, "behaviour", Behaviour(self.behaviour))
        if self.n_samples < 1:
            raise ValueError(f"row: samples must be >= 1, got {self.n_samples}")
        if self.sigma is not None and not 0.0 <= self.sigma <= 1.0:
            raise ValueError(f"row: sigma must lie in [0, 1], got {self.sigma}")
        route = self.predictor is LoopPredictor.ROUTE
        if route != (self.planner is PlannerKind.REFERENCE):
            raise ValueError("row: the route predictor goes with the reference planner only")
        needs_sigma = self.predictor is LoopPredictor.RAP or (
            self.planner is PlannerKind.RISK_SENSITIVE
        )
        if needs_sigma and self.sigma is None:
            raise ValueError(f"row: {self.predictor.value} / {self.planner.value} needs a sigma")

    @property
    def predictor_sigma(self) -> float | None:
        """The forecaster's sigma (RAP only)."""
        return self.sigma if self.predictor is LoopPredictor.RAP else None

    @property
    def planner_sigma(self) -> float | None:
        """The planner's risk level (risk-sensitive only)."""
        return self.sigma if self.planner is PlannerKind.RISK_SENSITIVE else None

    @property
    def shift(self) -> BehaviourShift:
        """The behaviour shift of the row."""
        return NOMINAL if self.behaviour is Behaviour.NOMINAL else AGGRESSIVE

    def label(self) -> str:
        """Short name, e.g. 'rap@1 risk-neutral s0.95 shifted'."""
        if self.predictor is LoopPredictor.ROUTE:
            return f"route-following {self.behaviour.value}"
        sig = "" if self.sigma is None else f" s{self.sigma:g}"
        return f"{self.predictor.value}@{self.n_samples} {self.planner.value}{sig} " + (
            self.behaviour.value
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        return {
            "predictor": self.predictor.value,
            "n_samples": self.n_samples,
            "planner": self.planner.value,
            "sigma": self.sigma,
            "behaviour": self.behaviour.value,
        }

    @classmethod
    def parse(cls, text: str) -> LoopRow:
        """Row from 'predictor,samples,planner,sigma,behaviour' ('-' for no sigma)."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 5:
            raise ValueError(
                f"row {text!r}: expected predictor,samples,planner,sigma,behaviour"
            )
        sigma = None if parts[3] in ("-", "", "none") else float(parts[3])
        return cls(
            LoopPredictor(parts[0]), int(parts[1]), PlannerKind(parts[2]), sigma,
            Behaviour(parts[4]),
        )  # fmt: skip


@dataclass
class ClosedLoopConfig:
    """Settings of the closed-loop episodes.

    Attributes:
        planner: the route planner's settings.
        episode_steps: closed-loop steps after the current one (80 = 8 s).
        replan_every_steps: steps driven between two solves (5 = 0.5 s).
        regap: waiting agents of gap-acceptance families re-check the gap at every replan.
        batch_scenes: scenes run in lockstep (forecasts and solves batched over them).
        seed: seed of the planner's candidates and the forecaster's latents.
    """

    planner: RoutePlannerConfig = field(default_factory=RoutePlannerConfig)
    episode_steps: int = 80
    replan_every_steps: int = 5
    regap: bool = True
    batch_scenes: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.planner, dict):
            self.planner = RoutePlannerConfig(**self.planner)
        for name in ("episode_steps", "replan_every_steps", "batch_scenes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        out = asdict(self)
        out["planner"] = self.planner.to_dict()
        return out


@dataclass
class StepRecord:
    """One replanning step of one scene, kept for figures (layout frame)."""

    t: int
    ego_xy_m: np.ndarray  # (2,)
    plan_xy_m: np.ndarray  # (T, 2) the chosen plan
    forecasts_m: np.ndarray | None  # (N, T, 2)
    forecast_cost: np.ndarray | None  # (N,) TTC cost of each forecast against the plan


@dataclass
class EpisodeResult:
    """One episode: its scene, metrics, timings and (optionally) its replanning steps."""

    scene: EpisodeScene
    metrics: EpisodeMetrics
    decision: int
    regapped: bool
    plan_time_s: float  # mean forecast + solve time per replanning step (batch share)
    forecast_time_s: float = 0.0  # its forecast part (sample building, encoding, sampling)
    steps: list[StepRecord] = field(default_factory=list)
    history_s_m: np.ndarray | None = None  # (A, E + 1) with keep_steps
    history_d_m: np.ndarray | None = None


def _others_cv(
    scenes: Sequence[EpisodeScene], world: ReactiveScenes, cfg: RoutePlannerConfig, steps: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
    """Up to max_others nearby agents per scene moving on at constant velocity (S, M, T, 2)."""
    m = cfg.max_others
    if m == 0:
        return None
    t = world.t
    s_n = len(scenes)
    pos = np.zeros((s_n, m, steps, 2))
    vel = np.zeros((s_n, m, steps, 2))
    valid = np.zeros((s_n, m), dtype=bool)
    horizon = DT_S * np.arange(1, steps + 1)
    for k, sc in enumerate(scenes):
        plan = sc.plan
        roll = world.scene_rollout(k, t - 1, t + 1)
        # positions of the ego and of the agents that may count (valid now, on their path):
        # the same per-agent values as poses() of every agent
        idx = [plan.ego]
        for i, a in enumerate(plan.agents):
            if i in (plan.ego, plan.predicted):
                continue
            s = roll.s_m[0, i, 1]
            if a.valid[0] <= t < a.valid[1] and not (s < -1.0 or s > a.path.length_m + 1.0):
                idx.append(i)
        if len(idx) == 1:
            continue
        xy, _ = poses(plan, roll, idx)
        now, prev = xy[0, :, 1], xy[0, :, 0]
        v = (now - prev) / DT_S
        d = np.linalg.norm(now - now[0], axis=-1)
        cand = [(d[j], i) for j, i in enumerate(idx) if j > 0 and d[j] <= cfg.others_radius_m]
        for j, (_, i) in enumerate(sorted(cand)[:m]):
            r = idx.index(i)
            pos[k, j] = now[r] + v[r] * horizon[:, None]
            vel[k, j] = v[r]
            valid[k, j] = True
    return torch.from_numpy(pos).float(), torch.from_numpy(vel).float(), torch.from_numpy(valid)


def _forecast_velocity(fc: np.ndarray, now: np.ndarray) -> np.ndarray:
    """(S, N, T, 2) backward differences, the first against the agent's position now."""
    first = np.broadcast_to(now[:, None, None], fc[:, :, :1].shape)
    prev = np.concatenate([first, fc[:, :, :-1]], 2)
    return (fc - prev) / DT_S


def run_batch(
    scenes: Sequence[EpisodeScene],
    row: LoopRow,
    source: ForecastSource | None,
    config: ClosedLoopConfig,
    seed: int,
    keep_steps: bool = False,
) -> list[EpisodeResult]:
    """Run the episodes of `scenes` in lockstep under one row.

    Args:
        scenes: the scenes (fresh plans and streams: each is used by one run only).
        row: the row (predictor, samples, planner, sigma, behaviour).
        source: forecasts of the row (None for the route baseline).
        config: episode and planner settings.
        seed: seed of this batch's planner candidates and latents.
        keep_steps: keep every replanning step's plan and forecasts (figures).
    """
    if row.predictor is not LoopPredictor.ROUTE and source is None:
        raise ValueError(f"row {row.label()}: no forecast source given")
    cfg = config
    pcfg = cfg.planner
    steps = pcfg.horizon_steps
    world = ReactiveScenes(
        [s.plan for s in scenes], [s.streams for s in scenes], CURRENT + cfg.episode_steps + 1
    )
    probs = world.run_past()
    shift = row.shift
    p = None
    if not shift.nominal:
        p = [
            shifted_probability(float(pr[1]), sc.plan, shift)
            for pr, sc in zip(probs, scenes, strict=True)
        ]
    world.decide(p)
    if not shift.nominal:
        for k, sc in enumerate(scenes):
            speed_up_pedestrian(sc.plan, world.view(k).v_des_mps, shift)
    s_n = len(scenes)
    ego = world.ego_g
    s_now = world.history.s_m[0, ego, CURRENT].copy()
    v_now = world.history.v_mps[0, ego, CURRENT].copy()
    a_start = world.state.a_mps2[0, ego].copy()
    a_now = a_start.copy()
    v_ref = np.maximum(world.ego_v_des_mps, 1.0)
    planner = RoutePlanner(pcfg)
    gen = torch.Generator().manual_seed(int(seed))
    paths = [sc.plan.agents[sc.plan.ego].path for sc in scenes]
    accel_hist = np.zeros((s_n, cfg.episode_steps))
    prev_plan = torch.zeros(s_n, steps)
    regapped = np.zeros(s_n, dtype=bool)
    plan_time = 0.0
    forecast_time = 0.0
    n_plans = 0
    records: list[list[StepRecord]] = [[] for _ in scenes]
    done = 0
    while done < cfg.episode_steps:
        t = world.t
        if done > 0 and cfg.regap:
            for k, sc in enumerate(scenes):
                react = GAP_FAMILIES.get(sc.family)
                if react is None:
                    continue
                view = world.view(k)
                p_go = float(sc.plan.controller.probabilities(sc.plan, view)[1])
                p_go = shifted_probability(p_go, sc.plan, shift)
                regapped[k] |= bool(regap(view, sc.streams.resample, p_go, t * DT_S, react)[0])
        start = time.perf_counter()
        drive = min(cfg.replan_every_steps, cfg.episode_steps - done)
        if done == 0:
            init = torch.zeros(s_n, steps)
        else:
            shifted = prev_plan[:, cfg.replan_every_steps :]
            init = torch.cat([shifted, shifted[:, -1:].expand(-1, steps - shifted.shape[1])], 1)
        span = pcfg.max_speed_mps * steps * DT_S + 5.0
        tables = PathTables.of(paths, s_now, span)
        inputs = PlanInputs(
            tables,
            torch.from_numpy(s_now).float(),
            torch.from_numpy(v_now).float(),
            torch.from_numpy(a_now).float(),
            torch.from_numpy(v_ref).float(),
        )
        fc_np = None
        if source is not None:
            s_i, v_i, _ = longitudinal_rollout(
                inputs.s0_m, inputs.v0_mps, init, DT_S, pcfg.max_speed_mps
            )
            pos_i, vel_i = tables.evaluate(s_i, v_i)
            pred_roll = [world.scene_rollout(k, t, t + 1) for k in range(s_n)]
            pred_now = np.stack(
                [
                    poses(sc.plan, r, [sc.plan.predicted])[0][0, 0, 0]
                    for sc, r in zip(scenes, pred_roll, strict=True)
                ]
            )
            step_view = StepView(
                scenes, world, pos_i.double().numpy(), vel_i.double().numpy(), pred_now
            )
            t_fc = time.perf_counter()
            fc_np = source.forecasts(step_view, row.n_samples, gen)
            forecast_time += time.perf_counter() - t_fc
            inputs.forecasts_m = torch.from_numpy(fc_np).float()
            inputs.forecast_vel_mps = torch.from_numpy(_forecast_velocity(fc_np, pred_now)).float()
            others = _others_cv(scenes, world, pcfg, steps)
            if others is not None:
                inputs.others_m, inputs.others_vel_mps, inputs.others_valid = others
        accel = planner.solve(inputs, init, row.planner, row.planner_sigma, gen, warm=done > 0)
        plan_time += time.perf_counter() - start
        n_plans += 1
        if keep_steps:
            s_p, v_p, _ = longitudinal_rollout(
                inputs.s0_m, inputs.v0_mps, accel, DT_S, pcfg.max_speed_mps
            )
            pos_p, vel_p = tables.evaluate(s_p, v_p)
            costs = None
            if fc_np is not None:
                assert inputs.forecasts_m is not None and inputs.forecast_vel_mps is not None
                from riskcore.cost import ttc_cost

                costs = ttc_cost(
                    pos_p[:, None], vel_p[:, None], inputs.forecasts_m, inputs.forecast_vel_mps,
                    pcfg.ttc,
                ).numpy()  # fmt: skip
            ego_xy, _ = tables.evaluate(inputs.s0_m[:, None], inputs.v0_mps[:, None])
            for k in range(s_n):
                records[k].append(
                    StepRecord(
                        t,
                        ego_xy[k, 0].numpy(),
                        pos_p[k].numpy(),
                        None if fc_np is None else fc_np[k],
                        None if costs is None else costs[k],
                    )
                )
        a_np = accel.double().numpy()
        for j in range(drive):
            v_new = np.clip(v_now + a_np[:, j] * DT_S, 0.0, pcfg.max_speed_mps)
            a_eff = (v_new - v_now) / DT_S
            s_now = s_now + v_new * DT_S
            v_now = v_new
            a_now = a_eff
            accel_hist[:, done + j] = a_eff
            world.step(s_now, v_now, a_eff)
        prev_plan = accel
        done += drive
    out = []
    for k, sc in enumerate(scenes):
        roll = world.scene_rollout(k, CURRENT, CURRENT + cfg.episode_steps + 1)
        metrics = episode_metrics(
            sc.plan, roll, accel_hist[k], float(a_start[k]), float(v_ref[k]), pcfg.ttc
        )
        out.append(
            EpisodeResult(
                sc,
                metrics,
                int(world.decisions()[k]),
                bool(regapped[k]),
                plan_time / max(n_plans, 1) / s_n,
                forecast_time / max(n_plans, 1) / s_n,
                steps=records[k],
                history_s_m=roll.s_m[0].copy() if keep_steps else None,
                history_d_m=roll.d_m[0].copy() if keep_steps else None,
            )
        )
    return out


ProgressFn = Callable[[int], None]
