"""Interrupts and dead workers of `rap preprocess --workers 2`, with real processes (item 2).

Each test starts the command as a subprocess in its own session (as a terminal would run it),
waits until two files are being written, then sends a signal: Ctrl-C to the whole process
group, SIGTERM or SIGKILL to the parent, or kill -9 to one worker. It asserts the message, the
exit code, the manifest of what was finished, no temporary file and no process left.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from preprocess.womd.tfrecord import write_records
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes
from tests.procs import alive, children, default_sigint

# Each test spawns real processes (a few seconds on an idle machine, mostly interpreter and
# import start-up), hence `slow`.
pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc"),
    pytest.mark.slow,
]

RECORD = scenario_to_proto_bytes(make_scenario(seed=0))
BIG = 800  # records: enough to be interrupted mid-file (signals go as soon as both are open)


def _inputs(folder: Path, sizes: dict[str, int]) -> Path:
    for name, n in sizes.items():
        write_records(folder / f"{name}.tfrecord", [RECORD] * n)
    return folder


def _start(inputs: Path, out: Path) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "rapcli.main", "preprocess", str(inputs), "--out", str(out),
           "--workers", "2", "--no-progress"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "120"}
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True, preexec_fn=default_sigint,
    )  # fmt: skip


def _wait_for(condition: Callable[[], bool], proc: subprocess.Popen[str], what: str) -> None:
    deadline = time.monotonic() + 90
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"run ended (rc {proc.returncode}) before {what}:\n{out}\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _temporaries(out: Path) -> list[Path]:
    return sorted(out.glob(".*.tmp")) + sorted(out.glob("_manifest/.*.tmp"))


def _running_big_files(out: Path) -> bool:
    return (out / "_manifest" / "a.tfrecord.parquet.json").is_file() and len(
        list(out.glob(".*.tmp"))
    ) == 2


def _assert_no_process_left(pids: list[int]) -> None:
    deadline = time.monotonic() + 5
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in pids if alive(p)], "worker processes outlived the run"


def _interrupt(tmp_path: Path, send: Callable[[subprocess.Popen[str]], None]):  # type: ignore[no-untyped-def]
    inputs = _inputs(tmp_path / "in", {"a": 1, "b": BIG, "c": BIG})
    out = tmp_path / "out"
    proc = _start(inputs, out)
    _wait_for(lambda: _running_big_files(out), proc, "two files were being written")
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    start = time.monotonic()
    send(proc)
    stdout, stderr = proc.communicate(timeout=30)
    return proc.returncode, stdout, stderr, time.monotonic() - start, workers, out


@pytest.mark.parametrize(
    ("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"]
)
def test_interrupt_stops_workers_and_keeps_what_was_finished(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    def send(proc: subprocess.Popen[str]) -> None:
        if sig is signal.SIGINT:
            os.killpg(proc.pid, sig)  # Ctrl-C: the terminal signals the whole group
        else:
            os.kill(proc.pid, sig)  # `kill PID`: the parent only

    rc, stdout, stderr, took_s, workers, out = _interrupt(tmp_path, send)
    assert rc == code, (stdout, stderr)
    assert took_s < 10.0
    text = " ".join((stdout + stderr).split())
    assert f"error: interrupted by {sig.name}: 1 of 3 files finished" in text
    assert "run the same command again to do the rest" in text
    assert "Traceback" not in stdout + stderr
    _assert_no_process_left(workers)
    assert _temporaries(out) == []
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files_by_status"] == {"written": 1}
    assert [p["shard"] for p in manifest["parts"]] == ["a.tfrecord.parquet"]
    assert sorted(p.name for p in out.glob("*.parquet")) == ["a.tfrecord.parquet"]


def test_killed_parent_takes_its_workers_and_the_next_run_cleans_up(tmp_path: Path) -> None:
    rc, _, _, _, workers, out = _interrupt(tmp_path, lambda p: os.kill(p.pid, signal.SIGKILL))
    assert rc == -signal.SIGKILL
    _assert_no_process_left(workers)  # PR_SET_PDEATHSIG
    leftovers = _temporaries(out)
    assert len(leftovers) == 2  # nobody could remove them: the next run does
    # The next run (one big file made small, so that it finishes quickly).
    write_records(tmp_path / "in" / "b.tfrecord", [RECORD])
    write_records(tmp_path / "in" / "c.tfrecord", [RECORD])
    result = subprocess.run(
        [sys.executable, "-m", "rapcli.main", "preprocess", str(tmp_path / "in"), "--out",
         str(out), "--no-progress"],
        capture_output=True, text=True, env={**os.environ, "COLUMNS": "120"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    text = " ".join((result.stdout + result.stderr).split())
    assert "removed 2 temporary files left by an earlier, interrupted run" in text
    assert _temporaries(out) == []


def test_a_worker_killed_mid_file_fails_only_that_file(tmp_path: Path) -> None:
    inputs = _inputs(tmp_path / "in", {"a": 1, "b": BIG, "c": 40, "d": 1})
    out = tmp_path / "out"
    proc = _start(inputs, out)

    def holding_b() -> bool:
        return bool(list(out.glob(".b.tfrecord.parquet.*.tmp")))

    _wait_for(holding_b, proc, "file b was being written")
    (tmp,) = out.glob(".b.tfrecord.parquet.*.tmp")
    victim = int(tmp.name.rsplit(".", 3)[1])  # the pid in the temporary's name
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, (stdout, stderr)
    text = " ".join((stdout + stderr).split())
    assert (
        f"{inputs / 'b.tfrecord'}: worker process {victim} was killed by SIGKILL "
        "(kill -9, or the out-of-memory killer) while processing this file"
    ) in text
    assert "Traceback" not in stdout + stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["files_by_status"] == {"failed": 1, "written": 3}
    assert sorted(p.name for p in out.glob("*.parquet")) == [
        "a.tfrecord.parquet", "c.tfrecord.parquet", "d.tfrecord.parquet",
    ]  # fmt: skip
    assert manifest["totals"]["records"] == 42
    assert _temporaries(out) == []
