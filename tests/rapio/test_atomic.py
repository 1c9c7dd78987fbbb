import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rapio.atomic import atomic_path, atomic_write_json, atomic_write_text, remove_stale_temporaries


def test_write_replaces_whole_and_failure_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "a.json"
    atomic_write_json(target, {"b": 1, "a": 2}, sort_keys=True)
    assert target.read_text() == '{\n  "a": 2,\n  "b": 1\n}\n'
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash mid-write")
    assert target.read_text().startswith('{\n  "a": 2')
    assert list(tmp_path.iterdir()) == [target]  # the temporary is gone


def _temp_of(folder: Path, pid: int) -> Path:
    path = folder / f".shard.parquet.{pid}.abcd1234.tmp"
    path.write_text("x")
    return path


def test_stale_temporaries_of_dead_and_zombie_processes_are_removed(tmp_path: Path) -> None:
    atomic_write_text(tmp_path / "kept.txt", "kept")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    # A zombie: exited but not reaped (as a worker re-parented to an init that reaps late).
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 10
    while Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
        assert time.monotonic() < deadline
        time.sleep(0.02)
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        stale = [_temp_of(tmp_path, dead.pid), _temp_of(tmp_path, zombie.pid)]
        busy = _temp_of(tmp_path, live.pid)
        mine = _temp_of(tmp_path, os.getpid())
        removed = remove_stale_temporaries(tmp_path)
        assert sorted(removed) == sorted(stale)
        assert busy.exists() and mine.exists() and (tmp_path / "kept.txt").exists()
    finally:
        live.kill()
        live.wait()
        zombie.wait()
