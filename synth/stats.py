"""`rap synth stats DIR`: per-family decision frequencies, speed and travel histograms, examples.

Reads DIR/scenes.parquet (written by `rap synth generate`) and the records themselves for one
example scene per family, which it preprocesses into a temporary shard and draws with the
`rap plot scene` code (preprocess.plot_scene). Writes DIR/stats/synth-stats.json (the table)
and DIR/stats/synth-stats.png (the figure), plus synth-example-<family>.png.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rapio.atomic import atomic_path, atomic_write_json
from synth.generate import SCENES_NAME, read_labels

SPEED_BINS_MPS = np.arange(0.0, 16.5, 1.0)
TRAVEL_BINS_M = np.arange(0.0, 132.0, 6.0)


@dataclass
class StatsReport:
    """What `run_stats` wrote, and the table."""

    json_path: Path
    png_path: Path
    table: dict[str, Any]


def family_table(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per family: scene count, outcome shares (recorded and stated), speed/travel summaries.

    Args:
        rows: scenes.parquet rows.
    """
    out: dict[str, Any] = {}
    for family in sorted({r["family"] for r in rows}):
        fam = [r for r in rows if r["family"] == family]
        outcomes = list(fam[0]["outcomes"])
        dec = np.array([r["decision"] for r in fam])
        probs = np.array([r["outcome_probs"] for r in fam])
        speed = np.array([r["predicted_speed_now_mps"] for r in fam])
        travel = np.array([r["predicted_travel_8s_m"] for r in fam])
        out[family] = {
            "scenes": len(fam),
            "outcomes": outcomes,
            "recorded_share": [float(np.mean(dec == k)) for k in range(len(outcomes))],
            "stated_mean_prob": [float(x) for x in probs.mean(axis=0)],
            "speed_now_mps": {
                "mean": float(speed.mean()),
                "p10": float(np.percentile(speed, 10)),
                "p90": float(np.percentile(speed, 90)),
            },
            "travel_8s_m": {
                "mean": float(travel.mean()),
                "p10": float(np.percentile(travel, 10)),
                "p90": float(np.percentile(travel, 90)),
            },
            "speed_hist": np.histogram(speed, SPEED_BINS_MPS)[0].tolist(),
            "travel_hist": np.histogram(travel, TRAVEL_BINS_M)[0].tolist(),
            "agents_mean": float(np.mean([r["num_agents"] for r in fam])),
            "both_outcomes_10_90": bool(
                all(0.1 <= float(np.mean(dec == k)) <= 0.9 for k in range(len(outcomes)))
            ),
        }
    return out


def _example_pngs(directory: Path, rows: list[dict[str, Any]], out: Path) -> dict[str, Path]:
    """Preprocess the first scene of each family and draw it with the `rap plot scene` code."""
    from preprocess.pipeline import run_preprocess
    from preprocess.plot_scene import plot_scene
    from preprocess.womd.tfrecord import iter_records, write_records

    first: dict[str, dict[str, Any]] = {}
    for r in sorted(rows, key=lambda r: r["index"]):
        first.setdefault(r["family"], r)
    pngs = {}
    with tempfile.TemporaryDirectory(prefix="rap-synth-stats-") as tmp:
        for family, row in sorted(first.items()):
            src = directory / row["file"]
            data = next(
                rec.data for i, rec in enumerate(iter_records(src)) if i == row["record_index"]
            )
            raw = Path(tmp) / family / "example.tfrecord"
            write_records(raw, [data])
            run_preprocess([raw], Path(tmp) / family / "shards", show_progress=False)
            pngs[family] = plot_scene(
                Path(tmp) / family / "shards", 0, out / f"synth-example-{family}.png"
            )
    return pngs


def run_stats(directory: str | Path, out_dir: str | Path | None = None) -> StatsReport:
    """Write the table (JSON) and the figure (PNG) of a generated directory.

    Raises:
        FileNotFoundError: DIR has no scenes.parquet (not a `rap synth generate` output).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    if not (directory / SCENES_NAME).is_file():
        raise FileNotFoundError(f"{directory}: no {SCENES_NAME} (run `rap synth generate` first)")
    out = Path(out_dir) if out_dir is not None else directory / "stats"
    out.mkdir(parents=True, exist_ok=True)
    rows = read_labels(directory)
    table = family_table(rows)
    pngs = _example_pngs(directory, rows, out)
    fams = sorted(table)
    fig, axes = plt.subplots(
        len(fams),
        4,
        figsize=(18, 4.2 * len(fams)),
        dpi=80,
        gridspec_kw={"width_ratios": [1, 1.2, 1.2, 1.5]},
    )
    axes = np.atleast_2d(axes)
    for ax, fam in zip(axes, fams, strict=True):
        t = table[fam]
        x = np.arange(len(t["outcomes"]))
        ax[0].bar(x - 0.2, t["recorded_share"], 0.4, label="recorded")
        ax[0].bar(x + 0.2, t["stated_mean_prob"], 0.4, label="stated (mean)")
        ax[0].set_xticks(x, t["outcomes"])
        ax[0].set_ylim(0, 1)
        ax[0].set_title(f"{fam}: decisions ({t['scenes']} scenes)")
        ax[0].legend(fontsize=8)
        ax[1].bar(SPEED_BINS_MPS[:-1], t["speed_hist"], width=0.9, align="edge")
        ax[1].set_title("predicted agent speed now (m/s)")
        ax[2].bar(TRAVEL_BINS_M[:-1], t["travel_hist"], width=5.5, align="edge", color="#2a9d8f")
        ax[2].set_title("predicted agent travel over 8 s (m)")
        ax[3].imshow(plt.imread(pngs[fam]))
        ax[3].set_axis_off()
        ax[3].set_title("example scene (rap plot scene)")
    fig.tight_layout()
    png = out / "synth-stats.png"
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    json_path = out / "synth-stats.json"
    atomic_write_json(json_path, {"directory": str(directory), "families": table}, indent=2)
    return StatsReport(json_path, png, table)


def render_stats(report: StatsReport) -> None:
    """Print the table."""
    from rich.console import Console
    from rich.table import Table

    tab = Table(title="rap synth stats")
    for col in (
        "family",
        "scenes",
        "outcomes",
        "recorded share",
        "stated mean p",
        "speed now (m/s)",
        "travel 8 s (m)",
        "both in 10-90%",
    ):
        tab.add_column(col)
    for fam, t in report.table.items():
        tab.add_row(
            fam,
            str(t["scenes"]),
            " / ".join(t["outcomes"]),
            " / ".join(f"{x:.2f}" for x in t["recorded_share"]),
            " / ".join(f"{x:.2f}" for x in t["stated_mean_prob"]),
            f"{t['speed_now_mps']['mean']:.1f}",
            f"{t['travel_8s_m']['mean']:.1f}",
            "yes" if t["both_outcomes_10_90"] else "NO",
        )
    console = Console()
    console.print(tab)
    console.print(f"wrote {report.png_path} and {report.json_path}")
