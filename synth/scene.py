"""A planned scene (map, agents, controller), its rollouts, and its conversion to a `Scenario`.

A family plans a scene from the scene's *past* random stream: layout, agents and everything
they do up to the current step. At the current step (index 10) the controller draws the
discrete decision and the future's continuous variation from a *future* stream. Rolling the
same plan out with another future stream re-simulates the future from the same past
(`rollout(..., resamples=K)`): the past is computed once and forked, so it is identical in
every re-simulation by construction (and tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final, Protocol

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
from synth.motion import (
    DT_S,
    AgentModel,
    Controls,
    SimState,
    SpeedProfile,
    ar1_noise,
    idm_step,
)
from synth.paths import Path

CURRENT: Final[int] = WOMD_CURRENT_INDEX
STEPS: Final[int] = WOMD_NUM_STEPS

# Box sizes (length, width, height), metres, and IDM constants per kind (docs/sources.md 1b).
CAR_SIZE: Final[tuple[float, float, float]] = (4.6, 1.9, 1.6)
CYCLIST_SIZE: Final[tuple[float, float, float]] = (1.8, 0.7, 1.7)
PEDESTRIAN_SIZE: Final[tuple[float, float, float]] = (0.6, 0.6, 1.75)


@dataclass(frozen=True)
class Idm:
    """IDM constants of one agent: max acceleration, comfortable deceleration, headway, jam gap."""

    a_max_mps2: float
    b_comf_mps2: float
    headway_s: float
    min_gap_m: float


def driver_idm(rng: np.random.Generator) -> Idm:
    """Draw a driver's IDM constants, drawn within docs/sources.md section 1b's ranges."""
    return Idm(
        a_max_mps2=float(rng.uniform(1.0, 2.0)),
        b_comf_mps2=float(rng.uniform(1.5, 2.0)),
        headway_s=float(rng.uniform(1.2, 1.8)),
        min_gap_m=float(rng.uniform(1.5, 2.5)),
    )


WALKER_IDM: Final[Idm] = Idm(0.8, 1.2, 0.3, 0.5)
CYCLIST_IDM: Final[Idm] = Idm(1.0, 1.5, 1.0, 1.5)


@dataclass
class AgentSpec:
    """One agent of a plan.

    Attributes:
        kind: object type.
        size_m: (length, width, height).
        path: the path it follows (layout frame).
        s0_m: arc length at step 0.
        v0_mps: speed at step 0.
        v_des_mps: desired speed in the past (the controller may re-draw it for the future).
        idm: longitudinal constants.
        static: never moves.
        noise_std: std of the AR(1) relative speed noise.
        valid: [first, last) valid steps.
        leader: default leader (agent index on the same path coordinate), -1 for none.
        stop_at_end: hold at the end of the path (walkers at the end of a walkway).
        hold_at_m: a stop position the agent's front keeps behind for the whole scene (a red
            light, a queue waiting its turn), applied by the engine; inf for none.
    """

    kind: ObjectType
    size_m: tuple[float, float, float]
    path: Path
    s0_m: float
    v0_mps: float
    v_des_mps: float
    idm: Idm
    static: bool = False
    noise_std: float = 0.02
    valid: tuple[int, int] = (0, STEPS)
    leader: int = -1
    stop_at_end: bool = False
    hold_at_m: float = float("inf")


@dataclass
class Layout:
    """Map of a scene in the layout frame.

    Attributes:
        features: (map type, (N, 2) points) in feature order; IDs are assigned on writing.
        signals: (feature index of the controlled lane, stop point (2,), (T,) states).
    """

    features: list[tuple[MapType, np.ndarray]] = field(default_factory=list)
    signals: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)

    def add(self, code: MapType, points: np.ndarray) -> int:
        """Append a feature; return its index."""
        self.features.append((code, np.asarray(points, dtype=np.float64).reshape(-1, 2)))
        return len(self.features) - 1


class ControllerGroup(Protocol):
    """Optional: a family's rules for several scenes at once (see `_Engine.run`).

    A controller class may offer `group(plans, views, offsets, t0) -> ControllerGroup`: the
    scenes of that family in one engine state (their views, the offset of each scene's agents
    on the shared agent axis) for a run starting at step t0. Its `control(t, state, controls)`
    then does for all of them what `Controller.control` does for one, on the shared (B, A)
    arrays (leaders are still scene-local indices); it must give the same numbers.
    """

    def control(self, t: int, state: SimState, controls: Controls) -> None:
        """Set leaders and stop positions for step t for every scene of the group."""
        ...


class Controller(Protocol):
    """A family's behaviour rules: the decision at the current step and per-step controls."""

    outcomes: tuple[str, ...]

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        """(O,) stated outcome probabilities, a function of the state at the current step."""
        ...

    def decide(
        self,
        plan: ScenePlan,
        state: SimState,
        rng: np.random.Generator,
        p: float | None = None,
    ) -> None:
        """Draw the decision and the future's variation into `state.mem` (B rollouts).

        `p`, when given, replaces the stated probability of outcome 1 (a behaviour shift);
        None draws from `probabilities`.
        """
        ...

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        """Set leaders and stop positions for step t (called before every step)."""
        ...

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        """(B,) the outcome the trajectories show (tests check it equals the decision)."""
        ...


