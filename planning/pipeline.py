"""Entry points behind `rap plan` and `rap bench planner`: build the predictors, run, report."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console

from planning.bench import benchmark_planner
from planning.cem import PlannerKind
from planning.evaluate import (
    ORACLE_ROWS,
    TABLE1_ROWS,
    EvalRow,
    PlanEvalConfig,
    PredictorKind,
    evaluate_rows,
    make_factory,
    summaries,
    sweep_rows,
)
from planning.modes import RowSet
from planning.predictor import OraclePredictor, Predictor
from planning.report import print_table, write_results
from rapio.atomic import atomic_write_json
from sim.scenes import scene_episodes


def select_rows(
    row_set: RowSet, samples: list[int], sigma: float, sweep_scale: float, extra: list[str]
) -> list[EvalRow]:
    """Rows of a named set plus rows given as text ('predictor,samples,planner,sigma,scale')."""
    row_set = RowSet(row_set)
    if row_set is RowSet.TABLE1:
        rows = list(TABLE1_ROWS)
    elif row_set is RowSet.ORACLE:
        rows = list(ORACLE_ROWS)
    elif row_set is RowSet.ALL:
        rows = list(TABLE1_ROWS) + list(ORACLE_ROWS)
    elif row_set is RowSet.SWEEP:
        rows = sweep_rows(samples, sigma, sweep_scale)
    elif row_set is RowSet.ORACLE_SWEEP:
        rows = []
        for n in samples:
            rows.append(
                EvalRow(PredictorKind.ORACLE_PRIOR, n, PlannerKind.RISK_NEUTRAL, None, sweep_scale)
            )
            rows.append(
                EvalRow(
                    PredictorKind.ORACLE_PRIOR, n, PlannerKind.RISK_SENSITIVE, sigma, sweep_scale
                )
            )
    elif row_set is RowSet.NONE:
        rows = []
    else:
        raise ValueError(f"row_set: unknown row set {row_set!r}")
    rows += [EvalRow.parse(text) for text in extra]
    if not rows:
        raise ValueError("no rows to evaluate: choose --rows or give --row")
    return rows


def checkpoint_fingerprint(run_dir: Path | None) -> dict[str, Any] | None:
    """sha256 (12 hex) and modification time of every `*.pt` of a run folder.

    Saved with the results so that a table can be traced to the exact checkpoints (a run
    folder may be retrained in place).
    """
    if run_dir is None:
        return None
    import datetime
    import hashlib

    out: dict[str, Any] = {"dir": str(run_dir)}
    for path in sorted(Path(run_dir).glob("*.pt")):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
        mtime = datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.timezone.utc)
        out[path.name] = {"sha256": digest, "mtime_utc": mtime.isoformat(timespec="seconds")}
    return out


def learned_loader(
    cvae_dir: Path | None, biaser_dir: Path | None
) -> Callable[[int], Predictor] | None:
    """Loader of the trained predictor (read now, once; re-seeded per row), or None."""
    if cvae_dir is None:
        return None
    from models.didactic.predictor import CVAEPredictor

    base = CVAEPredictor.from_checkpoints(cvae_dir, biaser_dir)

    def build(seed: int) -> Predictor:
        return CVAEPredictor(base.cvae, base.biaser, seed=seed)

    return build


def run_plan(
    rows: list[EvalRow],
    config: PlanEvalConfig,
    out_dir: Path,
    cvae_dir: Path | None = None,
    biaser_dir: Path | None = None,
    name: str = "table1",
    console: Console | None = None,
    threads: int = 1,
) -> list[dict[str, Any]]:
    """Evaluate rows, print the table and write CSV / JSON / Markdown + resolved config.

    Args:
        rows: configurations to run.
        config: evaluation settings.
        out_dir: output folder.
        cvae_dir: trained CVAE run folder (CVAE / RAP rows).
        biaser_dir: trained biaser run folder (RAP rows).
        name: file stem of the outputs.
        console: rich console for the table.
        threads: torch intra-op threads during the evaluation (restored afterwards).

    Returns:
        Row summaries.
    """
    needs_learned = any(r.predictor in (PredictorKind.CVAE, PredictorKind.RAP) for r in rows)
    if needs_learned and cvae_dir is None:
        raise ValueError("rows with cvae / rap predictors need --cvae (and --biaser)")
    if any(r.predictor is PredictorKind.RAP for r in rows) and biaser_dir is None:
        raise ValueError("rows with the rap predictor need --biaser")
    # Fingerprint before loading: the files the predictor reads are the ones recorded.
    fingerprint_cvae = checkpoint_fingerprint(cvae_dir)
    fingerprint_biaser = checkpoint_fingerprint(biaser_dir)
    factory = make_factory(learned_loader(cvae_dir, biaser_dir))
    import torch

    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        results = evaluate_rows(rows, config, factory, progress=True)
    finally:
        torch.set_num_threads(previous_threads)
    rows_out = summaries(results)
    resolved = {
        "eval": config.to_dict(),
        "rows": [r.to_dict() for r in rows],
        "cvae_checkpoints": fingerprint_cvae,
        "biaser_checkpoints": fingerprint_biaser,
        "threads": threads,
    }
    title = (
        f"Ground-truth TTC cost of the optimised plan, {config.n_episodes} episodes, "
        f"scene {config.scene.value}"
    )
    print_table(rows_out, title, console)
    write_results(out_dir, name, rows_out, resolved, title)
    return rows_out


def run_bench(
    sample_counts: list[int],
    repeats: int,
    out: Path | None,
    cvae_dir: Path | None = None,
    biaser_dir: Path | None = None,
    sigma: float = 0.95,
    seed: int = 0,
    console: Console | None = None,
) -> dict[str, Any]:
    """Benchmark one-episode solves, print the table with ratios, optionally write JSON.

    RAP + risk-neutral CEM if checkpoints are given, else the oracle + risk-neutral CEM.
    """
    config = PlanEvalConfig(n_episodes=2, seed=seed)
    episode = scene_episodes(config.scene, 1, seed, config.sim)
    loader = learned_loader(cvae_dir, biaser_dir)
    predictor: Predictor
    if loader is not None and biaser_dir is not None:
        predictor, predictor_sigma, label = loader(seed), sigma, f"RAP (sigma {sigma:g})"
    else:
        predictor = OraclePredictor.for_episodes(episode, config.sim, seed=seed)
        predictor_sigma, label = None, "oracle (no checkpoints given)"
    result = benchmark_planner(
        predictor,
        episode,
        sample_counts,
        repeats,
        PlannerKind.RISK_NEUTRAL,
        None,
        predictor_sigma,
    )
    result["predictor"] = label
    from rich.table import Table

    table = Table(title=f"CEM solve, one episode, {result['threads']} thread, {label}")
    for h in ("samples", "median ms", "min ms", "ratio to 1st", "ms / sample"):
        table.add_column(h, justify="right")
    for r in result["rows"]:
        table.add_row(
            str(r["n_samples"]),
            f"{r['median_ms']:.2f}",
            f"{r['min_ms']:.2f}",
            f"{r['ratio_to_first']:.2f}",
            f"{r['ms_per_sample']:.2f}",
        )
    fit = result["linear_fit"]
    (console or Console()).print(table)
    (console or Console()).print(
        f"linear fit: {fit['intercept_ms']:.2f} ms + {fit['slope_ms_per_sample']:.3f} ms x "
        f"samples (R^2 {fit['r2']:.4f})"
    )
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out, result)
    return result
