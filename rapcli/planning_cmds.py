"""Commands of the planner area: `rap plan`, `rap plan-closed-loop`, benchmarks, plots.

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
from rapcli.apps import app, bench_app, exit_interrupted, plot_app

_SCENES = validate.enum_values("sim.scenes:EvalScene")


PLAN_KEPT = ("the tables are written only once every row has run, each file whole, so "
             "what OUT holds is an earlier run's; rerun to get this one's")


def _parse_row(text: str) -> Any:
    from planning.evaluate import EvalRow

    return EvalRow.parse(text)


def _library_error(option: str | None, exc: Exception) -> typer.Exit:
    """Print a library's complaint about a value on one line; the caller raises the Exit."""
    where = f"invalid value for {option}: " if option else ""
    typer.echo(f"error: {where}{exc}", err=True)
    return typer.Exit(2)


def _pair(cvae: Path | None, biaser: Path | None, cvae_dir: Path | None,
          biaser_dir: Path | None) -> tuple[Path | None, Path | None]:
    """Return the pair of `--cvae`/`--biaser` (or their old names); a biaser needs its CVAE."""
    cvae = validate.alias(cvae, cvae_dir, "--cvae", "--cvae-dir")
    biaser = validate.alias(biaser, biaser_dir, "--biaser", "--biaser-dir")
    if biaser is not None and cvae is None:
        raise typer.BadParameter("a biaser needs the CVAE it was trained on: give --cvae too",
                                 param_hint="--biaser")  # fmt: skip
    return cvae, biaser


# The names `rap eval`, `rap train biaser` and `rap plan-closed-loop` use; the old
# --cvae-dir / --biaser-dir stay accepted (hidden from the help).
_OldCvaeOpt = Annotated[Path | None, typer.Option("--cvae-dir", hidden=True,
                                                  callback=validate.run_dir)]
_OldBiaserOpt = Annotated[Path | None, typer.Option("--biaser-dir", hidden=True,
                                                    callback=validate.run_dir)]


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
    cvae: Annotated[
        Path | None,
        typer.Option(
            help="Trained CVAE run folder (for cvae / rap rows).", callback=validate.run_dir
        ),
    ] = None,
    biaser: Annotated[
        Path | None,
        typer.Option(help="Trained biaser run folder (for rap rows).", callback=validate.run_dir),
    ] = None,
    cvae_dir: _OldCvaeOpt = None,
    biaser_dir: _OldBiaserOpt = None,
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

    cvae, biaser = _pair(cvae, biaser, cvae_dir, biaser_dir)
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
        run_plan(selected, config, out, cvae, biaser, name, threads=threads)
    except KeyboardInterrupt:
        exit_interrupted(PLAN_KEPT)
    except CheckpointError as exc:
        raise _library_error(None, exc) from None
    except ValueError as exc:  # rows that need checkpoints not given
        raise _library_error(None, exc) from None


def _parse_loop_row(text: str) -> Any:
    from planning.closed_loop.episode import LoopRow

    return LoopRow.parse(text)


def _families(value: list[str] | None) -> list[str] | None:
    """Check family names against synth's (one line naming --families, exit 2)."""
    if value is None:
        return value
    from synth.families import FAMILIES

    for name in value:
        if name not in FAMILIES:
            raise typer.BadParameter(
                f"unknown family {name!r}; known: {', '.join(FAMILIES)}"
            )
    return value


def _synth_dir(value: Path | None) -> Path | None:
    """Check a `rap synth generate` folder (it holds synth_config.json)."""
    if value is None:
        return value
    if not value.is_dir():
        raise typer.BadParameter(f"{value}: no such folder")
    if not (value / "synth_config.json").is_file():
        raise typer.BadParameter(
            f"{value}: not a `rap synth generate` folder (no synth_config.json)"
        )
    return value


