"""Per-output-directory manifest: one part per shard plus a merged view.

Several processes or hosts may write to the same output directory (`--workers`, `--shard i/n`).
Each shard's report goes to its own part file `_manifest/<shard>.json`, written atomically (a
unique temporary name, then os.replace), so writers never touch each other's files. The merged
view `manifest.json` is rebuilt from all parts present, also atomically, under an exclusive
`fcntl.flock` on `.manifest.lock`: two processes finishing at once merge one after the other,
so the last view written always includes every part written before it.

The merged view tells the truth about the folder: totals count only parts whose shard file is
present with the recorded size (what a loader will read); a part whose shard is gone or changed
size is marked stale, and so is a part whose input is not among the latest run's inputs.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from preprocess.shards.schema import SCHEMA_VERSION
from rapio import atomic as rapio_atomic

MANIFEST_NAME = "manifest.json"
PARTS_DIR = "_manifest"
LOCK_NAME = ".manifest.lock"
SHARD_STATUSES = frozenset({"written", "kept"})
"""Part statuses that promise a shard file."""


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


def read_part(out_dir: Path, shard_name: str) -> dict[str, Any] | None:
    """Return the manifest part of one shard, or None when absent or unreadable."""
    try:
        part = json.loads(part_path(out_dir, shard_name).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return part if isinstance(part, dict) else None


@contextlib.contextmanager
def manifest_lock(out_dir: Path) -> Iterator[None]:
    """Hold an exclusive flock on the folder's lock file (blocks until it is free)."""
    fd = os.open(out_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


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


def _mark_stale(part: dict[str, Any], out_dir: Path, expected: set[str] | None) -> None:
    """Set part["stale"] (a reason) when the part no longer describes the folder's truth."""
    reasons = []
    if part.get("status") in SHARD_STATUSES:
        shard = out_dir / str(part.get("shard", ""))
        if not shard.is_file():
            reasons.append("its shard file is missing")
        elif part.get("bytes") not in (None, shard.stat().st_size):
            reasons.append("its shard file changed size since (run `rap inspect --verify`)")
    if expected is not None and part.get("input") not in expected:
        reasons.append("its input is not among the inputs of the latest run")
    if reasons:
        part["stale"] = "; ".join(reasons)
    else:
        part.pop("stale", None)


def merge_manifest(
    out_dir: str | Path, expected_inputs: Iterable[str] | None = None
) -> dict[str, Any]:
    """Rebuild `manifest.json` from the parts (under the folder's lock) and return it.

    The merged view holds the totals (records, scenarios, samples, bytes) of the shards that
    are present, the skip reasons summed over them, the files per status, every error message,
    the config hashes and schema versions seen (more than one means mixed shards), the stale
    parts with their reason, shard files without a part, and the per-file parts.

    Args:
        out_dir: the output folder.
        expected_inputs: every input of the latest run (all hosts' shares); a part of another
            input is marked stale. None checks only the shard files.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    expected = set(expected_inputs) if expected_inputs is not None else None
    with manifest_lock(out_dir):
        merged = _merge(out_dir, expected)
        atomic_write_json(out_dir / MANIFEST_NAME, merged)
    return merged


def _merge(out_dir: Path, expected: set[str] | None) -> dict[str, Any]:
    parts = read_parts(out_dir)
    totals: Counter[str] = Counter()
    skips: Counter[str] = Counter()
    statuses: Counter[str] = Counter()
    timings: Counter[str] = Counter()
    errors: list[str] = []
    for part in parts:
        _mark_stale(part, out_dir, expected)
        statuses[part.get("status", "unknown")] += 1
        errors.extend(part.get("errors", []))
        in_folder = part.get("status") in SHARD_STATUSES and "its shard file" not in part.get(
            "stale", ""
        )
        if not in_folder:
            continue
        for key in ("records", "scenarios", "samples", "bad_records", "bytes"):
            totals[key] += int(part.get(key, 0) or 0)
        skips.update(part.get("skips", {}))
        timings.update({k: float(v) for k, v in part.get("timings_s", {}).items()})
    described = {p.get("shard") for p in parts}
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
        "stale": {p["shard"]: p["stale"] for p in parts if "stale" in p},
        "shards_without_part": sorted(
            p.name for p in out_dir.glob("*.parquet") if p.name not in described
        ),
        "merged_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "parts": parts,
    }
    return merged
