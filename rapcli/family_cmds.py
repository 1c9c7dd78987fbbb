"""`rap train cvae|biaser` and `rap eval`: the commands that work for every model family.

The preset names its family and :mod:`models.registry` hands the request to that family's
entry point; errors of the request (an option, a checkpoint, a shard) come back typed and are
printed here as one line with exit code 2.

Each command converts its arguments and calls one library function; torch is imported inside
the functions so that `rap --help` stays fast.
"""

from __future__ import annotations

import errno
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from rapcli.apps import EVAL_KEPT, app, exit_interrupted, is_main_process, train_app
from rapcli.options import (
    MAX_REFERENCE_SAMPLES,
    BiaserOpt,
    CvaeOpt,
    PresetOpt,
    ProgressOpt,
    fail,
    option_of,
    print_table,
)
from rapcli.validate import out_dir, positive
from rapio.errors import FieldError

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


def _training_kept(out: Path) -> str:
    """Say what an interrupted training run leaves in OUT (checkpoints are atomic)."""
    from models.training.checkpoint import LAST_NAME

    last = out / LAST_NAME
    if last.is_file():
        return f"{last} holds the last finished epoch; add --resume to continue from it"
    return f"no epoch finished, so {out} holds no checkpoint"


# The options of `rap eval` that set a field a family's evaluation may refuse (its
# Table2Config or request field).
_EVAL_FIELDS = {"sigmas": "--sigma", "reference_samples": "--reference-samples",
                "batch_size": "--batch-size", "seed": "--seed", "cvae": "--cvae",
                "biaser": "--biaser", "data": "--data", "futures": "--futures", "out": "--out"}


def _run(call: Callable[[], Any], kept: Callable[[], str] | None = None,
         fields: dict[str, str] | None = None) -> Any:
    """Run a family entry point; option and checkpoint errors become one line, exit 2.

    `kept` says, after Ctrl-C, what the interrupted call left behind (exit 130); `fields`
    maps a refused field (`rapio.errors.FieldError`) to the command's option.
    """
    from models.registry import OptionError
    from models.training.checkpoint import CheckpointError
    from models.womd.forecast_api import DataSourceError
    from preprocess.shards.futures import FuturesFileError
    from preprocess.shards.reader import CorruptShardError
    from preprocess.shards.schema import SchemaVersionError

    try:
        return call()
    except KeyboardInterrupt:
        exit_interrupted(kept() if kept is not None else "nothing was written")
    except OptionError as exc:
        raise typer.BadParameter(str(exc), param_hint=exc.option) from exc
    except FieldError as exc:
        option = option_of(exc, fields or {})
        if option is None:
            fail(exc)
        raise typer.BadParameter(str(exc), param_hint=option) from exc
    except (DataSourceError, SchemaVersionError) as exc:  # the shards named by --data
        raise typer.BadParameter(str(exc), param_hint="--data") from exc
    except FuturesFileError as exc:
        raise typer.BadParameter(str(exc), param_hint="--futures") from exc
    except (CheckpointError, CorruptShardError) as exc:
        fail(exc)
    except OSError as exc:  # writing config.json, metrics or tables: a full disk, say
        fail(OSError(f"disk full: {exc}") if exc.errno == errno.ENOSPC else exc)


def _echo_training(summary: Any) -> None:
    # under torchrun rank 0 alone: the others may end before it has written the checkpoint
    if not is_main_process():
        return
    typer.echo(f"best epoch {summary.best_epoch}: {summary.metric} {summary.value:.4f} -> "
               f"{summary.checkpoint}")


