"""Shard overview page: what `rap inspect` prints, plus the manifest's skip reasons, as Markdown.

The statistics come from `preprocess.summary.inspect_shards` (one record batch in memory at a
time); the skip reasons and per-file status from the folder's `manifest.json`, read only
(never rebuilt: the viewer writes nothing into the shard folder).
"""

from __future__ import annotations

from typing import Any

from viewer.sources import ViewerSources


def shard_overview(sources: ViewerSources) -> dict[str, Any]:
    """Collect counts, skip reasons and value ranges of the given shards.

    Returns:
        {"shards": [{shard, format, rows, bytes, config_hash}], "num_samples",
         "ranges": {quantity: (min, mean, max, count)}, "agent_types": {name: n},
         "map_types": {name: n}, "skips": {reason: n} (empty without a manifest),
         "files_by_status": {...}, "skip_free_shards": [shard names]}.
    """
    from preprocess.summary import inspect_shards

    report = inspect_shards(sources.shards_dir)
    manifest = report.manifest or {}
    parts = manifest.get("parts", [])
    skip_free = [
        name for name in sources.shard_names
        if not any(sum((p.get("skips") or {}).values()) for p in parts
                   if _part_matches(p, name))
    ]  # fmt: skip
    return {
        "shards": [{k: s[k] for k in ("shard", "format", "rows", "bytes", "config_hash")}
                   for s in report.shards],
        "num_samples": report.num_samples,
        "ranges": {k: (r.lo, r.mean, r.hi, r.count) for k, r in report.ranges.items()},
        "agent_types": dict(report.agent_types.most_common()),
        "map_types": dict(report.map_types.most_common()),
        "skips": dict(manifest.get("skips", {})),
        "files_by_status": dict(manifest.get("files_by_status", {})),
        "skip_free_shards": skip_free if parts else list(sources.shard_names),
        "has_manifest": bool(manifest),
    }


def _part_matches(part: dict[str, Any], shard_name: str) -> bool:
    """Whether a manifest part describes the shard file `shard_name`."""
    name = str(part.get("shard", ""))
    return name == shard_name or f"{name}.parquet" == shard_name or \
        str(part.get("output", "")).endswith(shard_name)


def overview_markdown(overview: dict[str, Any]) -> str:
    """Format the overview as Markdown tables (what the page shows)."""
    lines = [f"### {len(overview['shards'])} shards, {overview['num_samples']} samples", "",
             "| shard | format | samples | KB | config |", "| --- | --- | --- | --- | --- |"]
    for s in overview["shards"]:
        lines.append(f"| {s['shard']} | {s['format']} | {s['rows']} | "
                     f"{s['bytes'] / 1e3:.1f} | {s['config_hash']} |")
    lines += ["", "### Skip reasons (manifest.json)", ""]
    if not overview["has_manifest"]:
        lines.append("No manifest.json in the folder: skip reasons unknown.")
    elif overview["skips"]:
        lines += ["| reason | scenarios |", "| --- | --- |"]
        lines += [f"| {k} | {v} |" for k, v in overview["skips"].items()]
    else:
        lines.append("No scenario was skipped.")
    if overview["files_by_status"]:
        status = ", ".join(f"{k}: {v}" for k, v in overview["files_by_status"].items())
        lines += ["", f"Files by status: {status}."]
    lines += ["", "### Value ranges (valid entries)", "",
              "| quantity | min | mean | max | count |", "| --- | --- | --- | --- | --- |"]
    for k, (lo, mean, hi, count) in overview["ranges"].items():
        lines.append(f"| {k} | {lo:.3g} | {mean:.3g} | {hi:.3g} | {count} |")
    lines += ["", "### Counts", "", "| agent types (valid rows) | n |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in overview["agent_types"].items()]
    lines += ["", "| map chunk types | n |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in overview["map_types"].items()]
    return "\n".join(lines)
