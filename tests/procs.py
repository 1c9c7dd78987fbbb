"""Process helpers of the tests that signal real `rap` runs (Linux: they read /proc)."""

from __future__ import annotations

import signal
from pathlib import Path


def default_sigint() -> None:
    """In the child before exec: Ctrl-C's default action, so the interpreter installs its
    KeyboardInterrupt handler even when the tests run in a background job (a shell starts
    those with SIGINT ignored, and an ignored SIGINT stays ignored across exec).
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def children(pid: int, marker: bytes | None = None) -> list[int]:
    """Process ids whose parent is ``pid`` (with ``marker`` in their command line, if given)."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes() if marker is not None else b""
        except OSError:
            continue
        if ppid == pid and (marker is None or marker in cmdline):
            kids.append(int(stat.parent.name))
    return kids


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, reaped or not, does not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
