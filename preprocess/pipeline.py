"""`rap preprocess`: WOMD TFRecord files -> one Parquet sample shard per file, plus a manifest.

Work splits by input file: `shard=(i, n)` takes this host's share of the sorted file list,
`workers` runs files in a process pool (`preprocess.workers`). Every result is checked: an
exception in a worker, or a worker that dies, becomes a failed file in the summary and a
non-zero exit code (the reference implementation lost such errors). A file's shard is written
to a temporary name and renamed when whole, so a failure never leaves a partial shard and
never touches another file's shard; the shard of an earlier run of a file that now fails is
moved aside (`NAME.parquet.previous`), so no loader reads it as if it were this input's.
Ctrl-C or SIGTERM stops every worker, removes the temporaries, writes the manifest of what was
finished and raises `PreprocessInterrupted`.
"""

from __future__ import annotations

import functools
import os
import signal
import socket
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from preprocess.build.samples import BadScenarioError, build_samples
from preprocess.build.select import SkipReason
from preprocess.config import OnError, PreprocessConfig
from preprocess.errors import CorruptRecordError, InputError, InvalidScenarioError
from preprocess.inputs import fingerprint, scan_inputs
from preprocess.shards.manifest import PARTS_DIR, merge_manifest, read_part, write_part
from preprocess.shards.schema import SCHEMA_VERSION, read_shard_metadata
from preprocess.shards.verify import file_blake2b
from preprocess.shards.writer import ShardWriter, shard_is_complete
from preprocess.womd.scenario import Scenario, SourceFormat
from preprocess.workers import Terminated, sigterm_raises
from rapio.atomic import remove_stale_temporaries

PREVIOUS_SUFFIX = ".previous"
"""Suffix of an earlier run's shard moved aside when its file now fails (not `*.parquet`)."""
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
    on_error: str = ""
    """The `--on-error` mode the shard was made with (kept shards keep theirs)."""
    fingerprint: dict[str, Any] = field(default_factory=dict)
    """Content fingerprint of the input (`preprocess.inputs.fingerprint`)."""
    blake2b: str | None = None
    """Digest of the shard file (`rap inspect --verify` checks it)."""
    previous_shard: str | None = None
    """Where an earlier run's shard of this file was moved when this run failed it."""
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
    input_problems: list[str] = field(default_factory=list)
    """Inputs that gave no file (dangling symlinks, loops, folders without TFRecords)."""
    removed_temporaries: list[Path] = field(default_factory=list)
    """Temporaries of crashed earlier runs removed at the start."""
    pending: list[str] = field(default_factory=list)
    """Inputs not finished when the run was interrupted."""

    @property
    def failed(self) -> list[FileReport]:
        """Reports of the files that failed."""
        return [r for r in self.reports if r.status == "failed"]

    @property
    def exit_code(self) -> int:
        """0 when every file is written or kept and every input was usable, 1 otherwise."""
        return 1 if self.failed or self.input_problems or self.pending else 0

    def total(self, key: str) -> int:
        """Sum of an integer report field over the files."""
        return sum(int(getattr(r, key)) for r in self.reports)


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Return the usable input files of `inputs`, sorted.

    `preprocess.inputs.scan_inputs` returns the unusable inputs too.

    Raises:
        FileNotFoundError: naming an input that is neither a file, a directory nor a glob match.
    """
    return scan_inputs(inputs).files


def shard_files(files: Sequence[Path], index: int, count: int) -> list[Path]:
    """Return this host's share of a sorted file list: every `count`-th file from `index`.

    Raises:
        ValueError: when not 0 <= index < count.
    """
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"--shard {index}/{count}: need 0 <= i < n and n >= 1")
    return list(files[index::count])


class NoInputError(ValueError):
    """The inputs named no usable file at all."""


class PreprocessInterrupted(Exception):
    """Ctrl-C or SIGTERM stopped the run; `summary` holds what was finished.

    Attributes:
        summary: the files finished before the interrupt (their manifest is written).
        signal_name: SIGINT or SIGTERM.
    """

    def __init__(self, summary: Summary, signal_name: str) -> None:
        self.summary = summary
        self.signal_name = signal_name
        done = len(summary.reports)
        super().__init__(
            f"interrupted by {signal_name}: {done} of {done + len(summary.pending)} files "
            f"finished (manifest: {summary.out_dir / 'manifest.json'}); the workers are "
            "stopped and no temporary file is left; run the same command again to do the rest"
        )

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process killed by it (130, 143)."""
        return 128 + int(signal.Signals[self.signal_name])


