"""Commands of the risk / simulator / planner area: `rap sim ...`, `rap plan`, benchmarks, plots.

Heavy libraries (torch, matplotlib) are imported inside the command functions so that
`rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rapcli.apps import app, bench_app, plot_app, sim_app


@sim_app.command("generate")
def sim_generate(
    split: Annotated[
        list[str] | None,
        typer.Option("--split", help="Split(s) to generate: train, val, test (default: all)."),
    ] = None,
    cache_dir: Annotated[Path, typer.Option(help="Folder of the cached datasets.")] = Path(
        "runs/didactic/data"
    ),
    size: Annotated[
        int | None,
        typer.Option(help="Episodes per split (default: 100000 / 10000 / 30000)."),
    ] = None,
    pedestrian_speed_scale: Annotated[
        float,
        typer.Option(help="Factor on both pedestrian speeds (0.75 = the paper's test shift)."),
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


@app.command("plan")
def plan(
    rows: Annotated[
        str,
        typer.Option(
            help="Row set: table1 (the paper's 6 rows), oracle (simulator-model reference "
            "rows), all, sweep / oracle-sweep (cost vs --samples), none (only --row)."
        ),
    ] = "table1",
    row: Annotated[
        list[str] | None,
        typer.Option(
            "--row",
            help="Extra row 'predictor,samples,planner,sigma,scale', e.g. "
            "'rap,1,risk-neutral,0.95,0.75' (predictor: cvae, rap, oracle, oracle-prior).",
        ),
    ] = None,
    episodes: Annotated[int, typer.Option(help="Episodes per row (paper: 500).")] = 500,
    seed: Annotated[int, typer.Option(help="Seed of episodes, control samples, predictors.")] = 0,
    scene: Annotated[
        str, typer.Option(help="Evaluation scene: safer-fast (Table 1) or safer-slow.")
    ] = "safer-fast",
    samples: Annotated[
        list[int] | None, typer.Option("--samples", help="Sample counts of the sweep rows.")
    ] = None,
    sigma: Annotated[float, typer.Option(help="Risk level of the sweep rows.")] = 0.95,
    sweep_scale: Annotated[
        float, typer.Option(help="Pedestrian speed scale of the sweep rows.")
    ] = 1.0,
    cvae_dir: Annotated[
        Path | None, typer.Option(help="Trained CVAE run folder (for cvae / rap rows).")
    ] = None,
    biaser_dir: Annotated[
        Path | None, typer.Option(help="Trained biaser run folder (for rap rows).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("runs/didactic/plan"),
    name: Annotated[str, typer.Option(help="File stem of the outputs.")] = "table1",
    threads: Annotated[int, typer.Option(help="Torch CPU threads (1 on a shared machine).")] = 1,
    resample_predictions: Annotated[
        bool,
        typer.Option(help="Redraw predictions every CEM iteration for the current mean plan."),
    ] = False,
) -> None:
    """Run the planning evaluation (paper Table 1): CEM plans, ground-truth TTC cost, 95% CI."""
    from planning.cem import CEMConfig
    from planning.evaluate import PlanEvalConfig
    from planning.pipeline import RowSet, run_plan, select_rows
    from sim.scenes import EvalScene

    selected = select_rows(
        RowSet(rows), samples or [1, 2, 4, 8, 16, 32, 64], sigma, sweep_scale, row or []
    )
    config = PlanEvalConfig(
        n_episodes=episodes,
        seed=seed,
        scene=EvalScene(scene),
        cem=CEMConfig(resample_predictions=resample_predictions),
    )
    run_plan(selected, config, out, cvae_dir, biaser_dir, name, threads=threads)


@bench_app.command("planner")
def bench_planner(
    samples: Annotated[
        list[int] | None, typer.Option("--samples", help="Sample counts (first = baseline).")
    ] = None,
    repeats: Annotated[int, typer.Option(help="Timed solves per sample count.")] = 20,
    cvae_dir: Annotated[Path | None, typer.Option(help="Trained CVAE run folder.")] = None,
    biaser_dir: Annotated[
        Path | None, typer.Option(help="Trained biaser run folder (RAP is benchmarked).")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="JSON file of the timings.")] = None,
) -> None:
    """Median time of one CEM solve on one thread at 1, 4, 16, 64 samples, ratio to 1."""
    from planning.pipeline import run_bench

    run_bench(samples or [1, 4, 16, 64], repeats, out, cvae_dir, biaser_dir)


@plot_app.command("planner-cost")
def plot_planner_cost_cmd(
    results: Annotated[Path, typer.Argument(help="JSON written by `rap plan` (a sweep).")],
    out: Annotated[Path, typer.Option(help="PNG file.")] = Path("runs/didactic/planner-cost.png"),
) -> None:
    """TTC and tracking cost of the optimised plan vs number of samples, 95% CI ribbons."""
    from planning.plots import load_json, plot_planner_cost

    typer.echo(plot_planner_cost(load_json(results)["rows"], out))


@plot_app.command("planner-time")
def plot_planner_time_cmd(
    bench: Annotated[Path, typer.Argument(help="JSON written by `rap bench planner --out`.")],
    out: Annotated[Path, typer.Option(help="PNG file.")] = Path("runs/didactic/planner-time.png"),
) -> None:
    """Planner solve time vs number of prediction samples."""
    from planning.plots import load_json, plot_planner_time

    typer.echo(plot_planner_time(load_json(bench), out))


@plot_app.command("ttc-map")
def plot_ttc_map_cmd(
    out: Annotated[Path, typer.Option(help="PNG file.")] = Path("runs/didactic/ttc-map.png"),
    lambda_t: Annotated[float, typer.Option(help="Time bandwidth (paper figure: 0.2).")] = 0.2,
    lambda_d: Annotated[float, typer.Option(help="Distance bandwidth.")] = 2.0,
    agent_speed: Annotated[float, typer.Option(help="Speed of the second agent, m/s.")] = 2.0,
) -> None:
    """TTC cost map of a road scene: robot at 14 m/s, second agent with eight headings."""
    from models.cost import TTCCostConfig
    from planning.plots import plot_ttc_map

    config = TTCCostConfig(lambda_t=lambda_t, lambda_d=lambda_d)
    typer.echo(plot_ttc_map(out, config, agent_speed))
