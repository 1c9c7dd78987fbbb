"""`rap inspect`: what a shard or an output directory holds (schema, counts, ranges, a sample).

Statistics are accumulated one record batch at a time, so inspecting a large directory needs
no more memory than one batch. Value ranges are taken over valid entries only (padding zeros
would otherwise hide the real minimum and maximum).
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from preprocess.build.samples import AGENT_FEATURES
from preprocess.data.loader import batch_from_table, shard_paths
from preprocess.shards.manifest import MANIFEST_NAME
from preprocess.shards.schema import check_schema_version, read_shard_metadata
from preprocess.womd.scenario import WOMD_CURRENT_INDEX, MapType, ObjectType


@dataclass
class Range:
    """Running min / max / mean of a quantity over valid entries."""

    lo: float = float("inf")
    hi: float = float("-inf")
    total: float = 0.0
    count: int = 0

    def update(self, values: np.ndarray) -> None:
        """Fold in a 1-D array of valid values."""
        if values.size:
            self.lo = min(self.lo, float(values.min()))
            self.hi = max(self.hi, float(values.max()))
            self.total += float(values.sum(dtype=np.float64))
            self.count += int(values.size)

    @property
    def mean(self) -> float:
        """Mean of the values seen (nan when none)."""
        return self.total / self.count if self.count else float("nan")


@dataclass
class InspectReport:
    """Everything `rap inspect` prints."""

    shards: list[dict[str, Any]] = field(default_factory=list)
    schema: list[tuple[str, str]] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    ranges: dict[str, Range] = field(default_factory=dict)
    agent_types: Counter[str] = field(default_factory=Counter)
    map_types: Counter[str] = field(default_factory=Counter)
    sample: dict[str, Any] = field(default_factory=dict)
    manifest: dict[str, Any] | None = None

    @property
    def num_samples(self) -> int:
        """Samples over all shards."""
        return sum(int(s["rows"]) for s in self.shards)


def inspect_shards(source: str | Path, sample_index: int = 0) -> InspectReport:
    """Collect schema, counts, value ranges and one summarised sample of shards.

    Args:
        source: a shard file or an output directory.
        sample_index: which sample (over all shards, in order) to summarise.

    Raises:
        SchemaVersionError: a shard of another schema version.
        ValueError: no shard found.
    """
    paths = shard_paths(source)
    if not paths:
        raise ValueError(f"{source}: no *.parquet shards")
    report = InspectReport()
    manifest_path = Path(source) / MANIFEST_NAME
    if manifest_path.is_file():
        report.manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    keys = [f"agent {f}" for f in AGENT_FEATURES] + [
        "agent speed_mps", "valid agents per sample", "map x_m", "map y_m", "map chunks per sample",
    ]  # fmt: skip
    report.ranges = {k: Range() for k in keys}
    seen = 0
    for path in paths:
        meta = read_shard_metadata(path)
        check_schema_version(meta)
        pf = pq.ParquetFile(path)
        if not report.schema:
            report.schema = [(f.name, str(f.type)) for f in pf.schema_arrow]
            report.config = meta.config
        report.shards.append({
            "shard": path.name, "rows": pf.metadata.num_rows, "row_groups": pf.num_row_groups,
            "bytes": path.stat().st_size, "schema_version": meta.schema_version,
            "config_hash": meta.config_hash, "format": meta.source.get("format", "?"),
        })  # fmt: skip
        for rb in pf.iter_batches(batch_size=256):
            batch = batch_from_table(rb)
            _accumulate(report, batch)
            if not report.sample and sample_index < seen + len(batch):
                report.sample = summarise_sample(batch, sample_index - seen)
                report.sample["index"] = sample_index
                report.sample["shard"] = path.name
            seen += len(batch)
    return report


def _accumulate(report: InspectReport, batch: Any) -> None:
    valid = batch.agent_valid
    states = batch.agent_states[valid]  # (V, 7)
    for k, name in enumerate(AGENT_FEATURES):
        report.ranges[f"agent {name}"].update(states[:, k])
    report.ranges["agent speed_mps"].update(np.hypot(states[:, 3], states[:, 4]))
    report.ranges["valid agents per sample"].update(valid.any(axis=2).sum(axis=1))
    pts = batch.map_points[batch.map_valid]
    report.ranges["map x_m"].update(pts[:, 0])
    report.ranges["map y_m"].update(pts[:, 1])
    report.ranges["map chunks per sample"].update((batch.map_types >= 0).sum(axis=1))
    types = batch.agent_types[valid.any(axis=2)]
    report.agent_types.update(_name(ObjectType, int(t)) for t in types)
    chunk_types = batch.map_types[batch.map_types >= 0]
    report.map_types.update(_name(MapType, int(t)) for t in chunk_types)


def _name(enum_cls: Any, code: int) -> str:
    try:
        return str(enum_cls(code).name)
    except ValueError:
        return f"code {code}"


def summarise_sample(batch: Any, i: int) -> dict[str, Any]:
    """Summarise sample `i` of a batch in a few human-readable facts."""
    valid = batch.agent_valid[i]
    rows = valid.any(axis=1)
    cur = batch.agent_states[i, :, WOMD_CURRENT_INDEX]
    types = batch.map_types[i]
    tl = batch.map_tl_state[i]
    return {
        "index": i,
        "scenario_id": batch.scenario_id[i],
        "record_index": int(batch.record_index[i]),
        "predicted track id": int(batch.agent_track_ids[i, 0]),
        "ego track id": int(batch.agent_track_ids[i, 1]),
        "ego at current step (x, y, heading)": tuple(round(float(v), 2) for v in cur[1, :3]),
        "predicted speed at current step (m/s)": round(float(np.hypot(*cur[0, 3:5])), 2),
        "neighbours": int(rows[2:].sum()),
        "predicted valid steps (past, future)": (
            int(valid[0, :11].sum()),
            int(valid[0, 11:].sum()),
        ),
        "map chunks": int((types >= 0).sum()),
        "map chunks by type": dict(Counter(_name(MapType, int(t)) for t in types[types >= 0])),
        "chunks with a signal": int((tl >= 0).any(axis=1).sum()),
        "frame origin (world m)": tuple(round(float(v), 2) for v in batch.frame_origin_xy_m[i]),
        "frame yaw (rad)": round(float(batch.frame_yaw_rad[i]), 4),
    }


def render_inspect(report: InspectReport, console: Any = None) -> None:
    """Print an `InspectReport` as rich tables."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    shards = Table(title=f"shards ({len(report.shards)}, {report.num_samples} samples)")
    for col in ("shard", "format", "rows", "row groups", "bytes", "KB/sample", "schema", "config"):
        shards.add_column(col, overflow="fold")
    for s in report.shards:
        per = f"{s['bytes'] / s['rows'] / 1e3:.1f}" if s["rows"] else "-"
        shards.add_row(
            s["shard"], s["format"], str(s["rows"]), str(s["row_groups"]), str(s["bytes"]), per,
            str(s["schema_version"]), s["config_hash"],
        )  # fmt: skip
    console.print(shards)
    schema = Table(title="schema")
    schema.add_column("column")
    schema.add_column("type", overflow="fold")
    for name, typ in report.schema:
        schema.add_row(name, typ)
    console.print(schema)
    ranges = Table(title="value ranges (valid entries)")
    for col in ("quantity", "min", "mean", "max", "count"):
        ranges.add_column(col, justify="right" if col != "quantity" else "left")
    for name, r in report.ranges.items():
        ranges.add_row(name, f"{r.lo:.3g}", f"{r.mean:.3g}", f"{r.hi:.3g}", str(r.count))
    console.print(ranges)
    counts = Table(title="counts")
    counts.add_column("agent types (valid rows)")
    counts.add_column("map chunk types")
    left = [f"{k}: {v}" for k, v in report.agent_types.most_common()]
    right = [f"{k}: {v}" for k, v in report.map_types.most_common()]
    for i in range(max(len(left), len(right))):
        counts.add_row(left[i] if i < len(left) else "", right[i] if i < len(right) else "")
    console.print(counts)
    if report.sample:
        sample = Table(title=f"sample {report.sample['index']} of {report.sample.get('shard', '')}")
        sample.add_column("field")
        sample.add_column("value", overflow="fold")
        for k, v in report.sample.items():
            sample.add_row(k, str(v))
        console.print(sample)
    if report.manifest is not None:
        m = report.manifest
        console.print(
            f"manifest: {m.get('files')} files {m.get('files_by_status')}, "
            f"totals {m.get('totals')}, skips {m.get('skips')}, "
            f"config hashes {m.get('config_hashes')}"
        )
