"""The closed-loop planner's faster paths give the plain computations' answers; paired rows."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import planning.closed_loop.planner as planner_mod
from planning.cem import PlannerKind
from planning.closed_loop.planner import PathTables, PlanInputs, RoutePlanner
from planning.closed_loop.table import paired_difference, paired_section
from planning.tracking import reference_directions, tracking_cost, tracking_cost_along
from riskcore.cost import TTCCostConfig, ttc_cost
from synth.paths import Path as SynthPath


def _inputs(s_n: int, n: int, m: int, seed: int = 0) -> PlanInputs:
    g = torch.Generator().manual_seed(seed)
    pts = np.stack([np.linspace(0, 200, 60), 4 * np.sin(np.linspace(0, 3, 60))], -1)
    tables = PathTables.of([SynthPath.from_points(pts)] * s_n, np.full(s_n, 10.0), 165.0)
    inp = PlanInputs(tables, torch.full((s_n,), 10.0), torch.full((s_n,), 8.0),
                     torch.zeros(s_n), torch.full((s_n,), 10.0))  # fmt: skip
    inp.forecasts_m = 20 + 30 * torch.rand(s_n, n, 80, 2, generator=g)
    inp.forecast_vel_mps = 3 * torch.randn(s_n, n, 80, 2, generator=g)
    if m:
        inp.others_m = 20 + 30 * torch.rand(s_n, m, 80, 2, generator=g)
        inp.others_vel_mps = 3 * torch.randn(s_n, m, 80, 2, generator=g)
        inp.others_valid = torch.rand(s_n, m, generator=g) > 0.3
    return inp


def test_the_path_lookup_interpolates_a_straight_road_exactly() -> None:
    # a road along x from (5, 2): position s -> (5 + s, 2), velocity (v, 0)
    path = SynthPath.from_points(np.stack([5 + np.linspace(0, 100, 11), np.full(11, 2.0)], -1))
    tables = PathTables.of([path, path], np.array([10.0, 30.0]), 40.0)
    s = torch.tensor([[10.0, 12.25, 30.1], [30.0, 31.3, 55.55]])
    v = torch.tensor([[1.0, 2.0, 3.0], [0.0, 4.0, 5.0]])
    pos, vel = tables.evaluate(s, v)
    torch.testing.assert_close(pos[..., 0], 5 + s)
    torch.testing.assert_close(pos[..., 1], torch.full_like(s, 2.0))
    torch.testing.assert_close(vel, torch.stack([v, torch.zeros_like(v)], -1))


@pytest.mark.parametrize("chunk", [1, 8_000, 48_000, 96_000, 10**9])
def test_chunked_ttc_costs_equal_one_pass_of_the_risk_core(
    chunk: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(planner_mod, "CHUNK_ELEMENTS", chunk)
    g = torch.Generator().manual_seed(1)
    pos = 40 * torch.rand(3, 7, 80, 2, generator=g)
    vel = 5 * torch.randn(3, 7, 80, 2, generator=g)
    agent = 40 * torch.rand(3, 5, 80, 2, generator=g)
    agent_vel = 5 * torch.randn(3, 5, 80, 2, generator=g)
    planner = RoutePlanner()
    got = planner.ttc_costs(pos, vel, agent, agent_vel)
    want = ttc_cost(pos.unsqueeze(2), vel.unsqueeze(2), agent.unsqueeze(1),
                    agent_vel.unsqueeze(1), planner.config.ttc)  # fmt: skip
    assert got.shape == (3, 7, 5)
    torch.testing.assert_close(got, want, rtol=0, atol=0)


def test_one_ttc_pass_over_forecasts_and_neighbours_is_their_two_terms() -> None:
    inp = _inputs(4, 6, 2)
    planner = RoutePlanner()
    accel = torch.randn(4, 9, 80, generator=torch.Generator().manual_seed(2))
    ref = planner.reference(inp)
    base = planner.objective(inp, accel, PlannerKind.REFERENCE, None, ref)
    s, v, _ = planner_mod.longitudinal_rollout(
        inp.s0_m[:, None].expand(-1, 9), inp.v0_mps[:, None].expand(-1, 9), accel, 0.1, 20.0
    )
    pos, vel = inp.paths.evaluate(s, v)
    cfg = planner.config
    assert inp.forecasts_m is not None and inp.forecast_vel_mps is not None
    assert inp.others_m is not None and inp.others_vel_mps is not None
    assert inp.others_valid is not None
    fc = ttc_cost(pos[:, :, None], vel[:, :, None], inp.forecasts_m[:, None],
                  inp.forecast_vel_mps[:, None], cfg.ttc)  # fmt: skip
    ot = ttc_cost(pos[:, :, None], vel[:, :, None], inp.others_m[:, None],
                  inp.others_vel_mps[:, None], cfg.ttc)  # fmt: skip
    others = (ot * inp.others_valid[:, None].float()).sum(-1)
    got = planner.objective(inp, accel, PlannerKind.RISK_NEUTRAL, None, ref)
    torch.testing.assert_close(got, base + cfg.ttc_weight * (fc.mean(-1) + others))


def test_tracking_with_precomputed_directions_is_the_tracking_cost() -> None:
    g = torch.Generator().manual_seed(3)
    ref = torch.cumsum(torch.rand(4, 30, 2, generator=g), 1)
    ref[1, 10:14] = ref[1, 10]  # a standing reference counts nothing there
    pos = ref.unsqueeze(1) + torch.randn(4, 5, 30, 2, generator=g)
    want = tracking_cost(pos, ref.unsqueeze(1), 1e-2, 1.0, 0.1)
    direction = reference_directions(ref, 0.1)
    got = tracking_cost_along(pos, ref.unsqueeze(1), direction.unsqueeze(1), 1e-2, 1.0)
    assert torch.equal(got, want)


def test_a_paired_difference_by_hand() -> None:
    a = [{"index": i, "family": f, "collision": c}
         for i, f, c in [(0, "x", 1), (1, "x", 0), (2, "y", 1), (3, "y", 1)]]  # fmt: skip
    b = [{"index": i, "family": f, "collision": c}
         for i, f, c in [(3, "y", 0), (2, "y", 1), (1, "x", 1), (0, "x", 1), (9, "x", 1)]]
    d = paired_difference(a, b, "collision")
    # differences by index: 0, -1, 0, +1 (index 9 has no partner)
    assert d["episodes"] == 4 and d["mean"] == 0.0
    assert d["ci95"] == pytest.approx(1.96 * math.sqrt(2 / 3) / 2)
    assert d["families"]["x"]["mean"] == -0.5 and d["families"]["y"]["mean"] == 0.5


def test_the_paired_section_pairs_rap_at_one_with_its_behaviours_rows() -> None:
    def row(name: str, predictor: str, n: int, behaviour: str, vals: list[int]) -> dict:
        eps = [{"index": i, "family": "x", "collision": v, "ttc_cost": 0.1 * v, "progress": 1.0}
               for i, v in enumerate(vals)]  # fmt: skip
        return {"row": name, "predictor": predictor, "n_samples": n, "behaviour": behaviour,
                "per_episode": eps}  # fmt: skip

    rows = [row("rap1 s", "rap", 1, "shifted", [0, 0, 1]),
            row("cvae1 s", "cvae", 1, "shifted", [1, 0, 1]),
            row("cvae1 n", "cvae", 1, "nominal", [1, 1, 1]),
            {**row("cvar1 s", "cvae", 1, "shifted", [1, 0, 1]), "same_as": "cvae1 s"}]
    paired = paired_section(rows)
    assert [(p["row"], p["against"]) for p in paired] == [("rap1 s", "cvae1 s")]
    assert paired[0]["collision"]["mean"] == pytest.approx(-1 / 3)
    assert paired[0]["progress"]["mean"] == 0.0


def test_the_route_planners_defaults_keep_the_ttc_settings() -> None:
    cfg = planner_mod.RoutePlannerConfig()
    assert cfg.ttc == TTCCostConfig(min_relative_speed_mps=0.1, scale=10.0)
    assert (cfg.cem.num_control_samples, cfg.cem.num_elites, cfg.cem.num_iterations) == (
        100, 30, 10,
    )  # fmt: skip


class _Held:
    """Forecasts: the predicted agent stays where it is."""

    def forecasts(self, view, n_samples, generator):  # type: ignore[no-untyped-def]
        steps = view.plan_xy_m.shape[1]
        shape = (len(view.scenes), n_samples, steps, 2)
        return np.broadcast_to(view.pred_now_m[:, None, None], shape).copy()


def test_the_benchmark_times_every_row_on_the_same_episodes() -> None:
    from planning.closed_loop.bench import bench_closed_loop, default_bench_rows, render_bench
    from planning.closed_loop.episode import ClosedLoopConfig
    from planning.closed_loop.table import episodes_from_seed

    rows = default_bench_rows(samples=4)
    assert [r.label() for r in rows] == [
        "rap@1 risk-neutral s0.95 shifted", "cvae@1 risk-neutral shifted",
        "cvae@4 risk-sensitive s0.95 shifted",
    ]  # fmt: skip
    cfg = ClosedLoopConfig(episode_steps=10, batch_scenes=2)
    res = bench_closed_loop(rows, episodes_from_seed(0, 20_000, 2), cfg,
                            lambda sigma: _Held(), rounds=2)  # fmt: skip
    d = res.to_dict()
    assert d["rounds"] == 2 and len(d["rows"]) == 3
    assert d["rows"][-1]["ratio_to_last"] == 1.0
    for r in d["rows"]:
        assert r["plan_ms_per_step"] > 0 and len(r["rounds_ms"]) == 2
        assert r["ratio_to_last"] == pytest.approx(
            r["plan_ms_per_step"] / d["rows"][-1]["plan_ms_per_step"]
        )
    assert "ratio to cvae@4" in render_bench(res)
    with pytest.raises(ValueError, match="forecaster"):
        bench_closed_loop(rows, episodes_from_seed(0, 20_000, 2), cfg, None)


def test_the_episodes_csv_reads_back_for_pairing_across_runs(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from planning.closed_loop.table import (
        ScenesSourceError,
        episodes_csv,
        read_episodes_csv,
    )

    eps = [{"index": i, "family": "left_turn", "decision": 1, "regapped": 0, "collision": c,
            "collision_any": c, "ttc_cost": 0.5 * c, "min_distance_m": 3.0, "progress": 1.0,
            "time_to_clear_s": float("nan"), "peak_decel_mps2": 1.0, "peak_jerk_mps3": 2.0,
            "plan_time_ms": 1.0} for i, c in enumerate([1, 0, 1])]  # fmt: skip
    path = tmp_path / "x-episodes.csv"
    path.write_text(episodes_csv([{"row": "rap@1", "per_episode": eps}]))
    back = read_episodes_csv(path)
    assert list(back) == ["rap@1"]
    assert [r["collision"] for r in back["rap@1"]] == [1.0, 0.0, 1.0]
    assert math.isnan(back["rap@1"][0]["time_to_clear_s"])
    assert paired_difference(back["rap@1"], eps, "ttc_cost")["mean"] == 0.0
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ScenesSourceError, match="bad.csv"):
        read_episodes_csv(bad)


# The plain computations the planner's faster paths must reproduce bit for bit.


def _plain_evaluate(tables: PathTables, s_m: torch.Tensor, v_mps: torch.Tensor):  # type: ignore[no-untyped-def]
    s, g = s_m.shape[0], tables.xy_m.shape[1]
    lead = s_m.shape[1:]
    rel = (s_m - tables.s_lo_m.view(s, *([1] * len(lead)))) / planner_mod.TABLE_STEP_M
    rel = rel.clamp(0.0, g - 1.001).reshape(s, -1)
    i0 = rel.floor()
    frac = (rel - i0).reshape(-1, 1)
    flat = (i0.long() + g * torch.arange(s).unsqueeze(-1)).reshape(-1)
    cell = tables.cells.reshape(-1, planner_mod.CELL_FLOATS)[flat]
    pos = torch.addcmul(cell[:, 0:2], frac, cell[:, 2:4]).reshape(*s_m.shape, 2)
    vel = (cell[:, 4:6] * v_mps.reshape(-1, 1)).reshape(*s_m.shape, 2)
    return pos, vel


def _plain_route_terms(planner: RoutePlanner, inp: PlanInputs, accel: torch.Tensor,
                       ref: torch.Tensor, direction: torch.Tensor):  # type: ignore[no-untyped-def]  # fmt: skip
    cfg = planner.config
    dt, k = cfg.cem.dt_s, accel.shape[1]
    s, v, a_eff = planner_mod.longitudinal_rollout(
        inp.s0_m[:, None].expand(-1, k), inp.v0_mps[:, None].expand(-1, k), accel, dt,
        cfg.max_speed_mps,
    )  # fmt: skip
    pos, vel = _plain_evaluate(inp.paths, s, v)
    total = tracking_cost_along(pos, ref.unsqueeze(1), direction.unsqueeze(1),
                                cfg.cem.tracking_weight_longitudinal,
                                cfg.cem.tracking_weight_lateral)  # fmt: skip
    prev_a = torch.cat([inp.a0_mps2[:, None, None].expand(-1, k, 1), a_eff[..., :-1]], -1)
    jerk = (a_eff - prev_a) / dt
    total = total + cfg.accel_weight * a_eff.square().mean(-1)
    total = total + cfg.jerk_weight * jerk.square().mean(-1)
    return total, pos, vel


def _curvy_inputs(s_n: int, seed: int) -> PlanInputs:
    rng = np.random.default_rng(seed)
    paths = []
    for _ in range(s_n):
        u = np.linspace(0, 1, 40)
        pts = np.stack([150 * u + rng.normal(0, 0.3, 40).cumsum(),
                        rng.uniform(-20, 20) * np.sin(rng.uniform(1, 4) * u)], -1)  # fmt: skip
        paths.append(SynthPath.from_points(pts))
    s0 = rng.uniform(0, 40, s_n)
    tables = PathTables.of(paths, s0, 60.0)  # short tables: long plans run off their end
    g = torch.Generator().manual_seed(seed)
    v0, a0 = 12 * torch.rand(s_n, generator=g), torch.randn(s_n, generator=g)
    v_ref = 3 + 10 * torch.rand(s_n, generator=g)
    return PlanInputs(tables, torch.from_numpy(s0).float(), v0, a0, v_ref)


@pytest.mark.parametrize("seed", range(6))
def test_the_path_lookup_gives_the_plain_lookups_values(seed: int) -> None:
    inp = _curvy_inputs(5, seed)
    g = torch.Generator().manual_seed(seed)
    # arc lengths behind, on and past the table (clamped), speeds of any size
    s = inp.s0_m[:, None, None] - 10 + 90 * torch.rand(5, 7, 80, generator=g)
    v = 25 * torch.rand(5, 7, 80, generator=g)
    pos, vel = inp.paths.evaluate(s, v)
    want_pos, want_vel = _plain_evaluate(inp.paths, s, v)
    assert pos.shape == want_pos.shape == (5, 7, 80, 2)
    assert torch.equal(pos, want_pos) and torch.equal(vel, want_vel)
    # and one step ahead of each ego, the layout the episode loop asks for
    one = inp.paths.evaluate(inp.s0_m[:, None], inp.v0_mps[:, None])
    plain = _plain_evaluate(inp.paths, inp.s0_m[:, None], inp.v0_mps[:, None])
    assert torch.equal(one[0], plain[0]) and torch.equal(one[1], plain[1])


@pytest.mark.parametrize("seed", range(6))
def test_the_route_terms_are_the_plain_rollout_lookup_tracking_and_comfort(seed: int) -> None:
    inp = _curvy_inputs(4, seed)
    planner = RoutePlanner()
    g = torch.Generator().manual_seed(100 + seed)
    # knots held over 5 steps and clamped, as the solve expands them; large values drive the
    # speed into both of its bounds (0 and 20 m/s)
    knots = 6 * torch.randn(4, 9, 16, generator=g)
    accel = knots.repeat_interleave(5, dim=-1).clamp(-8.0, 4.0)
    ref = planner.reference(inp)
    direction = reference_directions(ref, 0.1)
    total, pos, vel = planner.route_terms(inp, accel, ref, direction)
    want_total, want_pos, want_vel = _plain_route_terms(planner, inp, accel, ref, direction)
    assert torch.equal(pos, want_pos) and torch.equal(vel, want_vel)
    assert torch.equal(total, want_total)
    objective = planner.objective(inp, accel, PlannerKind.REFERENCE, None, ref, direction)
    assert torch.equal(objective, want_total)


def test_the_route_terms_of_a_constant_speed_on_a_straight_road_by_hand() -> None:
    # along x at the desired speed from the reference's start: no tracking error, no
    # acceleration, no jerk (a0 = 0): every term is zero
    path = SynthPath.from_points(np.stack([np.linspace(0, 300, 31), np.zeros(31)], -1))
    tables = PathTables.of([path], np.array([20.0]), 200.0)
    inp = PlanInputs(tables, torch.tensor([20.0]), torch.tensor([10.0]), torch.zeros(1),
                     torch.tensor([10.0]))  # fmt: skip
    planner = RoutePlanner()
    ref = planner.reference(inp)
    total, pos, vel = planner.route_terms(inp, torch.zeros(1, 2, 80), ref,
                                          reference_directions(ref, 0.1))  # fmt: skip
    torch.testing.assert_close(pos[0, 0, :, 0], 20.0 + torch.arange(1, 81) * 1.0)
    torch.testing.assert_close(vel[0, 1], torch.tensor([10.0, 0.0]).expand(80, 2))
    assert total.shape == (1, 2)
    torch.testing.assert_close(total, torch.zeros(1, 2), atol=1e-9, rtol=0)
    # one knot of +2 m/s^2 for 0.5 s from rest at a0 = 0: mean a^2 = 4 * 5 / 80, mean jerk^2
    # = (2 / 0.1)^2 * 2 / 80 (on, then off), the weights 1e-2 and 1e-3
    inp.v0_mps = torch.tensor([0.0])
    accel = torch.zeros(1, 1, 80)
    accel[..., :5] = 2.0
    direction = reference_directions(ref, 0.1)
    total, pos, _ = planner.route_terms(inp, accel, ref, direction)
    plain, _, _ = _plain_route_terms(planner, inp, accel, ref, direction)
    assert torch.equal(total, plain)
    comfort = 1e-2 * 4 * 5 / 80 + 1e-3 * 400 * 2 / 80
    # falling behind the reference: 1e-2 x the mean squared gap along x (no lateral error)
    gap = (pos[0, 0, :, 0] - ref[0, :, 0]).double()
    tracking = 1e-2 * float(gap.square().mean())
    assert float(total) == pytest.approx(tracking + comfort, rel=1e-5)
