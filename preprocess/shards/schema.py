"""Arrow schema of the sample shards, conversion samples <-> Arrow, and the file metadata.

Column layout and meaning are documented in docs/schema.md; bump SCHEMA_VERSION whenever a
column is added, removed or changes meaning or storage, so that readers reject shards they
would misread. Version 2 stores the tensor columns as `rap.tensor` (fixed-size binary rows,
`preprocess.shards.tensor`) instead of Arrow's fixed-shape tensor (fixed-size lists): same
arrays, written about 5x faster.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from preprocess.build.samples import NUM_AGENT_FEATURES, SampleArrays
from preprocess.config import PreprocessConfig
from preprocess.shards.tensor import TensorArray, TensorType, tensor_array
from preprocess.womd.scenario import WOMD_NUM_PAST_STEPS, WOMD_NUM_STEPS

SCHEMA_VERSION: Final[int] = 2

META_SCHEMA_VERSION: Final[bytes] = b"rap.schema_version"
META_CONFIG: Final[bytes] = b"rap.config"
META_CONFIG_HASH: Final[bytes] = b"rap.config_hash"
META_SOURCE: Final[bytes] = b"rap.source"
META_STATS: Final[bytes] = b"rap.stats"
"""Per-file counts and timings, added to the footer when the shard is closed."""

TENSOR_COLUMNS: Final[tuple[str, ...]] = (
    "agent_track_ids",
    "agent_track_index",
    "agent_types",
    "agent_flags",
    "agent_states",
    "agent_valid",
    "map_points",
    "map_valid",
    "map_types",
    "map_feature_ids",
    "map_tl_state",
    "frame_origin_xy_m",
    "timestamps_s",
)
FLOAT_COLUMNS: Final[tuple[str, ...]] = (
    "agent_states",
    "map_points",
    "frame_origin_xy_m",
    "timestamps_s",
    "frame_yaw_rad",
)


class SchemaVersionError(ValueError):
    """A shard written with another schema version than this reader's."""


def tensor_shapes(config: PreprocessConfig) -> dict[str, tuple[tuple[int, ...], Any]]:
    """Per-row shape and numpy dtype of every tensor column for a config."""
    a, m, k = config.max_agents, config.max_map_chunks, config.chunk_points
    t, p = WOMD_NUM_STEPS, WOMD_NUM_PAST_STEPS
    return {
        "agent_track_ids": ((a,), np.int64),
        "agent_track_index": ((a,), np.int32),
        "agent_types": ((a,), np.int8),
        "agent_flags": ((a,), np.uint8),
        "agent_states": ((a, t, NUM_AGENT_FEATURES), np.float32),
        "agent_valid": ((a, t), np.uint8),
        "map_points": ((m, k, 2), np.float32),
        "map_valid": ((m, k), np.uint8),
        "map_types": ((m,), np.int8),
        "map_feature_ids": ((m,), np.int64),
        "map_tl_state": ((m, p), np.int8),
        "frame_origin_xy_m": ((2,), np.float64),
        "timestamps_s": ((t,), np.float32),
    }


def arrow_schema(config: PreprocessConfig, source: dict[str, Any] | None = None) -> pa.Schema:
    """Arrow schema of a shard, with the schema version and config in its metadata.

    Args:
        config: preprocessing config (fixes the tensor shapes).
        source: optional JSON-ready description of the input file (path, format).
    """
    fields_ = [
        pa.field("scenario_id", pa.string()),
        pa.field("source_format", pa.string()),
        pa.field("record_index", pa.int32()),
    ]
    for name, (shape, dtype) in tensor_shapes(config).items():
        fields_.append(pa.field(name, TensorType(dtype, shape)))
    fields_.append(pa.field("frame_yaw_rad", pa.float64()))
    meta = {
        META_SCHEMA_VERSION: str(SCHEMA_VERSION).encode(),
        META_CONFIG: config.to_json().encode(),
        META_CONFIG_HASH: config.hash.encode(),
        META_SOURCE: json.dumps(source or {}, sort_keys=True).encode(),
    }
    return pa.schema(fields_, metadata=meta)


def byte_stream_split_columns() -> list[str]:
    """Parquet column paths of the float columns that BYTE_STREAM_SPLIT applies to.

    Only the float scalar: the tensor columns are fixed-size binary rows (`rap.tensor`), which
    BYTE_STREAM_SPLIT would cut into one stream per byte of a whole row, not per float.
    """
    return ["frame_yaw_rad"]


