"""The input files of `rap preprocess`: expanding files, folders and globs, and fingerprints.

Nothing named by the user is dropped silently: a dangling symlink, a symlink loop, a folder
that holds no TFRecord and a glob that matches nothing usable are each reported as a problem
with the path in it. The run's own outputs (shards, manifests, temporaries, the lock file)
are never taken as inputs, whatever glob the user gives.

A fingerprint identifies an input's content cheaply enough for 1 GB files: the size, the
modification time in nanoseconds and a blake2b digest of the first and last MiB. A complete
shard is kept by a re-run only for an input with the same fingerprint (docs/preprocess.md).
"""

from __future__ import annotations

import errno
import glob
import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

TFRECORD_MARK: Final[str] = "tfrecord"
"""A directory input contributes the files whose name contains this."""
FINGERPRINT_CHUNK_BYTES: Final[int] = 1 << 20
"""Bytes hashed at the head and at the tail of an input for its fingerprint (1 MiB each)."""
OUTPUT_NAMES: Final[frozenset[str]] = frozenset({"manifest.json", ".manifest.lock"})
"""Files a run writes into its output folder besides the shards."""
OUTPUT_SUFFIXES: Final[tuple[str, ...]] = (".parquet", ".parquet.previous", ".tmp")


@dataclass
class InputScan:
    """What `scan_inputs` found.

    Attributes:
        files: resolved input files, sorted, without duplicates.
        problems: one message per input that could not be used (dangling symlink, loop,
            folder without TFRecords, glob without a usable match), naming the path.
    """

    files: list[Path] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def is_own_output(path: Path) -> bool:
    """Whether a file is one `rap preprocess` writes (a shard, manifest, temporary, lock)."""
    name = path.name
    return (
        name in OUTPUT_NAMES
        or name.endswith(OUTPUT_SUFFIXES)
        or path.parent.name == "_manifest"
    )


def _symlink_problem(path: Path) -> str | None:
    """Return a message when `path` is a dangling symlink or a symlink loop, else None."""
    if not path.is_symlink():
        return None
    try:
        os.stat(path)
    except OSError as exc:
        target = os.readlink(path)
        if exc.errno == errno.ELOOP:
            return f"input {path}: symlink loop (-> {target})"
        return f"input {path}: dangling symlink (-> {target}: {exc.strerror})"
    return None


def _from_directory(folder: Path, scan: InputScan) -> set[Path]:
    found: set[Path] = set()
    for entry in sorted(folder.iterdir()):
        if TFRECORD_MARK not in entry.name or entry.name.startswith("."):
            continue
        if is_own_output(entry):
            continue
        problem = _symlink_problem(entry)
        if problem is not None:
            scan.problems.append(problem)
        elif entry.is_file():
            found.add(entry.resolve())
    if not found:
        scan.problems.append(
            f"input {folder}: folder holds no file whose name contains {TFRECORD_MARK!r}"
        )
    return found


def scan_inputs(inputs: Sequence[str | Path]) -> InputScan:
    """Files named by `inputs` (files, directories, globs), and the inputs that gave none.

    A directory contributes its non-hidden files whose name contains "tfrecord" (WOMD names its
    shards `training.tfrecord-00000-of-01000`), not recursively; a file named explicitly or
    matched by a glob is taken whatever its name. Files the run itself writes (shards,
    manifests, temporaries) are never taken, so `--out` may lie inside an input folder.

    Raises:
        FileNotFoundError: naming an input that is neither a file, a directory, a symlink nor
            a matching glob (a typo: nothing could be meant).
    """
    scan = InputScan()
    files: set[Path] = set()
    for item in inputs:
        path = Path(item)
        problem = _symlink_problem(path)
        if problem is not None:
            scan.problems.append(problem)
        elif path.is_file():
            files.add(path.resolve())
        elif path.is_dir():
            files.update(_from_directory(path, scan))
        else:
            matches = sorted(Path(m) for m in glob.glob(str(item)))
            if not matches:
                raise FileNotFoundError(
                    f"input {item!s}: no such file or directory, and no glob match"
                )
            usable = set()
            for match in matches:
                problem = _symlink_problem(match)
                if problem is not None:
                    scan.problems.append(problem)
                elif match.is_file() and not is_own_output(match):
                    usable.add(match.resolve())
            if not usable:
                scan.problems.append(f"input {item!s}: the glob matches no usable input file")
            files.update(usable)
    scan.files = sorted(files)
    return scan


def fingerprint(path: str | Path) -> dict[str, Any]:
    """Content fingerprint of an input file: size, mtime (ns), blake2b of head and tail.

    Reads at most 2 MiB whatever the size. A changed size or modification time, or any byte
    changed in the first or last MiB, changes it; a file rewritten in place with the same
    size, the same mtime and the same first and last MiB does not (tools that rewrite a
    file set its mtime; `--overwrite` redoes everything in doubt).
    """
    path = Path(path)
    st = path.stat()
    digest = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        digest.update(fh.read(FINGERPRINT_CHUNK_BYTES))
        if st.st_size > FINGERPRINT_CHUNK_BYTES:
            fh.seek(max(FINGERPRINT_CHUNK_BYTES, st.st_size - FINGERPRINT_CHUNK_BYTES))
            digest.update(fh.read(FINGERPRINT_CHUNK_BYTES))
    return {
        "size": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "head_tail_blake2b": digest.hexdigest(),
    }
