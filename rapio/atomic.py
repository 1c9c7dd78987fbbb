"""Atomic file writes: the one implementation every package of the toolkit uses.

A file is written under a unique hidden temporary name in its own folder (same filesystem, so
the final `os.replace` is atomic on POSIX) and renamed over the target only once it is whole.
A reader therefore sees the old file or the new one, never a half-written one; a crash or an
exception leaves the old file untouched and removes the temporary. Leftover temporaries of a
killed process match `TEMP_GLOB` and can be swept by the next run (`remove_stale_temporaries`);
so can the staging folders of `make_staging_dir` (`remove_stale_staging`).
Temporary names carry a tag of the host that writes them, so that processes on several hosts
writing into one shared folder (`rap preprocess --shard i/n`) never sweep each other's work.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Final

TEMP_SUFFIX: Final[str] = ".tmp"
TEMP_GLOB: Final[str] = ".*.tmp"
HOST_TAG: Final[str] = hashlib.blake2b(socket.gethostname().encode(), digest_size=3).hexdigest()
"""Six hex digits naming this host in temporary names (a pid means nothing on another host)."""
FOREIGN_TEMP_MAX_AGE_S: Final[float] = 24 * 3600.0
"""A temporary of another host untouched for this long is taken as left by a dead process."""


def temp_path_for(path: str | Path) -> Path:
    """Return a unique hidden temporary name beside `path` (pid, host tag and random tag in it)."""
    final = Path(path)
    tag = f"{HOST_TAG}-{uuid.uuid4().hex[:8]}"
    return final.with_name(f".{final.name}.{os.getpid()}.{tag}{TEMP_SUFFIX}")


@contextlib.contextmanager
def atomic_path(path: str | Path, mode: int = 0o644) -> Iterator[Path]:
    """Yield a temporary path to write; rename it over `path` if the block succeeds.

    The parent folder must exist. On any exception the temporary is removed and `path` keeps
    its old content (or stays absent).

    Args:
        path: the final file.
        mode: permission bits of the written file (temporaries are often created 0600).
    """
    final = Path(path)
    tmp = temp_path_for(final)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp}: nothing was written for {final}")
        os.chmod(tmp, mode)
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically (flushed and fsynced before the rename)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 `text` to `path` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(
    path: str | Path, obj: Any, indent: int | None = 2, sort_keys: bool = False
) -> None:
    """Write `obj` as JSON with a trailing newline, atomically."""
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove temporaries left in `folder` by processes that no longer run.

    A temporary whose embedded pid is a live process is kept (another writer may be busy).
    One written on another host (its host tag differs) is kept unless it has not been
    modified for `FOREIGN_TEMP_MAX_AGE_S`: this host cannot tell whether its writer lives.

    Returns:
        The removed paths.
    """
    removed: list[Path] = []
    for tmp in Path(folder).glob(TEMP_GLOB):
        parts = tmp.name.rsplit(".", 3)  # [".name", pid, "host-random" or "random", "tmp"]
        pid = int(parts[1]) if len(parts) == 4 and parts[1].isdigit() else None
        host = parts[2].split("-")[0] if len(parts) == 4 and "-" in parts[2] else HOST_TAG
        if _writer_gone(tmp, pid, host):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def make_staging_dir(folder: str | Path, prefix: str) -> Path:
    """Create a new hidden folder `{prefix}{pid}.{host tag}-{random}` in `folder`.

    A command that writes a whole set of files into it and moves them out once complete can
    sweep the folders of killed runs with `remove_stale_staging` (same rules as temporaries).
    """
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}.{HOST_TAG}-", dir=folder))


def remove_stale_staging(folder: str | Path, prefix: str) -> list[Path]:
    """Remove the `make_staging_dir` folders in `folder` left by processes that no longer run.

    The rules of `remove_stale_temporaries`: a folder of a live process (or of this one) is
    kept, one of another host only once untouched for `FOREIGN_TEMP_MAX_AGE_S`; a folder whose
    name carries no pid (an older layout) is taken as stale.

    Returns:
        The removed folders.
    """
    removed: list[Path] = []
    for staging in sorted(Path(folder).glob(f"{prefix}*")):
        if not staging.is_dir():
            continue
        parts = staging.name[len(prefix):].split(".", 1)  # [pid, "host-random"]
        tagged = len(parts) == 2 and parts[0].isdigit() and "-" in parts[1]
        pid = int(parts[0]) if tagged else None
        host = parts[1].split("-")[0] if tagged else HOST_TAG
        if _writer_gone(staging, pid, host):
            shutil.rmtree(staging, ignore_errors=True)
            removed.append(staging)
    return removed


def _writer_gone(path: Path, pid: int | None, host: str) -> bool:
    """Whether the process named in `path`'s name (pid, host tag) can no longer write to it."""
    if host != HOST_TAG:
        return _untouched_for(path, FOREIGN_TEMP_MAX_AGE_S)
    return pid is None or not (pid == os.getpid() or _alive(pid))


def _untouched_for(path: Path, seconds: float) -> bool:
    """Whether `path` was last modified more than `seconds` ago (False when it is gone)."""
    try:
        return time.time() - path.stat().st_mtime > seconds
    except OSError:
        return False


def _alive(pid: int) -> bool:
    """Whether `pid` is a running process (a zombie is not: it can write nothing).

    A killed worker whose parent died too is re-parented to the container's init, which may
    reap it late or never; `kill(pid, 0)` still succeeds on such a zombie, so /proc is asked.
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc (not Linux): trust kill()
    return stat.rsplit(")", 1)[-1].split()[:1] not in (["Z"], ["X"])


def remove_stale_outputs(folder: str | Path, names: tuple[str, ...],
                         written: list[Path]) -> list[Path]:
    """Remove the files of ``names`` in ``folder`` that this run did not write.

    A command that writes an optional file (a figure only with --plot, say) calls this after
    writing its set, so that a folder never holds this run's table beside an earlier run's
    figure.

    Returns:
        The removed paths.
    """
    keep = {Path(p).name for p in written}
    removed = []
    for name in names:
        path = Path(folder) / name
        if name not in keep and path.is_file():
            path.unlink()
            removed.append(path)
    return removed
