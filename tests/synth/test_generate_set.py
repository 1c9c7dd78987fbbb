"""`rap synth generate` writes one set: an earlier set is refused or replaced whole.

An output folder holding a set is refused (nothing touched); `--overwrite` replaces it and
removes the files the old set had and the new one lacks (extra record files, futures.parquet),
so `scenes.parquet` and the records always agree. An interrupted or failed run leaves nothing
of itself (no record file that looks complete) and the earlier set unchanged.
"""

from __future__ import annotations

import errno
from pathlib import Path

import pytest
from typer.testing import CliRunner

import synth.generate as generate
from rapcli.main import app
from synth.generate import SynthConfig, read_labels, run_generate

runner = CliRunner()


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _records(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("*.tfrecord-*"))


@pytest.fixture
def earlier(tmp_path: Path) -> Path:
    """A folder with a 4-scene, 2-file set with futures, and a file of the user's."""
    out = tmp_path / "set"
    run_generate(SynthConfig(scenes=4, seed=1, files=2, resample=2), out, show_progress=False)
    (out / "notes.txt").write_text("mine")
    return out


def test_a_folder_holding_a_set_is_refused_untouched(earlier: Path) -> None:
    before = _snapshot(earlier)
    result = runner.invoke(app, ["synth", "generate", "--out", str(earlier), "--scenes", "2",
                                 "--no-progress"])
    assert result.exit_code == 2, result.output
    assert "already holds a generated set" in result.output and "--overwrite" in result.output
    assert len([line for line in result.output.splitlines() if "error" in line]) == 1
    assert _snapshot(earlier) == before


def test_overwrite_replaces_the_set_whole(earlier: Path) -> None:
    result = runner.invoke(app, ["synth", "generate", "--out", str(earlier), "--scenes", "2",
                                 "--overwrite", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert _records(earlier) == ["synth.tfrecord-00000-of-00001"]
    assert not (earlier / "futures.parquet").exists()  # the old set's, not this one's
    assert len(read_labels(earlier)) == 2
    assert (earlier / "notes.txt").read_text() == "mine"  # not part of any set
    assert not [p for p in earlier.iterdir() if p.name.startswith(".")]
    fresh = earlier.parent / "fresh"
    run_generate(SynthConfig(scenes=2), fresh, show_progress=False)
    assert _snapshot(fresh)["synth.tfrecord-00000-of-00001"] == \
        _snapshot(earlier)["synth.tfrecord-00000-of-00001"]


def test_overwrite_then_preprocess_sees_only_the_new_scenes(earlier: Path) -> None:
    from preprocess.pipeline import run_preprocess

    run_generate(SynthConfig(scenes=2, seed=3), earlier, show_progress=False, overwrite=True)
    summary = run_preprocess([earlier], earlier.parent / "shards", show_progress=False)
    assert sum(r.records for r in summary.reports) == len(read_labels(earlier)) == 2


@pytest.mark.parametrize("error", [KeyboardInterrupt(), OSError(errno.ENOSPC, "No space left")])
def test_an_interrupted_or_failed_run_leaves_nothing_of_itself(
    earlier: Path, monkeypatch: pytest.MonkeyPatch, error: BaseException
) -> None:
    before = _snapshot(earlier)
    original = generate._write_labels

    def fail_after_records(path: Path, rows: list) -> None:  # type: ignore[type-arg]
        assert any(path.parent.glob("*.tfrecord-*"))  # the records are whole by now
        raise error

    monkeypatch.setattr(generate, "_write_labels", fail_after_records)
    result = runner.invoke(app, ["synth", "generate", "--out", str(earlier), "--scenes", "3",
                                 "--overwrite", "--no-progress"])
    monkeypatch.setattr(generate, "_write_labels", original)
    if isinstance(error, KeyboardInterrupt):
        assert result.exit_code == 130, result.output
        assert "nothing of this run was kept" in result.output
        assert f"what {earlier} held before is unchanged" in result.output
    else:
        assert result.exit_code == 2, result.output
        assert "error: disk full" in result.output and "Traceback" not in result.output
    assert _snapshot(earlier) == before
    assert not [p for p in earlier.iterdir() if p.name.startswith(".")]


def test_out_a_regular_file_is_one_line(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("keep")
    result = runner.invoke(app, ["synth", "generate", "--out", str(afile), "--scenes", "2"])
    assert result.exit_code == 2 and "'--out'" in result.output, result.output
    assert afile.read_text() == "keep"


def test_a_killed_runs_staging_is_removed_by_the_next_run(earlier: Path) -> None:
    """kill -9 leaves a staging folder; the next run removes it unless its process lives."""
    import os
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(gone.stdout)
    from rapio.atomic import HOST_TAG

    prefix = generate.STAGING_PREFIX
    stale = earlier / f"{prefix}{dead_pid}.{HOST_TAG}-abc"
    older = earlier / f"{prefix}q1w2e3"  # a name from before the PID was part of it
    live = earlier / f"{prefix}{os.getpid()}.{HOST_TAG}-def"
    other_host = earlier / f"{prefix}{dead_pid}.zzzzzz-ghi"  # recent: its writer may live
    for folder in (stale, older, live, other_host):
        folder.mkdir()
        (folder / "synth.tfrecord-00000-of-00001").write_bytes(b"half")
    run_generate(SynthConfig(scenes=2, seed=2), earlier, show_progress=False, overwrite=True)
    assert not stale.exists() and not older.exists()
    assert (live / "synth.tfrecord-00000-of-00001").read_bytes() == b"half"
    assert (other_host / "synth.tfrecord-00000-of-00001").read_bytes() == b"half"
    assert len(read_labels(earlier)) == 2
    left = {p.name for p in earlier.iterdir() if p.name.startswith(prefix)}
    assert left == {live.name, other_host.name}  # this run's own staging folder is gone too


def test_a_refused_run_removes_nothing(earlier: Path) -> None:
    stale = earlier / f"{generate.STAGING_PREFIX}q1w2e3"
    stale.mkdir()
    with pytest.raises(generate.ExistingSetError):
        run_generate(SynthConfig(scenes=2), earlier, show_progress=False)
    assert stale.is_dir()
