"""Tests of the didactic simulator (sim/): reproducibility, statistics, shift, cache, scenes."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from rapcli.main import app
from sim.config import SimConfig
from sim.dataset import (
    SPLIT_SEEDS,
    DidacticData,
    Split,
    cache_path,
    generate,
    load,
    load_or_generate,
)
from sim.kinematics import future_velocity
from sim.pedestrian import walk
from sim.robot import reference_trajectory, sample_robot_trajectories
from sim.scenes import SCENE_HEADING_RAD, EvalScene, scene_episodes, scene_start_m

N = 20_000


@pytest.fixture(scope="module")
def data() -> DidacticData:
    return generate(N, seed=7)


def _clean(d: DidacticData, cfg: SimConfig) -> torch.Tensor:
    return walk(d.agent_start.double(), d.agent_heading.double(), d.agent_is_fast, cfg)


def test_shapes_and_dtypes(data: DidacticData) -> None:
    assert data.agent_past.shape == (N, 5, 2) and data.agent_future.shape == (N, 45, 2)
    assert data.robot_past.shape == (N, 5, 2) and data.robot_future.shape == (N, 45, 2)
    for t in (data.agent_past, data.agent_future, data.robot_past, data.robot_future):
        assert t.dtype == torch.float32
    assert len(data) == N
    sub = data.subset(torch.tensor([3, 1]))
    assert len(sub) == 2
    torch.testing.assert_close(sub.agent_past[1], data.agent_past[1])


def test_seeded_generation_matches_the_committed_scenes() -> None:
    """Same seed, another process and another day: the committed golden input
    (tests/golden/didactic_input.json, written by generate(6, seed=424242)) comes back
    bit for bit; another seed gives other scenes."""
    from tests.golden.didactic_golden import INPUT_SCENES, INPUT_SEED, load_input

    golden = load_input()
    again = generate(INPUT_SCENES, INPUT_SEED)
    for name in ("agent_past", "agent_future", "robot_past", "robot_future"):
        assert torch.equal(getattr(again, name), golden[name]), name
    other = generate(INPUT_SCENES, INPUT_SEED + 1)
    assert not torch.equal(other.agent_past, golden["agent_past"])


def test_start_bounds_and_heading(data: DidacticData) -> None:
    x, y = data.agent_start[:, 0], data.agent_start[:, 1]
    assert float(x.min()) >= 2.0 and float(x.max()) <= 80.0
    assert float(y.min()) >= -3.0 and float(y.max()) <= 6.0
    # Uniform on [2, 80] and [-3, 6]: means 41 and 1.5, std 78 / sqrt(12) and 9 / sqrt(12).
    assert float(x.mean()) == pytest.approx(41.0, abs=5 * 78 / math.sqrt(12 * N))
    assert float(y.mean()) == pytest.approx(1.5, abs=5 * 9 / math.sqrt(12 * N))
    assert float(data.agent_heading.abs().max()) <= math.pi


def test_speed_modes_and_switching_rate(data: DidacticData) -> None:
    cfg = SimConfig()
    clean = _clean(data, cfg)
    step_speed = (clean[:, 1:] - clean[:, :-1]).norm(dim=-1) / cfg.dt_s
    is_fast = data.agent_is_fast[:, 1:]
    torch.testing.assert_close(step_speed[is_fast], torch.full_like(step_speed[is_fast], 2.0))
    torch.testing.assert_close(step_speed[~is_fast], torch.full_like(step_speed[~is_fast], 1.0))
    p_fast_type = float(data.agent_is_fast_type.double().mean())
    assert p_fast_type == pytest.approx(0.5, abs=5 * 0.5 / math.sqrt(N))
    switched = (is_fast != data.agent_is_fast_type.unsqueeze(-1)).double().mean()
    assert float(switched) == pytest.approx(0.2, abs=5 * 0.4 / math.sqrt(N * 49))


def test_observation_noise_and_clean_now(data: DidacticData) -> None:
    cfg = SimConfig()
    clean = _clean(data, cfg).float()
    observed = torch.cat((data.agent_past, data.agent_future), dim=1)
    residual = observed - clean
    assert float(residual.std()) == pytest.approx(0.05, rel=0.01)
    assert float(residual.mean().abs()) < 1e-3
    torch.testing.assert_close(data.agent_clean_now, clean[:, 4], atol=1e-5, rtol=0)


def test_speed_scale_scales_both_speeds() -> None:
    base, shifted = SimConfig(), SimConfig(pedestrian_speed_scale=0.75)
    a, b = generate(2000, 3, base), generate(2000, 3, shifted)
    assert torch.equal(a.agent_is_fast, b.agent_is_fast)  # same draws, slower walk
    da = _clean(a, base) - a.agent_start.double().unsqueeze(1)
    db = _clean(b, shifted) - b.agent_start.double().unsqueeze(1)
    torch.testing.assert_close(db, 0.75 * da)
    assert base.config_hash() != shifted.config_hash()


def test_robot_training_trajectories() -> None:
    cfg = SimConfig()
    gen = torch.Generator().manual_seed(0)
    n = 20_000
    robot = sample_robot_trajectories(n, cfg, gen).double()
    assert float(robot[..., 1].abs().max()) == 0.0 and float(robot[:, 0, 0].abs().max()) == 0.0
    v = (robot[:, 1:, 0] - robot[:, :-1, 0]) / cfg.dt_s  # v_1 .. v_49
    a = (v[:, 1:] - v[:, :-1]) / cfg.dt_s  # a_2 .. a_49
    # Per-trajectory acceleration noise std 3 (within-trajectory std, mean removed).
    assert float(a.std(dim=1).mean()) == pytest.approx(3.0, rel=0.02)
    # Mean acceleration U(-1.5, 1.5) averaged over trajectories: 0; initial speed U(4, 16).
    assert float(a.mean()) == pytest.approx(0.0, abs=0.05)
    v0 = v[:, 0]  # = v_init + a_1 dt
    assert float(v0.mean()) == pytest.approx(10.0, abs=0.1)
    # Robot velocities by finite differences are exact (x_k = x_{k-1} + v_k dt).
    vel = future_velocity(robot[:, :5], robot[:, 5:], cfg.dt_s)
    torch.testing.assert_close(vel[..., 0], v[:, 4:])


def test_reference_trajectory() -> None:
    ref = reference_trajectory(SimConfig())
    assert ref.shape == (50, 2)
    torch.testing.assert_close(ref[10], torch.tensor([14.0, 0.0]))
    torch.testing.assert_close(ref[-1], torch.tensor([14.0 * 4.9, 0.0]))


def test_cache_round_trip_and_reuse(tmp_path: Path) -> None:
    cfg = SimConfig()
    a = load_or_generate(Split.VAL, cfg, tmp_path, size=300)
    path = cache_path(tmp_path, Split.VAL, cfg, SPLIT_SEEDS[Split.VAL], 300)
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == [path.name]
    mtime = path.stat().st_mtime_ns
    b = load_or_generate(Split.VAL, cfg, tmp_path, size=300)
    assert path.stat().st_mtime_ns == mtime  # reused, not rewritten
    assert torch.equal(a.agent_future, b.agent_future)
    assert torch.equal(a.agent_future, generate(300, SPLIT_SEEDS[Split.VAL], cfg).agent_future)



def test_a_split_without_size_has_the_split_size(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import sim.dataset as dataset

    monkeypatch.setitem(dataset.SPLIT_SIZES, Split.TEST, 37)
    data = load_or_generate(Split.TEST, SimConfig(), tmp_path)
    assert len(data) == 37
    assert cache_path(tmp_path, Split.TEST, SimConfig(), SPLIT_SEEDS[Split.TEST], 37).is_file()
    # the splits differ (own seeds): the first validation scene is not the first test scene
    val = load_or_generate(Split.VAL, SimConfig(), tmp_path, size=37)
    assert not torch.equal(val.agent_past[0], data.agent_past[0])


def test_corrupt_cache_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="bad.pt"):
        load(bad)


def test_scene_starts_and_heading() -> None:
    cfg = SimConfig()
    assert scene_start_m(EvalScene.SAFER_SLOW, cfg) == pytest.approx((64.4, 6.9))
    assert scene_start_m(EvalScene.SAFER_FAST, cfg) == pytest.approx((64.4, 2.4))
    ep = scene_episodes(EvalScene.SAFER_FAST, 50, seed=0, config=cfg)
    torch.testing.assert_close(ep.agent_heading, torch.full((50,), SCENE_HEADING_RAD))
    torch.testing.assert_close(ep.robot_past[0, -1], torch.tensor([5.6, 0.0]))


@pytest.mark.parametrize(
    ("scene", "fast_in_lane", "slow_in_lane"),
    [(EvalScene.SAFER_FAST, False, True), (EvalScene.SAFER_SLOW, True, False)],
    ids=["safer-fast", "safer-slow"],
)
def test_scene_danger_by_mode(scene: EvalScene, fast_in_lane: bool, slow_in_lane: bool) -> None:
    # Without pace changes: where is the pedestrian at t = 4.6 s, when the robot reaches x=64.4?
    cfg = SimConfig(p_change_pace=0.0, position_noise_std_m=0.0)
    ep = scene_episodes(scene, 200, seed=1, config=cfg)
    y_end = walk(ep.agent_start.double(), ep.agent_heading.double(), ep.agent_is_fast, cfg)[
        :, 46, 1
    ]
    _, y0 = scene_start_m(scene, cfg)
    # By hand: y(t) = y0 - speed * t / sqrt(2).
    fast, slow = ep.agent_is_fast_type, ~ep.agent_is_fast_type
    torch.testing.assert_close(
        y_end[fast], torch.full_like(y_end[fast], y0 - 2 * 4.6 / 2**0.5), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(
        y_end[slow], torch.full_like(y_end[slow], y0 - 1 * 4.6 / 2**0.5), atol=1e-5, rtol=0
    )
    in_lane = y_end.abs() < cfg.lane_width_m / 2
    assert bool(in_lane[fast].all()) is fast_in_lane
    assert bool(in_lane[slow].all()) is slow_in_lane


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="p_change_pace"):
        SimConfig(p_change_pace=1.5)
    with pytest.raises(ValueError, match="pedestrian_speed_scale"):
        SimConfig(pedestrian_speed_scale=0.0)
    with pytest.raises(ValueError, match="unknown fields"):
        SimConfig.from_dict({"nope": 1})


def test_cli_sim_generate(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["sim", "generate", "--split", "val", "--size", "64", "--cache-dir", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    files = list(tmp_path.glob("didactic-val-*-n64.pt"))
    assert len(files) == 1
    assert len(load(files[0], SimConfig())) == 64


def test_the_simulator_imports_nothing_of_models() -> None:
    import subprocess
    import sys

    code = ("import sys, sim.config, sim.dataset, sim.kinematics, sim.pedestrian, sim.robot, "
            "sim.scenes; print(sorted(m for m in sys.modules if m.split('.')[0] == 'models'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
