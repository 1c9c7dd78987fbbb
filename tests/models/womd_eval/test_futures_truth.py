"""The futures.parquet reader: schema checks, world <-> batch frame, the join on track ids."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from models.womd.futures_truth import (
    FuturesFileError,
    join_truth,
    read_futures,
    world_to_batch_frame,
)
from tests.models.womd_eval.stub import make_batch, write_futures_file


def test_world_to_batch_frame_inverts_to_world() -> None:
    batch = make_batch(4)
    local = np.random.default_rng(1).normal(size=(4, 3, 80, 2)) * 30
    back = world_to_batch_frame(batch, batch.to_world(local))
    np.testing.assert_allclose(back, local, atol=1e-9)


def test_read_and_join(tmp_path: Path) -> None:
    batch = make_batch(4)
    path = tmp_path / "futures.parquet"
    write_futures_file(path, batch, [0.0, 2.0, 4.0], skip=(0,), wrong_track=(2,))
    index = read_futures(path)
    assert index.num_resamples == 3 and len(index.sets) == 3
    one = index.sets[("scene-1", 101)]
    assert one.futures_xy_m.shape == (3, 80, 2) and one.outcomes == ("yield", "go")
    join = join_truth(batch, index)
    assert join.has_truth.tolist() == [False, True, False, True]
    assert join.no_row.tolist() == [True, False, False, False]
    assert join.role_mismatch.tolist() == [False, False, True, False]
    # Back in the batch frame the futures are the truth shifted by 0, 2, 4 m along x.
    truth = batch.agent_states[1, 0, 11:, :2]
    np.testing.assert_allclose(join.futures_xy_m[1, 2] - truth, [[4.0, 0.0]] * 80, atol=1e-6)
    assert not join.futures_xy_m[0].any()


def _write(path: Path, table: pa.Table) -> Path:
    pq.write_table(table, path)
    return path


@pytest.mark.parametrize("case", ["missing", "not-parquet", "version", "column"],
                         ids=["missing", "not-parquet", "version", "column"])
def test_bad_futures_files(tmp_path: Path, case: str) -> None:
    path = tmp_path / "futures.parquet"
    batch = make_batch(2)
    if case == "not-parquet":
        path.write_text("not a parquet file")
    elif case == "version":
        write_futures_file(path, batch, [0.0], version=b"9")
    elif case == "column":
        write_futures_file(path, batch, [0.0])
        _write(path, pq.read_table(path).drop_columns(["futures_xy_m"]))
    match = {"missing": "not found", "not-parquet": "not a readable Parquet",
             "version": "rap_futures_version", "column": "missing column"}[case]
    with pytest.raises(FuturesFileError, match=match) as info:
        read_futures(path)
    assert str(path) in str(info.value)
