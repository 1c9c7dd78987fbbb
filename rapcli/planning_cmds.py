"""Commands of the risk / simulator / planner area: `rap sim ...`, `rap plan`, benchmarks, plots.

Heavy libraries (torch, matplotlib) are imported inside the command functions so that
`rap --help` stays fast. Option values are checked by `rapcli.validate` callbacks before
the command body runs: a wrong value ends in one line naming the option, exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from planning.modes import RowSet  # torch-free module: cheap at start-up
from rapcli import validate
from rapcli.apps import app, bench_app, plot_app, sim_app

_SCENES = validate.enum_values("sim.scenes:EvalScene")


def _parse_row(text: str) -> Any:
    from planning.evaluate import EvalRow

    return EvalRow.parse(text)


def _library_error(option: str | None, exc: Exception) -> typer.Exit:
    """Print a library's complaint about a value on one line; the caller raises the Exit."""
    where = f"invalid value for {option}: " if option else ""
    typer.echo(f"error: {where}{exc}", err=True)
    return typer.Exit(2)


@sim_app.command("generate")
def sim_generate(
    split: Annotated[
        list[str] | None,
        typer.Option(
            "--split", help="Split(s) to generate: train, val, test (default: all).",
            callback=validate.enum_values("sim.dataset:Split"),
        ),
    ] = None,
    cache_dir: Annotated[
        Path, typer.Option(help="Folder of the cached datasets.", callback=validate.out_dir)
    ] = Path("runs/didactic/data"),
    size: Annotated[
        int | None,
        typer.Option(
            help="Episodes per split (default: 100000 / 10000 / 30000).", callback=validate.positive
        ),
    ] = None,
    pedestrian_speed_scale: Annotated[
        float,
        typer.Option(
            help="Factor on both pedestrian speeds (0.75 = the paper's test shift).",
            callback=validate.positive_float,
        ),
    ] = 1.0,
) -> None:
    """Generate the seeded didactic datasets once and store them (reused afterwards)."""
    import time

    from rich.console import Console

    from sim.config import SimConfig
    from sim.dataset import Split, generate_splits

    console = Console()
    splits = [Split(s) for s in split] if split else list(Split)
    config = SimConfig(pedestrian_speed_scale=pedestrian_speed_scale)
    start = time.perf_counter()
    with console.status("generating didactic datasets..."):
        paths = generate_splits(splits, config, cache_dir, size)
    for s, path in paths.items():
        console.print(f"{s.value}: {path}")
    console.print(
        f"done in {time.perf_counter() - start:.1f} s (config hash {config.config_hash()})"
    )


def _needs_cvae(cvae_dir: Path | None, biaser_dir: Path | None) -> None:
    if biaser_dir is not None and cvae_dir is None:
        raise typer.BadParameter(
            "a biaser needs the CVAE it was trained on: give --cvae-dir too",
            param_hint="--biaser-dir",
        )


@app.command("plan")
def plan(
    rows: Annotated[
        RowSet,
        typer.Option(
            help="Row set: table1 (the paper's 6 rows), oracle (simulator-model reference "
            "rows), all, sweep / oracle-sweep (cost vs --samples), none (only --row)."
        ),
    ] = RowSet.TABLE1,
    row: Annotated[
        list[str] | None,
        typer.Option(
            "--row",
            help="Extra row 'predictor,samples,planner,sigma,scale', e.g. "
            "'rap,1,risk-neutral,0.95,0.75' (predictor: cvae, rap, oracle, oracle-prior).",
            callback=validate.parse_with(_parse_row),
        ),
    ] = None,
    episodes: Annotated[int, typer.Option(help="Episodes per row (paper: 500).", min=2)] = 500,
    seed: Annotated[int, typer.Option(help="Seed of episodes, control samples, predictors.")] = 0,
    scene: Annotated[
        str,
        typer.Option(
            help="Evaluation scene: safer-fast (Table 1) or safer-slow.", callback=_SCENES
        ),
    ] = "safer-fast",
    samples: Annotated[
        list[int] | None,
        typer.Option(
            "--samples", help="Sample counts of the sweep rows.", callback=validate.positive
        ),
    ] = None,
    sigma: Annotated[
        float, typer.Option(help="Risk level of the sweep rows.", min=0.0, max=1.0)
    ] = 0.95,
    sweep_scale: Annotated[
        float,
        typer.Option(
            help="Pedestrian speed scale of the sweep rows.", callback=validate.positive_float
        ),
    ] = 1.0,
    cvae_dir: Annotated[
        Path | None,
        typer.Option(
            help="Trained CVAE run folder (for cvae / rap rows).", callback=validate.run_dir
        ),
    ] = None,
    biaser_dir: Annotated[
        Path | None,
        typer.Option(help="Trained biaser run folder (for rap rows).", callback=validate.run_dir),
    ] = None,
    out: Annotated[
        Path, typer.Option(help="Output folder.", callback=validate.out_dir)
    ] = Path("runs/didactic/plan"),
    name: Annotated[str, typer.Option(help="File stem of the outputs.")] = "table1",
    threads: Annotated[
        int, typer.Option(help="Torch CPU threads (1 on a shared machine).", min=1)
    ] = 1,
    resample_predictions: Annotated[
        bool,
        typer.Option(help="Redraw predictions every CEM iteration for the current mean plan."),
    ] = False,
) -> None:
    """Run the planning evaluation (paper Table 1): CEM plans, ground-truth TTC cost, 95% CI."""
    from models.training.checkpoint import CheckpointError
    from planning.cem import CEMConfig
    from planning.evaluate import PlanEvalConfig
    from planning.pipeline import run_plan, select_rows
    from sim.scenes import EvalScene

    _needs_cvae(cvae_dir, biaser_dir)
    try:
        selected = select_rows(
            rows, samples or [1, 2, 4, 8, 16, 32, 64], sigma, sweep_scale, row or []
        )
    except ValueError as exc:
        raise _library_error("--rows / --row", exc) from None
    config = PlanEvalConfig(
        n_episodes=episodes,
        seed=seed,
        scene=EvalScene(scene),
        cem=CEMConfig(resample_predictions=resample_predictions),
    )
    try:
        run_plan(selected, config, out, cvae_dir, biaser_dir, name, threads=threads)
    except CheckpointError as exc:
        raise _library_error(None, exc) from None
    except ValueError as exc:  # rows that need checkpoints not given
        raise _library_error(None, exc) from None


