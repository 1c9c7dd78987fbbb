"""The whole didactic pipeline in one call (data, CVAE, biaser, Table 3), timed per step."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from models.didactic.config import DidacticPreset
from models.didactic.data import load_splits
from models.didactic.table3 import Table3Row, run_table3
from models.didactic.train_biaser import train_biaser
from models.didactic.train_cvae import train_cvae
from models.training.checkpoint import LAST_NAME
from rapio.atomic import atomic_write_json

TIMINGS_NAME = "timings.json"


def run_pipeline(
    preset: DidacticPreset, out_dir: Path, progress: bool = True
) -> tuple[list[Table3Row], dict[str, Any]]:
    """Generate/load data, train the CVAE (out/cvae), the biaser (out/biaser), run Table 3.

    Writes ``out/timings.json`` (seconds per step) after every step, so a killed run still
    says how far it got. Re-running into the same folder resumes each training phase from
    its ``last.pt`` (a finished phase is kept as it is; a changed config is refused with the
    field named), so the command is safe to repeat.

    Returns:
        The Table 3 rows and the timings.
    """
    timings: dict[str, Any] = {"preset": preset.name}

    def step(name: str, start: float) -> None:
        timings[f"{name}_s"] = round(time.perf_counter() - start, 2)
        atomic_write_json(out_dir / TIMINGS_NAME, timings)
        print(f"[pipeline] {name}: {timings[f'{name}_s']:.1f} s", file=sys.stderr, flush=True)

    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    data = load_splits(preset.data)
    step("data", start)
    start = time.perf_counter()
    cvae_dir, biaser_dir = out_dir / "cvae", out_dir / "biaser"
    train_cvae(preset, cvae_dir, resume=(cvae_dir / LAST_NAME).is_file(), progress=progress,
               data=data)
    step("cvae", start)
    start = time.perf_counter()
    train_biaser(preset, cvae_dir, biaser_dir, resume=(biaser_dir / LAST_NAME).is_file(),
                 progress=progress, data=data)
    step("biaser", start)
    start = time.perf_counter()
    rows, _ = run_table3(preset, cvae_dir, biaser_dir, out_dir / "eval",
                         progress=progress, data=data[1])
    step("eval", start)
    return rows, timings