def shard_name_for(input_path: Path) -> str:
    """Output shard file name for an input file: its name plus `.parquet`."""
    return f"{input_path.name}.parquet"


def find_name_clashes(files: Sequence[Path]) -> dict[str, list[Path]]:
    """Return the inputs that would write the same shard name, by shard name (empty when none)."""
    by_name: dict[str, list[Path]] = {}
    for f in files:
        by_name.setdefault(shard_name_for(f), []).append(f)
    return {n: fs for n, fs in sorted(by_name.items()) if len(fs) > 1}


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

    A shard is kept only when complete for this config and made from an input with the same
    content fingerprint (`shard_is_complete`). A shard under this name made from *another*
    input (another path, other content: two inputs with the same file name, in separate runs)
    fails this file instead of being overwritten, unless `overwrite`. When the file fails, an
    earlier run's shard of it is moved aside to `NAME.parquet.previous`.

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
    report = FileReport(
        input=str(input_path), shard=final.name, config_hash=config.hash,
        on_error=config.on_error.value,
    )  # fmt: skip
    start = time.perf_counter()
    try:
        report.fingerprint = fingerprint(input_path)
    except OSError as exc:
        return _fail(report, out_dir, f"{input_path}: cannot read the input ({exc.strerror})")
    if not overwrite:
        other = _other_input_of(final, input_path, report.fingerprint)
        if other is not None:
            return _fail(
                report, out_dir,
                f"{input_path}: shard {final} already holds another input with the same file "
                f"name, {other} (other content); rename one of them or use --overwrite",
                move_aside=False,
            )  # fmt: skip
        complete, _ = shard_is_complete(final, config, report.fingerprint)
        if complete:
            return _kept_report(final, out_dir, report)
    try:
        if report.fingerprint["size"] == 0:
            raise CorruptRecordError(input_path, "empty file (0 bytes): no TFRecord in it", 0, 0)
        fmt = fmt or reader.detect_format(input_path)
        report.format = fmt.value
        records = reader.iter_scenarios(input_path, fmt=fmt)
        write_records(input_path, records, final, config, fmt, report, on_scenario)
    except InputError as exc:
        report.errors.append(exc.message)
        report.timings_s["total"] = time.perf_counter() - start
        return _fail(report, out_dir, None)
    report.timings_s["total"] = time.perf_counter() - start
    write_part(out_dir, final.name, report.to_dict())
    return report


def _other_input_of(final: Path, input_path: Path, fp: dict[str, Any]) -> str | None:
    """Return the input an existing shard came from, when another file with other content."""
    if not final.is_file():
        return None
    try:
        source = read_shard_metadata(final).source
    except ValueError:
        return None  # unreadable: redone like any incomplete shard
    recorded = source.get("input")
    if recorded is None or recorded == str(input_path) or source.get("fingerprint") == fp:
        return None  # the same file, or the same content moved elsewhere
    return str(recorded)


