"""Reading shards safely: page CRCs checked, every error naming the shard, one config per set.

Every reader of the toolkit (the loader, `rap inspect`, `rap plot scene`) goes through these,
so a corrupt shard is named by file wherever it is read, and a folder whose shards were made
with different configs is refused by every entry point rather than mixed into one batch.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from preprocess.shards.schema import ShardMetadata, check_schema_version, read_shard_metadata


class CorruptShardError(ValueError):
    """A shard whose bytes cannot be read back (bad page CRC, truncated, garbled).

    Raised in a DataLoader worker, the error comes back to the main process rebuilt from
    the worker's whole traceback text; the constructor keeps only the original message, so
    that the error stays one line naming the shard wherever it was read.
    """

    def __init__(self, message: str) -> None:
        if message.startswith(f"Caught {type(self).__name__}"):
            last = [line for line in message.splitlines() if line.strip()][-1]
            message = last.split(f"{type(self).__name__}: ", 1)[-1]
        super().__init__(message)


class MixedConfigError(ValueError):
    """Shards of one set were made with different preprocessing configs."""


def open_shard(path: str | Path) -> pq.ParquetFile:
    """Open a shard with page-CRC verification on.

    Raises:
        ValueError: naming the file when it does not exist.
        CorruptShardError: naming the file when its footer cannot be read.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such shard file")
    try:
        return pq.ParquetFile(path, page_checksum_verification=True)
    except (OSError, pa.ArrowException) as exc:
        raise CorruptShardError(f"{path}: corrupt shard, footer unreadable ({exc})") from exc


def _corrupt(path: Path, group: int, exc: BaseException) -> CorruptShardError:
    return CorruptShardError(f"{path}: corrupt shard, row group {group} unreadable ({exc})")


def read_row_group(
    pf: pq.ParquetFile, path: str | Path, group: int, columns: Sequence[str] | None = None
) -> pa.Table:
    """Row group ``group`` of a shard opened by :func:`open_shard` (page CRCs checked).

    Raises:
        CorruptShardError: naming the file and the row group.
    """
    try:
        return pf.read_row_group(group, columns=list(columns) if columns else None)
    except (OSError, pa.ArrowException) as exc:
        raise _corrupt(Path(path), group, exc) from exc


def iter_shard_batches(
    path: str | Path, batch_size: int, columns: Sequence[str] | None = None
) -> Iterator[pa.RecordBatch]:
    """Record batches of one shard (page CRCs checked).

    A read error becomes a `CorruptShardError` naming the file and the row group.
    """
    path = Path(path)
    pf = open_shard(path)
    for group in range(pf.num_row_groups):
        it = pf.iter_batches(batch_size=batch_size, row_groups=[group],
                             columns=list(columns) if columns else None)
        while True:
            try:
                batch = next(it)
            except StopIteration:
                break
            except (OSError, pa.ArrowException) as exc:
                raise _corrupt(path, group, exc) from exc
            yield batch


def check_shard_set(paths: Sequence[Path]) -> list[ShardMetadata]:
    """Footers of a set of shards read together: one schema version, one config hash.

    Raises:
        SchemaVersionError: a shard of another schema version (naming it).
        MixedConfigError: naming the shards of each config hash.
        ValueError: a footer that is not a rap shard's (naming it).
    """
    metas = [read_shard_metadata(p) for p in paths]
    for meta in metas:
        check_schema_version(meta)
    by_hash: dict[str, list[str]] = {}
    for meta in metas:
        by_hash.setdefault(meta.config_hash, []).append(meta.path.name)
    if len(by_hash) > 1:
        groups = "; ".join(
            f"config {h}: {', '.join(_abbreviate(names))}" for h, names in sorted(by_hash.items())
        )
        raise MixedConfigError(
            f"shards made with different preprocessing configs cannot be read as one set "
            f"({groups}); re-run `rap preprocess` with one config or read them separately"
        )
    return metas


def _abbreviate(names: list[str], keep: int = 3) -> list[str]:
    return names if len(names) <= keep else [*names[:keep], f"... ({len(names)} shards)"]

