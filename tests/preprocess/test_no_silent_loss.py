"""Preprocessing never loses or mixes data silently.

Each test names the case it guards against; each asserts the message a user sees and that
nothing else was lost.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest

from preprocess.config import OnError, PreprocessConfig
from preprocess.data.loader import iter_batches, load_samples
from preprocess.inputs import scan_inputs
from preprocess.pipeline import NoInputError, render_summary, run_preprocess
from preprocess.shards.manifest import LOCK_NAME, merge_manifest, write_part
from preprocess.shards.reader import CorruptShardError, MixedConfigError
from preprocess.shards.verify import ShardState, verify_shards
from preprocess.womd.tfrecord import encode_record, write_records
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes


def _record(seed: int, scenario_id: str | None = None) -> bytes:
    sc = make_scenario(seed=seed)
    if scenario_id is not None:
        sc.scenario_id = scenario_id
    return scenario_to_proto_bytes(sc)


def _write(path: Path, seeds: list[int]) -> Path:
    write_records(path, [_record(s) for s in seeds])
    return path


def _run(inputs: list[Path | str], out: Path, **kwargs: object):  # type: ignore[no-untyped-def]
    return run_preprocess(inputs, out, show_progress=False, **kwargs)  # type: ignore[arg-type]


def test_name_clash_is_refused_by_every_shard_of_a_split_run(tmp_path: Path) -> None:
    a = _write(tmp_path / "a" / "part.tfrecord", [0])
    b = _write(tmp_path / "b" / "part.tfrecord", [1])
    for i in range(2):  # each host sees all inputs, so each refuses, whichever file it gets
        with pytest.raises(ValueError, match="same file name") as info:
            _run([a, b], tmp_path / "out", shard=(i, 2))
        assert str(a.resolve()) in str(info.value) and str(b.resolve()) in str(info.value)
    assert not list((tmp_path / "out").glob("*.parquet"))


def test_same_name_from_another_folder_in_a_later_run_fails_instead_of_replacing(
    tmp_path: Path,
) -> None:
    a = _write(tmp_path / "a" / "part.tfrecord", [0])
    b = _write(tmp_path / "b" / "part.tfrecord", [1, 2])
    out = tmp_path / "out"
    assert _run([a], out).exit_code == 0
    before = (out / "part.tfrecord.parquet").read_bytes()
    second = _run([b], out)
    assert second.exit_code == 1
    (error,) = second.failed[0].errors
    assert "already holds another input with the same file name" in error
    assert str(a.resolve()) in error
    assert (out / "part.tfrecord.parquet").read_bytes() == before  # a's shard untouched
    assert _run([b], out, overwrite=True).reports[0].samples == 2  # the explicit way


def test_replaced_input_of_equal_size_and_mtime_is_redone(tmp_path: Path) -> None:
    path = tmp_path / "in" / "x.tfrecord"
    write_records(path, [_record(0, "scene-aaaa")])
    out = tmp_path / "out"
    assert _run([path], out).reports[0].status == "written"
    st = path.stat()
    write_records(path, [_record(0, "scene-bbbb")])  # same length id: same size
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    again = _run([path], out)
    assert again.reports[0].status == "written"  # the head/tail digest changed
    assert load_samples(out).scenario_id == ["scene-bbbb"]
    assert _run([path], out).reports[0].status == "kept"


def test_unusable_inputs_are_reported_and_no_input_fails(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    good = _write(folder / "a.tfrecord", [0])
    (folder / "b.tfrecord").symlink_to(folder / "gone.tfrecord")  # dangling
    (folder / "c.tfrecord").symlink_to(folder / "c.tfrecord")  # loop
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no records here")
    scan = scan_inputs([folder, empty])
    assert scan.files == [good.resolve()]
    assert sorted(scan.problems) == sorted([
        f"input {folder / 'b.tfrecord'}: dangling symlink (-> {folder / 'gone.tfrecord'}: "
        "No such file or directory)",
        f"input {folder / 'c.tfrecord'}: symlink loop (-> {folder / 'c.tfrecord'})",
        f"input {empty}: folder holds no file whose name contains 'tfrecord'",
    ])  # fmt: skip
    summary = _run([folder, empty], tmp_path / "out")
    assert summary.reports[0].status == "written"
    assert summary.exit_code == 1  # the good file is written, the problems still count
    assert summary.input_problems == scan.problems
    with pytest.raises(NoInputError, match="no input file found") as info:
        _run([empty, folder / "b.tfrecord"], tmp_path / "out2")
    assert "dangling symlink" in str(info.value) and "folder holds no file" in str(info.value)


def test_own_outputs_are_never_inputs_even_through_a_glob(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    for i in range(2):
        _write(folder / f"p{i}.tfrecord", [i])
    first = _run([folder / "*"], folder)  # --out is the input folder, inputs by a glob
    again = _run([folder / "*"], folder)
    assert [r.status for r in first.reports] == ["written", "written"]
    assert [r.status for r in again.reports] == ["kept", "kept"], again.reports
    assert again.exit_code == 0 and not again.input_problems


def test_manifest_marks_stale_parts_and_totals_count_present_shards(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    paths = [_write(folder / f"p{i}.tfrecord", [i]) for i in range(3)]
    out = tmp_path / "out"
    _run([folder], out)
    paths[2].unlink()  # an input gone from the folder
    (out / "p1.tfrecord.parquet").unlink()  # a shard deleted behind the manifest's back
    summary = _run([paths[0]], out)
    manifest = summary.manifest
    assert manifest["stale"] == {
        "p1.tfrecord.parquet": "its shard file is missing; its input is not among the inputs "
        "of the latest run",
        "p2.tfrecord.parquet": "its input is not among the inputs of the latest run",
    }
    assert manifest["totals"]["samples"] == 2  # p0 and p2 are on disk, p1 is not
    assert manifest["totals"]["samples"] == len(load_samples(out))


def test_manifest_merges_wait_for_the_lock(tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    write_part(out, "a.parquet", {"shard": "a.parquet", "status": "failed"})
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as another process merging right now
    done = threading.Event()
    thread = threading.Thread(target=lambda: (merge_manifest(out), done.set()))
    thread.start()
    time.sleep(0.3)
    assert not done.is_set() and not (out / "manifest.json").exists()
    write_part(out, "b.parquet", {"shard": "b.parquet", "status": "failed"})
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
    thread.join(5)
    assert done.is_set()
    assert json.loads((out / "manifest.json").read_text())["files"] == 2


def test_corrupt_shard_is_named_by_verify_and_by_the_loader(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    _write(folder / "a.tfrecord", [0, 1])
    _write(folder / "b.tfrecord", [2])
    out = tmp_path / "out"
    _run([folder], out)
    assert [c.state for c in verify_shards(out).checks] == [ShardState.OK, ShardState.OK]
    shard = out / "a.tfrecord.parquet"
    raw = bytearray(shard.read_bytes())
    raw[len(raw) // 3] ^= 0xFF  # inside a data page
    shard.write_bytes(bytes(raw))
    report = verify_shards(out)
    (bad,) = report.bad
    assert bad.shard == "a.tfrecord.parquet"
    assert report.messages[0].startswith(f"{shard}: ")
    with pytest.raises(CorruptShardError, match=str(shard)):
        load_samples(out)
    assert len(load_samples(out / "b.tfrecord.parquet")) == 1  # the other shard still reads


def test_shards_of_two_configs_are_refused_by_every_loader_entry_point(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    a = _write(folder / "a.tfrecord", [0])
    b = _write(folder / "b.tfrecord", [1])
    out = tmp_path / "out"
    _run([a], out)
    _run([b], out, config=PreprocessConfig(max_map_chunks=16))
    for read in (lambda: next(iter_batches(out)), lambda: load_samples(out)):
        with pytest.raises(MixedConfigError) as info:
            read()
        assert "a.tfrecord.parquet" in str(info.value) and "b.tfrecord.parquet" in str(info.value)


def _with_bad_record(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode_record(_record(0)) + encode_record(b"\x00\x01 not a proto"))
    return path


def test_rerun_with_other_on_error_states_what_it_kept(tmp_path: Path) -> None:
    # --on-error is not in the config hash (it does not change what a sample holds); instead
    # a fail run never keeps a shard a skip run wrote with holes, and a re-run says what it kept.
    bad = _with_bad_record(tmp_path / "in" / "bad.tfrecord")
    good = _write(tmp_path / "in" / "good.tfrecord", [1])
    out = tmp_path / "out"
    skip = PreprocessConfig(on_error=OnError.SKIP)
    assert _run([bad, good], out, config=skip).exit_code == 0
    kept = _run([bad, good], out, config=skip)
    assert [(r.status, r.bad_records, r.on_error) for r in kept.reports] == [
        ("kept", 1, "skip"), ("kept", 0, "skip"),
    ]  # fmt: skip
    from rich.console import Console

    console = Console(record=True, width=100)
    render_summary(kept, console)
    text = " ".join(console.export_text().split())
    assert "kept 2 complete shards of earlier runs" in text
    assert "1 of them made with --on-error skip hold 1 skipped bad records" in text
    strict = _run([bad, good], out)  # --on-error fail: the shard with a hole is redone
    assert {r.shard: r.status for r in strict.reports} == {
        "bad.tfrecord.parquet": "failed", "good.tfrecord.parquet": "kept",
    }  # fmt: skip
    assert not (out / "bad.tfrecord.parquet").exists()
    assert (out / "bad.tfrecord.parquet.previous").is_file()


def test_stale_temporaries_of_a_crashed_run_are_removed(tmp_path: Path) -> None:
    path = _write(tmp_path / "in" / "a.tfrecord", [0])
    out = tmp_path / "out"
    (out / "_manifest").mkdir(parents=True)
    dead = 2**22 + 12345  # above the default pid_max: no such process
    leftovers = [
        out / f".a.tfrecord.parquet.{dead}.0123abcd.tmp",
        out / "_manifest" / f".a.tfrecord.parquet.json.{dead}.0123abcd.tmp",
    ]
    for p in leftovers:
        p.write_bytes(b"half a shard")
    summary = _run([path], out)
    assert sorted(summary.removed_temporaries) == sorted(leftovers)
    assert not any(p.exists() for p in leftovers)
    assert summary.reports[0].status == "written"
