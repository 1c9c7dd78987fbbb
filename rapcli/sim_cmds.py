"""`rap sim generate`: the didactic simulator's seeded datasets.

The command converts its arguments and calls `sim.dataset.generate_splits`; option values are
checked by `rapcli.validate` callbacks (one line naming the option, exit code 2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rapcli import validate
from rapcli.apps import sim_app


@sim_app.command("generate")
def sim_generate(
    split: Annotated[
        list[str] | None,
        typer.Option(
            "--split", help="Split(s) to generate: train, val, test (default: all).",
            callback=validate.enum_values("sim.dataset:Split"),
        ),
    ] = None,
    cache_dir: Annotated[
        Path, typer.Option(help="Folder of the cached datasets.", callback=validate.out_dir)
    ] = Path("runs/didactic/data"),
    size: Annotated[
        int | None,
        typer.Option(
            help="Episodes per split (default: 100000 / 10000 / 30000).", callback=validate.positive
        ),
    ] = None,
    pedestrian_speed_scale: Annotated[
        float,
        typer.Option(
            help="Factor on both pedestrian speeds (0.75 = the paper's test shift).",
            callback=validate.positive_float,
        ),
    ] = 1.0,
) -> None:
    """Generate the seeded didactic datasets once and store them (reused afterwards)."""
    import time

    from rich.console import Console

    from sim.config import SimConfig
    from sim.dataset import Split, generate_splits

    console = Console()
    splits = [Split(s) for s in split] if split else list(Split)
    config = SimConfig(pedestrian_speed_scale=pedestrian_speed_scale)
    start = time.perf_counter()
    with console.status("generating didactic datasets..."):
        paths = generate_splits(splits, config, cache_dir, size)
    for s, path in paths.items():
        console.print(f"{s.value}: {path}")
    console.print(
        f"done in {time.perf_counter() - start:.1f} s (config hash {config.config_hash()})"
    )
