"""Commands of the didactic CVAE area: training, Table 3, the pipeline and its figures.

`rap train cvae|biaser`, `rap eval`, `rap didactic`, `rap plot travel-histogram|
risk-vs-samples|latent`.

Each command converts its arguments and calls one library function; torch and matplotlib
are imported inside the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rapcli.apps import app, plot_app, train_app  # noqa: F401  (plot_app: figures below)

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
) -> None:
    """Table 3: minFDE(16), FDE(1), risk error(4) and |error|(4) on the validation set."""
    import dataclasses

    from models.didactic.table3 import run_table3
    from models.training.checkpoint import CheckpointError

    resolved = _load(preset, eval__val_size=val_size)
    sigmas = list(sigma or []) + list(more_sigmas or [])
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
    """Run the whole didactic pipeline: data, CVAE, biaser, Table 3 (timed per step)."""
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
