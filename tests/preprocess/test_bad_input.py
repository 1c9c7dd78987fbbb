"""Bad input: each case names the file, the record and the byte offset, and never costs another
file its shard (or an earlier run its output)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from preprocess.config import OnError, PreprocessConfig
from preprocess.data.loader import load_samples
from preprocess.pipeline import run_preprocess
from preprocess.womd.tfrecord import encode_record
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes

D0 = scenario_to_proto_bytes(make_scenario(seed=0))
D1 = scenario_to_proto_bytes(make_scenario(seed=1))
OFFSET1 = 16 + len(D0)  # header (8 + 4) + data + footer (4) of record 0


def _nan_record() -> bytes:
    sc = make_scenario(seed=2)
    sc.tracks.xyz_m[1, 10, 0] = np.nan
    return scenario_to_proto_bytes(sc)


def _invalid_current_record() -> bytes:
    sc = make_scenario(seed=3, ooi_indices=(1, 3))
    sc.tracks.valid[3, 10] = False
    return scenario_to_proto_bytes(sc)


def _good() -> bytes:
    return encode_record(D0) + encode_record(D1)


def _truncated() -> bytes:
    return _good()[:-100]


def _crc() -> bytes:
    raw = bytearray(_good())
    raw[OFFSET1 + 12 + 50] ^= 0xFF  # a byte inside record 1's data
    return bytes(raw)


CASES: list[tuple[str, Callable[[], bytes], str]] = [
    (
        "truncated",
        _truncated,
        rf"record 1 at byte {OFFSET1}: record length \d+ runs beyond the end of the file",
    ),
    ("crc", _crc, rf"record 1 at byte {OFFSET1}: data CRC mismatch"),
    ("empty", lambda: b"", r"record 0 at byte 0: empty file \(0 bytes\)"),
    (
        "not_womd",
        lambda: encode_record(D0) + encode_record(b"\x00\x01 not a proto"),
        rf"record 1 at byte {OFFSET1}: not a WOMD",
    ),
    (
        "nan",
        lambda: encode_record(D0) + encode_record(_nan_record()),
        rf"record 1 at byte {OFFSET1}: non-finite value",
    ),
]


def _setup(tmp_path: Path, bad: bytes) -> tuple[Path, Path, Path]:
    folder = tmp_path / "in"
    folder.mkdir()
    good = folder / "a_good.tfrecord"
    good.write_bytes(_good())
    bad_path = folder / "b_bad.tfrecord"
    bad_path.write_bytes(bad)
    return folder, good, bad_path


def _assert_good_shard_whole(out: Path) -> None:
    table = pq.read_table(out / "a_good.tfrecord.parquet")
    assert table.num_rows == 2 and table.column("scenario_id").to_pylist() == [
        "synthetic-0",
        "synthetic-1",
    ]
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


@pytest.mark.parametrize(("name", "make", "message"), CASES, ids=[c[0] for c in CASES])
def test_bad_file_fails_alone_with_its_location(
    tmp_path: Path, name: str, make: Callable[[], bytes], message: str
) -> None:
    folder, _, bad_path = _setup(tmp_path, make())
    out = tmp_path / "out"
    summary = run_preprocess([folder], out, show_progress=False)
    assert summary.exit_code == 1
    statuses = {r.shard: r.status for r in summary.reports}
    assert statuses == {"a_good.tfrecord.parquet": "written", "b_bad.tfrecord.parquet": "failed"}
    (error,) = summary.failed[0].errors
    assert error.startswith(f"{bad_path}: ")
    assert re.search(message, error), error
    assert not (out / "b_bad.tfrecord.parquet").exists()
    _assert_good_shard_whole(out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files_by_status"] == {"failed": 1, "written": 1}
    assert manifest["errors"] == [error]


@pytest.mark.parametrize(("name", "make", "message"), CASES, ids=[c[0] for c in CASES])
def test_skip_mode_keeps_good_records_of_content_errors(
    tmp_path: Path, name: str, make: Callable[[], bytes], message: str
) -> None:
    folder, _, bad_path = _setup(tmp_path, make())
    out = tmp_path / "out"
    summary = run_preprocess(
        [folder], out, PreprocessConfig(on_error=OnError.SKIP), show_progress=False
    )
    bad = next(r for r in summary.reports if r.shard == "b_bad.tfrecord.parquet")
    if name in ("not_womd", "nan"):  # content error: record 1 skipped, record 0 kept
        assert bad.status == "written" and bad.samples == 1 and bad.skips == {"bad_record": 1}
        assert re.search(message, bad.errors[0])
        assert pq.read_table(out / "b_bad.tfrecord.parquet").num_rows == 1
        assert summary.exit_code == 0
    else:  # broken framing fails the file in both modes
        assert bad.status == "failed" and summary.exit_code == 1
    _assert_good_shard_whole(out)


def test_invalid_current_step_is_a_counted_skip_with_location(tmp_path: Path) -> None:
    folder, _, bad_path = _setup(
        tmp_path, encode_record(D0) + encode_record(_invalid_current_record())
    )
    summary = run_preprocess([folder], tmp_path / "out", show_progress=False)
    assert summary.exit_code == 0
    bad = next(r for r in summary.reports if r.shard == "b_bad.tfrecord.parquet")
    assert bad.samples == 1 and bad.skips == {"agent_invalid_at_current_step": 1}
    tid = int(make_scenario(seed=3).tracks.ids[3])
    assert bad.skip_examples == [
        f"{bad_path.resolve()}: record 1 at byte {OFFSET1}: agent_invalid_at_current_step: "
        f"track {tid} invalid at current step 10"
    ]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["skips"] == {"agent_invalid_at_current_step": 1}


@pytest.mark.parametrize("overwrite", [False, True], ids=["replaced-input", "overwrite"])
def test_earlier_shard_of_a_now_failing_file_is_moved_aside(
    tmp_path: Path, overwrite: bool
) -> None:
    # The input is replaced by a broken one (or redone with --overwrite): the earlier shard
    # is not this input's any more, so it must not stay where loaders read (`*.parquet`),
    # but its bytes are not lost either.
    folder, good, _ = _setup(tmp_path, _good())
    out = tmp_path / "out"
    assert run_preprocess([folder], out, show_progress=False).exit_code == 0
    before = (out / "b_bad.tfrecord.parquet").read_bytes()
    (folder / "b_bad.tfrecord").write_bytes(_truncated())
    summary = run_preprocess([folder], out, overwrite=overwrite, show_progress=False)
    assert summary.exit_code == 1
    assert not (out / "b_bad.tfrecord.parquet").exists()
    previous = out / "b_bad.tfrecord.parquet.previous"
    assert previous.read_bytes() == before  # not lost, not corrupted
    (failed,) = summary.failed
    assert failed.previous_shard == str(previous)
    assert any("moved to b_bad.tfrecord.parquet.previous" in e for e in failed.errors)
    _assert_good_shard_whole(out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files_by_status"] == {"failed": 1, "kept": 1} if not overwrite else {
        "failed": 1, "written": 1,
    }  # fmt: skip
    assert manifest["totals"]["samples"] == 2  # the good shard only
    assert load_samples(out).scenario_id == ["synthetic-0", "synthetic-1"]
