"""`rap bench preprocess`: time per scenario on one core against a plain protobuf parse.

End-to-end preprocessing (`process_file`: read, CRC check, decode with every check, select,
build, write, rename, manifest part) and a plain protobuf parse of the same records are
measured in the same run, with the bytes written per sample. The goals of docs/preprocess.md
("Benchmark"), each printed with whether this run meets it: at most 15 ms per scenario per
core end to end; end to end at most 8x the parse with `--pairs sdc` and at most 5x with
interactive pairs (`RATIO_GOALS`); at most 100 KB per sample.

Every figure is the CPU time of this process (`time.process_time`), best of `repeats` runs:
the machines this runs on are shared, and CPU time is disturbed less by other processes than
wall time (the 1-2 ms of fsync and rename per file are I/O waits, not counted). The stages
(read + CRC, decode, build, write) are timed separately with the same library calls the
pipeline makes, so they add up to about the end-to-end figure. The repeats are interleaved
(each repeat times the parse, every stage and the end-to-end run once), so that the two
sides of the ratio see the same phases of a shared machine.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import pyarrow.parquet as pq

from preprocess.config import PairMode, PreprocessConfig
from preprocess.pipeline import expand_inputs, process_file

REPO_ROOT = Path(__file__).resolve().parents[1]

MS_PER_SCENARIO_GOAL: Final[float] = 15.0
"""End-to-end CPU ms per scenario on one core, at most."""
RATIO_GOALS: Final[dict[PairMode, float]] = {PairMode.SDC: 8.0, PairMode.INTERACTIVE: 5.0}
"""End-to-end time over the plain protobuf parse, at most, per pair mode (pure Python/numpy)."""
KB_PER_SAMPLE_GOAL: Final[float] = 100.0
"""Shard bytes per sample on disk, at most (KB = 1000 bytes)."""
WOMD_TRAINING_SCENARIOS: Final[int] = 486_995
"""Scenarios of WOMD v1.x's training split (docs/sources.md section 2)."""
EXTRAPOLATION_CORES: Final[int] = 16


def default_inputs() -> list[Path]:
    """Return the real WOMD samples if present, else the committed fixtures.

    The real samples are looked up in RAP_WOMD_SAMPLES or ../shared/womd-samples.
    """
    env = os.environ.get("RAP_WOMD_SAMPLES")
    real = Path(env) if env else REPO_ROOT.parent / "shared" / "womd-samples"
    files = sorted(real.glob("*.tfrecord")) if real.is_dir() else []
    return files or sorted((REPO_ROOT / "fixtures").glob("*.tfrecord"))


@dataclass
class FileBench:
    """Figures for one input file (CPU ms per scenario, best of the repeats)."""

    path: str
    format: str
    records: int
    samples: int
    parse_ms: float
    end_to_end_ms: float
    decode_ms: float
    build_ms: float
    write_ms: float
    shard_bytes: int
    data_bytes: int
    """Compressed bytes of the row groups (the shard without footer and schema)."""
    data_bytes_no_bss: int
    size_samples: int = 0
    """Samples of the unreplicated file, the one the sizes are measured on."""
    end_to_end_runs_ms: list[float] = field(default_factory=list)
    read_ms: float = 0.0
    """Reading the file and checking both CRCs of every record."""
    pairs: str = ""

    @property
    def ratio(self) -> float:
        """End-to-end time over parse-only time."""
        return self.end_to_end_ms / self.parse_ms if self.parse_ms else float("nan")


def _data_bytes(path: Path) -> int:
    meta = pq.ParquetFile(path).metadata
    return sum(
        meta.row_group(g).column(c).total_compressed_size
        for g in range(meta.num_row_groups)
        for c in range(meta.num_columns)
    )


