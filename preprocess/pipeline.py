"""`rap preprocess`: WOMD TFRecord files -> one Parquet sample shard per file, plus a manifest.

Work splits by input file: `shard=(i, n)` takes this host's share of the sorted file list,
`workers` runs files in a process pool. Every future is checked: an exception in a worker
becomes a failed file in the summary and a non-zero exit code (the reference implementation
lost such errors). A file's shard is written to a temporary name and renamed when whole, so a
failure never leaves a partial shard and never touches another file's shard.
"""

from __future__ import annotations

import glob
import multiprocessing
import os
import socket
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from preprocess.build.samples import BadScenarioError, build_samples
from preprocess.build.select import SkipReason
from preprocess.config import OnError, PreprocessConfig
from preprocess.errors import CorruptRecordError, InputError, InvalidScenarioError
from preprocess.shards.manifest import merge_manifest, part_path, write_part
from preprocess.shards.schema import SCHEMA_VERSION, read_shard_metadata
from preprocess.shards.writer import ShardWriter, shard_is_complete
from preprocess.womd.scenario import Scenario, SourceFormat

TFRECORD_MARK = "tfrecord"
"""A directory input contributes the files whose name contains this."""
MAX_EXAMPLES_PER_REASON = 5
"""Skip messages kept per reason and file in the manifest (counts are always complete)."""


class RecordLike(Protocol):
    """What `preprocess.womd.reader.iter_scenarios` yields (`DecodedRecord`)."""

    index: int
    offset: int
    scenario: Scenario | None
    error: InputError | None


@dataclass
class FileReport:
    """What happened to one input file (also the shard's manifest part and footer stats)."""

    input: str
    shard: str
    status: str = "pending"
    """written | kept (complete shard from an earlier run) | failed."""
    format: str | None = None
    records: int = 0
    scenarios: int = 0
    samples: int = 0
    bad_records: int = 0
    bytes: int = 0
    row_groups: int = 0
    skips: dict[str, int] = field(default_factory=dict)
    skip_examples: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    config_hash: str = ""
    schema_version: int = SCHEMA_VERSION
    host: str = field(default_factory=socket.gethostname)
    pid: int = field(default_factory=os.getpid)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FileReport:
        """Inverse of `to_dict` (unknown keys ignored)."""
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})


