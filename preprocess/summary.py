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

from preprocess.build.samples import AGENT_FEATURES
from preprocess.data.loader import batch_from_table, shard_paths
from preprocess.shards.manifest import MANIFEST_NAME
from preprocess.shards.reader import iter_shard_batches, open_shard
from preprocess.shards.schema import check_schema_version, read_shard_metadata
from preprocess.shards.verify import VerifyReport, verify_shards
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
    verify: VerifyReport | None = None

    @property
    def num_samples(self) -> int:
        """Samples over all shards."""
        return sum(int(s["rows"]) for s in self.shards)


def inspect_shards(
    source: str | Path, sample_index: int = 0, verify: bool = False
) -> InspectReport:
    """Collect schema, counts, value ranges and one summarised sample of shards.

    Args:
        source: a shard file or an output directory.
        sample_index: which sample (over all shards, in order) to summarise.
        verify: also verify every shard (`preprocess.shards.verify`); the shards that fail
            are listed in `report.verify` and left out of the statistics.

    Raises:
        SchemaVersionError: a shard of another schema version.
        CorruptShardError: an unreadable shard (without `verify`), naming it.
        IndexError: `sample_index` out of range.
        ValueError: no shard found.
    """
    paths = shard_paths(source)
    if not paths:
        raise ValueError(f"{source}: no *.parquet shards")
    if sample_index < 0:
        raise IndexError(f"sample index {sample_index} out of range (must be >= 0)")
    report = InspectReport()
    if verify:
        report.verify = verify_shards(source)
        bad = {c.shard for c in report.verify.bad}
        paths = [p for p in paths if p.name not in bad]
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
        pf = open_shard(path)
        if not report.schema:
            report.schema = [(f.name, _type_name(f.type)) for f in pf.schema_arrow]
            report.config = meta.config
        report.shards.append({
            "shard": path.name, "rows": pf.metadata.num_rows, "row_groups": pf.num_row_groups,
            "bytes": path.stat().st_size, "schema_version": meta.schema_version,
            "config_hash": meta.config_hash, "format": meta.source.get("format", "?"),
        })  # fmt: skip
        for rb in iter_shard_batches(path, batch_size=256):
            batch = batch_from_table(rb)
            _accumulate(report, batch)
            if not report.sample and sample_index < seen + len(batch):
                report.sample = summarise_sample(batch, sample_index - seen)
                report.sample["index"] = sample_index
                report.sample["shard"] = path.name
            seen += len(batch)
    if not report.sample and seen and sample_index >= seen:
        raise IndexError(f"sample index {sample_index} out of range ({seen} samples)")
    return report


def _type_name(typ: Any) -> str:
    """Short type name: `tensor float (52, 91, 7)` instead of the extension type's repr."""
    shape = getattr(typ, "shape", None)
    value_type = getattr(typ, "value_type", None)
    if shape is not None and value_type is not None:
        return f"tensor {value_type} ({', '.join(str(d) for d in shape)})"
    return str(typ)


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
    """Print an `InspectReport` as rich tables (readable in an 80-column terminal)."""
    from rich.console import Console

    from preprocess.display import (
        compact_table,
        elide_middle,
        name_column_width,
        short_shard_name,
    )

    console = console or Console()
    names = [short_shard_name(str(s["shard"])) for s in report.shards]
    headers = {"format": 10, "rows": 6, "groups": 6, "MB": 7, "KB/sample": 9}
    width = name_column_width(console.width, names, headers.values())
    shards = compact_table(f"shards ({len(report.shards)}, {report.num_samples} samples)")
    shards.add_column("shard (.parquet)", no_wrap=True, min_width=min(width, 16))
    for col, col_width in headers.items():
        justify = "left" if col == "format" else "right"
        shards.add_column(col, no_wrap=True, justify=justify, min_width=col_width)
    for s, name in zip(report.shards, names, strict=True):
        per = f"{s['bytes'] / s['rows'] / 1e3:.1f}" if s["rows"] else "-"
        shards.add_row(
            elide_middle(name, width), s["format"], str(s["rows"]), str(s["row_groups"]),
            f"{s['bytes'] / 1e6:.2f}", per,
        )  # fmt: skip
    console.print(shards)
    by_config = Counter((s["schema_version"], s["config_hash"]) for s in report.shards)
    for (version, config_hash), count in sorted(by_config.items()):
        console.print(f"schema version {version}, config hash {config_hash}: {count} shards")
    if len(by_config) > 1:
        console.print(
            "[red]error[/red] the shards were made with different configs: the loader refuses "
            "to read them as one set"
        )
    schema = compact_table("schema")
    schema.add_column("column", no_wrap=True)
    schema.add_column("type", overflow="fold")
    for name, typ in report.schema:
        schema.add_row(name, typ)
    console.print(schema)
    ranges = compact_table("value ranges (valid entries)")
    for col in ("quantity", "min", "mean", "max", "count"):
        ranges.add_column(col, justify="right" if col != "quantity" else "left")
    for name, r in report.ranges.items():
        ranges.add_row(name, f"{r.lo:.3g}", f"{r.mean:.3g}", f"{r.hi:.3g}", str(r.count))
    console.print(ranges)
    counts = compact_table("counts")
    counts.add_column("agent types (valid rows)")
    counts.add_column("map chunk types")
    left = [f"{k}: {v}" for k, v in report.agent_types.most_common()]
    right = [f"{k}: {v}" for k, v in report.map_types.most_common()]
    for i in range(max(len(left), len(right))):
        counts.add_row(left[i] if i < len(left) else "", right[i] if i < len(right) else "")
    console.print(counts)
    if report.sample:
        sample = compact_table(
            f"sample {report.sample['index']} of {report.sample.get('shard', '')}"
        )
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
    if report.verify is not None:
        v = report.verify
        good = len(v.checks) - len(v.bad)
        console.print(
            f"verify: {good} of {len(v.checks)} shards match their manifest checksum and read "
            "back with valid page CRCs"
        )
        for line in v.messages:
            console.print(f"[red]error[/red] {line}")
