"""Commands of the WOMD evaluation: Table 2, the forecast figure, forecasts, the benchmark.

`rap plot forecast`, `rap forecast`, `rap bench forecast` (`rap eval --data ...` goes through
the registry like every family, see rapcli/family_cmds.py).

Each command converts its arguments and calls one library function; torch and matplotlib
are imported inside the functions so that `rap --help` stays fast. Bad input ends with one
line naming the option and exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, NoReturn

import typer

from rapcli.apps import app, bench_app, plot_app
from rapcli.validate import at_most, out_file, png_file, positive, torch_device

CvaeOpt = Annotated[Path, typer.Option(help="Folder written by `rap train cvae` (womd preset).")]
BiaserOpt = Annotated[Path, typer.Option(help="Folder written by `rap train biaser`.")]
OptBiaserOpt = Annotated[
    Path | None, typer.Option(help="Folder written by `rap train biaser` (needed for --sigma).")
]
DataOpt = Annotated[Path, typer.Option(help="Shard folder (or file) written by `rap preprocess`.")]
IndexOpt = Annotated[int, typer.Option(help="Sample position over the shards (0-based).")]
FuturesOpt = Annotated[
    Path | None, typer.Option(help="futures.parquet of `rap synth generate --resample K`.")
]
DeviceOpt = Annotated[str | None, typer.Option(help="cpu, cuda, cuda:1... (default: CUDA when "
                                                    "available).", callback=torch_device)]
MAX_FORECAST_SAMPLES = 65536
"""Largest --samples of one scene's forecast (65536 x 80 steps x 2 float64: 84 MB)."""
SeedOpt = Annotated[int, typer.Option(help="Seed of the latent samples.")]


def _fail(exc: BaseException) -> NoReturn:
    message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    typer.secho(f"error: {message}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


@plot_app.command("forecast")
def plot_forecast_cmd(
    cvae: CvaeOpt,
    biaser: BiaserOpt,
    data: DataOpt,
    out: Annotated[Path, typer.Option(help="PNG to write (the plotted numbers go beside it "
                                           "as .json).", callback=png_file)],
    index: IndexOpt = 0,
    sigma: Annotated[float, typer.Option(help="Risk level of the biased panel.")] = 0.95,
    samples: Annotated[int, typer.Option(help="Forecasts per panel (at most 4096).",
                                         callback=at_most(4096))] = 16,
    futures: FuturesOpt = None,
    seed: SeedOpt = 0,
    device: DeviceOpt = None,
) -> None:
    """Scene figure: lanes grey, past black, truth green, forecasts red by cost, ego blue."""
    from models.womd.forecast_api import load_forecaster, load_scene
    from models.womd.futures_truth import read_futures
    from models.womd.plots import plot_forecast_scene
    from rapio.atomic import atomic_write_json

    try:
        scene = load_scene(data, index)
        truth = read_futures(futures) if futures is not None else None
        forecaster = load_forecaster(cvae, biaser, device=device)
        numbers = plot_forecast_scene(forecaster, scene, out, sigma=sigma, num_samples=samples,
                                      futures=truth, seed=seed)
        atomic_write_json(out.with_suffix(".json"), numbers)
    except (ValueError, OSError) as exc:
        _fail(exc)
    typer.echo(f"wrote {out} and {out.with_suffix('.json')}")


@app.command("forecast")
def forecast_cmd(
    cvae: CvaeOpt,
    data: DataOpt,
    out: Annotated[Path, typer.Option(help="FILE.json (nested) or FILE.parquet (one row per "
                                           "sample), world coordinates.", callback=out_file)],
    biaser: OptBiaserOpt = None,
    index: IndexOpt = 0,
    sigma: Annotated[float | None, typer.Option(help="Risk level of the biased encoder; "
                                                     "unbiased samples when omitted.")] = None,
    samples: Annotated[int, typer.Option(help=f"Forecast samples (at most "
                                              f"{MAX_FORECAST_SAMPLES}).",
                                         callback=at_most(MAX_FORECAST_SAMPLES))] = 16,
    seed: SeedOpt = 0,
    device: DeviceOpt = None,
) -> None:
    """Forecast one scene's predicted agent and write the trajectories in world coordinates."""
    from models.womd.forecast_api import (
        forecast_world,
        load_forecaster,
        load_scene,
        write_forecasts,
    )

    try:
        if out.suffix.lower() not in (".json", ".parquet"):
            raise ValueError(f"--out: {out} must end in .json or .parquet")
        if samples < 1:
            raise ValueError(f"--samples: must be >= 1, got {samples}")
        scene = load_scene(data, index)
        forecaster = load_forecaster(cvae, biaser, device=device)
        forecasts = forecast_world(forecaster, scene, num_samples=samples, sigma=sigma, seed=seed)
        write_forecasts(forecasts, out)
    except (ValueError, OSError) as exc:
        _fail(exc)
    typer.echo(f"wrote {samples} forecasts of {forecasts.scenario_id[0]} track "
               f"{int(forecasts.agent_track_id[0])} to {out}")


@bench_app.command("forecast")
def bench_forecast_cmd(
    data: DataOpt,
    cvae: Annotated[Path | None, typer.Option(help="Folder written by `rap train cvae` "
                                                   "(or give --preset).")] = None,
    biaser: OptBiaserOpt = None,
    preset: Annotated[str | None, typer.Option(help="Benchmark freshly initialised networks "
                                                    "of this womd preset instead of --cvae "
                                                    "(latency does not depend on weights).")
                      ] = None,
    index: IndexOpt = 0,
    sigma: Annotated[float | None, typer.Option(help="Time biased samples at this risk "
                                                     "level (needs --biaser).")] = None,
    repeats: Annotated[int, typer.Option(help="Timed calls per number of samples.",
                                         callback=positive)] = 20,
    threads: Annotated[int | None, typer.Option(help="torch CPU threads (default: torch's "
                                                     "choice).", callback=positive)] = None,
    out: Annotated[Path | None, typer.Option(help="Also write the figures as JSON.",
                                             callback=out_file)] = None,
    device: DeviceOpt = None,
) -> None:
    """Inference latency at batch 1 for 1, 16, 256 samples (ratio to 1), peak memory at 20."""
    import torch

    from models.womd.bench_inference import bench_forecast, untrained_forecaster
    from models.womd.forecast_api import check_sigma, load_forecaster, load_scene
    from rapio.atomic import atomic_write_json

    try:
        if (cvae is None) == (preset is None):
            raise ValueError("--cvae / --preset: give exactly one of them")
        if threads is not None:
            torch.set_num_threads(threads)
        scene = load_scene(data, index)
        if cvae is not None:
            forecaster = load_forecaster(cvae, biaser, device=device)
        else:
            forecaster = untrained_forecaster(str(preset), device=device)
        check_sigma(sigma, forecaster)
        result = bench_forecast(forecaster, scene, repeats=repeats, sigma=sigma)
        if out is not None:
            atomic_write_json(out, result.as_dict() | {
                "torch_threads": torch.get_num_threads(), "preset": preset,
                "cvae": None if cvae is None else str(cvae)})
    except (ValueError, OSError) as exc:
        _fail(exc)
    for line in result.lines():
        typer.echo(line)