@dataclass
class ScenePlan:
    """Everything a scene is, before it is rolled out.

    Attributes:
        family: family name.
        layout: the map.
        agents: the agents; index 0.. in plan order (written in `track_order`).
        predicted: index of the decision maker (the default-role predicted object of interest).
        ego: index of the other object of interest (also the SDC).
        tracks_to_predict: agent indices (predicted and ego included).
        controller: the family's rules.
        params: the plan's drawn geometry and situation, for the stats and docs.
    """

    family: str
    layout: Layout
    agents: list[AgentSpec]
    predicted: int
    ego: int
    tracks_to_predict: list[int]
    controller: Controller
    params: dict[str, float] = field(default_factory=dict)


@dataclass
class Rollout:
    """Trajectories of B rollouts: arc length and lateral offset per agent and step.

    Attributes:
        s_m: (B, A, T) arc length.
        d_m: (B, A, T) lateral offset.
        v_mps: (B, A, T) speed along the path.
        decision: (B,) int8 outcome index of each rollout.
    """

    s_m: np.ndarray
    d_m: np.ndarray
    v_mps: np.ndarray
    decision: np.ndarray


@dataclass
class SceneRollouts:
    """The recorded rollout, optional re-simulations, and the stated probabilities."""

    recorded: Rollout
    resampled: Rollout | None
    probs: np.ndarray


