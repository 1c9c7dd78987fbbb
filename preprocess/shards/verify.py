"""Checksums of shards and `rap inspect --verify`.

A shard's blake2b digest is recorded in its manifest part when it is committed. Verifying a
folder recomputes every digest, compares it and the size with the part, and reads every data
page back with its CRC checked, so that truncation, bit rot and a shard replaced behind the
manifest's back are all named by file.
"""

from __future__ import annotations

import enum
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa

DIGEST_SIZE = 32
READ_BYTES = 1 << 22


def file_blake2b(path: str | Path) -> str:
    """Hex blake2b digest (32 bytes) of a whole file, read in 4 MiB blocks."""
    digest = hashlib.blake2b(digest_size=DIGEST_SIZE)
    with open(path, "rb") as fh:
        while block := fh.read(READ_BYTES):
            digest.update(block)
    return digest.hexdigest()


class ShardState(str, enum.Enum):
    """Outcome of verifying one shard."""

    OK = "ok"
    NO_PART = "no manifest part"
    NO_CHECKSUM = "no checksum recorded"
    SIZE_MISMATCH = "size differs from the manifest"
    CHECKSUM_MISMATCH = "checksum differs from the manifest"
    UNREADABLE = "unreadable"


@dataclass
class ShardCheck:
    """Verification result of one shard."""

    shard: str
    state: ShardState
    detail: str = ""


@dataclass
class VerifyReport:
    """Verification of every shard of a folder."""

    folder: Path
    checks: list[ShardCheck] = field(default_factory=list)

    @property
    def bad(self) -> list[ShardCheck]:
        """Shards that did not verify."""
        return [c for c in self.checks if c.state is not ShardState.OK]

    @property
    def messages(self) -> list[str]:
        """One line per bad shard, naming its file."""
        return [f"{self.folder / c.shard}: {c.state.value}{c.detail}" for c in self.bad]


def _read_all_pages(path: Path) -> str | None:
    from preprocess.shards.reader import CorruptShardError, iter_shard_batches

    try:
        for _ in iter_shard_batches(path, batch_size=1024):
            pass
    except (CorruptShardError, pa.ArrowException, OSError) as exc:
        return str(exc)
    return None


def verify_shards(source: str | Path) -> VerifyReport:
    """Check every `*.parquet` of an output folder (or one shard) against its manifest part.

    Args:
        source: a `rap preprocess` output folder, or one shard file in it.

    Raises:
        ValueError: `source` is neither a folder nor a file.
    """
    from preprocess.shards.manifest import part_path

    source = Path(source)
    if source.is_dir():
        folder, paths = source, sorted(source.glob("*.parquet"))
    elif source.is_file():
        folder, paths = source.parent, [source]
    else:
        raise ValueError(f"{source}: no such shard file or folder")
    report = VerifyReport(folder)
    for path in paths:
        part_file = part_path(folder, path.name)
        problem = _read_all_pages(path)
        if problem is not None:
            report.checks.append(ShardCheck(path.name, ShardState.UNREADABLE, f": {problem}"))
            continue
        try:
            part = json.loads(part_file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            report.checks.append(ShardCheck(path.name, ShardState.NO_PART, f" ({part_file})"))
            continue
        size = path.stat().st_size
        if part.get("bytes") not in (None, size):
            report.checks.append(ShardCheck(
                path.name, ShardState.SIZE_MISMATCH, f" ({size} bytes, manifest {part['bytes']})"
            ))  # fmt: skip
            continue
        recorded = part.get("blake2b")
        if not recorded:
            report.checks.append(ShardCheck(path.name, ShardState.NO_CHECKSUM))
            continue
        actual = file_blake2b(path)
        state = ShardState.OK if actual == recorded else ShardState.CHECKSUM_MISMATCH
        report.checks.append(ShardCheck(path.name, state))
    return report
