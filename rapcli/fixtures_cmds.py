"""Commands `rap fixtures generate` and `rap fixtures check` (synthetic WOMD records).

The generator is imported inside the commands so that `rap --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rapcli import validate
from rapcli.apps import fixtures_app

_DEFAULT_DIR = Path(__file__).resolve().parents[1] / "fixtures"


def _existing_dir(value: Path) -> Path:
    if not value.is_dir():
        raise typer.BadParameter(f"{value}: no such folder")
    return value


@fixtures_app.command(
    "generate",
    help="Write the seeded synthetic WOMD fixtures (both formats) into DIR. The same code "
    "writes the same bytes: `rap fixtures check` verifies it.",
)
def generate_cmd(
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Directory to write the .tfrecord fixtures into.",
            callback=validate.out_dir,
        ),
    ] = _DEFAULT_DIR,
) -> None:
    """Write the fixtures."""
    from synth.fixtures import write_fixtures

    for path in write_fixtures(out):
        typer.echo(f"wrote {path} ({path.stat().st_size} bytes)")


@fixtures_app.command(
    "check",
    help="Regenerate the fixtures in a temporary directory and compare them byte by byte "
    "with DIR. Exit code 1 when a file is missing or differs.",
)
def check_cmd(
    fixtures_dir: Annotated[
        Path,
        typer.Option(
            "--dir", help="Directory holding the committed fixtures.", callback=_existing_dir
        ),
    ] = _DEFAULT_DIR,
) -> None:
    """Compare the committed fixtures with freshly generated ones."""
    from synth.fixtures import check_fixtures

    problems = check_fixtures(fixtures_dir)
    for line in problems:
        typer.echo(line, err=True)
    if problems:
        raise typer.Exit(code=1)
    typer.echo(f"fixtures in {fixtures_dir} match the generator")
