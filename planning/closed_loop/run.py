"""`rap plan closed-loop` as one library call: check inputs, run the rows, write everything."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from planning.closed_loop.episode import ClosedLoopConfig, LoopPredictor, LoopRow
from planning.closed_loop.forecast import MissingFuturesError, OracleForecasts
from planning.closed_loop.pool import SourceSpec
from planning.closed_loop.table import (
    EpisodeSet,
    learned_factory,
    markdown,
    run_rows,
    write_tables,
)


@dataclass
class ClosedLoopRun:
    """Everything one run needs.

    Attributes:
        rows: the table's rows.
        episodes: which scenes.
        config: episode and planner settings.
        out_dir: output folder.
        name: file stem.
        cvae_dir, biaser_dir: the trained pair (None: only oracle and route rows).
        futures_path: futures.parquet for the oracle rows (default: the episodes').
        threads: torch CPU threads (of each worker).
        figure: write the episode figure.
        workers: processes running the (row, batch) jobs; the numbers do not depend on it.
    """

    rows: Sequence[LoopRow]
    episodes: EpisodeSet
    config: ClosedLoopConfig
    out_dir: Path
    name: str = "closed-loop"
    cvae_dir: Path | None = None
    biaser_dir: Path | None = None
    futures_path: Path | None = None
    threads: int = 1
    figure: bool = True
    workers: int = 1


def _oracle(run: ClosedLoopRun) -> OracleForecasts | None:
    if not any(r.predictor is LoopPredictor.ORACLE for r in run.rows):
        return None
    path = run.futures_path if run.futures_path is not None else run.episodes.futures_path
    if path is None:
        raise MissingFuturesError(
            f"--scenes {run.episodes.source}: no futures.parquet for the oracle rows (generate "
            "the scenes with --resample K, or give --futures)"
        )
    if not Path(path).is_file():
        raise MissingFuturesError(f"--futures {path}: no such file")
    from preprocess.shards.futures import read_futures

    return OracleForecasts(read_futures(path))


def _figure_row(rows: Sequence[LoopRow]) -> LoopRow:
    for r in rows:
        if r.predictor is LoopPredictor.RAP and r.n_samples > 1:
            return r
    for r in rows:
        if r.predictor is not LoopPredictor.ROUTE:
            return r
    return rows[0]


def run_closed_loop(run: ClosedLoopRun, progress: bool = True) -> list[dict[str, Any]]:
    """Run the rows, print the table, write tables, config and figure.

    Raises:
        CheckpointError: a checkpoint folder that is not a WOMD run (e.g. didactic).
        MissingFuturesError: oracle rows without futures.
        ValueError: rows that need a forecaster or a biaser not given.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from planning.pipeline import checkpoint_fingerprint

    if not run.rows:
        raise ValueError("no rows to run")
    torch.set_num_threads(run.threads)
    oracle = _oracle(run)
    futures = None if oracle is None else (run.futures_path or run.episodes.futures_path)
    learned = learned_factory(run.cvae_dir, run.biaser_dir)
    fig_row = _figure_row(run.rows)
    console = Console(stderr=True)
    total = len(run.rows) * len(run.episodes.indices)
    start = time.perf_counter()
    with Progress(
        "[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), console=console, disable=not progress, transient=True,
    ) as bar:  # fmt: skip
        task = bar.add_task("closed-loop episodes", total=total)
        summaries, kept = run_rows(
            run.rows,
            run.episodes,
            run.config,
            learned,
            oracle,
            on_episodes=lambda n: bar.advance(task, n),
            figure_row=fig_row if run.figure else None,
            workers=run.workers,
            spec=SourceSpec(run.cvae_dir, run.biaser_dir, futures, run.threads),
        )
    wall = time.perf_counter() - start
    config = {
        "rows": [r.to_dict() for r in run.rows],
        "episodes": run.episodes.to_dict(),
        "closed_loop": run.config.to_dict(),
        "cvae": checkpoint_fingerprint(run.cvae_dir),
        "biaser": checkpoint_fingerprint(run.biaser_dir),
        "futures": None if oracle is None else str(run.futures_path or run.episodes.futures_path),
        "threads": run.threads,
        "workers": run.workers,
        "wall_s": round(wall, 1),
    }
    paths = write_tables(run.out_dir, run.name, summaries, config)
    if run.figure and kept:
        from planning.closed_loop.plots import plot_episode

        paths.append(plot_episode(kept[0], fig_row, run.out_dir / f"{run.name}-episode.png"))
    console.print(markdown(summaries, families=False))
    console.print(f"{total} episodes in {wall:.1f} s")
    for p in paths:
        console.print(str(p))
    return summaries
