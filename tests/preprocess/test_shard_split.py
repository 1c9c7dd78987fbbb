"""`rap preprocess --shard i/n` in n processes at once == one run (docs/scale-out.md).

The n processes write into one folder as the tasks of a Slurm array or a Kubernetes indexed job
would; the shards must hold the same rows and footer, and the merged manifest must be the same,
as one process over all files. What says when, how long or where a file was made differs
between any two runs, one process or not, and is left out: timings, the merge time, pid and
host, and so the file's digest and its size (the footer holds the timings). The
separate-folders recipe (copy, then one plain run) is checked too.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from preprocess.pipeline import run_preprocess
from preprocess.shards.manifest import PARTS_DIR
from preprocess.womd.tfrecord import write_records
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes

REPO_ROOT = Path(__file__).resolve().parents[2]
FILES = 5
SHARDS = 3

# Fields that say when, how long or where, not what: they differ between any two runs.
_RUN_FIELDS = ("merged_at", "timings_s", "pid", "host", "blake2b", "bytes")


def _write_inputs(folder: Path) -> list[Path]:
    paths = []
    for f in range(FILES):
        records = [scenario_to_proto_bytes(make_scenario(seed=100 + 10 * f + r)) for r in range(2)]
        path = folder / f"train.tfrecord-{f:05d}-of-{FILES:05d}"
        write_records(path, records)
        paths.append(path)
    return paths


def _without_run_fields(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _without_run_fields(v) for k, v in obj.items() if k not in _RUN_FIELDS}
    if isinstance(obj, list):
        return [_without_run_fields(v) for v in obj]
    return obj


def _manifest(out: Path) -> dict[str, Any]:
    return _without_run_fields(json.loads((out / "manifest.json").read_text()))


def _shards(out: Path) -> dict[str, tuple[dict[str, Any], Any]]:
    """Per shard file: its footer metadata (run fields left out) and its rows."""
    found = {}
    for path in sorted(out.glob("*.parquet")):
        table = pq.read_table(path)
        meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
        meta = {k: _without_run_fields(json.loads(v)) if v.startswith("{") else v
                for k, v in meta.items()}  # fmt: skip
        found[path.name] = (meta, table.replace_schema_metadata(None).to_pydict())
    return found


@pytest.mark.slow  # three CLI processes: 12 s at load average 10 on 2 cores
def test_n_processes_with_shard_equal_one_run(tmp_path: Path) -> None:
    _write_inputs(tmp_path / "in")
    one = tmp_path / "one"
    assert run_preprocess([tmp_path / "in"], one, show_progress=False).exit_code == 0

    split = tmp_path / "split"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO_ROOT)}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "rapcli",
                "preprocess",
                str(tmp_path / "in"),
                "--out",
                str(split),
                "--shard",
                f"{i}/{SHARDS}",
                "--no-progress",
            ],
            cwd=REPO_ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )  # fmt: skip
        for i in range(SHARDS)
    ]
    for proc in procs:
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 0, out

    shards = _shards(one)
    assert len(shards) == FILES
    assert _shards(split) == shards
    merged = _manifest(split)
    assert merged == _manifest(one)
    assert merged["files_by_status"] == {"written": FILES} and merged["stale"] == {}
    assert merged["totals"]["samples"] == 2 * FILES


def test_separate_folders_joined_by_one_plain_run(tmp_path: Path) -> None:
    inputs = _write_inputs(tmp_path / "in")
    one = tmp_path / "one"
    assert run_preprocess([tmp_path / "in"], one, show_progress=False).exit_code == 0
    joined = tmp_path / "joined"
    (joined / PARTS_DIR).mkdir(parents=True)
    for i in range(SHARDS):  # each task in its own folder
        own = tmp_path / f"task{i}"
        run_preprocess([tmp_path / "in"], own, shard=(i, SHARDS), show_progress=False)
        for shard in own.glob("*.parquet"):
            shutil.copy2(shard, joined / shard.name)
        for part in (own / PARTS_DIR).glob("*.json"):
            shutil.copy2(part, joined / PARTS_DIR / part.name)
    summary = run_preprocess([tmp_path / "in"], joined, show_progress=False)
    assert [r.status for r in summary.reports] == ["kept"] * len(inputs)  # nothing redone
    assert _shards(joined) == _shards(one)
    merged = _manifest(joined)
    assert merged["files_by_status"] == {"kept": FILES} and merged["stale"] == {}
    assert merged["totals"] == _manifest(one)["totals"]
