"""Planner benchmark: median wall time of one CEM solve (one episode) on one CPU thread.

docs/design.md section 5: one solve with RAP at 1 prediction sample in at most 20 ms on one core,
cost linear in the number of samples. The figure of each sample count is printed beside the
1-sample baseline measured in the same run, as a ratio; no timed assertions anywhere.
"""

from __future__ import annotations

import platform
import statistics
import time
from typing import Any

import torch

from planning.cem import CEMConfig, CEMPlanner, PlannerKind
from planning.predictor import Predictor
from sim.dataset import DidacticData


def linear_fit(x: list[int], y: list[float]) -> dict[str, float]:
    """Least-squares line y = intercept + slope x and its R^2 (linear growth check).

    Args:
        x: sample counts.
        y: times in ms.

    Returns:
        {"intercept_ms", "slope_ms_per_sample", "r2"} (slope 0 and R^2 1 for one point).
    """
    n = len(x)
    mean_x, mean_y = sum(x) / n, sum(y) / n
    sxx = sum((a - mean_x) ** 2 for a in x)
    if sxx == 0:
        return {"intercept_ms": mean_y, "slope_ms_per_sample": 0.0, "r2": 1.0}
    slope = sum((a - mean_x) * (b - mean_y) for a, b in zip(x, y, strict=True)) / sxx
    intercept = mean_y - slope * mean_x
    ss_res = sum((b - intercept - slope * a) ** 2 for a, b in zip(x, y, strict=True))
    ss_tot = sum((b - mean_y) ** 2 for b in y)
    return {
        "intercept_ms": intercept,
        "slope_ms_per_sample": slope,
        "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
    }


def benchmark_planner(
    predictor: Predictor,
    episode: DidacticData,
    sample_counts: list[int],
    repeats: int = 20,
    kind: PlannerKind = PlannerKind.RISK_NEUTRAL,
    planner_sigma: float | None = None,
    predictor_sigma: float | None = None,
    config: CEMConfig | None = None,
    threads: int = 1,
) -> dict[str, Any]:
    """Time single-episode solves (predictor call included) for several sample counts.

    Args:
        predictor: prediction source (RAP for the design goal).
        episode: one episode (batch of 1).
        sample_counts: numbers of prediction samples, the first is the baseline.
        repeats: timed solves per count (after 2 warm-up solves); the median is reported.
        kind: planner kind.
        planner_sigma: risk level of a risk-sensitive planner.
        predictor_sigma: risk level passed to the predictor.
        config: planner parameters.
        threads: torch intra-op threads during the benchmark (restored afterwards).

    Returns:
        {"rows": [{"n_samples", "median_ms", "min_ms", "ratio_to_first", "ms_per_sample"}],
        "threads", "torch", "machine"}.
    """
    if len(episode) != 1:
        raise ValueError(f"episode: benchmark one episode at a time, got {len(episode)}")
    if repeats < 1:
        raise ValueError(f"repeats: must be >= 1, got {repeats}")
    planner = CEMPlanner(config)
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    rows: list[dict[str, Any]] = []
    try:
        for n in sample_counts:
            times: list[float] = []
            gen = torch.Generator().manual_seed(0)
            for i in range(repeats + 2):
                start = time.perf_counter()
                planner.solve(
                    predictor,
                    episode.agent_past,
                    episode.robot_past,
                    episode.robot_future,
                    n,
                    kind,
                    planner_sigma,
                    predictor_sigma,
                    gen,
                )
                if i >= 2:
                    times.append(time.perf_counter() - start)
            rows.append(
                {
                    "n_samples": n,
                    "median_ms": 1e3 * statistics.median(times),
                    "min_ms": 1e3 * min(times),
                }
            )
    finally:
        torch.set_num_threads(previous_threads)
    base = rows[0]["median_ms"]
    for r in rows:
        r["ratio_to_first"] = r["median_ms"] / base
        r["ms_per_sample"] = r["median_ms"] / r["n_samples"]
    return {
        "rows": rows,
        "linear_fit": linear_fit([r["n_samples"] for r in rows], [r["median_ms"] for r in rows]),
        "threads": threads,
        "repeats": repeats,
        "torch": torch.__version__,
        "machine": f"{platform.machine()} {platform.processor() or platform.platform()}",
    }