def bench_file(path: Path, config: PreprocessConfig, repeats: int, work: Path) -> FileBench:
    """Measure one file: parse-only baseline, each stage, end to end (CPU time, best of runs)."""
    from preprocess.build.samples import build_samples
    from preprocess.shards.writer import ShardWriter
    from preprocess.womd.reader import decode_record, detect_format, parse_only
    from preprocess.womd.tfrecord import iter_records

    fmt = detect_format(path)
    records = list(iter_records(path))
    n = max(len(records), 1)
    payloads = [r.data for r in records]

    def parse() -> None:
        for data in payloads:
            parse_only(data, fmt)

    def decode() -> list[Any]:
        return [decode_record(r.data, fmt, path, r.index, r.offset) for r in records]

    scenarios = decode()

    def build() -> list[Any]:
        return [build_samples(s, config)[0] for s in scenarios]

    built = build()

    def write() -> None:
        with ShardWriter(work / "stage.parquet", config, fmt.value, {"input": str(path)}) as w:
            for index, samples in enumerate(built):
                w.add(samples, index)
            w.commit({})

    def end_to_end() -> Any:
        report = process_file(path, work, config, fmt=None, overwrite=True)
        if report.status != "written":
            raise RuntimeError(f"{path}: benchmark run failed: {report.errors}")
        return report

    stages: dict[str, Callable[[], Any]] = {
        "parse": parse, "read": lambda: list(iter_records(path)), "decode": decode,
        "build": build, "write": write, "e2e": end_to_end,
    }  # fmt: skip
    # Interleaved: each repeat times every stage once, so that the parse baseline and the
    # end-to-end time of the ratio see the same phases of a shared machine (timed one after
    # the other in blocks, a slow phase during one block moved the ratio by +-30%).
    best_s = dict.fromkeys(stages, float("inf"))
    e2e_runs: list[float] = []
    report: Any = None
    for _ in range(max(repeats, 1)):
        for name, fn in stages.items():
            start = time.process_time()
            result = fn()
            took = time.process_time() - start
            best_s[name] = min(best_s[name], took)
            if name == "e2e":
                e2e_runs.append(took)
                report = result
    parse_s, read_s, decode_s = best_s["parse"], best_s["read"], best_s["decode"]
    build_s, write_s, e2e_s = best_s["build"], best_s["write"], best_s["e2e"]
    return FileBench(
        path=str(path), format=fmt.value, records=report.records, samples=report.samples,
        parse_ms=1e3 * parse_s / n, end_to_end_ms=1e3 * e2e_s / n, decode_ms=1e3 * decode_s / n,
        build_ms=1e3 * build_s / n, write_ms=1e3 * write_s / n, read_ms=1e3 * read_s / n,
        shard_bytes=0, data_bytes=0, data_bytes_no_bss=0,
        end_to_end_runs_ms=[1e3 * r / n for r in e2e_runs], pairs=config.pairs.value,
    )  # fmt: skip


def measure_bytes(path: Path, config: PreprocessConfig, work: Path) -> tuple[int, int, int, int]:
    """Bytes of the shard of `path` as it is (distinct records, no replication).

    Returns:
        (samples, shard bytes, row-group bytes, row-group bytes without BYTE_STREAM_SPLIT).
    """
    report = process_file(path, work / "bss", config, overwrite=True)
    plain = process_file(path, work / "plain", _without_bss(config), overwrite=True)
    if report.status != "written" or plain.status != "written":
        raise RuntimeError(f"{path}: benchmark run failed: {report.errors + plain.errors}")
    shard = work / "bss" / report.shard
    return (
        report.samples, shard.stat().st_size, _data_bytes(shard),
        _data_bytes(work / "plain" / plain.shard),
    )  # fmt: skip


def _without_bss(config: PreprocessConfig) -> PreprocessConfig:
    data = config.to_dict()
    data["byte_stream_split"] = False
    return PreprocessConfig.from_dict(data)


