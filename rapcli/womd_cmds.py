"""Commands of the WOMD model area: `rap bench train`.

(`rap train cvae|biaser --preset womd-*` go through the registry, see rapcli/family_cmds.py.)
Each command converts its arguments and calls one library function; torch is imported inside.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rapcli.apps import bench_app
from rapcli.validate import at_most, out_file, positive, torch_device

MAX_BENCH_BATCH = 1024
"""Largest `rap bench train --batch-size`: 16x the presets' 64; with K1 = 256 that is 262144
samples in one forward pass, the bound `rap eval` keeps too."""


@bench_app.command("train")
def bench_train_cmd(
    data: Annotated[Path, typer.Option(help="Shard folder (the batch is its first samples).")],
    preset: Annotated[str, typer.Option(help="WOMD preset name or JSON path.")] = "womd-small",
    repeats: Annotated[int, typer.Option(help="Timed repetitions per stage (median).",
                                         callback=positive)] = 5,
    batch_size: Annotated[int | None, typer.Option(
        help=f"Default: the preset's; at most {MAX_BENCH_BATCH} (the biaser stage draws K1 "
             "samples of each scene).", callback=at_most(MAX_BENCH_BATCH))] = None,
    device: Annotated[str | None, typer.Option(help="Default: CUDA if available.",
                                               callback=torch_device)] = None,
    out: Annotated[Path | None, typer.Option(help="JSON file of the figures.",
                                             callback=out_file)] = None,
) -> None:
    """Training samples/s per stage and the biaser step against re-encoding per sample."""
    from models.womd.bench import bench_training, format_bench, write_bench
    from models.womd.presets import load_preset
    from preprocess.data.stream import DataSourceError

    try:
        resolved = load_preset(preset)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from exc
    if not data.exists():
        typer.secho(f"error: --data {data}: data folder not found", err=True,
                    fg=typer.colors.RED)
        raise typer.Exit(code=2)
    try:
        result = bench_training(resolved, data, repeats=repeats, device=device,
                                batch_size=batch_size)
    except (DataSourceError, ValueError) as exc:
        typer.secho(f"error: --data {data}: {exc}", err=True, fg=typer.colors.RED)
        raise typer.Exit(code=2) from exc
    typer.echo(format_bench(result))
    if out is not None:
        write_bench(result, out)
        typer.echo(f"wrote {out}")