class _Engine:
    """Several scenes simulated in one state: their agents side by side on the agent axis.

    The IDM step is element-wise per agent, so a scene's numbers do not depend on which other
    scenes share the state (the arithmetic is IEEE-exact per element); only the controllers
    and the noise draws run scene by scene, each on views of its own agents and with its own
    random stream. Batching scenes this way makes the per-step overhead of numpy calls shared.
    """

    def __init__(self, plans: list[ScenePlan]) -> None:
        agents = [a for p in plans for a in p.agents]
        self.plans = plans
        sizes = [len(p.agents) for p in plans]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self.model = AgentModel(
            length_m=np.array([a.size_m[0] for a in agents]),
            a_max_mps2=np.array([a.idm.a_max_mps2 for a in agents]),
            b_comf_mps2=np.array([a.idm.b_comf_mps2 for a in agents]),
            headway_s=np.array([a.idm.headway_s for a in agents]),
            min_gap_m=np.array([a.idm.min_gap_m for a in agents]),
            static=np.array([a.static for a in agents]),
        )
        self.profile = SpeedProfile([a.path for a in agents], self.model.b_comf_mps2)
        self.noise_std = np.array([a.noise_std for a in agents])
        self.leader = np.array([a.leader for a in agents], dtype=np.int64)
        self.agent_offset = np.repeat(self.offsets[:-1], sizes)
        self.end_stop = np.array([a.path.length_m if a.stop_at_end else np.inf for a in agents])
        self.model.any_leader = bool((self.leader >= 0).any())
        self.static_hold = np.array([a.hold_at_m for a in agents])
        self.any_static_hold = bool(np.isfinite(self.static_hold).any())

    @property
    def num_agents(self) -> int:
        return int(self.offsets[-1])

    def initial(self) -> SimState:
        agents = [a for p in self.plans for a in p.agents]
        n = len(agents)
        row = np.zeros((1, n))
        return SimState(
            s_m=np.array([[a.s0_m for a in agents]]),
            v_mps=np.array([[0.0 if a.static else a.v0_mps for a in agents]]),
            a_mps2=row.copy(),
            v_des_mps=np.array([[0.0 if a.static else a.v_des_mps for a in agents]]),
            noise=row.copy(),
            lc_s0_m=np.full((1, n), np.inf),
            lc_len_m=np.ones((1, n)),
            lc_d0_m=row.copy(),
            lc_d1_m=row.copy(),
        )

    def views(self, state: SimState, mems: list[dict[str, np.ndarray]]) -> list[SimState]:
        """Per-scene states sharing `state`'s arrays (basic slices are numpy views)."""
        out = []
        for k, mem in enumerate(mems):
            sl = slice(int(self.offsets[k]), int(self.offsets[k + 1]))
            out.append(
                SimState(
                    state.s_m[:, sl],
                    state.v_mps[:, sl],
                    state.a_mps2[:, sl],
                    state.v_des_mps[:, sl],
                    state.noise[:, sl],
                    state.lc_s0_m[:, sl],
                    state.lc_len_m[:, sl],
                    state.lc_d0_m[:, sl],
                    state.lc_d1_m[:, sl],
                    mem,
                )
            )
        return out

    def base_controls(self, state: SimState, local: Controls) -> None:
        """Reset the controls of a step: default leaders, end-of-path and static stops."""
        local.leader[...] = self.leader
        if self.any_static_hold:
            held_stop = np.minimum(self.end_stop, self.static_hold)
            local.stop_front_m[...] = np.where(
                state.s_m + self.model.half_length_m <= self.static_hold + 0.5,
                held_stop,
                self.end_stop,
            )
        else:
            local.stop_front_m[...] = self.end_stop

    def advance(self, state: SimState, local: Controls, glob: Controls, eps: np.ndarray) -> None:
        """One step of every agent once the controllers have set `local` (scene-local leaders).

        `glob` shares `local`'s stop array; its leaders are set here on the shared agent axis.
        `eps` (B, A) are the step's noise draws.
        """
        glob.leader = np.where(local.leader >= 0, local.leader + self.agent_offset, -1)
        ar1_noise(state, eps, self.noise_std)
        idm_step(self.model, self.profile, state, glob)

    def run(
        self,
        state: SimState,
        views: list[SimState],
        t0: int,
        t1: int,
        rngs: list[np.random.Generator],
        out: Rollout,
    ) -> None:
        """Run steps t0 -> t1 (writing states t0 + 1 .. t1 into `out`)."""
        batch, n = state.batch, self.num_agents
        local = Controls(np.empty((batch, n), dtype=np.int64), np.empty((batch, n)))
        glob = Controls(local.leader, local.stop_front_m)
        spans = [(int(self.offsets[k]), int(self.offsets[k + 1])) for k in range(len(self.plans))]
        # Each scene's controls are views of the shared arrays, made once (filled in place).
        ctls = [Controls(local.leader[:, a:b], local.stop_front_m[:, a:b]) for a, b in spans]
        # Each scene's noise for all the steps in one draw from its own stream: the same
        # numbers in the same order as one (B, A_k) draw per step (controllers draw nothing
        # while stepping), at one call per scene instead of one per scene and step.
        eps = np.empty((t1 - t0, batch, n))
        for rng, (a, b) in zip(rngs, spans, strict=True):
            if b > a:
                eps[:, :, a:b] = rng.standard_normal((t1 - t0, batch, b - a))
        # Controllers whose class offers `group` run once per step for all their scenes (one
        # numpy step over the scenes instead of one per scene); the others scene by scene.
        controlled = []
        grouped: dict[Any, list[int]] = {}  # controller class -> its scenes
        for k, (plan, view, ctl) in enumerate(zip(self.plans, views, ctls, strict=True)):
            if hasattr(type(plan.controller), "group"):
                grouped.setdefault(type(plan.controller), []).append(k)
            else:
                controlled.append((plan, view, ctl))
        groups: list[ControllerGroup] = [
            cls.group([self.plans[k] for k in ks], [views[k] for k in ks], self.offsets[ks], t0)
            for cls, ks in grouped.items()
        ]
        for t in range(t0, t1):
            self.base_controls(state, local)
            for plan, view, ctl in controlled:
                plan.controller.control(plan, t, view, ctl)
            for group in groups:
                group.control(t, state, local)
            self.advance(state, local, glob, eps[t - t0])
            out.s_m[:, :, t + 1] = state.s_m
            out.v_mps[:, :, t + 1] = state.v_mps
            if any(v.lane_changes for v in views):
                out.d_m[:, :, t + 1] = state.lateral_m()