@bench_app.command("planner")
def bench_planner(
    samples: Annotated[
        list[int] | None,
        typer.Option(
            "--samples", help="Sample counts (first = baseline).", callback=validate.positive
        ),
    ] = None,
    repeats: Annotated[int, typer.Option(help="Timed solves per sample count.", min=1)] = 20,
    cvae_dir: Annotated[
        Path | None, typer.Option(help="Trained CVAE run folder.", callback=validate.run_dir)
    ] = None,
    biaser_dir: Annotated[
        Path | None,
        typer.Option(
            help="Trained biaser run folder (RAP is benchmarked).", callback=validate.run_dir
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="JSON file of the timings.", callback=validate.out_file)
    ] = None,
) -> None:
    """Median time of one CEM solve on one thread at 1, 4, 16, 64 samples, ratio to 1."""
    from models.training.checkpoint import CheckpointError
    from planning.pipeline import run_bench

    _needs_cvae(cvae_dir, biaser_dir)
    try:
        run_bench(samples or [1, 4, 16, 64], repeats, out, cvae_dir, biaser_dir)
    except CheckpointError as exc:
        raise _library_error(None, exc) from None


def _load_results(path: Path) -> Any:
    from planning.plots import load_json

    try:
        return load_json(path)
    except ValueError as exc:
        raise _library_error(None, exc) from None


@plot_app.command("planner-cost")
def plot_planner_cost_cmd(
    results: Annotated[
        Path,
        typer.Argument(help="JSON written by `rap plan` (a sweep).", callback=validate.in_file),
    ],
    out: Annotated[
        Path, typer.Option(help="PNG file.", callback=validate.out_file)
    ] = Path("runs/didactic/planner-cost.png"),
) -> None:
    """TTC and tracking cost of the optimised plan vs number of samples, 95% CI ribbons."""
    from planning.plots import plot_planner_cost

    payload = _load_results(results)
    if not isinstance(payload, dict) or "rows" not in payload:
        raise typer.BadParameter(f"{results}: no 'rows' (not written by `rap plan`)",
                                 param_hint="RESULTS")  # fmt: skip
    typer.echo(plot_planner_cost(payload["rows"], out))


@plot_app.command("planner-time")
def plot_planner_time_cmd(
    bench: Annotated[
        Path,
        typer.Argument(
            help="JSON written by `rap bench planner --out`.", callback=validate.in_file
        ),
    ],
    out: Annotated[
        Path, typer.Option(help="PNG file.", callback=validate.out_file)
    ] = Path("runs/didactic/planner-time.png"),
) -> None:
    """Planner solve time vs number of prediction samples."""
    from planning.plots import plot_planner_time

    payload = _load_results(bench)
    if not isinstance(payload, dict) or "rows" not in payload:
        raise typer.BadParameter(f"{bench}: no 'rows' (not written by `rap bench planner`)",
                                 param_hint="BENCH")  # fmt: skip
    typer.echo(plot_planner_time(payload, out))


@plot_app.command("ttc-map")
def plot_ttc_map_cmd(
    out: Annotated[
        Path, typer.Option(help="PNG file.", callback=validate.out_file)
    ] = Path("runs/didactic/ttc-map.png"),
    lambda_t: Annotated[
        float,
        typer.Option(help="Time bandwidth (paper figure: 0.2).", callback=validate.positive_float),
    ] = 0.2,
    lambda_d: Annotated[
        float, typer.Option(help="Distance bandwidth.", callback=validate.positive_float)
    ] = 2.0,
    agent_speed: Annotated[
        float, typer.Option(help="Speed of the second agent, m/s.", min=0.0)
    ] = 2.0,
) -> None:
    """TTC cost map of a road scene: robot at 14 m/s, second agent with eight headings."""
    from models.cost import TTCCostConfig
    from planning.plots import plot_ttc_map

    config = TTCCostConfig(lambda_t=lambda_t, lambda_d=lambda_d)
    typer.echo(plot_ttc_map(out, config, agent_speed))
