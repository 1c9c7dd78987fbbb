"""Closed-loop planning on synth scenes: known answers, the in-loop sample, determinism."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from planning.closed_loop.episode import ClosedLoopConfig, LoopRow, run_batch
from planning.closed_loop.forecast import StepView
from planning.closed_loop.planner import RoutePlannerConfig
from planning.closed_loop.scenes import (
    AGGRESSIVE,
    EpisodeScene,
    load_episode_scenes,
    scenario_batch,
    scenario_samples,
    shifted_probability,
    window_scenario,
)
from preprocess.config import PreprocessConfig
from preprocess.womd.scenario import ObjectType
from synth.families import FAMILIES, left_turn
from synth.motion import DT_S, Controls, SimState
from synth.paths import Path as SynthPath
from synth.reactive import ReactiveScenes
from synth.rules import logistic, regap, time_to
from synth.scene import (
    CAR_SIZE,
    CURRENT,
    PEDESTRIAN_SIZE,
    WALKER_IDM,
    AgentSpec,
    Idm,
    Layout,
    Rollout,
    ScenePlan,
    SceneStreams,
)

CAR_IDM = Idm(1.5, 2.0, 1.5, 2.0)
SMALL = ClosedLoopConfig(
    planner=RoutePlannerConfig(max_others=0), episode_steps=40, replan_every_steps=5
)


@dataclass
class _AlwaysGo:
    """A test controller: the predicted agent walks on at its speed whatever the ego does."""

    outcomes: tuple[str, ...] = ("wait", "go")

    def probabilities(self, plan: ScenePlan, state: SimState) -> np.ndarray:
        return np.array([0.0, 1.0])

    def decide(
        self, plan: ScenePlan, state: SimState, rng: np.random.Generator, p: float | None = None
    ) -> None:
        state.mem["decision"] = np.ones(state.batch, dtype=np.int8)

    def control(self, plan: ScenePlan, t: int, state: SimState, controls: Controls) -> None:
        return None

    def observed(self, plan: ScenePlan, roll: Rollout) -> np.ndarray:
        return np.ones(roll.s_m.shape[0], dtype=np.int8)


def _line(start: tuple[float, float], end: tuple[float, float]) -> SynthPath:
    return SynthPath.from_points(np.linspace(start, end, 50))


def _scene(crossing: bool) -> EpisodeScene:
    """Ego east at 10 m/s; a walker at 1.5 m/s crossing its road, or walking beside it.

    Crossing: both reach the point (60, 0) 4 s after step 0 at their speeds (3 s after the
    current step): a route-following ego hits the walker.
    """
    ego = AgentSpec(ObjectType.VEHICLE, CAR_SIZE, _line((0, 0), (300, 0)), 20.0, 10.0, 10.0,
                    CAR_IDM, noise_std=0.0)  # fmt: skip
    if crossing:
        path = _line((60, -30), (60, 30))
        s0 = 30.0 - 4.0 * 1.5
    else:
        path = _line((0, 20), (300, 20))
        s0 = 40.0
    walker = AgentSpec(ObjectType.PEDESTRIAN, PEDESTRIAN_SIZE, path, s0, 1.5, 1.5, WALKER_IDM,
                       noise_std=0.0)  # fmt: skip
    plan = ScenePlan("test", Layout(), [ego, walker], 1, 0, [0, 1], _AlwaysGo())
    rng = np.random.default_rng(0)
    return EpisodeScene(0, "test", plan, SceneStreams(rng, rng, rng))


class _ConstantVelocity:
    """Forecasts: the predicted agent goes on at its current velocity (exact in these scenes)."""

    def forecasts(self, view: StepView, n_samples: int, generator: torch.Generator) -> np.ndarray:
        t = view.world.t
        out = []
        for k in range(len(view.scenes)):
            pred = int(view.world.pred_g[k])
            roll = view.world.history
            s, v = roll.s_m[0, pred, t], roll.v_mps[0, pred, t]
            steps = view.plan_xy_m.shape[1]
            future = s + v * DT_S * np.arange(1, steps + 1)
            xy = view.scenes[k].plan.agents[view.scenes[k].plan.predicted].path.xy_at(future)
            out.append(np.broadcast_to(xy, (n_samples, steps, 2)))
        return np.stack(out).copy()


def test_no_conflict_gives_no_collision_and_full_progress() -> None:
    row = LoopRow.parse("cvae,1,risk-neutral,-,nominal")
    (res,) = run_batch([_scene(crossing=False)], row, _ConstantVelocity(), SMALL, seed=0)
    m = res.metrics
    assert not m.collision and not m.collision_any
    assert 0.97 <= m.progress <= 1.03, m
    assert m.min_distance_m > 19.0
    assert m.peak_decel_mps2 < 1.0


def test_an_agent_that_always_goes_forces_a_yield() -> None:
    go = _ConstantVelocity()
    (route,) = run_batch([_scene(True)], LoopRow.parse("route,1,reference,-,nominal"), None,
                         SMALL, seed=0)  # fmt: skip
    assert route.metrics.collision  # by construction: constant speed meets the walker
    for text in ("cvae,1,risk-neutral,-,nominal", "cvae,4,risk-sensitive,0.95,nominal"):
        (res,) = run_batch([_scene(True)], LoopRow.parse(text), go, SMALL, seed=0)
        m = res.metrics
        assert not m.collision, (text, m)
        assert m.peak_decel_mps2 > 1.0  # it braked
        assert m.progress < route.metrics.progress  # and let the walker go first


def test_the_reactive_decision_reads_the_egos_actual_gap() -> None:
    """A turner told to yield re-checks the gap against where the ego actually is."""
    scenes = load_episode_scenes(0, [0], list(FAMILIES))  # scene 0 is a left turn
    sc = scenes[0]
    assert sc.family == left_turn.NAME
    world = ReactiveScenes([sc.plan], [sc.streams], CURRENT + 40)
    world.run_past()
    world.decide([0.0])  # yield
    ctl = sc.plan.controller
    assert isinstance(ctl, left_turn.LeftTurnController)
    ego = int(world.ego_g[0])
    s_stop = float(world.history.s_m[0, ego, CURRENT])
    for _ in range(10):  # the ego stands still where it is instead of driving on
        world.step(np.array([s_stop]), np.zeros(1), np.zeros(1))
    view = world.view(0)
    conflict_s = ctl.conflicts[0].s_b_m
    h = max(conflict_s - s_stop, 0.0) / 0.5  # time_to at the 0.5 m/s floor of a standing car
    assert float(time_to(view, sc.plan.ego, conflict_s)[0]) == pytest.approx(h)
    p = float(ctl.probabilities(sc.plan, view)[1])
    expected = logistic((h - 4.1) / left_turn.SPREAD_S) if ctl.ego_can_stop(sc.plan, view) else 0
    assert p == pytest.approx(expected)
    assert p > 0.99  # a stopped ego far away: the turner goes
    flipped = regap(view, np.random.default_rng(1), p, world.t * DT_S, left_turn.REACT_S)
    assert bool(flipped[0])
    turner = int(world.pred_g[0])
    before = float(world.history.s_m[0, turner, world.t])
    for _ in range(25):
        world.step(np.array([s_stop]), np.zeros(1), np.zeros(1))
    assert float(world.history.s_m[0, turner, world.t]) > before + 2.0  # released: it turns
    # the shift makes the bold outcome likelier, never a certain or impossible one
    assert shifted_probability(0.3, sc.plan, AGGRESSIVE) > 0.3
    assert shifted_probability(0.0, sc.plan, AGGRESSIVE) == 0.0


def _fields(batch: Any, k: int) -> dict[str, np.ndarray]:
    names = ("agent_track_ids", "agent_types", "agent_flags", "map_points", "map_valid",
             "map_types", "map_feature_ids", "map_tl_state", "frame_origin_xy_m",
             "frame_yaw_rad")  # fmt: skip
    out = {n: np.asarray(getattr(batch, n)[k]) for n in names}
    out["past_states"] = np.asarray(batch.agent_states[k, :, : CURRENT + 1])
    out["past_valid"] = np.asarray(batch.agent_valid[k, :, : CURRENT + 1])
    return out


def _world(batch: Any, k: int) -> np.ndarray:
    xy = batch.agent_states[k, :, : CURRENT + 1, 0:2].astype(np.float64)
    c, s = np.cos(batch.frame_yaw_rad[k]), np.sin(batch.frame_yaw_rad[k])
    rot = np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], -1)
    return rot + batch.frame_origin_xy_m[k]


def test_the_sample_built_in_the_loop_is_rap_preprocess_of_the_scene(tmp_path: Path) -> None:
    from preprocess.data.loader import batch_from_table
    from preprocess.pipeline import run_preprocess
    from preprocess.shards.reader import open_shard
    from synth.generate import SynthConfig, run_generate

    run_generate(SynthConfig(scenes=5, seed=0, start=0), tmp_path / "synth", show_progress=False)
    summary = run_preprocess(sorted((tmp_path / "synth").glob("*.tfrecord*")),
                             tmp_path / "shards", PreprocessConfig(), show_progress=False)
    assert summary.exit_code == 0
    shard = sorted((tmp_path / "shards").glob("*.parquet"))[0]
    stored = batch_from_table(open_shard(shard).read())
    scenes = load_episode_scenes(0, range(5), list(FAMILIES))
    world = ReactiveScenes([s.plan for s in scenes], [s.streams for s in scenes], CURRENT + 2)
    world.run_past()
    world.decide()
    for k, sc in enumerate(scenes):
        row = stored.scenario_id.index(sc.scenario_id)
        want = _fields(stored, row)
        # with the next step known (what a record holds), exactly the stored sample
        rec = sc.record.rollouts.recorded
        same = scenario_batch([window_scenario(sc, rec, CURRENT, next_known=True)],
                              PreprocessConfig())  # fmt: skip
        for name, value in _fields(same, 0).items():
            np.testing.assert_array_equal(value, want[name], err_msg=name)
        # the same through the scene's map built once (what the loop feeds the forecaster)
        m = sc.scene_map(PreprocessConfig())
        cached, kept = scenario_samples(
            [window_scenario(sc, rec, CURRENT, next_known=True, map_features=m.features)],
            PreprocessConfig(), [m.geometry],
        )  # fmt: skip
        assert cached is not None and kept == [0]
        for name, value in _fields(cached, 0).items():
            np.testing.assert_array_equal(value, want[name], err_msg=name)
        # in the loop (the next step unknown): the past positions are the record's
        live = scenario_batch([window_scenario(sc, world.scene_rollout(k, 0, CURRENT + 1),
                                               CURRENT)], PreprocessConfig())  # fmt: skip
        got = _fields(live, 0)
        np.testing.assert_array_equal(got["agent_track_ids"], want["agent_track_ids"])
        # (the frame's heading is the predicted agent's; a walker's follows its velocity,
        # which is a backward difference in the loop, so compare world positions)
        w_live = _world(live, 0)
        w_want = _world(stored, row)
        mask = want["past_valid"]
        np.testing.assert_allclose(w_live[mask], w_want[mask], atol=2e-3)


def test_the_scene_map_built_once_gives_every_steps_sample_unchanged() -> None:
    cfg = PreprocessConfig()
    scenes = load_episode_scenes(0, range(5), list(FAMILIES))
    for sc in scenes:
        rec = sc.record.rollouts.recorded
        m = sc.scene_map(cfg)
        assert sc.scene_map(cfg) is m  # built once
        for t in (CURRENT, CURRENT + 25, CURRENT + 60):
            plain, kept = scenario_samples([window_scenario(sc, rec, t)], cfg)
            cached, kept2 = scenario_samples(
                [window_scenario(sc, rec, t, map_features=m.features)], cfg, [m.geometry]
            )
            assert kept == kept2
            if plain is None:
                continue
            assert cached is not None
            for name, value in _fields(plain, 0).items():
                np.testing.assert_array_equal(_fields(cached, 0)[name], value, err_msg=name)


def test_episodes_are_deterministic() -> None:
    row = LoopRow.parse("cvae,2,risk-sensitive,0.9,shifted")
    runs = []
    for _ in range(2):
        scenes = load_episode_scenes(0, [1, 2], list(FAMILIES))
        runs.append(run_batch(scenes, row, _ConstantVelocity(), SMALL, seed=3, keep_steps=True))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_equal(a.metrics.to_dict(), b.metrics.to_dict())
        np.testing.assert_array_equal(a.history_s_m, b.history_s_m)
        assert a.decision == b.decision


def test_cvar_of_one_sample_is_that_sample_so_such_rows_are_shared() -> None:
    from models.risk import RiskMeasure, compute_risk
    from planning.closed_loop.table import same_planner_key

    costs = torch.rand(5, 30, 1) * 4
    for sigma in (0.0, 0.5, 0.95, 1.0):
        assert torch.equal(compute_risk(costs, sigma, RiskMeasure.CVAR), costs[..., 0])
    def key(text: str) -> Any:
        return same_planner_key(LoopRow.parse(text))

    assert key("cvae,1,risk-sensitive,0.95,shifted") == key("cvae,1,risk-neutral,-,shifted")
    assert key("cvae,16,risk-sensitive,0.95,shifted") != key("cvae,16,risk-neutral,-,shifted")
    assert key("rap,1,risk-neutral,0.95,shifted") != key("cvae,1,risk-neutral,-,shifted")
    assert key("cvae,1,risk-neutral,-,nominal") != key("cvae,1,risk-neutral,-,shifted")


def test_a_pair_out_of_sensor_range_gives_no_sample_and_no_crash() -> None:
    from dataclasses import replace

    from planning.closed_loop.scenes import scenario_samples

    scenes = load_episode_scenes(0, [0, 1], list(FAMILIES))
    scs = [window_scenario(s, s.record.rollouts.recorded, CURRENT, True) for s in scenes]
    gone = scs[0].tracks.valid.copy()
    gone[:, CURRENT] = False  # every agent of the first scene invalid now
    scs[0] = replace(scs[0], tracks=replace(scs[0].tracks, valid=gone))
    batch, kept = scenario_samples(scs, PreprocessConfig())
    assert kept == [1]
    assert batch is not None and len(batch) == 1
    assert batch.scenario_id == [scenes[1].scenario_id]


def _plain_others(scenes, world, cfg, steps):  # type: ignore[no-untyped-def]
    """The neighbours by poses() of every agent (what `_others_cv` must reproduce)."""
    from synth.scene import poses

    m, t = cfg.max_others, world.t
    pos = np.zeros((len(scenes), m, steps, 2))
    vel = np.zeros((len(scenes), m, steps, 2))
    valid = np.zeros((len(scenes), m), dtype=bool)
    horizon = DT_S * np.arange(1, steps + 1)
    for k, sc in enumerate(scenes):
        plan = sc.plan
        roll = world.scene_rollout(k, t - 1, t + 1)
        xy, _ = poses(plan, roll)
        now = xy[0, :, 1]
        v = (now - xy[0, :, 0]) / DT_S
        d = np.linalg.norm(now - now[plan.ego], axis=-1)
        cand = []
        for i, a in enumerate(plan.agents):
            s = roll.s_m[0, i, 1]
            if i in (plan.ego, plan.predicted) or not (a.valid[0] <= t < a.valid[1]):
                continue
            if not (s < -1.0 or s > a.path.length_m + 1.0) and d[i] <= cfg.others_radius_m:
                cand.append((d[i], i))
        for j, (_, i) in enumerate(sorted(cand)[:m]):
            pos[k, j], vel[k, j], valid[k, j] = now[i] + v[i] * horizon[:, None], v[i], True
    return pos, vel, valid


@pytest.mark.parametrize("max_others", [1, 2, 4])
def test_the_neighbours_are_those_of_every_agents_poses(max_others: int) -> None:
    from planning.closed_loop.episode import _others_cv

    scenes = load_episode_scenes(0, range(10), list(FAMILIES))
    world = ReactiveScenes([s.plan for s in scenes], [s.streams for s in scenes], CURRENT + 81)
    world.run_past()
    world.decide(None)
    cfg = RoutePlannerConfig(max_others=max_others)
    ego = world.ego_g
    seen = 0
    for step in range(60):
        if step % 10 == 0:
            got = _others_cv(scenes, world, cfg, 80)
            assert got is not None
            want = _plain_others(scenes, world, cfg, 80)
            for a, b in zip(got, want, strict=True):
                assert torch.equal(a, torch.from_numpy(b).to(a.dtype))
            seen += int(got[2].sum())
        s, v = world.history.s_m[0, ego, world.t], world.history.v_mps[0, ego, world.t]
        world.step(s + v * DT_S, v, np.zeros(len(scenes)))
    assert seen > 0  # some neighbours were costed