def to_record_batch(
    schema: pa.Schema,
    samples: list[SampleArrays],
    record_indices: list[int],
    source_format: str,
) -> pa.RecordBatch:
    """Stack the samples of several scenarios into one record batch.

    Args:
        schema: from `arrow_schema`.
        samples: per-scenario samples (any may have N = 0).
        record_indices: the record index of each scenario in its file.
        source_format: `SourceFormat` value of the file.
    """
    counts = [s.num_samples for s in samples]
    columns: dict[str, pa.Array] = {
        "scenario_id": pa.array(
            [s.scenario_id for s, n in zip(samples, counts, strict=True) for _ in range(n)],
            pa.string(),
        ),
        "source_format": pa.array([source_format] * sum(counts), pa.string()),
        "record_index": pa.array(np.repeat(np.asarray(record_indices, np.int32), counts)),
    }
    for name in TENSOR_COLUMNS:
        parts = [getattr(s, name) for s in samples]
        values = parts[0] if len(parts) == 1 else np.concatenate(parts)
        columns[name] = tensor_array(values, schema.field(name).type)
    columns["frame_yaw_rad"] = pa.array(np.concatenate([s.frame_yaw_rad for s in samples]))
    return pa.RecordBatch.from_arrays([columns[f.name] for f in schema], schema=schema)


def column_to_numpy(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """Convert a tensor or primitive column to one numpy array (N, *shape).

    Tensor columns: `rap.tensor` (the shards) or Arrow's fixed-shape tensor (other rap
    tables, e.g. the synth futures), both zero-copy when the column has one chunk.
    """
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    parts = []
    for chunk in chunks:
        if isinstance(chunk, TensorArray):
            parts.append(chunk.to_numpy_ndarray())
        elif isinstance(chunk, pa.FixedShapeTensorArray):
            parts.append(chunk.to_numpy_ndarray())
        else:
            parts.append(chunk.to_numpy(zero_copy_only=False))
    if not parts:
        typ = column.type
        if isinstance(typ, TensorType):
            return np.zeros((0, *typ.shape), typ.numpy_dtype)
        if isinstance(typ, pa.FixedShapeTensorType):
            return np.zeros((0, *typ.shape), typ.value_type.to_pandas_dtype())
        return np.zeros(0, typ.to_pandas_dtype())
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


@dataclass
class ShardMetadata:
    """What a shard's footer says about it."""

    path: Path
    schema_version: int
    config: dict[str, Any]
    config_hash: str
    source: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] | None = None
    num_rows: int = 0


def read_shard_metadata(path: str | Path) -> ShardMetadata:
    """Read a shard's footer metadata (no data pages).

    Raises:
        ValueError: not a readable Parquet file or not a rap shard (message names the file).
    """
    path = Path(path)
    try:
        meta = pq.ParquetFile(path).metadata
    except Exception as exc:  # pyarrow raises several types for a bad footer
        raise ValueError(f"{path}: not a readable Parquet file ({exc})") from exc
    kv = meta.metadata or {}
    if META_SCHEMA_VERSION not in kv:
        raise ValueError(
            f"{path}: not a rap sample shard (no {META_SCHEMA_VERSION.decode()} metadata)"
        )
    stats = json.loads(kv[META_STATS]) if META_STATS in kv else None
    return ShardMetadata(
        path=path,
        schema_version=int(kv[META_SCHEMA_VERSION]),
        config=json.loads(kv[META_CONFIG]),
        config_hash=kv[META_CONFIG_HASH].decode(),
        source=json.loads(kv.get(META_SOURCE, b"{}")),
        stats=stats,
        num_rows=meta.num_rows,
    )


def check_schema_version(meta: ShardMetadata) -> None:
    """Reject a shard whose schema version differs from SCHEMA_VERSION, with a clear message.

    Raises:
        SchemaVersionError: naming the file, its version and the expected one.
    """
    if meta.schema_version != SCHEMA_VERSION:
        raise SchemaVersionError(
            f"{meta.path}: shard schema version {meta.schema_version}, this reader expects "
            f"{SCHEMA_VERSION}; re-run `rap preprocess --overwrite` on its input"
        )
