"""The didactic family's own commands: `rap didactic` and its figures.

`rap didactic` and `rap plot travel-histogram|risk-vs-samples|latent`; training and
evaluation, which work for every family, are in :mod:`rapcli.family_cmds`.

Each command converts its arguments and calls one library function; torch and matplotlib
are imported inside the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rapcli.apps import app, plot_app
from rapcli.options import (
    MAX_REFERENCE_SAMPLES,
    BiaserOpt,
    CvaeOpt,
    PresetOpt,
    ProgressOpt,
    fail,
    print_table,
)
from rapcli.validate import at_most, out_dir, png_file, positive

if TYPE_CHECKING:
    from models.didactic.config import DidacticPreset


def _load(preset: str) -> DidacticPreset:
    """Load a didactic preset (commands that only the didactic family has)."""
    from models.didactic.presets import load_preset

    try:
        return load_preset(preset)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from exc


@app.command("didactic")
def didactic_cmd(
    out: Annotated[Path, typer.Option(help="Output folder (cvae/, biaser/, eval/, "
                                           "timings.json).", callback=out_dir)],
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
        fail(exc)
    from models.didactic.table3 import cells, header

    print_table(f"Table 3, preset {resolved.name}", header(resolved), [cells(r) for r in rows])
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
        fail(exc)
    return resolved, cvae_model, biaser_model, cost_config_of(resolved)


def _write_numbers(out: Path, numbers: dict[str, Any]) -> None:
    from models.training.config_io import to_jsonable
    from rapio.atomic import atomic_write_json

    atomic_write_json(out.with_suffix(".json"), to_jsonable(numbers))
    typer.echo(f"wrote {out} and {out.with_suffix('.json')}")


OutPng = Annotated[Path, typer.Option(help="PNG to write (the plotted numbers go beside it "
                                           "as .json).", callback=png_file)]


@plot_app.command("travel-histogram")
def plot_travel_histogram_cmd(
    cvae: CvaeOpt, biaser: BiaserOpt, out: OutPng, preset: PresetOpt = "didactic",
    scene: Annotated[str, typer.Option(help="safer-slow (the paper's figure) or "
                                            "safer-fast.")] = "safer-slow",
    sigma: Annotated[float, typer.Option(help="Risk level of the biased panel.")] = 0.95,
    samples: Annotated[int, typer.Option(help="Episodes / forecasts per panel (at most "
                                              "100000).", callback=at_most(100000))] = 4000,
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
    scenes: Annotated[int, typer.Option(help="First N validation scenes.",
                                        callback=positive)] = 1000,
    max_samples: Annotated[int, typer.Option(help="Largest number of samples (at most "
                                                  "4096).", callback=at_most(4096))] = 256,
    reference_samples: Annotated[int, typer.Option(
        help=f"Unbiased samples of the reference CVaR (at most {MAX_REFERENCE_SAMPLES}).",
        callback=at_most(MAX_REFERENCE_SAMPLES))] = 4096,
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