def _empty(batch: int, agents: int) -> Rollout:
    return Rollout(
        s_m=np.zeros((batch, agents, STEPS)),
        d_m=np.zeros((batch, agents, STEPS)),
        v_mps=np.zeros((batch, agents, STEPS)),
        decision=np.zeros(batch, dtype=np.int8),
    )


def _slice(roll: Rollout, a: int, b: int, decision: np.ndarray) -> Rollout:
    return Rollout(roll.s_m[:, a:b], roll.d_m[:, a:b], roll.v_mps[:, a:b], decision)


@dataclass(frozen=True)
class SceneStreams:
    """A scene's random streams: past (plan and past noise), recorded future, re-simulation."""

    past: np.random.Generator
    future: np.random.Generator
    resample: np.random.Generator


def rollout_many(
    plans: list[ScenePlan], streams: list[SceneStreams], resamples: int = 0
) -> list[SceneRollouts]:
    """Simulate several plans: the past once, then the recorded future and K re-simulated ones.

    Each scene uses only its own streams, so its rollouts do not depend on the other plans
    (tested). The re-simulations of a scene start from its state at the current step and use
    the scene's `resample` stream, independent of `future`, so the recorded scene does not
    depend on whether or how many futures are re-simulated.

    Args:
        plans: the scene plans.
        streams: one `SceneStreams` per plan (the past stream has already planned the scene).
        resamples: K.

    Returns:
        One `SceneRollouts` per plan.
    """
    engine = _Engine(plans)
    n = engine.num_agents
    state = engine.initial()
    past = _empty(1, n)
    past.s_m[:, :, 0], past.v_mps[:, :, 0] = state.s_m, state.v_mps
    mems: list[dict[str, np.ndarray]] = [{} for _ in plans]
    views = engine.views(state, mems)
    engine.run(state, views, 0, CURRENT, [s.past for s in streams], past)
    probs = [p.controller.probabilities(p, v) for p, v in zip(plans, views, strict=True)]
    snapshot = state.fork(1)
    snap_mems = [dict(m) for m in mems]
    for plan, view, st in zip(plans, views, streams, strict=True):
        plan.controller.decide(plan, view, st.future)
    engine.run(state, views, CURRENT, STEPS - 1, [s.future for s in streams], past)
    resampled: list[Rollout | None] = [None] * len(plans)
    if resamples > 0:
        for lo in range(0, len(plans), RESIM_GROUP):
            group = list(range(lo, min(lo + RESIM_GROUP, len(plans))))
            rolls = _resimulate(engine, group, snapshot, snap_mems, past, streams, resamples)
            for k, roll in zip(group, rolls, strict=True):
                resampled[k] = roll
    out = []
    for k in range(len(plans)):
        a, b = int(engine.offsets[k]), int(engine.offsets[k + 1])
        recorded = _slice(past, a, b, views[k].mem["decision"].astype(np.int8))
        out.append(SceneRollouts(recorded, resampled[k], probs[k]))
    return out