def run_bench(
    inputs: list[str | Path] | None = None,
    config: PreprocessConfig | None = None,
    repeats: int = 5,
    replicate: int = 20,
) -> list[FileBench]:
    """Benchmark every input file (default: `default_inputs()`), one core, best of `repeats`.

    Args:
        inputs: TFRecord files, directories or globs.
        config: preprocessing config.
        repeats: runs per file; the best is reported (the machine is shared).
        replicate: each file's records are repeated this many times in a temporary file, so
            that per-file costs (open, Parquet footer, rename, manifest) are amortised as over
            the ~500 records of a real WOMD shard; 1 benchmarks the files as they are.
    """
    from preprocess.womd.tfrecord import iter_records, write_records

    files = expand_inputs(inputs) if inputs else default_inputs()
    if not files:
        raise FileNotFoundError("no benchmark inputs: give TFRecord files or generate the fixtures")
    if replicate < 1:
        raise ValueError(f"replicate must be >= 1, got {replicate}")
    config = config or PreprocessConfig()
    work = Path(tempfile.mkdtemp(prefix="rap-bench-"))
    try:
        results = []
        for f in files:
            source = f
            if replicate > 1:
                source = work / "inputs" / f.name
                payloads = [r.data for r in iter_records(f)]
                write_records(source, [p for _ in range(replicate) for p in payloads])
            result = bench_file(source, config, repeats, work / "out")
            result.path = str(f)
            # Sizes from the file as it is: identical replicated rows would compress unfairly.
            samples, result.shard_bytes, result.data_bytes, result.data_bytes_no_bss = (
                measure_bytes(f, config, work / "size")
            )
            result.size_samples = samples
            results.append(result)
        return results
    finally:
        shutil.rmtree(work, ignore_errors=True)


@dataclass(frozen=True)
class BenchTotals:
    """Figures over all benchmarked files, weighted by their records (ms per scenario)."""

    scenarios: int
    parse_ms: float
    end_to_end_ms: float

    @property
    def ratio(self) -> float:
        """End-to-end over parse-only: the figure of the <= 5x goal."""
        return self.end_to_end_ms / self.parse_ms if self.parse_ms else float("nan")


@dataclass(frozen=True)
class GoalCheck:
    """One goal of the benchmark against this run's figure."""

    name: str
    value: float
    bound: float
    unit: str

    @property
    def met(self) -> bool:
        """The figure is at most the bound (a NaN figure meets nothing)."""
        return self.value <= self.bound

    def line(self) -> str:
        """`name: value unit (goal <= bound unit): met|NOT met`."""
        verdict = "met" if self.met else "NOT met"
        return (
            f"{self.name}: {self.value:.2f}{self.unit} (goal <= {self.bound:g}{self.unit}): "
            f"{verdict}"
        )


def check_goals(
    totals: BenchTotals, pairs: PairMode, kb_per_sample: float | None
) -> list[GoalCheck]:
    """Check the goals that apply to a run with `pairs` against this run's figures.

    Args:
        totals: record-weighted figures over the benchmarked files.
        pairs: the run's pair mode; picks the ratio bound of `RATIO_GOALS`.
        kb_per_sample: shard KB per sample on disk, None when no file yielded a sample.
    """
    checks = [
        GoalCheck("end to end per scenario, one core", totals.end_to_end_ms,
                  MS_PER_SCENARIO_GOAL, " ms"),
        GoalCheck(f"end to end / parse, --pairs {pairs.value}", totals.ratio,
                  RATIO_GOALS[pairs], "x"),
    ]  # fmt: skip
    if kb_per_sample is not None:
        checks.append(GoalCheck("shard size per sample", kb_per_sample, KB_PER_SAMPLE_GOAL, " KB"))
    return checks


def extrapolated_hours(
    ms_per_scenario: float,
    scenarios: int = WOMD_TRAINING_SCENARIOS,
    cores: int = EXTRAPOLATION_CORES,
) -> float:
    """Hours for `scenarios` at `ms_per_scenario` CPU each, spread evenly over `cores`.

    Assumes the per-core figure holds on every core (one `--workers` process per core, no
    I/O wait): a lower bound on the wall time of a real run.
    """
    if cores < 1:
        raise ValueError(f"cores must be >= 1, got {cores}")
    return ms_per_scenario * scenarios / cores / 3.6e6


def bench_totals(results: Sequence[FileBench]) -> BenchTotals:
    """Record-weighted parse-only and end-to-end times over the files."""
    recs = sum(r.records for r in results)
    parse = sum(r.parse_ms * r.records for r in results) / max(recs, 1)
    e2e = sum(r.end_to_end_ms * r.records for r in results) / max(recs, 1)
    return BenchTotals(recs, parse, e2e)


