"""A small process pool for `rap preprocess` that knows which file each worker holds.

Why not `concurrent.futures.ProcessPoolExecutor`: when one of its workers dies (the OOM
killer, kill -9) every pending future fails with BrokenProcessPool and nothing says which
file killed it; on Ctrl-C its workers get the signal too and print tracebacks, and a killed
parent can leave them running. Here each worker is a spawned process with its own pipe:

- a worker that dies fails only the file it was holding, named with the signal or exit code,
  and a fresh worker takes its place for the remaining files;
- workers ignore SIGINT (the parent decides), and die with their parent: Linux
  `prctl(PR_SET_PDEATHSIG, SIGKILL)` plus a thread polling `os.getppid()` elsewhere;
- on KeyboardInterrupt or any other exception in the parent, every worker is terminated and
  joined before the exception goes on, so no process outlives the run.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final

PR_SET_PDEATHSIG: Final[int] = 1
TICK_INTERVAL_S: Final[float] = 0.2
"""Shortest interval between two progress messages of a worker."""
PARENT_POLL_S: Final[float] = 0.5
STOP_TIMEOUT_S: Final[float] = 2.0
"""How long a terminated worker is given to exit before it is killed."""


def describe_exit(exitcode: int | None) -> str:
    """Return a worker's exit in words: a signal by name (SIGKILL: kill -9 or out of memory)."""
    if exitcode is None:
        return "did not exit"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (kill -9, or the out-of-memory killer)" if -exitcode == signal.SIGKILL else ""
        return f"was killed by {name}{hint}"
    return f"exited with code {exitcode}"


class Terminated(BaseException):
    """Raised by :func:`sigterm_raises`'s handler, so `kill PID` stops a run as Ctrl-C does."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` for the duration of a run (main thread only).

    Without it SIGTERM ends the process at once: no ``finally`` runs, so a run's workers,
    temporaries and staging folders would be left behind.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _die_with_parent(parent_pid: int) -> None:
    """Make this process end when the parent does (see the module docs)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _child_main(conn: Any, parent_pid: int, job: Callable[..., Any]) -> None:
    """Worker loop: receive (key, path), run `job(path, on_scenario=...)`, send the result."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent_pid)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        key, path = message
        last = [0.0]

        def tick(count: int, key: int = key, last: list[float] = last) -> None:
            now = time.monotonic()
            if now - last[0] >= TICK_INTERVAL_S:
                last[0] = now
                conn.send(("tick", key, count))

        try:
            result = job(path, on_scenario=tick)
        except Exception as exc:  # a bug must fail this file, loudly, not the worker
            detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
            conn.send(("error", key, f"unexpected error in worker: {detail}"))
        else:
            conn.send(("done", key, result))


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while a worker is spawned.

    The new interpreter inherits SIG_IGN, so a Ctrl-C during its start-up cannot print a
    traceback from it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class _Worker:
    process: Any
    conn: Any
    key: int | None = None


@dataclass
class PoolCallbacks:
    """What the pool reports back, in the parent.

    Attributes:
        done: (key, result) when a file's job returned.
        failed: (key, message) when the job raised or its worker died.
        tick: (key, scenarios read so far) progress of a running file.
    """

    done: Callable[[int, Any], None]
    failed: Callable[[int, str], None]
    tick: Callable[[int, int], None]


def run_pool(
    items: Sequence[Any], workers: int, job: Callable[..., Any], callbacks: PoolCallbacks
) -> None:
    """Run `job(item, on_scenario=...)` for every item in `workers` spawned processes.

    Items are input files for `rap preprocess`, chunks of scenes for `rap synth generate`; any
    picklable value will do. `job` must be picklable (a top-level function or a
    functools.partial of one). Returns when every item is done or failed; on any exception in
    the parent (KeyboardInterrupt included) every worker is stopped before it propagates.
    """
    ctx = multiprocessing.get_context("spawn")
    queue: deque[tuple[int, Any]] = deque(enumerate(items))
    live: list[_Worker] = []
    try:
        while queue or any(w.key is not None for w in live):
            while len(live) < min(workers, len(queue) + sum(w.key is not None for w in live)):
                live.append(_start(ctx, job))
            for w in live:
                if w.key is None and queue:
                    w.key, path = queue.popleft()
                    w.conn.send((w.key, path))
            waitables = [w.conn for w in live] + [w.process.sentinel for w in live]
            multiprocessing.connection.wait(waitables, timeout=0.5)
            for w in list(live):
                _drain(w, callbacks)
                if not w.process.is_alive():
                    w.process.join()
                    if w.key is not None:
                        key, w.key = w.key, None
                        callbacks.failed(
                            key, f"worker process {w.process.pid} "
                            f"{describe_exit(w.process.exitcode)} while processing this file",
                        )  # fmt: skip
                    w.conn.close()
                    live.remove(w)
        for w in live:
            with contextlib.suppress(OSError):
                w.conn.send(None)
        for w in live:
            w.process.join(STOP_TIMEOUT_S)
    finally:
        stop_workers(w.process for w in live)


def _start(ctx: Any, job: Callable[..., Any]) -> _Worker:
    parent_conn, child_conn = ctx.Pipe()
    process = ctx.Process(
        target=_child_main, args=(child_conn, os.getpid(), job), name="rap-preprocess-worker",
        daemon=True,
    )  # fmt: skip
    with _sigint_ignored():
        process.start()
    child_conn.close()
    return _Worker(process, parent_conn)


def _drain(w: _Worker, callbacks: PoolCallbacks) -> None:
    """Handle every message a worker has sent (a dead worker's pipe ends in EOF)."""
    try:
        while w.conn.poll():
            kind, key, payload = w.conn.recv()
            if kind == "tick":
                callbacks.tick(key, payload)
            elif kind == "done":
                w.key = None
                callbacks.done(key, payload)
            elif kind == "error":
                w.key = None
                callbacks.failed(key, payload)
            else:
                raise RuntimeError(f"worker sent an unknown message kind {kind!r}")
    except (EOFError, OSError):
        return


def stop_workers(processes: Iterator[Any] | Sequence[Any]) -> None:
    """Terminate (SIGTERM), join, and kill what is still alive after STOP_TIMEOUT_S."""
    procs = [p for p in processes if p.is_alive()]
    for p in procs:
        with contextlib.suppress(OSError):
            p.terminate()
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join()