def _fail(
    report: FileReport, out_dir: Path, message: str | None, move_aside: bool = True
) -> FileReport:
    """Mark a report failed, move an earlier shard of the file aside, write the part."""
    report.status = "failed"
    if message is not None:
        report.errors.append(message)
    final = out_dir / report.shard
    if move_aside and final.is_file():
        previous = final.with_name(final.name + PREVIOUS_SUFFIX)
        os.replace(final, previous)
        report.previous_shard = str(previous)
        report.errors.append(
            f"{final}: the shard of an earlier run was moved to {previous.name}, so that no "
            "loader reads it in place of this failed input"
        )
    write_part(out_dir, report.shard, report.to_dict())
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

    On success sets report.status = "written", its size and digest (the caller writes the
    manifest part). On an input error that fails the file, the temporary shard is deleted and
    the error re-raised.

    Raises:
        InputError: framing error (always), bad record when config.on_error is FAIL.
    """
    skips: Counter[str] = Counter()
    examples: Counter[str] = Counter()
    t_decode = t_build = 0.0
    source = {
        "input": str(input_path),
        "format": fmt.value,
        "input_bytes": report.fingerprint.get("size"),
        "fingerprint": report.fingerprint,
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
    report.blake2b = writer.blake2b


def _kept_report(final: Path, out_dir: Path, report: FileReport) -> FileReport:
    """Report of a complete shard from an earlier run; restores or refreshes its manifest part.

    The footer's stats say how the shard was made (its `on_error`, skipped records); the
    digest is taken from the existing part when the size agrees, else computed again.
    """
    stats = read_shard_metadata(final).stats or {}
    kept = FileReport.from_dict({**stats, "status": "kept"})
    kept.bytes = final.stat().st_size
    kept.fingerprint = report.fingerprint
    part = read_part(out_dir, final.name)
    if part is not None and part.get("bytes") == kept.bytes and part.get("blake2b"):
        kept.blake2b = part["blake2b"]
    else:
        kept.blake2b = file_blake2b(final)
    if part != kept.to_dict():
        write_part(out_dir, final.name, kept.to_dict())
    return kept


def _failed_report(
    input_path: Path, out_dir: Path, config: PreprocessConfig, message: str
) -> FileReport:
    """Report of a file whose worker raised something unexpected (a bug) or died."""
    report = FileReport(
        input=str(input_path), shard=shard_name_for(input_path), config_hash=config.hash,
        on_error=config.on_error.value,
    )  # fmt: skip
    return _fail(report, out_dir, f"{input_path}: {message}")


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
        The summary; `summary.exit_code` is 1 when any file failed or any input was unusable.

    Raises:
        FileNotFoundError: an input matches nothing.
        NoInputError: the inputs hold no usable file at all.
        ValueError: bad shard spec, workers < 1, `out_dir` a file, or two inputs that would
            write the same shard (checked over all inputs, before the `shard` split, so
            every host of a `--shard i/n` run refuses alike).
        PreprocessInterrupted: Ctrl-C or SIGTERM; the finished files' manifest is written.
    """
    config = config or PreprocessConfig()
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    scan = scan_inputs(inputs)
    if not scan.files:
        raise NoInputError("no input file found" + "".join(f"; {p}" for p in scan.problems))
    clashes = find_name_clashes(scan.files)
    if clashes:
        listed = "; ".join(f"{n}: {', '.join(map(str, fs))}" for n, fs in clashes.items())
        raise ValueError(f"inputs with the same file name would write the same shard: {listed}")
    files = shard_files(scan.files, *shard)
    out.mkdir(parents=True, exist_ok=True)
    removed = remove_stale_temporaries(out) + remove_stale_temporaries(out / PARTS_DIR)
    start = time.perf_counter()
    reports: list[FileReport] = []
    interrupted: str | None = None
    with _Progress(len(files), show_progress) as progress, sigterm_raises():
        try:
            if workers == 1 or len(files) <= 1:
                for path in files:
                    base = progress.scenarios
                    report = _run_inline(path, out, config, fmt, overwrite, progress, base)
                    reports.append(report)
                    progress.file_done(report, base)
            else:
                _run_pool(files, out, config, fmt, overwrite, workers, progress, reports)
        except KeyboardInterrupt:
            interrupted = "SIGINT"
        except Terminated:
            interrupted = "SIGTERM"
    if interrupted is not None:  # the workers are stopped: their temporaries can go
        remove_stale_temporaries(out)
        remove_stale_temporaries(out / PARTS_DIR)
    reports.sort(key=lambda r: r.shard)
    manifest = merge_manifest(out, expected_inputs=[str(f) for f in scan.files])
    done = {r.input for r in reports}
    summary = Summary(
        out_dir=out, reports=reports, wall_s=time.perf_counter() - start, manifest=manifest,
        input_problems=scan.problems, removed_temporaries=removed,
        pending=[str(f) for f in files if str(f) not in done] if interrupted else [],
    )  # fmt: skip
    if interrupted is not None:
        raise PreprocessInterrupted(summary, interrupted)
    return summary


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
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return _failed_report(path, out, config, f"unexpected error: {detail}")


