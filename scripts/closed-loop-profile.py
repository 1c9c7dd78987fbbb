"""Where a closed-loop row's planning time per step goes: forecast parts and objective terms.

    python scripts/closed-loop-profile.py --scenes data/synth-v1/val \
        --cvae runs/synth-v1-small/cvae --biaser runs/synth-v1-small/biaser

Runs the first --episodes scenes under one row (default RAP @1, shifted) for --steps steps,
timing the parts of the forecast (the scene so far written as a scenario, the sample builder,
the shard layout, the network) and of the step's other inputs (the path tables, the
neighbours) per scene and replanning step; then takes one of its solves' inputs and times each
term of the planner's objective on 100 random candidate plans of every scene (the rollout, the
path lookup, tracking, the rollout to tracking and comfort together as the planner computes
them, the TTC terms of the forecasts and neighbours), per 20-scene CEM iteration, each the
fastest of --repeats (the least disturbed by other jobs). One torch thread; the machine's load
is printed, times move with it.
"""

from __future__ import annotations

import argparse
import collections
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch


def main() -> None:
    """Run the row, then time the objective's terms on one of its solves' inputs."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=Path, required=True)
    parser.add_argument("--cvae", type=Path, required=True)
    parser.add_argument("--biaser", type=Path, required=True)
    parser.add_argument("--row", default="rap,1,risk-neutral,0.95,shifted")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--steps", type=int, default=80)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()

    import planning.closed_loop.episode as episode_mod
    import planning.closed_loop.forecast as fc_mod
    import planning.closed_loop.planner as planner_mod
    import planning.closed_loop.scenes as scenes_mod
    from planning.closed_loop.episode import ClosedLoopConfig, LoopRow
    from planning.closed_loop.table import episodes_from_folder, learned_factory, run_rows
    from planning.tracking import reference_directions, tracking_cost_along

    torch.set_num_threads(1)
    totals: dict[str, float] = collections.defaultdict(float)
    captured: list[tuple[Any, ...]] = []

    def timed(owner: Any, name: str, label: str) -> None:
        inner = getattr(owner, name)

        def wrapper(*a: Any, **k: Any) -> Any:
            start = time.perf_counter()
            out = inner(*a, **k)
            totals[label] += time.perf_counter() - start
            return out

        setattr(owner, name, wrapper)

    timed(fc_mod, "window_scenario", "scenario written")
    timed(scenes_mod, "build_samples", "sample builder")
    timed(scenes_mod, "_as_shard_batch", "shard layout")
    timed(fc_mod.LearnedForecasts, "forecasts", "forecast, all")
    timed(episode_mod.PathTables, "of", "path tables")
    timed(episode_mod, "_others_cv", "neighbours")
    timed(planner_mod.RoutePlanner, "solve", "solve")
    solve = planner_mod.RoutePlanner.solve

    def capture(self: Any, inputs: Any, *a: Any, **k: Any) -> Any:
        captured.append((inputs, a[1], a[2]))
        return solve(self, inputs, *a, **k)

    planner_mod.RoutePlanner.solve = capture  # type: ignore[method-assign]
    row = LoopRow.parse(args.row)
    episodes = episodes_from_folder(args.scenes, args.episodes)
    learned = learned_factory(args.cvae, args.biaser)
    config = ClosedLoopConfig(batch_scenes=args.episodes, episode_steps=args.steps)
    run_rows([row], episodes, config, learned, None)  # warm-up
    totals.clear()
    captured.clear()
    summaries, _ = run_rows([row], episodes, config, learned, None)
    steps = len(captured) * args.episodes
    print(f"{row.label()}, {args.episodes} scenes, load average {os.getloadavg()[0]:.1f}")
    print(f"plan ms/step {summaries[0]['plan_time_ms']:.2f}")
    for name, total in totals.items():
        print(f"  {name:<18} {1e3 * total / steps:.2f} ms per scene and step")

    inputs, kind, sigma = captured[len(captured) // 2]
    planner = planner_mod.RoutePlanner()
    reference = planner.reference(inputs)
    direction = reference_directions(reference, 0.1)
    s_n, k = inputs.s0_m.shape[0], planner.config.cem.num_control_samples
    gen = torch.Generator().manual_seed(0)
    accel = torch.randn(s_n, k, planner.config.horizon_steps, generator=gen)

    def clock(name: str, fn: Callable[[], Any]) -> Any:
        out = fn()
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - start)
        print(f"  {name:<18} {1e3 * best:.2f} ms")
        return out

    print(f"objective terms per CEM iteration of {s_n} scenes x {k} candidates:")
    s, v, _ = clock("rollout", lambda: planner_mod.longitudinal_rollout(
        inputs.s0_m[:, None].expand(-1, k), inputs.v0_mps[:, None].expand(-1, k), accel, 0.1,
        planner.config.max_speed_mps))  # fmt: skip
    pos, vel = clock("path lookup", lambda: inputs.paths.evaluate(s, v))
    clock("tracking", lambda: tracking_cost_along(
        pos, reference.unsqueeze(1), direction.unsqueeze(1), 1e-2, 1.0))  # fmt: skip
    if hasattr(planner, "route_terms"):
        clock("route terms", lambda: planner.route_terms(inputs, accel, reference, direction))
    agents = [t for t in (inputs.forecasts_m, inputs.others_m) if t is not None]
    agents_v = [t for t in (inputs.forecast_vel_mps, inputs.others_vel_mps) if t is not None]
    if agents:
        both, both_v = torch.cat(agents, 1), torch.cat(agents_v, 1)
        clock(f"TTC, {both.shape[1]} agents", lambda: planner.ttc_costs(pos, vel, both, both_v))
    clock("objective", lambda: planner.objective(inputs, accel, kind, sigma, reference, direction))


if __name__ == "__main__":
    main()
