"""Ctrl-C and a killed worker of `rap synth generate --workers 2`, with real processes.

As for `rap preprocess` (tests/preprocess/test_interrupts.py): the command runs as a
subprocess in its own session, the test waits until both workers run and the first record
file is being written into the staging folder, then sends Ctrl-C to the process group or
kill -9 to one worker. Asserted: the message, the exit code, no process left, no staging
folder, and the set that OUT held before unchanged byte for byte.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.procs import alive, children, default_sigint

pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc"),
    pytest.mark.slow,  # real processes: interpreter and import start-up, a few seconds each
]

SCENES = 3000  # far more than are generated before the signal goes


def _rap(*args: str) -> list[str]:
    return [sys.executable, "-m", "rapcli.main", "synth", "generate", *args, "--no-progress"]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "200"}


def _workers(pid: int) -> list[int]:
    """Pool workers of ``pid``: its spawned children (not multiprocessing's resource tracker)."""
    return children(pid, b"spawn_main")


def _snapshot(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()}


def _run_and_signal(tmp_path: Path, send: Callable[[subprocess.Popen[str], list[int]], None]
                    ) -> tuple[int, str, list[int], Path, dict[str, bytes]]:
    out = tmp_path / "out"
    first = subprocess.run(_rap("--out", str(out), "--scenes", "4", "--seed", "1"),
                           capture_output=True, text=True, env=_env())  # fmt: skip
    assert first.returncode == 0, first.stderr
    before = _snapshot(out)
    proc = subprocess.Popen(
        _rap("--out", str(out), "--scenes", str(SCENES), "--files", "2", "--workers", "2",
             "--overwrite"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
        start_new_session=True, preexec_fn=default_sigint,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not (len(_workers(proc.pid)) == 2 and list(out.glob(".synth-staging-*/.*.tmp"))):
        if proc.poll() is not None:
            pytest.fail(f"run ended (rc {proc.returncode}) before it was under way: "
                        f"{proc.communicate()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("timed out waiting for the workers and the first record file")
        time.sleep(0.05)
    workers = _workers(proc.pid)
    send(proc, workers)
    stdout, stderr = proc.communicate(timeout=60)
    return proc.returncode, stdout + stderr, workers, out, before


def _assert_nothing_left(out: Path, workers: list[int], before: dict[str, bytes]) -> None:
    deadline = time.monotonic() + 5
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in workers if alive(p)], "worker processes outlived the run"
    assert list(out.glob(".synth-staging-*")) == []  # no half-written set
    assert list(out.glob(".*.tmp")) == []
    assert _snapshot(out) == before  # the earlier set, untouched


def test_ctrl_c_stops_the_workers_and_keeps_the_earlier_set(tmp_path: Path) -> None:
    rc, text, workers, out, before = _run_and_signal(
        tmp_path, lambda proc, _: os.killpg(proc.pid, signal.SIGINT))  # the terminal's Ctrl-C
    assert rc == 130, text
    assert "interrupted (Ctrl-C): nothing of this run was kept" in " ".join(text.split())
    assert "Traceback" not in text
    _assert_nothing_left(out, workers, before)


def test_a_killed_worker_fails_the_run_naming_its_scenes(tmp_path: Path) -> None:
    victim: list[int] = []

    def kill_one(proc: subprocess.Popen[str], workers: list[int]) -> None:
        victim.append(workers[0])
        os.kill(workers[0], signal.SIGKILL)

    rc, text, workers, out, before = _run_and_signal(tmp_path, kill_one)
    assert rc == 1, text
    line = " ".join(text.split())
    assert f"worker process {victim[0]} was killed by SIGKILL" in line
    assert "error: scenes " in line and "of synth.tfrecord-0000" in line
    assert "nothing of this run was kept" in line
    assert "Traceback" not in text
    assert len(text.strip().splitlines()) == 1, text
    _assert_nothing_left(out, workers, before)


def test_sigterm_stops_the_workers_and_keeps_the_earlier_set(tmp_path: Path) -> None:
    rc, text, workers, out, before = _run_and_signal(
        tmp_path, lambda proc, _: os.kill(proc.pid, signal.SIGTERM))  # `kill PID`
    assert rc == 143, text  # 128 + SIGTERM, as a shell reports it
    assert "interrupted (SIGTERM): nothing of this run was kept" in " ".join(text.split())
    assert "Traceback" not in text
    _assert_nothing_left(out, workers, before)