@app.command("plan-closed-loop")
def plan_closed_loop(
    scenes: Annotated[
        Path | None,
        typer.Option(
            help="A `rap synth generate` folder (synth_config.json, futures.parquet for the "
            "oracle rows); its first scenes are the episodes. Default: scenes of --seed.",
            callback=_synth_dir,
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Synth seed of the scenes without --scenes.")] = 0,
    start: Annotated[
        int, typer.Option(help="First scene index without --scenes.", min=0)
    ] = 20_000,
    episodes: Annotated[
        int, typer.Option(help="Episodes per row (the families mixed).", min=1)
    ] = 500,
    families: Annotated[
        list[str] | None,
        typer.Option(
            "--families", help="Only scenes of these families (repeat; default: all).",
            callback=_families,
        ),
    ] = None,
    cvae: Annotated[
        Path | None,
        typer.Option(help="Trained WOMD CVAE folder (cvae / rap rows).", callback=validate.run_dir),
    ] = None,
    biaser: Annotated[
        Path | None,
        typer.Option(help="Trained WOMD biaser folder (rap rows).", callback=validate.run_dir),
    ] = None,
    futures: Annotated[
        Path | None,
        typer.Option(
            help="futures.parquet of the scenes for the oracle rows (default: --scenes').",
            callback=validate.in_file,
        ),
    ] = None,
    rows: Annotated[
        str,
        typer.Option(
            help="table (unbiased risk-neutral and CVaR, RAP, oracle, route; nominal and "
            "shifted) or none (only --row).",
            callback=validate.enum_values("planning.modes:LoopRowSet"),
        ),
    ] = "table",
    row: Annotated[
        list[str] | None,
        typer.Option(
            "--row",
            help="Extra row 'predictor,samples,planner,sigma,behaviour', e.g. "
            "'rap,1,risk-neutral,0.95,shifted' (predictor cvae, rap, oracle, route; "
            "behaviour nominal or shifted).",
            callback=validate.parse_with(_parse_loop_row),
        ),
    ] = None,
    sigma: Annotated[
        float, typer.Option(help="Risk level of the table's rows.", min=0.0, max=1.0)
    ] = 0.95,
    samples: Annotated[
        list[int] | None,
        typer.Option("--samples", help="Sample counts of the table's rows (default 1, 16).",
                     callback=validate.positive),
    ] = None,
    batch: Annotated[int, typer.Option(help="Episodes run in lockstep.", min=1)] = 16,
    replan_every: Annotated[
        int, typer.Option(help="Steps (0.1 s) driven between two solves.", min=1)
    ] = 5,
    regap: Annotated[
        bool, typer.Option(help="Waiting agents re-check the gap at every replanning step.")
    ] = True,
    plan_seed: Annotated[int, typer.Option(help="Seed of the planner and the latents.")] = 0,
    out: Annotated[
        Path, typer.Option(help="Output folder.", callback=validate.out_dir)
    ] = Path("runs/closed-loop"),
    name: Annotated[str, typer.Option(help="File stem of the outputs.")] = "closed-loop",
    threads: Annotated[int, typer.Option(help="Torch CPU threads.", min=1)] = 1,
    figure: Annotated[bool, typer.Option(help="Write the episode figure.")] = True,
    progress: Annotated[bool, typer.Option(help="Show the progress bar.")] = True,
    workers: Annotated[
        int, typer.Option(help="Processes running the batches (same numbers for any).", min=1)
    ] = 1,
) -> None:
    """Closed-loop planning on synth scenes: Table 1's rows with reacting humans, 95% CIs."""
    from models.training.checkpoint import CheckpointError
    from planning.closed_loop.episode import ClosedLoopConfig
    from planning.closed_loop.run import ClosedLoopRun, run_closed_loop
    from planning.closed_loop.table import (
        default_rows,
        episodes_from_folder,
        episodes_from_seed,
    )

    if biaser is not None and cvae is None:
        raise typer.BadParameter("a biaser needs its CVAE: give --cvae too",
                                 param_hint="--biaser")  # fmt: skip
    selected = default_rows(sigma, samples or [1, 16]) if rows == "table" else []
    selected += [_parse_loop_row(r) for r in row or []]
    if not selected:
        raise typer.BadParameter("no rows: use --rows table or give --row", param_hint="--rows")
    try:
        if scenes is not None:
            chosen = episodes_from_folder(scenes, episodes, families)
        else:
            chosen = episodes_from_seed(seed, start, episodes, families)
        run = ClosedLoopRun(
            selected, chosen,
            ClosedLoopConfig(replan_every_steps=replan_every, regap=regap, batch_scenes=batch,
                             seed=plan_seed),
            out, name, cvae, biaser, futures, threads, figure, workers,
        )  # fmt: skip
        run_closed_loop(run, progress=progress)
    except KeyboardInterrupt:
        exit_interrupted(PLAN_KEPT)
    except CheckpointError as exc:
        raise _library_error(None, exc) from None
    except ValueError as exc:  # unknown family, missing futures, rows without a forecaster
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
    cvae: Annotated[
        Path | None, typer.Option(help="Trained CVAE run folder.", callback=validate.run_dir)
    ] = None,
    biaser: Annotated[
        Path | None,
        typer.Option(
            help="Trained biaser run folder (RAP is benchmarked).", callback=validate.run_dir
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="JSON file of the timings.", callback=validate.out_file)
    ] = None,
    cvae_dir: _OldCvaeOpt = None,
    biaser_dir: _OldBiaserOpt = None,
) -> None:
    """Median time of one CEM solve on one thread at 1, 4, 16, 64 samples, ratio to 1."""
    from models.training.checkpoint import CheckpointError
    from planning.pipeline import run_bench

    cvae, biaser = _pair(cvae, biaser, cvae_dir, biaser_dir)
    try:
        run_bench(samples or [1, 4, 16, 64], repeats, out, cvae, biaser)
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
