"""Tables of planning results: rich table on the console, CSV / JSON / Markdown files.

Layout of the paper's Table 1: predictor, samples, planner, sigma, pedestrian behaviour, TTC
cost (mean +- 95% CI), plus the tracking cost, the paper's value and the wall time.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from rapio.atomic import atomic_write_text

_PREDICTOR_NAMES = {
    "cvae": "unbiased CVAE",
    "rap": "RAP",
    "oracle": "oracle (knows pace)",
    "oracle-prior": "oracle (prior pace)",
}


def _pedestrian(scale: float) -> str:
    if scale == 1.0:
        return "as in training"
    return f"{round((1 - scale) * 100):d}% slower" if scale < 1 else f"x{scale:g} speed"


def display_rows(summaries: list[dict[str, Any]]) -> list[list[str]]:
    """Table cells, one list per row, in the column order of `HEADERS`."""
    rows = []
    for s in summaries:
        paper = (
            f"{s['paper_ttc_cost']:.2f} +- {s['paper_ttc_cost_pm']:.2f}"
            if s.get("paper_ttc_cost") is not None
            else "-"
        )
        baseline = s["planner"] == "reference"
        rows.append(
            [
                "-" if baseline else _PREDICTOR_NAMES.get(s["predictor"], s["predictor"]),
                "-" if baseline else str(s["n_samples"]),
                "none (robot follows y_ref)" if baseline else f"{s['planner']} CEM",
                "-" if s["sigma"] is None else f"{s['sigma']:g}",
                _pedestrian(s["speed_scale"]),
                f"{s['ttc_cost']:.3f} +- {s['ttc_cost_ci95']:.3f}",
                f"{s['tracking_cost']:.3f} +- {s['tracking_cost_ci95']:.3f}",
                paper,
                f"{s['wall_s']:.1f}",
            ]
        )
    return rows


HEADERS = [
    "predictor",
    "samples",
    "planner",
    "sigma",
    "pedestrian",
    "TTC cost (95% CI)",
    "tracking cost (95% CI)",
    "paper TTC",
    "wall s",
]


_SHORT_PREDICTOR = {
    "cvae": "CVAE", "rap": "RAP", "oracle": "oracle", "oracle-prior": "oracle-prior",
}  # fmt: skip
_SHORT_PLANNER = {"risk-neutral": "neutral", "risk-sensitive": "sensitive", "reference": "none"}
CONSOLE_HEADERS = ["predictor", "n", "planner", "sigma", "ped.", "TTC cost", "tracking", "paper"]


def _short_pedestrian(scale: float) -> str:
    return "train" if scale == 1.0 else f"{round((scale - 1) * 100):+d}%"


def console_rows(summaries: list[dict[str, Any]]) -> list[list[str]]:
    """Compact cells of the console table (fits 80 columns; the files keep the long form)."""
    rows = []
    for s in summaries:
        baseline = s["planner"] == "reference"
        paper = (
            f"{s['paper_ttc_cost']:.2f}±{s['paper_ttc_cost_pm']:.2f}"
            if s.get("paper_ttc_cost") is not None
            else "-"
        )
        rows.append([
            "-" if baseline else _SHORT_PREDICTOR.get(s["predictor"], s["predictor"]),
            "-" if baseline else str(s["n_samples"]),
            _SHORT_PLANNER.get(s["planner"], s["planner"]),
            "-" if s["sigma"] is None else f"{s['sigma']:g}",
            _short_pedestrian(s["speed_scale"]),
            f"{s['ttc_cost']:.3f}±{s['ttc_cost_ci95']:.3f}",
            f"{s['tracking_cost']:.3f}±{s['tracking_cost_ci95']:.3f}",
            paper,
        ])  # fmt: skip
    return rows


def print_table(
    summaries: list[dict[str, Any]], title: str, console: Console | None = None
) -> None:
    """Print the rows as a compact rich table (80 columns) with a legend line."""
    table = Table(title=title, box=None, pad_edge=False, header_style="bold")
    for h in CONSOLE_HEADERS:
        table.add_column(h, justify="right" if h == "n" else "left", no_wrap=True)
    for cells in console_rows(summaries):
        table.add_row(*cells)
    console = console or Console()
    console.print(table)
    wall = sum(float(s["wall_s"]) for s in summaries)
    console.print(
        "ped.: pedestrian speed vs training; TTC and tracking cost: mean ± 95% CI over the "
        f"episodes; paper: Table 1; wall time {wall:.1f} s (per row in the .md/.csv files)"
    )


def markdown_table(summaries: list[dict[str, Any]]) -> str:
    """Render the rows as a Markdown table."""
    lines = ["| " + " | ".join(HEADERS) + " |", "|" + " --- |" * len(HEADERS)]
    lines += ["| " + " | ".join(cells) + " |" for cells in display_rows(summaries)]
    return "\n".join(lines) + "\n"


def write_results(
    out_dir: Path,
    name: str,
    summaries: list[dict[str, Any]],
    config: dict[str, Any],
    title: str,
) -> list[Path]:
    """Write `<name>.csv`, `<name>.json`, `<name>.md` and `<name>.config.json` atomically.

    Args:
        out_dir: output folder (created).
        name: file stem.
        summaries: row summaries.
        config: resolved configuration saved beside the results.
        title: heading of the Markdown file.

    Returns:
        The written files.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(summaries[0]) if summaries else [])
    writer.writeheader()
    writer.writerows(summaries)
    files = {
        f"{name}.csv": buf.getvalue(),
        f"{name}.json": json.dumps({"rows": summaries, "config": config}, indent=2) + "\n",
        f"{name}.md": f"# {title}\n\n" + markdown_table(summaries),
        f"{name}.config.json": json.dumps(config, indent=2) + "\n",
    }
    paths = []
    for fname, text in files.items():
        path = out_dir / fname
        atomic_write_text(path, text)
        paths.append(path)
    return paths
