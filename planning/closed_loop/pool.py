"""Closed-loop batches run by a pool of worker processes.

A table is (row, batch) jobs that share nothing but their inputs: each batch of a row runs
its scenes from fresh plans and streams, with the seed of its batch index
(`ClosedLoopConfig.seed * 1_000_003 + b`), so the numbers do not depend on which process
runs it or in which order. The workers (`preprocess.workers.run_pool`, spawned processes)
load the forecaster and the futures once each, from the paths of a `SourceSpec`, and keep
the scenes they regenerate (with their map chunks) for the later rows.

A worker sends back what the tables need, not the scenes: the metrics, decision, timings and,
for the figure's batch, the replanning steps; the parent puts its own scenes beside them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from planning.closed_loop.episode import (
    ClosedLoopConfig,
    EpisodeResult,
    LoopPredictor,
    LoopRow,
    run_batch,
)
from planning.closed_loop.forecast import ForecastSource, OracleForecasts
from planning.closed_loop.scenes import EpisodeScene, load_episode_scenes


@dataclass(frozen=True)
class SourceSpec:
    """Where a worker finds the rows' forecasts (paths, so that it pickles).

    Attributes:
        cvae_dir, biaser_dir: the trained pair, or None.
        futures_path: futures.parquet of the oracle rows, or None.
        threads: torch CPU threads of each worker.
    """

    cvae_dir: Path | None
    biaser_dir: Path | None
    futures_path: Path | None
    threads: int = 1


@dataclass(frozen=True)
class BatchJob:
    """One batch of one row: the scenes `indices` of `seed`, the row's batch number `b`."""

    row: LoopRow
    seed: int
    indices: tuple[int, ...]
    families: tuple[str, ...]
    b: int
    keep_steps: bool = False


_WORKER: dict[str, Any] = {}
"""A worker's loaded sources and regenerated scenes (one process, one spec)."""


def _sources(spec: SourceSpec) -> tuple[Callable[[float | None], ForecastSource] | None, Any]:
    if "spec" not in _WORKER or _WORKER["spec"] != spec:
        import torch

        from planning.closed_loop.table import learned_factory

        torch.set_num_threads(spec.threads)
        oracle = None
        if spec.futures_path is not None:
            from preprocess.shards.futures import read_futures

            oracle = OracleForecasts(read_futures(spec.futures_path))
        _WORKER.clear()
        _WORKER.update(
            spec=spec,
            learned=learned_factory(spec.cvae_dir, spec.biaser_dir),
            oracle=oracle,
            scenes={},
            made={},
        )
    return _WORKER["learned"], _WORKER["oracle"]


def _scenes(job: BatchJob) -> list[EpisodeScene]:
    cache: dict[tuple[int, tuple[int, ...]], list[EpisodeScene]] = _WORKER["scenes"]
    key = (job.seed, job.indices)
    if key not in cache:
        cache[key] = load_episode_scenes(job.seed, list(job.indices), list(job.families))
    return cache[key]


def run_job(
    job: BatchJob, config: ClosedLoopConfig, spec: SourceSpec, on_scenario: Any = None
) -> list[EpisodeResult]:
    """Run one batch in this process; results without their scenes' records (see module)."""
    from planning.closed_loop.table import _source, fresh_scene

    learned, oracle = _sources(spec)
    made: dict[LoopRow, ForecastSource | None] = _WORKER["made"]
    if job.row not in made:
        made[job.row] = _source(job.row, learned, oracle)
    batch = [fresh_scene(s, job.seed) for s in _scenes(job)]
    out = run_batch(
        batch, job.row, made[job.row], config, config.seed * 1_000_003 + job.b, job.keep_steps
    )
    return [replace(r, scene=_bare(r.scene)) for r in out]


def _bare(scene: EpisodeScene) -> EpisodeScene:
    """Return the scene without its record and map (the parent has them): a small pickle."""
    return replace(scene, generated=None, order=None, micros=None, maps={})


def run_jobs(
    jobs: Sequence[BatchJob],
    config: ClosedLoopConfig,
    spec: SourceSpec,
    workers: int,
    on_done: Callable[[int, list[EpisodeResult]], None],
) -> None:
    """Run `jobs` in `workers` processes; `on_done(job index, results)` in the parent.

    Raises:
        RuntimeError: a job that failed in its worker (its message).
    """
    from preprocess.workers import PoolCallbacks, run_pool

    errors: list[str] = []

    def failed(key: int, message: str) -> None:
        errors.append(f"closed-loop batch {jobs[key].b} of row {jobs[key].row.label()}: {message}")

    callbacks = PoolCallbacks(done=on_done, failed=failed, tick=lambda key, n: None)
    job_fn = functools.partial(_pool_job, config=config, spec=spec)
    run_pool(list(jobs), workers, job_fn, callbacks)
    if errors:
        raise RuntimeError(errors[0])


def _pool_job(
    job: BatchJob, config: ClosedLoopConfig, spec: SourceSpec, on_scenario: Any = None
) -> list[EpisodeResult]:
    return run_job(job, config, spec)


def needs_oracle(rows: Sequence[LoopRow]) -> bool:
    """Return True where a row's forecasts are the simulator's futures."""
    return any(r.predictor is LoopPredictor.ORACLE for r in rows)