@dataclass
class Summary:
    """Result of `run_preprocess`."""

    out_dir: Path
    reports: list[FileReport]
    wall_s: float
    manifest: dict[str, Any]

    @property
    def failed(self) -> list[FileReport]:
        """Reports of the files that failed."""
        return [r for r in self.reports if r.status == "failed"]

    @property
    def exit_code(self) -> int:
        """0 when every file is written or kept, 1 otherwise."""
        return 1 if self.failed else 0

    def total(self, key: str) -> int:
        """Sum of an integer report field over the files."""
        return sum(int(getattr(r, key)) for r in self.reports)


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Files named by `inputs` (files, directories, globs), sorted, without duplicates.

    A directory contributes its non-hidden files whose name contains "tfrecord" (WOMD names its
    shards `training.tfrecord-00000-of-01000`) and does not end in ".parquet", not
    recursively; a file named explicitly or matched by a glob is always taken.

    Raises:
        FileNotFoundError: naming an input that is neither a file, a directory nor a matching glob.
    """
    files: set[Path] = set()
    for item in inputs:
        path = Path(item)
        if path.is_file():
            files.add(path.resolve())
        elif path.is_dir():
            files.update(
                p.resolve()
                for p in path.iterdir()
                if p.is_file()
                and TFRECORD_MARK in p.name
                and not p.name.startswith(".")
                and not p.name.endswith(".parquet")  # our own shards, if --out is the input dir
            )
        else:
            matches = [Path(m) for m in glob.glob(str(item))]
            matched = [m.resolve() for m in matches if m.is_file()]
            if not matched:
                raise FileNotFoundError(
                    f"input {item!s}: no such file or directory, and no glob match"
                )
            files.update(matched)
    return sorted(files)


def shard_files(files: Sequence[Path], index: int, count: int) -> list[Path]:
    """Return this host's share of a sorted file list: every `count`-th file from `index`.

    Raises:
        ValueError: when not 0 <= index < count.
    """
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"--shard {index}/{count}: need 0 <= i < n and n >= 1")
    return list(files[index::count])


def shard_name_for(input_path: Path) -> str:
    """Output shard file name for an input file: its name plus `.parquet`."""
    return f"{input_path.name}.parquet"


def process_file(
    input_path: str | Path,
    out_dir: str | Path,
    config: PreprocessConfig,
    fmt: SourceFormat | None = None,
    overwrite: bool = False,
    on_scenario: Callable[[int], None] | None = None,
) -> FileReport:
    """Preprocess one input file into its shard, or keep the complete shard of a previous run.

    Input errors (framing, not WOMD, bad content) never raise: they make the report `failed`
    (or, with on_error=skip, a counted bad record), with a message naming the file, the record
    index and byte offset. Anything else (a bug) propagates to the caller.

    Args:
        input_path: the TFRecord file.
        out_dir: output directory.
        config: preprocessing config.
        fmt: force the record format; None detects it.
        overwrite: redo the shard even when a complete one exists.
        on_scenario: called with the number of scenarios read so far (progress display).
    """
    from preprocess.womd import reader  # the decoders are imported lazily

    input_path, out_dir = Path(input_path), Path(out_dir)
    final = out_dir / shard_name_for(input_path)
    report = FileReport(input=str(input_path), shard=final.name, config_hash=config.hash)
    start = time.perf_counter()
    if not overwrite:
        complete, _ = shard_is_complete(final, config, input_bytes=input_path.stat().st_size)
        if complete:
            return _kept_report(final, out_dir, report)
    try:
        if input_path.stat().st_size == 0:
            raise CorruptRecordError(input_path, "empty file (0 bytes): no TFRecord in it", 0, 0)
        fmt = fmt or reader.detect_format(input_path)
        report.format = fmt.value
        records = reader.iter_scenarios(input_path, fmt=fmt)
        write_records(input_path, records, final, config, fmt, report, on_scenario)
    except InputError as exc:
        report.status = "failed"
        report.errors.append(exc.message)
    report.timings_s["total"] = time.perf_counter() - start
    if report.status == "failed":
        write_part(out_dir, final.name, report.to_dict())
    return report


def write_records(
    input_path: Path,
    records: Iterable[RecordLike],
    final: Path,
    config: PreprocessConfig,
    fmt: SourceFormat,
    report: FileReport,
    on_scenario: Callable[[int], None] | None = None,
) -> None:
    """Build the samples of decoded records and write them to `final` (atomically).

    On success sets report.status = "written" and writes the manifest part. On an input error
    that fails the file, the temporary shard is deleted and the error re-raised.

    Raises:
        InputError: framing error (always), bad record when config.on_error is FAIL.
    """
    skips: Counter[str] = Counter()
    examples: Counter[str] = Counter()
    t_decode = t_build = 0.0
    source = {
        "input": str(input_path),
        "format": fmt.value,
        "input_bytes": input_path.stat().st_size,
    }
    with ShardWriter(final, config, fmt.value, source) as writer:
        it: Iterator[RecordLike] = iter(records)
        while True:
            t0 = time.perf_counter()
            try:
                rec = next(it)
            except StopIteration:
                break
            t1 = time.perf_counter()
            t_decode += t1 - t0
            report.records += 1
            error = rec.error
            samples = None
            if error is None and rec.scenario is not None:
                try:
                    samples, sample_skips = build_samples(rec.scenario, config)
                except BadScenarioError as exc:
                    error = InvalidScenarioError(input_path, str(exc), rec.index, rec.offset)
            elif error is None:
                error = InvalidScenarioError(
                    input_path, "no scenario decoded", rec.index, rec.offset
                )
            if error is not None:
                if isinstance(error, CorruptRecordError) or config.on_error is OnError.FAIL:
                    raise error
                report.bad_records += 1
                skips[SkipReason.BAD_RECORD.value] += 1
                report.errors.append(f"skipped: {error.message}")
                t_build += time.perf_counter() - t1
                continue
            assert samples is not None  # for mypy: set whenever error is None
            report.scenarios += 1
            for skip in sample_skips:
                skips[skip.reason.value] += 1
                if examples[skip.reason.value] < MAX_EXAMPLES_PER_REASON:
                    examples[skip.reason.value] += 1
                    report.skip_examples.append(
                        f"{input_path}: record {rec.index} at byte {rec.offset}: "
                        f"{skip.reason.value}: {skip.detail}"
                    )
            t2 = time.perf_counter()
            t_build += t2 - t1
            writer.add(samples, rec.index)
            report.samples += samples.num_samples
            if on_scenario is not None:
                on_scenario(report.records)
        report.skips = dict(sorted(skips.items()))
        report.status = "written"
        report.row_groups = writer.row_groups
        report.timings_s.update(decode=t_decode, build=t_build)
        stats = report.to_dict()
        writer.commit(stats)
    report.bytes = final.stat().st_size
    write_part(final.parent, final.name, report.to_dict())


def _kept_report(final: Path, out_dir: Path, report: FileReport) -> FileReport:
    """Report of a complete shard from an earlier run; restores its manifest part if missing."""
    stats = read_shard_metadata(final).stats or {}
    kept = FileReport.from_dict({**stats, "status": "kept"})
    kept.bytes = final.stat().st_size
    if not part_path(out_dir, final.name).is_file():
        write_part(out_dir, final.name, {**stats, "bytes": kept.bytes})
    return kept


def _failed_report(
    input_path: Path, out_dir: Path, config: PreprocessConfig, exc: BaseException
) -> FileReport:
    """Report of a file whose worker raised something unexpected (a bug or a crash)."""
    report = FileReport(
        input=str(input_path),
        shard=shard_name_for(input_path),
        status="failed",
        config_hash=config.hash,
    )
    detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    report.errors.append(f"{input_path}: unexpected error in worker: {detail}")
    write_part(out_dir, report.shard, report.to_dict())
    return report


def run_preprocess(
    inputs: Sequence[str | Path],
    out_dir: str | Path,
    config: PreprocessConfig | None = None,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    fmt: SourceFormat | None = None,
    overwrite: bool = False,
    show_progress: bool = True,
) -> Summary:
    """Preprocess this host's share of the input files, one shard per file.

    Args:
        inputs: files, directories or globs of WOMD TFRecords.
        out_dir: output directory (created).
        config: preprocessing config (default settings when None).
        workers: processes; 1 runs in this process.
        shard: (i, n): process every n-th sorted file starting at i.
        fmt: force the record format of every file; None detects it per file.
        overwrite: redo complete shards too.
        show_progress: rich progress bar on stderr.

    Returns:
        The summary; `summary.exit_code` is 1 when any file failed.

    Raises:
        FileNotFoundError: an input matches nothing.
        ValueError: bad shard spec, workers < 1, or two inputs that would write the same shard.
    """
    config = config or PreprocessConfig()
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = shard_files(expand_inputs(inputs), *shard)
    names = Counter(shard_name_for(f) for f in files)
    clashes = sorted(n for n, c in names.items() if c > 1)
    if clashes:
        raise ValueError(f"inputs with the same file name would write the same shard: {clashes}")
    start = time.perf_counter()
    reports: list[FileReport] = []
    with _Progress(len(files), show_progress) as progress:
        if workers == 1 or len(files) <= 1:
            for path in files:
                base = progress.scenarios
                report = _run_inline(path, out, config, fmt, overwrite, progress, base)
                reports.append(report)
                progress.file_done(report, base)
        else:
            reports = _run_pool(files, out, config, fmt, overwrite, workers, progress)
    reports.sort(key=lambda r: r.shard)
    manifest = merge_manifest(out)
    return Summary(
        out_dir=out, reports=reports, wall_s=time.perf_counter() - start, manifest=manifest
    )


def _run_inline(
    path: Path,
    out: Path,
    config: PreprocessConfig,
    fmt: SourceFormat | None,
    overwrite: bool,
    progress: _Progress,
    base: int,
) -> FileReport:
    try:
        return process_file(
            path,
            out,
            config,
            fmt,
            overwrite,
            on_scenario=lambda n: progress.scenario_seen(base + n),
        )
    except Exception as exc:  # a bug must fail this file, loudly, not the whole run silently
        return _failed_report(path, out, config, exc)


def _run_pool(
    files: list[Path],
    out: Path,
    config: PreprocessConfig,
    fmt: SourceFormat | None,
    overwrite: bool,
    workers: int,
    progress: _Progress,
) -> list[FileReport]:
    reports: list[FileReport] = []
    # spawn, not fork: the parent may hold threads (progress bar) or TensorFlow state.
    ctx = multiprocessing.get_context("spawn")
    with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        ticks = manager.Queue()  # workers report scenarios read, for the scenarios/s display
        futures: dict[Future[FileReport], int] = {
            pool.submit(process_file, path, out, config, fmt, overwrite, _Ticker(ticks, i)): i
            for i, path in enumerate(files)
        }
        pending = set(futures)
        live: dict[int, int] = {}
        done_records = 0
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            while not ticks.empty():
                key, count = ticks.get_nowait()
                live[key] = count
            for future in done:
                key = futures[future]
                live.pop(key, None)
                try:
                    report = future.result()  # every future is checked
                except Exception as exc:  # includes BrokenProcessPool (a worker died)
                    report = _failed_report(files[key], out, config, exc)
                reports.append(report)
                done_records += report.records
                progress.file_done(report, done_records - report.records)
            progress.scenario_seen(done_records + sum(live.values()), force=True)
    return reports


class _Ticker:
    """Picklable progress callback of a worker: puts (file key, scenarios read) on a queue."""

    def __init__(self, queue: Any, key: int) -> None:
        self.queue = queue
        self.key = key

    def __call__(self, count: int) -> None:
        if count % 8 == 0:
            self.queue.put((self.key, count))


class _Progress:
    """Rich progress bar: files done and scenarios per second (no-op when disabled)."""

    def __init__(self, num_files: int, enabled: bool) -> None:
        self.enabled = enabled
        self.num_files = num_files
        self.scenarios = 0
        self._start = time.perf_counter()
        self._bar: Any = None
        self._task: Any = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]preprocess"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("files"),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                transient=False,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task("files", total=self.num_files, rate="")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def _rate(self) -> str:
        elapsed = max(time.perf_counter() - self._start, 1e-9)
        done = self._bar.tasks[0].completed if self._bar is not None else 0
        rate = self.scenarios / elapsed
        return f"{done / elapsed:.2f} files/s  {self.scenarios} scenarios  {rate:.1f} scenarios/s"

    def scenario_seen(self, total_scenarios: int, force: bool = False) -> None:
        """Update the scenario count while files are running."""
        self.scenarios = total_scenarios
        if self._bar is not None and (force or total_scenarios % 16 == 0):
            self._bar.update(self._task, rate=self._rate())

    def file_done(self, report: FileReport, base: int) -> None:
        """Count a finished file and its records."""
        self.scenarios = base + report.records
        if self._bar is not None:
            self._bar.update(self._task, advance=1)
            self._bar.update(self._task, rate=self._rate())


def render_summary(summary: Summary, console: Any = None) -> None:
    """Print the final summary table (rich): one row per file, totals, errors."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console(stderr=True)
    table = Table(title=f"rap preprocess -> {summary.out_dir}")
    table.add_column("shard", overflow="fold", min_width=16)
    table.add_column("status")
    for col in ("records", "samples"):
        table.add_column(col, justify="right")
    table.add_column("skips", overflow="fold")
    table.add_column("KB/sample", justify="right")
    table.add_column("ms/record", justify="right")
    for r in summary.reports:
        per_sample = f"{r.bytes / r.samples / 1e3:.1f}" if r.samples else "-"
        ms = f"{1e3 * r.timings_s.get('total', 0.0) / r.records:.1f}" if r.records else "-"
        skips = ", ".join(f"{k} {v}" for k, v in r.skips.items()) or "-"
        style = "red" if r.status == "failed" else None
        table.add_row(
            r.shard,
            r.status,
            str(r.records),
            str(r.samples),
            skips,
            per_sample,
            ms,
            style=style,
        )
    console.print(table)
    statuses = Counter(r.status for r in summary.reports)
    by_status = ", ".join(f"{v} {k}" for k, v in sorted(statuses.items()))
    console.print(
        f"{len(summary.reports)} files ({by_status}), "
        f"{summary.total('records')} records, {summary.total('samples')} samples, "
        f"{summary.wall_s:.2f} s; manifest: {summary.out_dir / 'manifest.json'}"
    )
    for r in summary.reports:
        for msg in r.errors:
            console.print(
                f"[red]error[/red] {msg}"
                if r.status == "failed"
                else f"[yellow]warning[/yellow] {msg}"
            )