RESIM_GROUP: Final[int] = 32
"""Scenes whose K re-simulations share one (K, A) state (a whole chunk of the generator): one
numpy step and one grouped controller call serve them all (K = 64 x 32 scenes x 20 agents
x 91 steps: about 30 MB an array)."""


def _resimulate(
    engine: _Engine,
    group: list[int],
    snapshot: SimState,
    mems: list[dict[str, np.ndarray]],
    past: Rollout,
    streams: list[SceneStreams],
    resamples: int,
) -> list[Rollout]:
    """K futures of each scene of `group` from its state at the current step.

    The scenes' agents lie side by side as in the recorded rollout, with B = K rollouts;
    each scene draws its decisions and noise from its own re-simulation stream only, so its
    futures do not depend on the other scenes of the group (tested).
    """
    plans = [engine.plans[k] for k in group]
    sub = _Engine(plans)
    cols = np.concatenate(
        [np.arange(engine.offsets[k], engine.offsets[k + 1]) for k in group]
    ).astype(np.int64)
    single = SimState(
        snapshot.s_m[:, cols],
        snapshot.v_mps[:, cols],
        snapshot.a_mps2[:, cols],
        snapshot.v_des_mps[:, cols],
        snapshot.noise[:, cols],
        snapshot.lc_s0_m[:, cols],
        snapshot.lc_len_m[:, cols],
        snapshot.lc_d0_m[:, cols],
        snapshot.lc_d1_m[:, cols],
    )
    state = single.fork(resamples)
    fresh = [{key: np.repeat(v, resamples, axis=0) for key, v in mems[k].items()} for k in group]
    views = sub.views(state, fresh)
    for view in views:
        view.lane_changes = True  # exact zeros where no lane change runs
    out = _empty(resamples, sub.num_agents)
    for name in ("s_m", "d_m", "v_mps"):
        getattr(out, name)[:, :, : CURRENT + 1] = getattr(past, name)[:, cols, : CURRENT + 1]
    rngs = [streams[k].resample for k in group]
    for plan, view, rng in zip(plans, views, rngs, strict=True):
        plan.controller.decide(plan, view, rng)
    sub.run(state, views, CURRENT, STEPS - 1, rngs, out)
    return [
        _slice(out, int(sub.offsets[j]), int(sub.offsets[j + 1]),
               views[j].mem["decision"].astype(np.int8))
        for j in range(len(group))
    ]  # fmt: skip


def positions(plan: ScenePlan, roll: Rollout, agent: int) -> np.ndarray:
    """(B, T, 2) layout-frame positions of one agent in every rollout."""
    return poses(plan, roll, [agent])[0][:, 0]


