"""The Typer app objects every command module attaches its commands to.

Command modules import heavy libraries (torch, pyarrow, TensorFlow) inside the command
functions only, so that `rap --help` stays fast.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="rap",
    help="RAP: risk-aware prediction for robust planning (CoRL 2022). "
    "WOMD preprocessing, CVAE forecaster, risk-biased encoder, CEM planner.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


def _group(help_text: str) -> typer.Typer:
    """Make a command group that prints its help when called without a subcommand."""
    return typer.Typer(help=help_text, no_args_is_help=True)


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
