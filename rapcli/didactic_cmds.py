"""Commands of the forecaster area: training, evaluation, the didactic pipeline, its figures.

`rap train cvae|biaser` and `rap eval` work for every model family: the preset names its
family and :mod:`models.registry` hands the request to that family. `rap didactic` and
`rap plot travel-histogram|risk-vs-samples|latent` are the didactic family's own.

Each command converts its arguments and calls one library function; torch and matplotlib
are imported inside the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rapcli.apps import EVAL_KEPT, app, exit_interrupted, is_main_process, plot_app, train_app

if TYPE_CHECKING:
    from models.didactic.config import DidacticPreset

PresetOpt = Annotated[
    str,
    typer.Option(help="Preset name (e.g. didactic, didactic-tiny; its file names the model "
                      "family) or a JSON path."),
]
CvaeOpt = Annotated[Path, typer.Option(help="Folder written by `rap train cvae`.")]
BiaserOpt = Annotated[Path, typer.Option(help="Folder written by `rap train biaser`.")]
ProgressOpt = Annotated[bool, typer.Option(help="Show progress bars.")]
DataOpt = Annotated[Path | None, typer.Option(help="Training data (a shard folder; families "
                                                   "with their own data refuse it).")]
ValDataOpt = Annotated[Path | None, typer.Option(help="Validation data (a shard folder).")]
ResumeOpt = Annotated[bool, typer.Option(help="Continue OUT/last.pt (same config).")]


def _load_any(preset: str) -> Any:
    """Load a preset of any family through the registry (one-line error on --preset)."""
    from models.registry import load_preset

    try:
        return load_preset(preset)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from exc


def _load(preset: str) -> DidacticPreset:
    """Load a didactic preset (commands that only the didactic family has)."""
    from models.didactic.presets import load_preset

    try:
        return load_preset(preset)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from exc


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


def _training_kept(out: Path) -> str:
    """Say what an interrupted training run leaves in OUT (checkpoints are atomic)."""
    from models.training.checkpoint import LAST_NAME

    last = out / LAST_NAME
    if last.is_file():
        return f"{last} holds the last finished epoch; add --resume to continue from it"
    return f"no epoch finished, so {out} holds no checkpoint"


def _run(call: Callable[[], Any], kept: Callable[[], str] | None = None) -> Any:
    """Run a family entry point; option and checkpoint errors become one line, exit 2.

    `kept` says, after Ctrl-C, what the interrupted call left behind (exit 130).
    """
    from models.registry import OptionError
    from models.training.checkpoint import CheckpointError

    try:
        return call()
    except KeyboardInterrupt:
        exit_interrupted(kept() if kept is not None else "nothing was written")
    except OptionError as exc:
        raise typer.BadParameter(str(exc), param_hint=exc.option) from exc
    except CheckpointError as exc:
        _fail(exc)


def _echo_training(summary: Any) -> None:
    # under torchrun rank 0 alone: the others may end before it has written the checkpoint
    if not is_main_process():
        return
    typer.echo(f"best epoch {summary.best_epoch}: {summary.metric} {summary.value:.4f} -> "
               f"{summary.checkpoint}")


@train_app.command("cvae")
def train_cvae_cmd(
    out: Annotated[Path, typer.Option(help="Output folder (last.pt, best.pt, config.json, "
                                           "metrics.jsonl/csv).")],
    preset: PresetOpt = "didactic",
    resume: ResumeOpt = False,
    epochs: Annotated[int | None, typer.Option(help="Override the CVAE epochs (e.g. to "
                                                    "extend a resumed run).")] = None,
    data: DataOpt = None,
    val_data: ValDataOpt = None,
    progress: ProgressOpt = True,
) -> None:
    """Train the CVAE on the ELBO with the KL to the inferred prior (phase 1)."""
    from models.registry import TrainCVAERequest, family_of

    resolved = _load_any(preset)
    request = TrainCVAERequest(out=out, resume=resume, epochs=epochs, data=data,
                               val_data=val_data, progress=progress)
    _echo_training(_run(lambda: family_of(resolved).train_cvae(resolved, request),
                        kept=lambda: _training_kept(out)))


@train_app.command("biaser")
def train_biaser_cmd(
    cvae: CvaeOpt,
    out: Annotated[Path, typer.Option(help="Output folder of the biased encoder.")],
    preset: PresetOpt = "didactic",
    resume: ResumeOpt = False,
    epochs: Annotated[int | None, typer.Option(help="Override the biaser epochs.")] = None,
    data: DataOpt = None,
    val_data: ValDataOpt = None,
    condition_on_ego_plan: Annotated[bool | None, typer.Option(
        help="Condition the biased encoder on the ego's future plan, or not (WOMD; default: "
             "the preset's biaser.condition_on_ego_plan).", show_default=False)] = None,
    progress: ProgressOpt = True,
) -> None:
    """Train the risk-biased encoder by Algorithm 1 on a frozen CVAE (phase 2)."""
    from models.registry import TrainBiaserRequest, family_of

    resolved = _load_any(preset)
    request = TrainBiaserRequest(cvae=cvae, out=out, resume=resume, epochs=epochs, data=data,
                                 val_data=val_data, condition_on_ego_plan=condition_on_ego_plan,
                                 progress=progress)
    _echo_training(_run(lambda: family_of(resolved).train_biaser(resolved, request),
                        kept=lambda: _training_kept(out)))


def _print_table(title: str, columns: list[str], rows: list[list[str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for name in columns:
        table.add_column(name)
    for row in rows:
        table.add_row(*row)
    Console().print(table)


_EVAL_PRESET = "didactic"


@app.command("eval")
def eval_cmd(
    cvae: CvaeOpt,
    biaser: BiaserOpt,
    out: Annotated[Path, typer.Option(help="Output folder (table CSV/JSON/Markdown, "
                                           "config.json).")],
    sigma: Annotated[
        list[float] | None,
        typer.Option("--sigma", help="Risk levels of the RAP rows, space separated after one "
                                      "--sigma (e.g. --sigma 0 0.3 0.5 0.8 0.95 1)."),
    ] = None,
    more_sigmas: Annotated[list[float] | None, typer.Argument(hidden=True)] = None,
    preset: PresetOpt = _EVAL_PRESET,
    data: Annotated[Path | None, typer.Option(help="Evaluation data (a shard folder; without "
                                                   "--preset: a womd pair, Table 2).")] = None,
    val_size: Annotated[int | None, typer.Option(help="Evaluate the first N validation "
                                                      "scenes only.")] = None,
    reference_samples: Annotated[int | None, typer.Option(
        help="Unbiased samples of the reference risk (default: the preset's).")] = None,
    futures: Annotated[Path | None, typer.Option(
        help="Re-simulated true futures (`rap synth`), for the columns against truth.")] = None,
    plot: Annotated[bool, typer.Option(help="Also draw risk error vs number of "
                                            "samples.")] = False,
    progress: ProgressOpt = True,
    batch_size: Annotated[int, typer.Option(help="WOMD: scenes per forward pass.")] = 32,
    seed: Annotated[int, typer.Option(help="WOMD: seed of the latent samples.")] = 0,
) -> None:
    """Write the results table (Table 3 didactic, Table 2 WOMD) of a trained CVAE and biaser."""
    from models.registry import EvalRequest, family_of

    sigmas = tuple(list(sigma or []) + list(more_sigmas or []))
    if data is not None and preset == _EVAL_PRESET:
        # WOMD shards and no preset named: the womd pair's checkpoints carry their config,
        # Table 2 needs no preset (rapcli/womd_eval_cmds.py).
        from rapcli.womd_eval_cmds import womd_eval

        womd_eval(cvae, biaser, data, out, list(sigmas), reference_samples=reference_samples,
                  futures=futures, plot=plot, batch_size=batch_size, seed=seed,
                  progress=progress)
        return
    resolved = _load_any(preset)
    request = EvalRequest(cvae=cvae, biaser=biaser, out=out, sigmas=sigmas, data=data,
                          val_size=val_size, reference_samples=reference_samples,
                          futures=futures, plot=plot, progress=progress)
    summary = _run(lambda: family_of(resolved).evaluate(resolved, request),
                   kept=lambda: EVAL_KEPT)
    _print_table(summary.title, summary.columns, summary.rows)
    for path in summary.paths:
        typer.echo(f"wrote {path}")


@app.command("didactic")
def didactic_cmd(
    out: Annotated[Path, typer.Option(help="Output folder (cvae/, biaser/, eval/, "
                                           "timings.json).")],
    preset: PresetOpt = "didactic-tiny",
    progress: ProgressOpt = True,
) -> None:
    """Run the whole didactic pipeline: data, CVAE, biaser, Table 3 (timed per step).

    Re-running into the same OUT resumes/keeps the finished training phases (same config
    required), so the command can be repeated.
    """
    from models.didactic.pipeline import run_pipeline
    from models.training.checkpoint import CheckpointError

    resolved = _load(preset)
    try:
        rows, timings = run_pipeline(resolved, out, progress=progress)
    except CheckpointError as exc:
        _fail(exc)
    from models.didactic.table3 import cells, header

    _print_table(f"Table 3, preset {resolved.name}", header(resolved), [cells(r) for r in rows])
    typer.echo("timings (s): " + ", ".join(f"{k}={v}" for k, v in timings.items()
                                           if k.endswith("_s")))


def _figure_inputs(preset: str, cvae: Path, biaser: Path) -> tuple[Any, Any, Any, Any]:
    """Load the preset, both models and the TTC cost config for a figure command."""
    import torch

    from models.didactic.checkpoints import load_biaser, load_cvae
    from models.didactic.train_biaser import cost_config_of
    from models.training.checkpoint import CheckpointError

    resolved = _load(preset)
    torch.set_num_threads(resolved.torch_threads)
    try:
        cvae_model, _, _ = load_cvae(cvae, expect_model=resolved.model)
        biaser_model, _, _ = load_biaser(biaser, expect_model=resolved.model)
    except CheckpointError as exc:
        _fail(exc)
    return resolved, cvae_model, biaser_model, cost_config_of(resolved)


def _write_numbers(out: Path, numbers: dict[str, Any]) -> None:
    from models.training.config_io import to_jsonable
    from rapio.atomic import atomic_write_json

    atomic_write_json(out.with_suffix(".json"), to_jsonable(numbers))
    typer.echo(f"wrote {out} and {out.with_suffix('.json')}")


OutPng = Annotated[Path, typer.Option(help="PNG to write (the plotted numbers go beside it "
                                           "as .json).")]


@plot_app.command("travel-histogram")
def plot_travel_histogram_cmd(
    cvae: CvaeOpt, biaser: BiaserOpt, out: OutPng, preset: PresetOpt = "didactic",
    scene: Annotated[str, typer.Option(help="safer-slow (the paper's figure) or "
                                            "safer-fast.")] = "safer-slow",
    sigma: Annotated[float, typer.Option(help="Risk level of the biased panel.")] = 0.95,
    samples: Annotated[int, typer.Option(help="Episodes / forecasts per panel.")] = 4000,
    seed: Annotated[int, typer.Option(help="Seed of episodes and samples.")] = 0,
) -> None:
    """Travel-distance histograms coloured by mean TTC cost: truth, unbiased, biased."""
    from models.didactic.figures import plot_travel_histogram

    _, cvae_m, biaser_m, cost = _figure_inputs(preset, cvae, biaser)
    _write_numbers(out, plot_travel_histogram(cvae_m, biaser_m, out, cost, scene, sigma,
                                              samples, seed))


@plot_app.command("risk-vs-samples")
def plot_risk_vs_samples_cmd(
    cvae: CvaeOpt, biaser: BiaserOpt, out: OutPng, preset: PresetOpt = "didactic",
    scenes: Annotated[int, typer.Option(help="First N validation scenes.")] = 1000,
    max_samples: Annotated[int, typer.Option(help="Largest number of samples.")] = 256,
    reference_samples: Annotated[int, typer.Option(help="Unbiased samples of the "
                                                        "reference CVaR.")] = 4096,
    seed: Annotated[int, typer.Option(help="Seed of all samples.")] = 0,
) -> None:
    """Risk-estimation error vs number of samples (1..256), biased vs Monte-Carlo CVaR."""
    from models.didactic.data import head, load_splits
    from models.didactic.figures import plot_risk_vs_samples

    resolved, cvae_m, biaser_m, cost = _figure_inputs(preset, cvae, biaser)
    _, val = load_splits(resolved.data)
    numbers = plot_risk_vs_samples(cvae_m, biaser_m, head(val, scenes), out, cost,
                                   max_samples=max_samples,
                                   reference_samples=reference_samples, seed=seed)
    _write_numbers(out, numbers)


@plot_app.command("latent")
def plot_latent_cmd(
    cvae: CvaeOpt, biaser: BiaserOpt, out: OutPng, preset: PresetOpt = "didactic",
    scene: Annotated[str, typer.Option(help="safer-slow or safer-fast.")] = "safer-slow",
    seed: Annotated[int, typer.Option(help="Seed of the scene's episode.")] = 0,
) -> None:
    """2-D latent map of the decoded forecast's cost, biased distributions as ellipses."""
    from models.didactic.figures import plot_latent

    _, cvae_m, biaser_m, cost = _figure_inputs(preset, cvae, biaser)
    _write_numbers(out, plot_latent(cvae_m, biaser_m, out, cost, scene, seed=seed))