def poses(
    plan: ScenePlan, roll: Rollout, agents: list[int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Layout-frame positions (B, N, T, 2) and path tangent headings (B, N, T) of N agents.

    Linear interpolation along each agent's path polyline (extrapolated along the end
    segments), shifted sideways by the lateral offset: one segment lookup per agent, the
    rest on all agents and steps at once.

    Args:
        plan: the plan.
        roll: its rollouts.
        agents: plan agent indices (default: all, in plan order).
    """
    idx = list(range(len(plan.agents))) if agents is None else agents
    s = roll.s_m[:, idx]  # (B, N, T)
    tables = [plan.agents[i].path.segments for i in idx]
    sizes = [t[0].shape[0] for t in tables]
    base = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    seg = np.empty(s.shape, dtype=np.int64)
    for k, i in enumerate(idx):
        seg[:, k] = plan.agents[i].path.segment_of(s[:, k]) + base[k]
    s0, xy0, per_s, unit, heading = (np.concatenate([t[k] for t in tables]) for k in range(5))
    u = unit[seg]  # (B, N, T, 2)
    normal = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    d = roll.d_m[:, idx]
    xy = xy0[seg] + (s - s0[seg])[..., None] * per_s[seg] + d[..., None] * normal
    return xy, heading[seg]


@dataclass(frozen=True)
class Placement:
    """World placement of the layout frame: WOMD-like big coordinates, random rotation."""

    origin_xy_m: tuple[float, float]
    yaw_rad: float
    ground_z_m: float

    @staticmethod
    def draw(rng: np.random.Generator) -> Placement:
        """Draw a random placement (the same ranges as the fixture scenes)."""
        return Placement(
            (float(rng.uniform(-8000, 8000)), float(rng.uniform(-8000, 8000))),
            float(rng.uniform(-math.pi, math.pi)),
            float(rng.uniform(-50, 50)),
        )

    def to_world(self, xy_m: np.ndarray) -> np.ndarray:
        """(..., 2) layout points -> world, rounded to float32 values.

        Rounding to float32 makes the Scenario proto (double) and tf.Example (float) records
        of one scene hold the same numbers, so both formats preprocess to the same arrays.
        """
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        x, y = xy_m[..., 0], xy_m[..., 1]
        out = np.stack(
            [self.origin_xy_m[0] + c * x - s * y, self.origin_xy_m[1] + s * x + c * y], -1
        )
        return out.astype(np.float32).astype(np.float64)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def track_states(
    plan: ScenePlan, roll: Rollout, place: Placement
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World states of every agent in the recorded rollout (row 0 of `roll`).

    Returns:
        xy (A, T, 2) world positions, heading (A, T) world yaw, velocity (A, T, 2) world m/s
        (central differences of the positions, one-sided at the ends).
    """
    n = len(plan.agents)
    xy, tangent = poses(plan, roll)
    local, tangent = xy[0], tangent[0]  # (A, T, 2), (A, T)
    vel = np.gradient(local, DT_S, axis=1)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    motion = np.arctan2(vel[..., 1], vel[..., 0])
    walker = np.array([a.kind == ObjectType.PEDESTRIAN for a in plan.agents])[:, None]
    # Vehicles point along the lane, turned by the lane-change slope d'(s); walkers face
    # their direction of motion when they move.
    dd = np.gradient(roll.d_m[0], DT_S, axis=1) if n else roll.d_m[0]
    slope = np.arctan2(dd, np.maximum(roll.v_mps[0], 0.5))
    heading = np.where(walker, np.where(speed > 0.2, motion, tangent), tangent + slope)
    world = place.to_world(local)
    c, s = math.cos(place.yaw_rad), math.sin(place.yaw_rad)
    wvel = np.stack([c * vel[..., 0] - s * vel[..., 1], s * vel[..., 0] + c * vel[..., 1]], -1)
    return world, _wrap(heading + place.yaw_rad), wvel


def to_scenario(
    plan: ScenePlan,
    roll: Rollout,
    place: Placement,
    scenario_id: str,
    track_ids: np.ndarray,
    order: np.ndarray,
    micros: np.ndarray,
    map_features: MapFeatures | None = None,
) -> Scenario:
    """Write the recorded rollout as a WOMD `Scenario` (world coordinates).

    Args:
        plan: the plan.
        roll: its rollouts (row 0 is written).
        place: world placement.
        scenario_id: the record's id.
        track_ids: (A,) track ID of each plan agent.
        order: (A,) plan agent index of each written track (a permutation).
        micros: (T,) timestamps, microseconds.
        map_features: `scenario_map(plan.layout, place)` computed before (a scene written
            at many steps has one map), or None to compute it.
    """
    xy, heading, vel = track_states(plan, roll, place)
    n = len(plan.agents)
    valid = np.zeros((n, STEPS), dtype=bool)
    for i, a in enumerate(plan.agents):
        valid[i, a.valid[0] : a.valid[1]] = True
        # Off the drawn map an agent has left the sensor range (one contiguous run remains:
        # s only grows). The pair is planned to stay on the map (tested).
        s = roll.s_m[0, i]
        valid[i] &= (s >= -1.0) & (s <= a.path.length_m + 1.0)
    size = np.array([a.size_m for a in plan.agents], dtype=np.float32)
    xyz = np.zeros((n, STEPS, 3))
    xyz[..., :2] = xy
    xyz[..., 2] = np.float32(place.ground_z_m) + size[:, None, 2] / 2
    xyz = np.where(valid[..., None], xyz, 0.0)
    xyz[~valid, 2] = -1.0  # WOMD's invalid states carry only center_z = -1
    tracks = Tracks(
        ids=track_ids[order].astype(np.int64),
        types=np.array([int(plan.agents[i].kind) for i in order], dtype=np.int8),
        xyz_m=xyz[order],
        size_m=np.where(valid[..., None], size[:, None, :], 0.0)[order].astype(np.float32),
        heading_rad=np.where(valid, heading, 0.0)[order].astype(np.float32),
        velocity_mps=np.where(valid[..., None], vel, 0.0)[order].astype(np.float32),
        valid=valid[order],
    )
    where = np.argsort(order)  # plan index -> written track index
    pair = [plan.predicted, plan.ego]
    to_predict = pair + [i for i in plan.tracks_to_predict if i not in pair and valid[i].all()]
    return Scenario(
        scenario_id=scenario_id,
        timestamps_s=micros * 1e-6,
        current_time_index=CURRENT,
        sdc_index=int(where[plan.ego]),
        objects_of_interest=np.array(
            [track_ids[plan.predicted], track_ids[plan.ego]], dtype=np.int64
        ),
        tracks_to_predict=np.array([where[i] for i in to_predict], dtype=np.int64),
        tracks=tracks,
        map=scenario_map(plan.layout, place) if map_features is None else map_features,
        traffic_lights=_lights(plan.layout, place),
        source=SourceFormat.SCENARIO,
        extras={"difficulty": np.ones(len(to_predict), dtype=np.int64)},
    )


def feature_ids(layout: Layout) -> np.ndarray:
    """(F,) map feature IDs: 100 + feature index (stable, unique within a scene)."""
    return 100 + np.arange(len(layout.features), dtype=np.int64)


def scenario_map(layout: Layout, place: Placement) -> MapFeatures:
    """Place the layout's map features in the world (the record's map)."""
    pts = [p for _, p in layout.features]
    counts = [p.shape[0] for p in pts]
    world = place.to_world(np.concatenate(pts, axis=0))
    z = np.full((world.shape[0], 1), float(np.float32(place.ground_z_m)))
    return MapFeatures(
        ids=feature_ids(layout),
        types=np.array([int(c) for c, _ in layout.features], dtype=np.int8),
        point_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        points_m=np.concatenate([world, z], axis=1),
    )


def _lights(layout: Layout, place: Placement) -> TrafficLights:
    count = len(layout.signals)
    ids = feature_ids(layout)
    lane_ids = np.full((STEPS, max(count, 1)), -1, dtype=np.int64)
    states = np.zeros((STEPS, max(count, 1)), dtype=np.int8)
    stops = np.zeros((STEPS, max(count, 1), 3))
    valid = np.zeros((STEPS, max(count, 1)), dtype=bool)
    for k, (feature, point, per_step) in enumerate(layout.signals):
        lane_ids[:, k] = ids[feature]
        states[:, k] = per_step
        stops[:, k, :2] = place.to_world(np.asarray(point)[None])[0]
        stops[:, k, 2] = float(np.float32(place.ground_z_m))
        valid[:, k] = True
    if count == 0:
        return TrafficLights(lane_ids[:, :0], states[:, :0], stops[:, :0], valid[:, :0])
    return TrafficLights(lane_ids, states, stops, valid)


def red(states: np.ndarray) -> np.ndarray:
    """(T,) True where a signal says stop (or caution: the agents here stop on amber)."""
    return np.isin(states, [SignalState.STOP, SignalState.CAUTION, SignalState.ARROW_STOP])
