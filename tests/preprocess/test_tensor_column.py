"""The `rap.tensor` column type of the shards (schema version 2): round trips, exact bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from preprocess.shards.schema import column_to_numpy
from preprocess.shards.tensor import TensorArray, TensorType, tensor_array

CASES = [
    (np.float32, (3, 4, 2)),
    (np.float64, (2,)),
    (np.int64, (5,)),
    (np.int32, (5,)),
    (np.int8, (2, 3)),
    (np.uint8, (7,)),
]


@pytest.mark.parametrize(("dtype", "shape"), CASES, ids=[np.dtype(d).name for d, _ in CASES])
def test_parquet_round_trip_is_bit_exact(
    tmp_path: Path, dtype: type, shape: tuple[int, ...]
) -> None:
    rng = np.random.default_rng(0)
    values = (rng.standard_normal((6, *shape)) * 1e3).astype(dtype)
    if np.issubdtype(dtype, np.floating):
        values.flat[0] = np.float32(-0.0)  # sign of zero kept
        values.flat[1] = np.nan
    table = pa.table({"t": tensor_array(values)})
    pq.write_table(table, tmp_path / "t.parquet", compression="zstd", row_group_size=4)
    back = pq.read_table(tmp_path / "t.parquet")
    assert isinstance(back.column("t").type, TensorType)
    assert back.column("t").num_chunks == 2  # two row groups: chunks are joined
    got = column_to_numpy(back.column("t"))
    assert got.dtype == np.dtype(dtype) and got.shape == values.shape
    assert got.tobytes() == values.tobytes()


def test_sliced_chunk_reads_its_own_rows() -> None:
    values = np.arange(24, dtype=np.float32).reshape(6, 2, 2)
    sliced = tensor_array(values).slice(2, 3)
    assert isinstance(sliced, TensorArray)
    np.testing.assert_array_equal(sliced.to_numpy_ndarray(), values[2:5])


def test_empty_column_keeps_dtype_and_shape() -> None:
    arr = tensor_array(np.zeros((0, 3, 2), np.int8))
    out = column_to_numpy(pa.chunked_array([], type=arr.type))
    assert out.shape == (0, 3, 2) and out.dtype == np.int8
    assert arr.to_numpy_ndarray().shape == (0, 3, 2)


def test_storage_is_one_fixed_size_binary_value_per_row() -> None:
    typ = TensorType(np.float32, (52, 91, 7))
    assert typ.storage_type == pa.binary(4 * 52 * 91 * 7)
    meta = typ.__arrow_ext_serialize__()
    assert TensorType.__arrow_ext_deserialize__(typ.storage_type, meta) == typ
    with pytest.raises(ValueError, match="storage"):
        TensorType.__arrow_ext_deserialize__(pa.binary(3), meta)


def test_rows_not_of_the_column_type_are_refused() -> None:
    typ = TensorType(np.float32, (2, 3))
    assert tensor_array(np.zeros((4, 2, 3), np.float32), typ).type == typ
    with pytest.raises(ValueError, match=r"rows of float64\[2, 3\] for a column of float32"):
        tensor_array(np.zeros((4, 2, 3)), typ)
    with pytest.raises(ValueError, match=r"rows of float32\[3, 2\]"):
        tensor_array(np.zeros((4, 3, 2), np.float32), typ)