def _run_pool(
    files: list[Path],
    out: Path,
    config: PreprocessConfig,
    fmt: SourceFormat | None,
    overwrite: bool,
    workers: int,
    progress: _Progress,
    reports: list[FileReport],
) -> None:
    """Run the files in worker processes, appending each report as it arrives."""
    from preprocess.workers import PoolCallbacks, run_pool

    live: dict[int, int] = {}
    done_records = [0]

    def finished(key: int, report: FileReport) -> None:
        live.pop(key, None)
        reports.append(report)
        done_records[0] += report.records
        progress.file_done(report, done_records[0] - report.records)

    def failed(key: int, message: str) -> None:
        remove_stale_temporaries(out)  # a dead worker's temporary shard
        finished(key, _failed_report(files[key], out, config, message))

    def tick(key: int, count: int) -> None:
        live[key] = count
        progress.scenario_seen(done_records[0] + sum(live.values()), force=True)

    job = functools.partial(process_file, out_dir=out, config=config, fmt=fmt,
                            overwrite=overwrite)  # fmt: skip
    run_pool(files, workers, job, PoolCallbacks(done=finished, failed=failed, tick=tick))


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
    """Print the final summary (rich): one row per file, totals, what was kept, errors.

    The table fits an 80-column terminal: shard names are shortened in the middle rather
    than wrapped, and the skip reasons are summed below the table instead of a wide column.
    """
    from rich.console import Console

    from preprocess.display import (
        compact_table,
        elide_middle,
        name_column_width,
        short_shard_name,
    )

    console = console or Console(stderr=True)
    names = [short_shard_name(r.shard) for r in summary.reports]
    headers = {"status": 7, "records": 7, "samples": 7, "KB/sample": 9, "ms/rec": 6}
    width = name_column_width(console.width, names, headers.values())
    table = compact_table(f"rap preprocess -> {summary.out_dir}")
    table.add_column("shard (.parquet)", no_wrap=True, min_width=min(width, 16))
    for col, col_width in headers.items():
        justify = "left" if col == "status" else "right"
        table.add_column(col, justify=justify, no_wrap=True, min_width=col_width)
    for r, name in zip(summary.reports, names, strict=True):
        per_sample = f"{r.bytes / r.samples / 1e3:.1f}" if r.samples else "-"
        ms = f"{1e3 * r.timings_s.get('total', 0.0) / r.records:.1f}" if r.records else "-"
        style = "red" if r.status == "failed" else None
        table.add_row(
            elide_middle(name, width), r.status, str(r.records), str(r.samples), per_sample, ms,
            style=style,
        )  # fmt: skip
    console.print(table)
    statuses = Counter(r.status for r in summary.reports)
    by_status = ", ".join(f"{v} {k}" for k, v in sorted(statuses.items()))
    skips: Counter[str] = Counter()
    for r in summary.reports:
        skips.update(r.skips)
    console.print(
        f"{len(summary.reports)} files ({by_status}), "
        f"{summary.total('records')} records, {summary.total('samples')} samples, "
        f"{summary.wall_s:.2f} s; manifest: {summary.out_dir / 'manifest.json'}"
    )
    if skips:
        console.print("skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(skips.items())))
    kept = [r for r in summary.reports if r.status == "kept"]
    if kept:
        with_skips = [r for r in kept if r.bad_records]
        console.print(
            f"kept {len(kept)} complete shards of earlier runs (same config hash "
            f"{kept[0].config_hash}, same input fingerprint)"
            + (
                f"; {len(with_skips)} of them made with --on-error skip hold "
                f"{sum(r.bad_records for r in with_skips)} skipped bad records"
                if with_skips
                else ""
            )
        )
    if summary.removed_temporaries:
        console.print(
            f"removed {len(summary.removed_temporaries)} temporary files left by an earlier, "
            "interrupted run"
        )
    for problem in summary.input_problems:
        console.print(f"[red]error[/red] {problem}")
    for r in summary.reports:
        for msg in r.errors:
            console.print(
                f"[red]error[/red] {msg}"
                if r.status == "failed"
                else f"[yellow]warning[/yellow] {msg}"
            )
    stale = summary.manifest.get("stale", {})
    if stale:
        console.print(
            f"[yellow]warning[/yellow] {len(stale)} manifest parts are stale (see "
            f"'stale' in {summary.out_dir / 'manifest.json'}): "
            + "; ".join(f"{k}: {v}" for k, v in list(stale.items())[:3])
        )
