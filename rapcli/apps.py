"""The Typer app objects every command module attaches its commands to.

Command modules import heavy libraries (torch, pyarrow, TensorFlow) inside the command
functions only, so that `rap --help` stays fast.

Errors in command-line values are printed by click as one line (`Error: Invalid value for
'--epochs': ...`) after the usage line, exit code 2: rich's boxed error panel is switched off
(`rich_markup_mode=None`) because it wraps a long message over several lines.
"""

from __future__ import annotations

import signal
from typing import Annotated, NoReturn

import typer

DISTRIBUTION = "rap-toolkit"
"""The package name in pyproject.toml (what `rap --version` reports the version of)."""

app = typer.Typer(
    name="rap",
    help="RAP: risk-aware prediction for robust planning (CoRL 2022). "
    "WOMD preprocessing, CVAE forecaster, risk-biased encoder, CEM planner.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)


def version_text() -> str:
    """Return `rap <version>` of the installed package (or of the source tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"rap {version(DISTRIBUTION)}"
    except PackageNotFoundError:
        return "rap (version unknown: the package is not installed)"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(version_text())
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", help="Print the version and exit.", is_eager=True,
            callback=_print_version,
        ),
    ] = False,
) -> None:
    """RAP: risk-aware prediction for robust planning (CoRL 2022)."""  # fmt: skip


def _group(help_text: str) -> typer.Typer:
    """Make a command group that prints its help when called without a subcommand."""
    return typer.Typer(help=help_text, no_args_is_help=True, rich_markup_mode=None)


train_app = _group("Train the CVAE forecaster, then the risk-biased encoder.")
plot_app = _group("Figures (PNG): scenes, risk curves, latent space, cost maps.")
bench_app = _group("Benchmarks that print a figure beside a baseline from the same run.")
fixtures_app = _group("Tiny seeded synthetic WOMD records used by tests and the demo.")
sim_app = _group("Didactic road-crossing simulator: seeded datasets, evaluation scenes.")

app.add_typer(train_app, name="train")
app.add_typer(plot_app, name="plot")
app.add_typer(bench_app, name="bench")
app.add_typer(fixtures_app, name="fixtures")
app.add_typer(sim_app, name="sim")


def is_main_process() -> bool:
    """Return False on the non-zero ranks of a torchrun launch (RANK set and not 0)."""
    import os

    return os.environ.get("RANK", "0") == "0"


EVAL_KEPT = ("an evaluation writes its files only at the end, each whole, so nothing in OUT is "
             "from this run (what is there is an earlier run's); rerun it to get them")


def exit_interrupted(kept: str, signal_name: str = "SIGINT") -> NoReturn:
    """After Ctrl-C or SIGTERM: one line saying what was kept, then exit 130 or 143.

    128 + the signal's number, as a shell would report it. Typer alone ends a
    KeyboardInterrupt with a silent exit 130, which leaves a user guessing whether the run's
    files are usable. Only the main process prints (one line per launch).
    """
    how = "Ctrl-C" if signal_name == "SIGINT" else signal_name
    if is_main_process():
        typer.secho(f"interrupted ({how}): {kept}", err=True, fg=typer.colors.YELLOW)
    raise typer.Exit(code=128 + int(signal.Signals[signal_name]))
