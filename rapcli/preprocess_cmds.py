"""Commands `rap preprocess`, `rap inspect`, `rap plot scene`, `rap bench preprocess`.

Each command converts its arguments and calls one library function; pyarrow, matplotlib and
the decoders are imported inside the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from preprocess.config import FormatChoice, OnError, PairMode  # stdlib-only: cheap at start-up
from rapcli import validate
from rapcli.apps import app, bench_app, plot_app

_PREPROCESS_HELP = (
    "Convert WOMD TFRecords (Scenario or tf.Example) into one Parquet sample shard per file. "
    "A complete shard (same schema version and config hash) is kept on a re-run; shards are "
    "written to a temporary name and renamed when whole; DIR/manifest.json sums up counts, "
    "skip reasons, errors and timings. Exit code 1 when any file failed."
)

_ON_ERROR_HELP = (
    "What a bad record (not WOMD, NaN coordinates) does. 'fail' (default): its file fails as a "
    "whole - no shard, the error with file, record and byte offset in the summary and the "
    "manifest, exit code 1 - while the other files go on; nothing is dropped silently and a "
    "re-run redoes only that file. 'skip': the record is skipped and counted, the rest of the "
    "file is written. A broken framing (truncated file, CRC mismatch) fails the file either way."
)


def _parse_shard(spec: str) -> tuple[int, int]:
    try:
        i, n = (int(p) for p in spec.split("/"))
    except ValueError:
        raise typer.BadParameter(f"--shard must look like i/n (e.g. 0/4), got {spec!r}") from None
    if n < 1 or not 0 <= i < n:
        raise typer.BadParameter(f"--shard {spec}: need 0 <= i < n")
    return i, n


def _check_shard(spec: str) -> str:
    _parse_shard(spec)
    return spec


@app.command("preprocess", help=_PREPROCESS_HELP)
def preprocess_cmd(
    inputs: Annotated[
        list[str],
        typer.Argument(help="WOMD TFRecord files, directories or globs.", show_default=False),
    ],
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Output directory of the Parquet shards.", callback=validate.out_dir
        ),
    ],
    pairs: Annotated[
        PairMode,
        typer.Option(
            help="interactive: scenarios with exactly two objects_of_interest, one sample per "
            "pair. sdc: the self-driving car as ego of each tracks_to_predict agent."
        ),
    ] = PairMode.INTERACTIVE,
    fmt: Annotated[
        FormatChoice,
        typer.Option(
            "--format", help="Record format: auto (detect per file), scenario, tf_example."
        ),
    ] = FormatChoice.AUTO,
    workers: Annotated[
        int, typer.Option(help="Worker processes (files run in parallel).", min=1)
    ] = 1,
    shard: Annotated[
        str,
        typer.Option(
            help="This host's share i/n of the sorted input files (every n-th from i).",
            callback=_check_shard,
        ),
    ] = "0/1",
    on_error: Annotated[OnError, typer.Option("--on-error", help=_ON_ERROR_HELP)] = OnError.FAIL,
    overwrite: Annotated[bool, typer.Option(help="Redo shards that are already complete.")] = False,
    progress: Annotated[bool, typer.Option(help="Show the progress bar.")] = True,
) -> None:
    """Run `preprocess.pipeline.run_preprocess` (help text: _PREPROCESS_HELP)."""
    from preprocess.config import PreprocessConfig
    from preprocess.pipeline import PreprocessInterrupted, render_summary, run_preprocess
    from preprocess.womd.scenario import SourceFormat

    config = PreprocessConfig(pairs=pairs, on_error=on_error)
    source_format = None if fmt is FormatChoice.AUTO else SourceFormat(fmt.value)
    try:
        summary = run_preprocess(
            inputs, out, config, workers=workers, shard=_parse_shard(shard), fmt=source_format,
            overwrite=overwrite, show_progress=progress,
        )  # fmt: skip
    except PreprocessInterrupted as exc:
        render_summary(exc.summary)
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except (FileNotFoundError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    render_summary(summary)
    raise typer.Exit(summary.exit_code)


@app.command("inspect")
def inspect_cmd(
    path: Annotated[
        Path, typer.Argument(help="A shard file or an output directory.", show_default=False)
    ],
    index: Annotated[int, typer.Option(help="Which sample to summarise.", min=0)] = 0,
    verify: Annotated[
        bool,
        typer.Option(
            "--verify",
            help="Also read every page back (CRCs) and compare each shard's blake2b digest "
            "and size with its manifest part. Exit code 1 when a shard does not verify.",
        ),
    ] = False,
) -> None:
    """Show the schema, counts, value ranges and one sample of Parquet shards."""
    from preprocess.summary import inspect_shards, render_inspect

    try:
        report = inspect_shards(path, sample_index=index, verify=verify)
    except IndexError as exc:
        raise typer.BadParameter(str(exc), param_hint="--index") from None
    except (ValueError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    render_inspect(report)
    if report.verify is not None and report.verify.bad:
        raise typer.Exit(1)


@plot_app.command("scene")
def plot_scene_cmd(
    shard: Annotated[
        Path, typer.Argument(help="A shard file or an output directory.", show_default=False)
    ],
    index: Annotated[
        int, typer.Option("--index", help="Sample index (over the shards, in order).", min=0)
    ] = 0,
    out: Annotated[
        Path, typer.Option("--out", help="PNG to write.", callback=validate.out_file)
    ] = Path("scene.png"),
    swapped: Annotated[
        bool, typer.Option(help="Draw with the roles swapped (ego predicted).")
    ] = False,
) -> None:
    """Draw one sample in its frame: map by type, the pair's past and future, neighbours."""
    from preprocess.data.loader import RoleAssignment
    from preprocess.plot_scene import plot_scene

    roles = RoleAssignment.SWAPPED if swapped else RoleAssignment.STORED
    try:
        path = plot_scene(shard, index, out, roles=roles)
    except (IndexError, ValueError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"wrote {path}")


@bench_app.command("preprocess")
def bench_preprocess_cmd(
    inputs: Annotated[
        list[str] | None,
        typer.Argument(
            help="TFRecords to time (default: the real WOMD samples if present, else fixtures).",
            show_default=False,
        ),
    ] = None,
    pairs: Annotated[PairMode, typer.Option(help="Pair mode.")] = PairMode.INTERACTIVE,
    repeats: Annotated[int, typer.Option(help="Runs per file; the best is reported.", min=1)] = 5,
    replicate: Annotated[
        int,
        typer.Option(
            help="Repeat each file's records N times so per-file costs amortise as in real shards.",
            min=1,
        ),
    ] = 20,
) -> None:
    """Time preprocessing per scenario per core against a plain protobuf parse (same run)."""
    from preprocess.bench import render_bench, run_bench
    from preprocess.config import PreprocessConfig
    from preprocess.errors import InputError

    try:
        results = run_bench(
            list(inputs) if inputs else None, PreprocessConfig(pairs=pairs),
            repeats=repeats, replicate=replicate,
        )  # fmt: skip
    except (FileNotFoundError, InputError) as exc:  # e.g. a file that is not a TFRecord
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    render_bench(results)
