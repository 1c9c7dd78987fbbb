"""The `rap.tensor` Arrow extension type: one fixed-shape numpy array per row, as raw bytes.

Why not Arrow's canonical `arrow.fixed_shape_tensor`: its storage is a fixed-size list, which
Parquet can only write as a LIST with a repetition and a definition level for every one of
the ~70 000 values of a sample; encoding those levels was most of the shard write time
(docs/preprocess.md, "Where the time goes"). Here the storage is `fixed_size_binary` (one
value per row: the row's array in C order, little-endian), which Parquet writes as a plain
run of bytes without levels, about 5x faster, with the same numbers in it. The element type
and the shape are in the type's metadata; an Arrow reader that does not know `rap.tensor`
sees the `fixed_size_binary` storage and the metadata under `ARROW:extension:*`.

The type is registered with pyarrow when this module is imported (`preprocess.shards.schema`
imports it), so Parquet files read after that give `TensorArray` columns back.
"""

from __future__ import annotations

import json
import math
from typing import Any, cast

import numpy as np
import pyarrow as pa

EXTENSION_NAME = "rap.tensor"


class TensorType(pa.ExtensionType):
    """Arrow type of a column whose every row is a numpy array of one dtype and shape.

    Args:
        dtype: the element type (little-endian or one byte wide).
        shape: the shape of each row's array.
    """

    def __init__(self, dtype: Any, shape: tuple[int, ...]) -> None:
        dt = np.dtype(dtype)
        self._dtype = dt.newbyteorder("<") if dt.itemsize > 1 else dt
        self._shape = tuple(int(s) for s in shape)
        width = self._dtype.itemsize * math.prod(self._shape)
        self._serialized = json.dumps(
            {"dtype": self._dtype.str, "shape": list(self._shape)}
        ).encode()
        super().__init__(pa.binary(width), EXTENSION_NAME)

    @property
    def numpy_dtype(self) -> np.dtype:
        """Element dtype (explicitly little-endian when wider than a byte)."""
        return self._dtype

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of each row's array."""
        return self._shape

    def __arrow_ext_serialize__(self) -> bytes:
        return self._serialized

    @classmethod
    def __arrow_ext_deserialize__(cls, storage_type: pa.DataType, serialized: bytes) -> TensorType:
        # pyarrow rebuilds the Python type object whenever a column's type crosses from C++
        # (4 times per tensor column when a record batch is made: about 0.5 ms of the write
        # of every sdc scenario), so the types built are kept, by their metadata.
        key = (bytes(serialized), str(storage_type))
        cached = _DESERIALIZED.get(key)
        if cached is not None:
            return cached
        meta = json.loads(serialized)
        out = cls(meta["dtype"], tuple(meta["shape"]))
        if out.storage_type != storage_type:
            raise ValueError(
                f"rap.tensor {meta}: storage {storage_type}, expected {out.storage_type}"
            )
        if len(_DESERIALIZED) < _MAX_CACHED:
            _DESERIALIZED[key] = out
        return out

    def __arrow_ext_class__(self) -> type[pa.ExtensionArray]:
        return TensorArray

    def __arrow_ext_scalar_class__(self) -> type[pa.ExtensionScalar]:
        return TensorScalar

    def __reduce__(self) -> tuple[Any, ...]:
        return TensorType, (self._dtype.str, self._shape)


_DESERIALIZED: dict[tuple[bytes, str], TensorType] = {}
_MAX_CACHED = 1024
"""Bound on the cache (a shard has 13 tensor columns; files with odd shapes add a few)."""


class TensorScalar(pa.ExtensionScalar):
    """One row of a `rap.tensor` column."""

    def as_py(self, *args: Any, **kwargs: Any) -> list[Any] | None:
        """Return the row's values as a flat list, C order (as a fixed-shape tensor row does)."""
        if self.value is None:
            return None
        typ = cast(TensorType, self.type)
        values: list[Any] = np.frombuffer(self.value.as_py(), typ.numpy_dtype).tolist()
        return values


class TensorArray(pa.ExtensionArray):
    """A `rap.tensor` column chunk."""

    def to_numpy_ndarray(self) -> np.ndarray:
        """(N, *shape) zero-copy read-only view of the rows (a copy if the chunk is sliced).

        Raises:
            ValueError: the chunk has null rows (rap never writes any).
        """
        typ = cast(TensorType, self.type)
        if self.null_count:
            raise ValueError(f"rap.tensor column with {self.null_count} null rows")
        n = len(self)
        width = typ.storage_type.byte_width
        data = self.storage.buffers()[1]
        if n == 0 or data is None:
            return np.zeros((0, *typ.shape), typ.numpy_dtype)
        flat = np.frombuffer(data, np.uint8, count=n * width, offset=self.offset * width)
        return flat.view(typ.numpy_dtype).reshape(n, *typ.shape)


def tensor_array(values: np.ndarray, typ: TensorType | None = None) -> TensorArray:
    """(N, *shape) numpy array -> `rap.tensor` array of N rows (zero-copy when contiguous).

    Args:
        values: the rows.
        typ: the column type, when known (a shard writer's schema): saves building and
            comparing a new type per column and batch; must match `values`.

    Raises:
        ValueError: `values` does not have the dtype and shape of `typ`.
    """
    values = np.ascontiguousarray(values)
    if values.dtype.itemsize > 1 and values.dtype.byteorder == ">":
        values = values.astype(values.dtype.newbyteorder("<"))
    if typ is None:
        typ = TensorType(values.dtype, values.shape[1:])
    elif values.shape[1:] != typ.shape or values.dtype != typ.numpy_dtype:
        raise ValueError(
            f"rows of {values.dtype}{list(values.shape[1:])} for a column of "
            f"{typ.numpy_dtype}{list(typ.shape)}"
        )
    buffer = pa.py_buffer(values) if values.size else pa.py_buffer(b"")
    rows = values.shape[0]
    storage = pa.FixedSizeBinaryArray.from_buffers(typ.storage_type, rows, [None, buffer])
    return cast(TensorArray, pa.ExtensionArray.from_storage(typ, storage))


def _register() -> None:
    try:
        pa.register_extension_type(TensorType(np.uint8, (1,)))
    except pa.ArrowKeyError:  # already registered (a module reload)
        pass


_register()
