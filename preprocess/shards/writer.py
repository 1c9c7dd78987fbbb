"""Streaming, atomic Parquet shard writer.

Samples are buffered up to one row group (`config.row_group_size` rows) and then written, so a
worker's memory is bounded by one row group whatever the input size. The file is written under
a temporary name in the output directory and renamed (os.replace, atomic on POSIX) only once
it is whole, with its counts in the footer; an interrupted or failed write leaves no shard.

Integrity: every data page carries a CRC (`write_page_checksum`), checked by every reader of
the toolkit, and the whole file's blake2b digest is computed before the rename and recorded in
the shard's manifest part, so `rap inspect --verify` can tell a shard that changed since.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from preprocess.build.samples import SampleArrays
from preprocess.config import OnError, PreprocessConfig
from preprocess.shards.schema import (
    META_STATS,
    SCHEMA_VERSION,
    arrow_schema,
    byte_stream_split_columns,
    read_shard_metadata,
    to_record_batch,
)
from preprocess.shards.verify import file_blake2b
from rapio.atomic import temp_path_for

STATISTICS_COLUMNS: tuple[str, ...] = (
    "scenario_id",
    "source_format",
    "record_index",
    "frame_yaw_rad",
)
"""Columns whose Parquet pages carry min/max statistics."""


class ShardWriter:
    """Write one shard: `add` samples scenario by scenario, then `commit` or `abort`.

    Usable as a context manager: leaving the block by an exception aborts (deletes the
    temporary file); leaving it normally without `commit` aborts too.
    """

    def __init__(
        self,
        final_path: str | Path,
        config: PreprocessConfig,
        source_format: str,
        source: dict[str, Any] | None = None,
    ) -> None:
        self.final_path = Path(final_path)
        self.tmp_path = temp_path_for(self.final_path)
        self.config = config
        self.source_format = source_format
        self.schema = arrow_schema(config, source)
        self._pending: list[SampleArrays] = []
        self._pending_records: list[int] = []
        self._pending_rows = 0
        self.rows_written = 0
        self.row_groups = 0
        self.blake2b: str | None = None
        """Digest of the committed file (set by `commit`)."""
        self.final_path.parent.mkdir(parents=True, exist_ok=True)
        self._writer: pq.ParquetWriter | None = pq.ParquetWriter(
            self.tmp_path,
            self.schema,
            compression="zstd",
            compression_level=config.compression_level,
            use_dictionary=["scenario_id", "source_format"],
            # Min/max statistics only for the scalar columns: over the tensor columns they
            # cost about half of the write time and no reader uses them (a row group's min
            # and max of all agent states filter nothing).
            write_statistics=list(STATISTICS_COLUMNS),
            use_byte_stream_split=byte_stream_split_columns()
            if config.byte_stream_split
            else False,
            write_page_checksum=True,
        )

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._writer is not None:
            self.abort()

    def add(self, samples: SampleArrays, record_index: int) -> None:
        """Buffer one scenario's samples; write a row group when the buffer is full."""
        if samples.num_samples == 0:
            return
        self._pending.append(samples)
        self._pending_records.append(record_index)
        self._pending_rows += samples.num_samples
        if self._pending_rows >= self.config.row_group_size:
            self.flush()

    def flush(self) -> None:
        """Write the buffered samples as one row group."""
        if not self._pending or self._writer is None:
            return
        batch = to_record_batch(
            self.schema, self._pending, self._pending_records, self.source_format
        )
        self._writer.write_batch(batch, row_group_size=max(batch.num_rows, 1))
        self.rows_written += batch.num_rows
        self.row_groups += 1
        self._pending, self._pending_records, self._pending_rows = [], [], 0

    def commit(self, stats: dict[str, Any]) -> Path:
        """Flush, put `stats` (JSON-ready) in the footer, close and rename into place.

        Returns:
            The final shard path.
        """
        if self._writer is None:
            raise RuntimeError(f"{self.final_path}: shard already closed")
        self.flush()
        self._writer.add_key_value_metadata(
            {META_STATS.decode(): json.dumps(stats, sort_keys=True)}
        )
        self._writer.close()
        self._writer = None
        # Hashed after close (the footer is part of the file), from the page cache; measured
        # ~200 MB/s on the loaded 2-core machine (0.3 ms per 60 KB sample, a few % of the
        # time spent building and compressing it; faster on an idle core).
        self.blake2b = file_blake2b(self.tmp_path)
        os.replace(self.tmp_path, self.final_path)
        return self.final_path

    def abort(self) -> None:
        """Close and delete the temporary file; nothing is left at the final path."""
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
        self.tmp_path.unlink(missing_ok=True)


def shard_is_complete(
    path: str | Path, config: PreprocessConfig, fingerprint: dict[str, Any] | None = None
) -> tuple[bool, str]:
    """Whether an existing shard can be kept by a re-run with this config.

    Complete means: readable footer, our schema version, the same config hash, the stats that
    `commit` writes last, (when `fingerprint` is given) an input with the same content
    fingerprint as the one the shard was made from (`preprocess.inputs.fingerprint`), and,
    under `--on-error fail`, no record skipped (a shard written with `--on-error skip` that
    dropped records is redone, so that a fail run never keeps a shard with holes in it).
    Existence alone is not enough.

    Returns:
        (complete, reason in words when it is not).
    """
    path = Path(path)
    if not path.is_file():
        return False, "missing"
    try:
        meta = read_shard_metadata(path)
    except ValueError as exc:
        return False, str(exc)
    if meta.schema_version != SCHEMA_VERSION:
        return False, f"schema version {meta.schema_version} != {SCHEMA_VERSION}"
    if meta.config_hash != config.hash:
        return False, f"config hash {meta.config_hash} != {config.hash}"
    if meta.stats is None:
        return False, "no stats in footer"
    if fingerprint is not None:
        recorded = meta.source.get("fingerprint")
        if recorded is None:
            return False, "the shard records no input fingerprint (made by an older rap)"
        if recorded != fingerprint:
            changed = sorted(k for k in fingerprint if recorded.get(k) != fingerprint[k])
            return False, f"the input changed since the shard was made ({', '.join(changed)})"
    skipped = int(meta.stats.get("bad_records", 0) or 0)
    if config.on_error is OnError.FAIL and skipped:
        return False, (
            f"made with --on-error skip ({skipped} bad records skipped); --on-error fail "
            "redoes it"
        )
    return True, "complete"
