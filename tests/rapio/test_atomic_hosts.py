"""Temporaries of writers on other hosts sharing a folder are not swept as stale.

`rap preprocess --shard i/n` on several hosts writes into one folder; each run sweeps the
temporaries of dead writers when it starts. A pid names a process on its own host only, so a
temporary of another host (its host tag differs) must survive unless it is a day old.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

from rapio.atomic import FOREIGN_TEMP_MAX_AGE_S, HOST_TAG, remove_stale_temporaries, temp_path_for


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temp_names_carry_this_hosts_tag(tmp_path: Path) -> None:
    name = temp_path_for(tmp_path / "a.parquet").name
    assert name.startswith(f".a.parquet.{os.getpid()}.{HOST_TAG}-") and name.endswith(".tmp")
    assert len(HOST_TAG) == 6


def test_other_hosts_temporaries_are_kept_until_a_day_old(tmp_path: Path) -> None:
    dead = _dead_pid()  # on another host this pid may well be a live writer
    other = "000000" if HOST_TAG != "000000" else "ffffff"
    busy = tmp_path / f".a.parquet.{dead}.{other}-0123abcd.tmp"
    old = tmp_path / f".b.parquet.{dead}.{other}-0123abcd.tmp"
    local = tmp_path / f".c.parquet.{dead}.{HOST_TAG}-0123abcd.tmp"
    legacy = tmp_path / f".d.parquet.{dead}.0123abcd.tmp"  # names without a host tag
    for path in (busy, old, local, legacy):
        path.write_text("x")
    stale = time.time() - FOREIGN_TEMP_MAX_AGE_S - 60
    os.utime(old, (stale, stale))
    removed = remove_stale_temporaries(tmp_path)
    assert sorted(removed) == sorted([old, local, legacy])
    assert busy.exists()
