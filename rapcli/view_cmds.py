"""`rap view`: serve the local web viewer of shards, scenes and risk-biased forecasts.

Gradio, torch and pyarrow are imported inside the command only (the `viewer` extra), so
`rap --help` stays fast and works without the extra installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rapcli.apps import app, bench_app
from rapcli.validate import at_most, positive


@app.command("view")
def view(
    shards: Annotated[Path, typer.Option(help="Folder of Parquet shards (rap preprocess --out).")],
    cvae: Annotated[
        list[Path] | None,
        typer.Option(help="`rap train cvae` folder; once per family (didactic, womd)."),
    ] = None,
    biaser: Annotated[
        list[Path] | None,
        typer.Option(help="`rap train biaser` folder of a --cvae family (sigma slider)."),
    ] = None,
    futures: Annotated[
        Path | None,
        typer.Option(help="futures.parquet of `rap synth generate --resample` (true CVaR)."),
    ] = None,
    port: Annotated[int, typer.Option(help="TCP port.")] = 7860,
    host: Annotated[
        str,
        typer.Option(help="Interface to bind; anything but 127.0.0.1 exposes the viewer "
                          "(a warning is printed)."),
    ] = "127.0.0.1",
) -> None:
    """Serve the viewer at http://HOST:PORT: didactic tab, WOMD tab, shard overview."""
    try:
        import gradio  # noqa: F401
    except ImportError:
        typer.echo("error: rap view needs the viewer extra: pip install 'rap-toolkit[viewer]'",
                   err=True)
        raise typer.Exit(2) from None
    from models.training.checkpoint import CheckpointError
    from viewer.app import ServeConfig, serve
    from viewer.sources import ViewerSources

    try:
        config = ServeConfig(host=host, port=port)
        sources = ViewerSources.from_options(shards, cvae or [], biaser or [], futures)
        serve(sources, config)
    except (ValueError, CheckpointError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


@bench_app.command("viewer")
def bench_viewer(
    shards: Annotated[Path, typer.Option(help="Folder of Parquet shards (rap preprocess --out).")],
    cvae: Annotated[
        list[Path] | None, typer.Option(help="`rap train cvae` folder; once per family.")
    ] = None,
    biaser: Annotated[
        list[Path] | None, typer.Option(help="`rap train biaser` folder of a --cvae family.")
    ] = None,
    samples: Annotated[int, typer.Option(help="Forecasts per panel (at most 4096).",
                                         callback=at_most(4096))] = 16,
    moves: Annotated[int, typer.Option(help="Sigma moves timed (median reported).",
                                       callback=positive)] = 10,
    threads: Annotated[int, typer.Option(help="torch intra-op threads.",
                                         callback=positive)] = 1,
) -> None:
    """Time a sigma-slider move of `rap view` beside one forecast call (and their ratio)."""
    import torch

    from models.training.checkpoint import CheckpointError
    from viewer.app import load_womd_forecaster
    from viewer.bench import bench_didactic, bench_womd, format_result
    from viewer.sources import DIDACTIC, WOMD, ViewerSources

    torch.set_num_threads(threads)
    try:
        sources = ViewerSources.from_options(shards, cvae or [], biaser or [])
        if sources.pair(DIDACTIC) is None and sources.pair(WOMD) is None:
            raise ValueError("--cvae: give a didactic and/or a WOMD training folder")
        if sources.pair(DIDACTIC) is not None:
            typer.echo(format_result(bench_didactic(sources, samples, moves)))
        if sources.pair(WOMD) is not None:
            forecaster, _ = load_womd_forecaster(sources)
            typer.echo(format_result(bench_womd(sources, forecaster, samples, moves)))
    except (ValueError, CheckpointError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