def render_bench(results: list[FileBench], console: Any = None) -> None:
    """Print per-file figures, the breakdown, the totals and the ratio against the goals.

    Fits an 80-column terminal: one table of times, one of sizes, then the summary lines.
    """
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    pairs = results[0].pairs if results else ""
    table = Table(
        title=f"CPU ms per scenario, one core, best of runs (--pairs {pairs})", box=box.SIMPLE
    )
    cols = ("file", "rec", "parse", "e2e", "ratio", "read", "decode", "build", "write")
    for c in cols:
        table.add_column(
            c, justify="left" if c == "file" else "right", no_wrap=True, min_width=len(c)
        )
    for r in results:
        table.add_row(
            _short(r.path), str(r.records), f"{r.parse_ms:.2f}",
            f"{r.end_to_end_ms:.2f}", f"{r.ratio:.1f}x", f"{r.read_ms:.2f}", f"{r.decode_ms:.2f}",
            f"{r.build_ms:.2f}", f"{r.write_ms:.2f}",
        )  # fmt: skip
    console.print(table)
    sizes = Table(title="bytes per sample (distinct records)", box=box.SIMPLE)
    for c in ("file", "samples", "KB/sample", "KB row groups", "BSS saves"):
        sizes.add_column(
            c, justify="left" if c == "file" else "right", no_wrap=True, min_width=len(c)
        )
    for r in results:
        n = r.size_samples
        saves = (
            f"{100 * (1 - r.data_bytes / r.data_bytes_no_bss):.1f}%" if r.data_bytes_no_bss else "-"
        )
        sizes.add_row(
            _short(r.path), str(n), f"{r.shard_bytes / n / 1e3:.1f}" if n else "-",
            f"{r.data_bytes / n / 1e3:.1f}" if n else "-", saves,
        )  # fmt: skip
    console.print(sizes)
    totals = bench_totals(results)
    samples = sum(r.size_samples for r in results)
    data = sum(r.data_bytes for r in results if r.size_samples)
    shard = sum(r.shard_bytes for r in results if r.size_samples)
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    console.print(
        f"--pairs {pairs}, all files: {totals.scenarios} scenarios timed; parse-only "
        f"{totals.parse_ms:.2f} ms/scenario, end-to-end {totals.end_to_end_ms:.2f} ms/scenario, "
        f"ratio {totals.ratio:.1f}x; load average {load} on {os.cpu_count()} CPUs"
    )
    console.print(
        f"sizes over {samples} distinct samples: {shard / max(samples, 1) / 1e3:.1f} KB/sample "
        f"on disk, {data / max(samples, 1) / 1e3:.1f} KB/sample in row groups"
    )
    bounds = ", ".join(f"<= {b:g}x with --pairs {m.value}" for m, b in RATIO_GOALS.items())
    console.print(f"ratio goals: {bounds}")
    mode = PairMode(pairs) if pairs else PairMode.INTERACTIVE
    kb = shard / samples / 1e3 if samples else None
    for check in check_goals(totals, mode, kb):
        console.print(f"goal {check.line()}")
    hours = extrapolated_hours(totals.end_to_end_ms)
    console.print(
        f"at this rate WOMD's {WOMD_TRAINING_SCENARIOS:,} training scenarios take "
        f"{hours * EXTRAPOLATION_CORES:.2f} CPU hours: {60 * hours:.1f} min on "
        f"{EXTRAPOLATION_CORES} cores (per-core rate held, no I/O wait)"
    )
    spread = [statistics.median(r.end_to_end_runs_ms) for r in results]
    console.print(f"median end-to-end per file (ms/scenario): {[round(s, 2) for s in spread]}")


def _short(path: str) -> str:
    name = Path(path).name.removesuffix(".tfrecord")
    name = name.replace("synthetic_", "syn_").replace("interactive", "inter")
    return name.replace("scenario", "scen").replace("tf_example", "tfex")[:16]
