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
train_app = typer.Typer(help="Train the CVAE forecaster, then the risk-biased encoder.", no_args_is_help=True)
plot_app = typer.Typer(help="Figures (PNG): scenes, risk curves, latent space, cost maps.", no_args_is_help=True)
bench_app = typer.Typer(help="Benchmarks that print a figure beside a baseline from the same run.", no_args_is_help=True)
fixtures_app = typer.Typer(help="Tiny seeded synthetic WOMD records used by tests and the demo.", no_args_is_help=True)
sim_app = typer.Typer(help="Didactic road-crossing simulator: seeded datasets, evaluation scenes.", no_args_is_help=True)

app.add_typer(train_app, name="train")
app.add_typer(plot_app, name="plot")
app.add_typer(bench_app, name="bench")
app.add_typer(fixtures_app, name="fixtures")
app.add_typer(sim_app, name="sim")