@train_app.command("cvae")
def train_cvae_cmd(
    out: Annotated[Path, typer.Option(help="Output folder (last.pt, best.pt, config.json, "
                                           "metrics.jsonl/csv).", callback=out_dir)],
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
    out: Annotated[Path, typer.Option(help="Output folder of the biased encoder.",
                                      callback=out_dir)],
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


_EVAL_PRESET = "didactic"
_WOMD_FAMILY = "womd"
MAX_SAMPLES_PER_PASS = 262144
"""Largest --batch-size x --reference-samples of one WOMD forward pass (32 x 8192)."""


@app.command("eval")
def eval_cmd(
    cvae: CvaeOpt,
    biaser: BiaserOpt,
    out: Annotated[Path, typer.Option(help="Output folder (table CSV/JSON/Markdown, "
                                           "config.json).", callback=out_dir)],
    sigma: Annotated[
        list[float] | None,
        typer.Option("--sigma", help="Risk levels of the RAP rows, space separated after one "
                                      "--sigma (e.g. --sigma 0 0.3 0.5 0.8 0.95 1)."),
    ] = None,
    more_sigmas: Annotated[list[float] | None, typer.Argument(hidden=True)] = None,
    preset: Annotated[str | None, typer.Option(
        help="Preset name or JSON path; its file names the model family. Default: didactic, "
             "or with --data the womd family (the pair's checkpoints carry their config).",
        show_default=False)] = None,
    data: Annotated[Path | None, typer.Option(help="Evaluation data (a shard folder; without "
                                                   "--preset: a womd pair, Table 2).")] = None,
    val_size: Annotated[int | None, typer.Option(help="Evaluate the first N validation "
                                                      "scenes only (didactic).",
                                                 callback=positive)] = None,
    reference_samples: Annotated[int | None, typer.Option(
        help=f"Unbiased samples of the reference risk (default: the preset's; at most "
             f"{MAX_REFERENCE_SAMPLES}).", callback=positive)] = None,
    futures: Annotated[Path | None, typer.Option(
        help="Re-simulated true futures (`rap synth`), for the columns against truth.")] = None,
    plot: Annotated[bool, typer.Option(help="Also draw risk error vs number of "
                                            "samples.")] = False,
    progress: ProgressOpt = True,
    batch_size: Annotated[int | None, typer.Option(
        help="WOMD: scenes per forward pass (default 32).", callback=positive)] = None,
    seed: Annotated[int | None, typer.Option(
        help="WOMD: seed of the latent samples (default 0).")] = None,
) -> None:
    """Write the results table (Table 3 didactic, Table 2 WOMD) of a trained CVAE and biaser."""
    from models.registry import EvalRequest, family_of, get_family

    sigmas = tuple(list(sigma or []) + list(more_sigmas or []))
    _check_sample_budget(reference_samples, batch_size)
    request = EvalRequest(cvae=cvae, biaser=biaser, out=out, sigmas=sigmas, data=data,
                          val_size=val_size, reference_samples=reference_samples,
                          futures=futures, plot=plot, progress=progress,
                          batch_size=batch_size, seed=seed)
    if preset is None and data is not None:
        # WOMD shards and no preset named: the pair's checkpoints carry their config, and of
        # a preset Table 2 would use only the CPU thread count.
        family, resolved = get_family(_WOMD_FAMILY), None
    else:
        resolved = _load_any(preset or _EVAL_PRESET)
        family = family_of(resolved)
    summary = _run(lambda: family.evaluate(resolved, request), kept=lambda: EVAL_KEPT,
                   fields=_EVAL_FIELDS)
    print_table(summary.title, summary.columns, summary.rows)
    for title, columns, rows in summary.more_tables:
        print_table(title, columns, rows)
    for note in summary.notes:
        typer.echo(note)
    for path in summary.paths:
        typer.echo(f"wrote {path}")


def _check_sample_budget(reference_samples: int | None, batch_size: int | None) -> None:
    """Refuse sample counts whose tensors would not fit in memory (one line, the option)."""
    if reference_samples is not None and reference_samples > MAX_REFERENCE_SAMPLES:
        raise typer.BadParameter(f"at most {MAX_REFERENCE_SAMPLES}, got {reference_samples}",
                                 param_hint="--reference-samples")
    per_pass = (batch_size or 32) * (reference_samples or 256)
    if per_pass > MAX_SAMPLES_PER_PASS:
        raise typer.BadParameter(
            f"--batch-size x --reference-samples = {per_pass} samples in one forward pass, "
            f"more than {MAX_SAMPLES_PER_PASS}; lower either", param_hint="--batch-size")
