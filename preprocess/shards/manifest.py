"""Per-output-directory manifest: one part per shard plus a merged view.

Several processes or hosts may write to the same output directory (`--workers`, `--shard i/n`).
Each shard's report goes to its own part file `_manifest/<shard>.json`, written atomically (a
unique temporary name, then os.replace), so writers never touch each other's files. The merged
view `manifest.json` is rebuilt from all parts present, also atomically: any writer can rebuild
it at any time and the result only depends on the parts, never on who wrote last.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

from preprocess.shards.schema import SCHEMA_VERSION
from rapio import atomic as rapio_atomic

MANIFEST_NAME = "manifest.json"
PARTS_DIR = "_manifest"


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write a manifest JSON file (sorted keys) atomically, making its folder if needed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rapio_atomic.atomic_write_json(path, obj, sort_keys=True)


def part_path(out_dir: Path, shard_name: str) -> Path:
    """Where the manifest part of a shard lives."""
    return out_dir / PARTS_DIR / f"{shard_name}.json"


def write_part(out_dir: Path, shard_name: str, report: dict[str, Any]) -> Path:
    """Write (replace) the manifest part of one shard."""
    path = part_path(out_dir, shard_name)
    atomic_write_json(path, report)
    return path


def read_parts(out_dir: Path) -> list[dict[str, Any]]:
    """All manifest parts of a directory, sorted by shard name (unreadable parts are reported)."""
    parts = []
    for path in sorted((out_dir / PARTS_DIR).glob("*.json")):
        try:
            parts.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            parts.append(
                {"shard": path.stem, "status": "unreadable_part", "errors": [f"{path}: {exc}"]}
            )
    return parts


def merge_manifest(out_dir: str | Path) -> dict[str, Any]:
    """Rebuild `manifest.json` from the parts and return it.

    The merged view holds the totals (records, scenarios, samples, bytes), the skip reasons
    summed over files, the files per status, every error message, the config hashes and schema
    versions seen (more than one means mixed shards), and the per-file parts.
    """
    out_dir = Path(out_dir)
    parts = read_parts(out_dir)
    totals: Counter[str] = Counter()
    skips: Counter[str] = Counter()
    statuses: Counter[str] = Counter()
    timings: Counter[str] = Counter()
    errors: list[str] = []
    for part in parts:
        statuses[part.get("status", "unknown")] += 1
        for key in ("records", "scenarios", "samples", "bad_records", "bytes"):
            totals[key] += int(part.get(key, 0) or 0)
        skips.update(part.get("skips", {}))
        timings.update({k: float(v) for k, v in part.get("timings_s", {}).items()})
        errors.extend(part.get("errors", []))
    merged = {
        "schema_version": SCHEMA_VERSION,
        "config_hashes": sorted({p["config_hash"] for p in parts if p.get("config_hash")}),
        "schema_versions": sorted({p["schema_version"] for p in parts if "schema_version" in p}),
        "files": len(parts),
        "files_by_status": dict(sorted(statuses.items())),
        "totals": dict(sorted(totals.items())),
        "skips": dict(sorted(skips.items())),
        "timings_s": {k: round(v, 6) for k, v in sorted(timings.items())},
        "errors": errors,
        "merged_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "parts": parts,
    }
    atomic_write_json(out_dir / MANIFEST_NAME, merged)
    return merged
