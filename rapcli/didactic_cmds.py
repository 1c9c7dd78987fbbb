"""Commands of the didactic CVAE area: training, Table 3, the pipeline and its figures.

`rap train cvae|biaser`, `rap eval`, `rap didactic`, `rap plot travel-histogram|
risk-vs-samples|latent`.

Each command converts its arguments and calls one library function; torch and matplotlib
are imported inside the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rapcli.apps import app, plot_app, train_app

if TYPE_CHECKING:
    from models.didactic.config import DidacticPreset
    from models.didactic.table3 import Table3Row

PresetOpt = Annotated[
    str,
    typer.Option(help="Preset name (didactic, didactic-reference, didactic-tiny) or a JSON path."),
]
CvaeOpt = Annotated[Path, typer.Option(help="Folder written by `rap train cvae`.")]
BiaserOpt = Annotated[Path, typer.Option(help="Folder written by `rap train biaser`.")]
ProgressOpt = Annotated[bool, typer.Option(help="Show progress bars.")]


def _load(preset: str, **overrides: int | None) -> DidacticPreset:
    """Load a preset and apply ``section__field`` overrides that are not None."""
    import dataclasses

    from models.didactic.presets import load_preset

    try:
        resolved = load_preset(preset)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from exc
    for key, value in overrides.items():
        if value is None:
            continue
        section, name = key.split("__")
        sub = dataclasses.replace(getattr(resolved, section), **{name: value})
        resolved = dataclasses.replace(resolved, **{section: sub})
    return resolved


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


@train_app.command("cvae")
def train_cvae_cmd(
    out: Annotated[Path, typer.Option(help="Output folder (last.pt, best.pt, config.json, "
                                           "metrics.jsonl/csv).")],
    preset: PresetOpt = "didactic",
    resume: Annotated[bool, typer.Option(help="Continue OUT/last.pt (same config).")] = False,
    epochs: Annotated[int | None, typer.Option(help="Override cvae.epochs (e.g. to extend "
                                                    "a resumed run).")] = None,
    progress: ProgressOpt = True,
) -> None:
    """Train the didactic CVAE on the ELBO with the KL to the inferred prior (phase 1)."""
    from models.didactic.train_cvae import train_cvae
    from models.training.checkpoint import CheckpointError

    resolved = _load(preset, cvae__epochs=epochs)
    try:
        result = train_cvae(resolved, out, resume=resume, progress=progress)
    except CheckpointError as exc:
        _fail(exc)
    typer.echo(f"best epoch {result.best_epoch}: val minFDE {result.best_value:.4f} -> "
               f"{out / 'best.pt'}")


@train_app.command("biaser")
def train_biaser_cmd(
    cvae: CvaeOpt,
    out: Annotated[Path, typer.Option(help="Output folder of the biased encoder.")],
    preset: PresetOpt = "didactic",
    resume: Annotated[bool, typer.Option(help="Continue OUT/last.pt (same config).")] = False,
    epochs: Annotated[int | None, typer.Option(help="Override biaser.epochs.")] = None,
    progress: ProgressOpt = True,
) -> None:
    """Train the risk-biased encoder by Algorithm 1 on a frozen CVAE (phase 2)."""
    from models.didactic.train_biaser import train_biaser
    from models.training.checkpoint import CheckpointError

    resolved = _load(preset, biaser__epochs=epochs)
    try:
        result = train_biaser(resolved, cvae, out, resume=resume, progress=progress)
    except CheckpointError as exc:
        _fail(exc)
    typer.echo(f"best epoch {result.best_epoch}: val risk |error| {result.best_value:.4f} -> "
               f"{out / 'best.pt'}")


def _print_table(rows: list[Table3Row], resolved: DidacticPreset, title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    from models.didactic.table3 import _cells, header

    table = Table(title=title)
    for name in header(resolved):
        table.add_column(name)
    for row in rows:
        table.add_row(*_cells(row))
    Console().print(table)


@app.command("eval")
def eval_cmd(
    cvae: CvaeOpt,
    biaser: BiaserOpt,
    out: Annotated[Path, typer.Option(help="Output folder (table3.csv/json/md, config.json).")],
    sigma: Annotated[
        list[float] | None,
        typer.Option("--sigma", help="Risk levels of the RAP rows, space separated after one "
                                      "--sigma (e.g. --sigma 0 0.3 0.5 0.8 0.95 1)."),
    ] = None,
    more_sigmas: Annotated[list[float] | None, typer.Argument(hidden=True)] = None,
    preset: PresetOpt = "didactic",
    val_size: Annotated[int | None, typer.Option(help="Evaluate the first N validation "
                                                      "scenes only.")] = None,
    progress: ProgressOpt = True,
    data: Annotated[Path | None, typer.Option(help="WOMD shards: evaluate a womd pair "
                                                   "(Table 2) instead.")] = None,
    futures: Annotated[Path | None, typer.Option(help="WOMD: futures.parquet of `rap synth` "
                                                      "(truth columns).")] = None,
    reference_samples: Annotated[int, typer.Option(help="WOMD: unbiased samples of the "
                                                        "reference CVaR.")] = 256,
    plot: Annotated[bool, typer.Option(help="WOMD: also plot risk error vs samples.")] = False,
    batch_size: Annotated[int, typer.Option(help="WOMD: scenes per forward pass.")] = 32,
    seed: Annotated[int, typer.Option(help="WOMD: seed of the latent samples.")] = 0,
) -> None:
    """Table 3 (didactic) or, with --data, Table 2 on WOMD shards (rapcli/womd_eval_cmds.py)."""
    import dataclasses

    from models.didactic.table3 import run_table3
    from models.training.checkpoint import CheckpointError

    sigmas = list(sigma or []) + list(more_sigmas or [])
    if data is not None:
        from rapcli.womd_eval_cmds import womd_eval

        womd_eval(cvae, biaser, data, out, sigmas, reference_samples=reference_samples,
                  futures=futures, plot=plot, batch_size=batch_size, seed=seed,
                  progress=progress)
        return
    resolved = _load(preset, eval__val_size=val_size)
    if sigmas:
        try:
            resolved = dataclasses.replace(
                resolved, eval=dataclasses.replace(resolved.eval, sigmas=tuple(sigmas)))
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="--sigma") from exc
    try:
        rows, paths = run_table3(resolved, cvae, biaser, out, progress=progress)
    except CheckpointError as exc:
        _fail(exc)
    _print_table(rows, resolved, f"Table 3 ({rows[0].min_fde.n} validation scenes)")
    for path in paths:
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
    _print_table(rows, resolved, f"Table 3, preset {resolved.name}")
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
    from models.training.config_io import write_json_atomic

    write_json_atomic(out.with_suffix(".json"), numbers)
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
