"""Planning time per step in closed loop: RAP with one sample against CVaR with many.

The figure of the closed-loop table's `plan ms/step` column (forecast + solve of a batch of
scenes, divided by the scenes in it, one torch thread), measured for every benchmarked row on
the same episodes in the same process, the rows taking turns over `rounds` so that a change
of load on a shared machine falls on all of them alike. Printed as milliseconds and as a
ratio to the last row (by default CVaR @16, the paper's expensive robust planner); no timed
assertions anywhere.
"""

from __future__ import annotations

import platform
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from planning.closed_loop.episode import ClosedLoopConfig, LoopRow, run_batch
from planning.closed_loop.forecast import ForecastSource
from planning.closed_loop.scenes import load_episode_scenes
from planning.closed_loop.table import EpisodeSet, LearnedFactory, fresh_scene


def default_bench_rows(sigma: float = 0.95, samples: int = 16) -> list[LoopRow]:
    """RAP risk-neutral @1, unbiased risk-neutral @1, unbiased CVaR @samples (the baseline)."""
    return [
        LoopRow.parse(f"rap,1,risk-neutral,{sigma},shifted"),
        LoopRow.parse("cvae,1,risk-neutral,-,shifted"),
        LoopRow.parse(f"cvae,{samples},risk-sensitive,{sigma},shifted"),
    ]


@dataclass
class BenchResult:
    """Per row: the plan time per step of every round, in ms (and its forecast part)."""

    rows: list[LoopRow]
    plan_ms: list[list[float]] = field(default_factory=list)
    forecast_ms: list[list[float]] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Medians over rounds and the ratio of each row to the last."""
        base = statistics.median(self.plan_ms[-1])
        out = []
        for row, plan, fc in zip(self.rows, self.plan_ms, self.forecast_ms, strict=True):
            med = statistics.median(plan)
            out.append(
                {
                    "row": row.label(),
                    "plan_ms_per_step": med,
                    "forecast_ms_per_step": statistics.median(fc),
                    "solve_ms_per_step": med - statistics.median(fc),
                    "ratio_to_last": med / base,
                    "rounds_ms": plan,
                }
            )
        return {
            "rows": out,
            "rounds": len(self.plan_ms[0]),
            "wall_s": self.wall_s,
            "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "machine": f"{platform.machine()} {platform.processor() or platform.platform()}",
        }


def bench_closed_loop(
    rows: Sequence[LoopRow],
    episodes: EpisodeSet,
    config: ClosedLoopConfig,
    learned: LearnedFactory | None,
    rounds: int = 3,
    threads: int = 1,
) -> BenchResult:
    """Run the episodes under each row, the rows taking turns, `rounds` times.

    Every round of a row runs the same episodes with the same seeds (the same plans), so
    only the time differs between rounds; a warm-up batch of each row runs first, untimed.
    """
    if rounds < 1:
        raise ValueError(f"rounds: must be >= 1, got {rounds}")
    if learned is None and any(r.predictor.value in ("cvae", "rap") for r in rows):
        raise ValueError("the benchmarked rows need a trained forecaster (--cvae / --biaser)")
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    start = time.perf_counter()
    try:
        base = load_episode_scenes(episodes.seed, list(episodes.indices), list(episodes.families))
        sources: list[ForecastSource | None] = [
            None if learned is None or r.predictor.value == "route" else learned(r.predictor_sigma)
            for r in rows
        ]
        result = BenchResult(list(rows), [[] for _ in rows], [[] for _ in rows])
        bs = config.batch_scenes
        for row, source in zip(rows, sources, strict=True):  # warm-up
            run_batch([fresh_scene(s, episodes.seed) for s in base[:bs]], row, source, config, 0)
        for _ in range(rounds):
            for i, (row, source) in enumerate(zip(rows, sources, strict=True)):
                plan = fc = 0.0
                for b, lo in enumerate(range(0, len(base), bs)):
                    batch = [fresh_scene(s, episodes.seed) for s in base[lo : lo + bs]]
                    out = run_batch(batch, row, source, config, config.seed * 1_000_003 + b)
                    plan += sum(r.plan_time_s for r in out)
                    fc += sum(r.forecast_time_s for r in out)
                result.plan_ms[i].append(1e3 * plan / len(base))
                result.forecast_ms[i].append(1e3 * fc / len(base))
    finally:
        torch.set_num_threads(previous)
    result.wall_s = time.perf_counter() - start
    return result


def render_bench(result: BenchResult) -> str:
    """Markdown table of the benchmark."""
    d = result.to_dict()
    last = d["rows"][-1]["row"]
    lines = [
        f"plan ms per step, median of {d['rounds']} rounds, {d['threads']} torch thread(s), "
        f"{d['machine']}, torch {d['torch']}, {d['wall_s']:.0f} s",
        "",
        f"| row | plan ms/step | forecast | solve | ratio to {last} | rounds |",
        "|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        rounds = " ".join(f"{x:.1f}" for x in r["rounds_ms"])
        lines.append(
            f"| {r['row']} | {r['plan_ms_per_step']:.1f} | {r['forecast_ms_per_step']:.1f} | "
            f"{r['solve_ms_per_step']:.1f} | {r['ratio_to_last']:.2f} | {rounds} |"
        )
    return "\n".join(lines)
