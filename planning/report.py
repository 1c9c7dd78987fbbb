"""Tables of planning results: rich table on the console, CSV / JSON / Markdown files.

Layout of the paper's Table 1: predictor, samples, planner, sigma, pedestrian behaviour, TTC
cost (mean +- 95% CI), plus the tracking cost, the paper's value and the wall time.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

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


def print_table(
    summaries: list[dict[str, Any]], title: str, console: Console | None = None
) -> None:
    """Print the rows as a rich table."""
    table = Table(title=title)
    for h in HEADERS:
        table.add_column(h, justify="right" if h in ("samples", "wall s") else "left")
    for cells in display_rows(summaries):
        table.add_row(*cells)
    (console or Console()).print(table)


def markdown_table(summaries: list[dict[str, Any]]) -> str:
    """Render the rows as a Markdown table."""
    lines = ["| " + " | ".join(HEADERS) + " |", "|" + " --- |" * len(HEADERS)]
    lines += ["| " + " | ".join(cells) + " |" for cells in display_rows(summaries)]
    return "\n".join(lines) + "\n"


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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
        _atomic_write(path, text)
        paths.append(path)
    return paths
