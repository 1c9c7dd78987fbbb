"""Tests of the CEM planner, its pieces and the planning evaluation (planning/)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from planning.bench import linear_fit
from planning.cem import CEMConfig, CEMPlanner, PlannerKind
from planning.dynamics import current_state, rollout
from planning.evaluate import (
    TABLE1_ROWS,
    EvalRow,
    PlanEvalConfig,
    PredictorKind,
    evaluate_row,
    make_factory,
)
from planning.predictor import OraclePredictor
from planning.tracking import tracking_cost
from rapcli.main import app
from sim.config import SimConfig
from sim.dataset import DidacticData
from sim.pedestrian import walk
from sim.scenes import EvalScene, scene_episodes

QUIET = SimConfig(p_change_pace=0.0, position_noise_std_m=0.0)


def test_rollout_known_answer() -> None:
    accel = torch.tensor([[1.0, 0.0], [1.0, 0.0], [-2.0, 0.0]])
    pos, vel = rollout(torch.tensor([0.0, 0.0]), torch.tensor([10.0, 0.0]), accel, 0.5)
    # v: 10.5, 11, 10; x: 5.25, 10.75, 15.75.
    torch.testing.assert_close(vel[:, 0], torch.tensor([10.5, 11.0, 10.0]))
    torch.testing.assert_close(pos[:, 0], torch.tensor([5.25, 10.75, 15.75]))
    p, v = current_state(torch.tensor([[0.0, 0.0], [1.4, 0.0]]), 0.1)
    torch.testing.assert_close(v, torch.tensor([14.0, 0.0]))
    torch.testing.assert_close(p, torch.tensor([1.4, 0.0]))


def test_tracking_cost_known_answer() -> None:
    ref = torch.stack((torch.arange(5.0) * 1.4, torch.zeros(5)), dim=-1)
    offset = ref + torch.tensor([1.0, 2.0])  # 1 m ahead, 2 m to the side
    assert tracking_cost(offset, ref, 1e-2, 1.0, 0.1).item() == pytest.approx(1e-2 + 4.0)
    # Rotated reference (along +y): longitudinal is now y.
    ref_y = ref.flip(-1)
    off_y = ref_y + torch.tensor([2.0, 1.0])
    assert tracking_cost(off_y, ref_y, 1e-2, 1.0, 0.1).item() == pytest.approx(1e-2 + 4.0)


def test_oracle_reproduces_the_simulator() -> None:
    ep = scene_episodes(EvalScene.SAFER_FAST, 6, seed=0, config=QUIET)
    oracle = OraclePredictor.for_episodes(ep, QUIET, seed=1)
    samples = oracle.sample(ep.agent_past, ep.robot_past, ep.robot_future, 3, None)
    assert samples.shape == (6, 3, 45, 2)
    # Without pace changes and noise, every sample is the episode's true future.
    truth = walk(ep.agent_start.double(), ep.agent_heading.double(), ep.agent_is_fast, QUIET)
    torch.testing.assert_close(
        samples, truth[:, None, 5:].float().expand_as(samples), atol=1e-4, rtol=0
    )
    with pytest.raises(ValueError, match="sigma"):
        oracle.sample(ep.agent_past, ep.robot_past, ep.robot_future, 3, 0.5)


def _episodes_of_type(fast: bool, n: int, config: SimConfig) -> DidacticData:
    ep = scene_episodes(EvalScene.SAFER_FAST, 4 * n, seed=3, config=config)
    idx = torch.nonzero(ep.agent_is_fast_type == fast).squeeze(-1)[:n]
    return ep.subset(idx)


def _solve(
    ep: DidacticData,
    config: SimConfig,
    n: int,
    kind: PlannerKind,
    sigma: float | None = None,
    know_pace: bool = True,
) -> torch.Tensor:
    oracle = OraclePredictor.for_episodes(ep, config, know_pace=know_pace, seed=2)
    plan = CEMPlanner().solve(
        oracle,
        ep.agent_past,
        ep.robot_past,
        ep.robot_future,
        n,
        kind,
        sigma,
        None,
        torch.Generator().manual_seed(0),
    )
    return plan.positions_m


def test_slows_down_for_a_pedestrian_on_a_collision_course() -> None:
    # Safer-fast scene, slow pedestrian: it stands in the robot's lane when the robot arrives.
    ep = _episodes_of_type(False, 4, QUIET)
    plan = _solve(ep, QUIET, 4, PlannerKind.RISK_NEUTRAL)
    ref_final_x = ep.robot_future[:, -1, 0]
    assert bool((plan[:, -1, 0] < ref_final_x - 3.0).all()), (plan[:, -1, 0], ref_final_x)


def _far_pedestrian_episodes(n: int) -> DidacticData:
    # Behind the robot's start, on the top sidewalk, walking away from the road.
    ep = scene_episodes(EvalScene.SAFER_FAST, n, seed=4, config=QUIET)
    shift = torch.tensor([-62.0, 3.0])
    return DidacticData(
        **{
            **ep.to_dict(),
            "agent_past": ep.agent_past + shift,
            "agent_future": ep.agent_future + shift,
            "agent_clean_now": ep.agent_clean_now + shift,
            "agent_start": ep.agent_start + shift,
            "agent_heading": torch.full((n,), torch.pi / 2),
        }
    )


def test_keeps_speed_without_pedestrian_risk() -> None:
    ep = _far_pedestrian_episodes(4)
    plan = _solve(ep, QUIET, 4, PlannerKind.RISK_NEUTRAL)
    deviation = (plan[..., 0] - ep.robot_future[..., 0]).abs().max()
    assert float(deviation) < 1.0  # CEM noise on a flat objective only
    assert float(plan[..., 1].abs().max()) == 0.0  # longitudinal control only


def test_slows_less_for_the_safe_mode() -> None:
    # Fast pedestrian in the safer-fast scene: it has crossed before the robot arrives.
    slow_ep, fast_ep = _episodes_of_type(False, 4, QUIET), _episodes_of_type(True, 4, QUIET)
    slow = _solve(slow_ep, QUIET, 4, PlannerKind.RISK_NEUTRAL)
    fast = _solve(fast_ep, QUIET, 4, PlannerKind.RISK_NEUTRAL)
    lag_slow = (slow_ep.robot_future[:, -1, 0] - slow[:, -1, 0]).min()
    lag_fast = (fast_ep.robot_future[:, -1, 0] - fast[:, -1, 0]).max()
    assert float(lag_fast) < 3.0 < float(lag_slow)


def test_risk_sensitive_at_least_as_cautious_as_neutral() -> None:
    # Unknown pace (the oracle's prior): half the samples collide. CVaR at 0.95 weighs them more.
    cfg = SimConfig(pedestrian_speed_scale=0.75)
    ep = scene_episodes(EvalScene.SAFER_FAST, 8, seed=5, config=cfg)
    neutral = _solve(ep, cfg, 16, PlannerKind.RISK_NEUTRAL, know_pace=False)
    sensitive = _solve(ep, cfg, 16, PlannerKind.RISK_SENSITIVE, 0.95, know_pace=False)
    # Same seeds for both planners, so "at least as cautious" must be strict: identical plans
    # would mean the risk level is ignored. Measured: 0.16-1.17 m shorter, 0.5 m on average.
    lag = sensitive[:, -1, 0] - neutral[:, -1, 0]
    assert bool((lag < 0).all()) and float(lag.mean()) < -0.2, lag


def test_evaluate_row_ground_truth_cost_is_lower_than_reference_plan() -> None:
    config = PlanEvalConfig(n_episodes=16, seed=1)
    row = EvalRow(PredictorKind.ORACLE, 4, PlannerKind.RISK_NEUTRAL, None, 0.75)
    result = evaluate_row(row, config, make_factory())
    assert result.ttc_cost.shape == (16,)
    ep = scene_episodes(config.scene, 16, config.seed, config.sim.shifted(0.75))
    from sim.kinematics import scene_ttc_cost

    reference = scene_ttc_cost(ep.robot_past, ep.robot_future, ep.agent_past, ep.agent_future, 0.1)
    assert result.ttc_mean_ci[0] < float(reference.mean())
    again = evaluate_row(row, config, make_factory())
    torch.testing.assert_close(again.ttc_cost, result.ttc_cost)  # seeded


def test_rows_and_config_validation() -> None:
    assert len(TABLE1_ROWS) == 6
    assert EvalRow.parse("rap,1,risk-neutral,0.95,0.75") == TABLE1_ROWS[-1]
    with pytest.raises(ValueError, match="needs sigma"):
        EvalRow(PredictorKind.RAP, 1, PlannerKind.RISK_NEUTRAL, None)
    with pytest.raises(ValueError, match="num_elites"):
        CEMConfig(num_elites=200)
    with pytest.raises(ValueError, match="no trained checkpoints"):
        make_factory()(
            PredictorKind.CVAE, scene_episodes(EvalScene.SAFER_FAST, 2, 0), SimConfig(), 0
        )


def test_cli_plan_smoke(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app,
        [
            "plan",
            "--rows",
            "none",
            "--row",
            "oracle,2,risk-sensitive,0.95,0.75",
            "--row",
            "oracle-prior,1,risk-neutral,-,1.0",
            "--episodes",
            "4",
            "--out",
            str(tmp_path),
            "--name",
            "smoke",
        ],
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["smoke.config.json", "smoke.csv", "smoke.json", "smoke.md"]
    payload = json.loads((tmp_path / "smoke.json").read_text())
    assert [r["predictor"] for r in payload["rows"]] == ["oracle", "oracle-prior"]
    assert payload["config"]["eval"]["n_episodes"] == 4
    plot = CliRunner().invoke(
        app,
        ["plot", "planner-cost", str(tmp_path / "smoke.json"), "--out", str(tmp_path / "cost.png")],
    )
    assert plot.exit_code == 0, plot.output
    assert (tmp_path / "cost.png").stat().st_size > 0


def test_cli_bench_and_plots(tmp_path: Path) -> None:
    bench = tmp_path / "bench.json"
    result = CliRunner().invoke(
        app,
        [
            "bench",
            "planner",
            "--samples",
            "1",
            "--samples",
            "2",
            "--repeats",
            "1",
            "--out",
            str(bench),
        ],
    )
    assert result.exit_code == 0, result.output
    rows = json.loads(bench.read_text())["rows"]
    assert [r["n_samples"] for r in rows] == [1, 2]
    # The ratio is the second median over the first (not a constant of the format).
    assert rows[1]["ratio_to_first"] == pytest.approx(rows[1]["median_ms"] / rows[0]["median_ms"])
    for args in (["planner-time", str(bench)], ["ttc-map"]):
        out = tmp_path / f"{args[0]}.png"
        res = CliRunner().invoke(app, ["plot", *args, "--out", str(out)])
        assert res.exit_code == 0, res.output
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_linear_fit_known_answer() -> None:
    fit = linear_fit([1, 4, 16, 64], [5.0 + 2.0 * n for n in (1, 4, 16, 64)])
    assert fit["intercept_ms"] == pytest.approx(5.0)
    assert fit["slope_ms_per_sample"] == pytest.approx(2.0)
    assert fit["r2"] == pytest.approx(1.0)


def test_reference_row_is_the_unplanned_baseline() -> None:
    config = PlanEvalConfig(n_episodes=8, seed=2)
    row = EvalRow.parse("oracle,1,reference,-,0.75")
    result = evaluate_row(row, config, make_factory())
    assert float(result.tracking.abs().max()) == 0.0
    from sim.kinematics import scene_ttc_cost

    ep = scene_episodes(config.scene, 8, config.seed, config.sim.shifted(0.75))
    expected = scene_ttc_cost(ep.robot_past, ep.robot_future, ep.agent_past, ep.agent_future, 0.1)
    torch.testing.assert_close(result.ttc_cost, expected)


class _CountingOracle:
    def __init__(self, inner: OraclePredictor) -> None:
        self.inner = inner
        self.plans: list[torch.Tensor] = []

    def sample(
        self,
        agent_past: torch.Tensor,
        robot_past: torch.Tensor,
        robot_plan: torch.Tensor,
        n_samples: int,
        sigma: float | None,
    ) -> torch.Tensor:
        self.plans.append(robot_plan.clone())
        return self.inner.sample(agent_past, robot_past, robot_plan, n_samples, sigma)


@pytest.mark.parametrize("resample", [False, True], ids=["once", "every-iteration"])
def test_predictions_drawn_once_or_every_iteration(resample: bool) -> None:
    ep = _episodes_of_type(False, 2, QUIET)
    counting = _CountingOracle(OraclePredictor.for_episodes(ep, QUIET, seed=0))
    planner = CEMPlanner(CEMConfig(num_iterations=4, resample_predictions=resample))
    planner.solve(counting, ep.agent_past, ep.robot_past, ep.robot_future, 2)
    assert len(counting.plans) == (4 if resample else 1)
    # The first draw is conditioned on the zero-acceleration plan: constant speed, 14 m/s.
    torch.testing.assert_close(counting.plans[0], ep.robot_future)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--help"], ["plan", "sim"]),
        (["sim", "--help"], ["generate"]),
        (["bench", "--help"], ["planner"]),
        (["plot", "--help"], ["planner-cost", "planner-time", "ttc-map"]),
    ],
    ids=["root", "sim", "bench", "plot"],
)
def test_planning_commands_are_registered(args: list[str], expected: list[str]) -> None:
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    for name in expected:
        assert name in result.output
