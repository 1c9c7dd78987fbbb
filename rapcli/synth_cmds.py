"""Commands `rap synth generate`, `rap synth stats`, `rap synth benchmark` (synthetic WOMD).

Each converts its arguments and calls one library function; the generator is imported inside
the commands so that `rap --help` stays fast.
"""

from __future__ import annotations

import errno
from pathlib import Path
from typing import Annotated

import typer

from preprocess.womd.scenario import SourceFormat  # stdlib + numpy only: cheap at start-up
from rapcli.apps import app, exit_interrupted
from rapcli.options import option_of
from rapcli.validate import out_dir
from rapio.errors import FieldError

synth_app = typer.Typer(
    help="Synthetic interactive traffic in WOMD format, with known future distributions.",
    no_args_is_help=True,
)
app.add_typer(synth_app, name="synth")


def _fail(exc: Exception, options: bool = False) -> None:
    """One line, exit 2; with ``options`` a refused field is named by its option (--scenes)."""
    text = str(exc)
    if options and isinstance(exc, FieldError):  # every SynthConfig field has its option
        text = f"{option_of(exc)}: {text}"
    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
        text = f"disk full: {text}; nothing of this run was kept"
    typer.echo(f"error: {text}", err=True)
    raise typer.Exit(2) from None


@synth_app.command(
    "generate",
    help="Write N generated interactive scenes as real WOMD TFRecords (F files) that `rap "
    "preprocess` reads unchanged, plus scenes.parquet (family, decision, stated "
    "probabilities) and, with --resample K, futures.parquet (K re-simulated futures of each "
    "predicted agent from the same past). Scene i depends only on (seed, i): any --files / "
    "--workers split writes the same scenes.",
)
def generate_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output directory.", callback=out_dir)],
    scenes: Annotated[int, typer.Option("--scenes", help="Number of scenes N.")],
    seed: Annotated[int, typer.Option("--seed", help="Dataset seed.")] = 0,
    start: Annotated[
        int, typer.Option("--start", help="Index of the first scene (e.g. after training's).")
    ] = 0,
    files: Annotated[int, typer.Option("--files", help="Output TFRecord files F.")] = 1,
    fmt: Annotated[
        SourceFormat, typer.Option("--format", help="Record format.")
    ] = SourceFormat.SCENARIO,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 1,
    families: Annotated[
        list[str] | None,
        typer.Option(
            "--families", help="Families to cycle through (repeat the option; default: all)."
        ),
    ] = None,
    resample: Annotated[
        int, typer.Option("--resample", help="K re-simulated futures per scene (0: none).")
    ] = 0,
    prefix: Annotated[str, typer.Option("--prefix", help="File name prefix.")] = "synth",
    progress: Annotated[bool, typer.Option(help="Show the progress bar.")] = True,
    overwrite: Annotated[bool, typer.Option(
        help="Replace a set already in OUT whole (its files the new set lacks are removed "
             "too); without it such a folder is refused.")] = False,
) -> None:
    """Run `synth.generate.run_generate`."""
    from preprocess.workers import Terminated
    from synth.families import FAMILIES
    from synth.generate import (
        ExistingSetError,
        GenerationFailedError,
        SynthConfig,
        run_generate,
    )

    names = [n for item in (families or list(FAMILIES)) for n in item.split(",") if n]
    try:
        config = SynthConfig(
            scenes=scenes,
            seed=seed,
            start=start,
            files=files,
            format=fmt,
            families=tuple(names),
            resample=resample,
            prefix=prefix,
        )
        summary = run_generate(config, out, workers=workers, show_progress=progress,
                               overwrite=overwrite)
    except KeyboardInterrupt:
        exit_interrupted(f"nothing of this run was kept (it writes into a staging folder "
                         f"first); what {out} held before is unchanged")
    except Terminated:
        exit_interrupted(f"nothing of this run was kept (it writes into a staging folder "
                         f"first); what {out} held before is unchanged", signal_name="SIGTERM")
    except ExistingSetError as exc:
        found = ", ".join(p.name for p in exc.files[:3]) + (", ..." if len(exc.files) > 3
                                                            else "")
        _fail(ValueError(f"--out {exc.folder}: already holds a generated set "
                         f"({len(exc.files)} files: {found}); give another --out, or "
                         "--overwrite to replace that set whole"))
    except (ValueError, OSError) as exc:
        _fail(exc, options=True)
        return
    except GenerationFailedError as exc:  # a worker died or raised: not a usage error
        typer.echo(f"error: {exc}; nothing of this run was kept, what {out} held before is "
                   "unchanged", err=True)
        raise typer.Exit(1) from None
    typer.echo(
        f"wrote {summary.scenes} scenes in {len(summary.files)} files to {summary.out_dir} "
        f"({summary.bytes_written / summary.scenes / 1024:.1f} KiB per scene) in "
        f"{summary.wall_s:.1f} s: {summary.scenes_per_s:.1f} scenes/s with {workers} worker(s)"
    )


@synth_app.command(
    "stats",
    help="Per family: decision frequencies, speed and travel-distance histograms and one "
    "example scene (the `rap plot scene` drawing), as DIR/stats/synth-stats.png and .json.",
)
def stats_cmd(
    directory: Annotated[Path, typer.Argument(help="A `rap synth generate` output directory.")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Where to write (default DIR/stats).",
                                  callback=out_dir)
    ] = None,
) -> None:
    """Run `synth.stats.run_stats`."""
    from preprocess.errors import InputError
    from synth.stats import render_stats, run_stats

    try:
        report = run_stats(directory, out)
    except (ValueError, OSError, InputError) as exc:  # a truncated record names its file
        _fail(exc)
        return
    render_stats(report)


@synth_app.command(
    "benchmark",
    help="Regenerate a named benchmark set (synth-v1: seed 0, 20 000 training scenes in 16 "
    "files, 2 000 validation scenes in 2 files with --resample 64), preprocess it into "
    "OUT/shards/{train,val} and print the timings.",
)
def benchmark_cmd(
    name: Annotated[str, typer.Argument(help="Benchmark name (synth-v1).")],
    out: Annotated[Path, typer.Option("--out", help="Output directory.", callback=out_dir)],
    workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 2,
    scale: Annotated[
        float, typer.Option("--scale", help="Fraction of the scenes (a quick trial run).")
    ] = 1.0,
) -> None:
    """Run `synth.benchmark.run_benchmark`."""
    from synth.benchmark import run_benchmark

    try:
        run_benchmark(name, out, workers=workers, scale=scale)
    except FieldError as exc:
        _fail(exc, options=exc.owner == "run_benchmark")  # --scale; a SynthConfig field is not
    except (ValueError, OSError) as exc:  # an option of this command
        _fail(exc)
