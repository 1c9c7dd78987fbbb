"""Option types and output helpers shared by the command modules.

Only what more than one command module uses lives here: the preset and checkpoint-folder
options (same name and help in every command that takes them), the one-line error exit and
the results-table printer.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, NoReturn

import typer

from rapio.errors import FieldError

PresetOpt = Annotated[
    str,
    typer.Option(help="Preset name (e.g. didactic, didactic-tiny; its file names the model "
                      "family) or a JSON path."),
]
CvaeOpt = Annotated[Path, typer.Option(help="Folder written by `rap train cvae`.")]
BiaserOpt = Annotated[Path, typer.Option(help="Folder written by `rap train biaser`.")]
ProgressOpt = Annotated[bool, typer.Option(help="Show progress bars.")]

MAX_REFERENCE_SAMPLES = 16384
"""Largest --reference-samples (the paper uses 4096 for Table 3, 256 for Table 2)."""


def option_of(exc: FieldError, options: Mapping[str, str] | None = None) -> str | None:
    """Return the option that sets the refused field, None where no option does.

    Args:
        exc: the library's typed error (its ``field``).
        options: field -> option of the running command; None: every field is set by
            ``--`` + its name with dashes (SynthConfig.resample: --resample).
    """
    if options is None:
        return "--" + exc.field.replace("_", "-")
    return options.get(exc.field)


def fail(exc: Exception) -> NoReturn:
    """Print ``error: <exc>`` as one red line on stderr and exit with 2."""
    typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
    raise typer.Exit(code=2)


def print_table(title: str, columns: list[str], rows: list[list[str]]) -> None:
    """Print a results table (rich) to stdout."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for name in columns:
        table.add_column(name)
    for row in rows:
        table.add_row(*row)
    Console().print(table)
