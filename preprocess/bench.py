"""`rap bench preprocess`: end-to-end time per scenario per core vs a plain protobuf parse.

End-to-end preprocessing and a plain protobuf parse of the same records are measured in the
same run, with the bytes written per sample.

Both figures run in this process (one core). The records are read once into memory for the
parse baseline; the end-to-end figure is `process_file` on the file itself (read, CRC check,
decode, select, build, write, rename, manifest part), best of `repeats` runs. The breakdown
(decode / build / write) comes from the per-file timings the pipeline records anyway.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from preprocess.config import PreprocessConfig
from preprocess.pipeline import expand_inputs, process_file

REPO_ROOT = Path(__file__).resolve().parents[1]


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
    """Figures for one input file (times in ms per scenario, best of the repeats)."""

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
    """Measure one file: parse-only baseline, end to end, and the bytes written."""
    from preprocess.womd.reader import detect_format, parse_only
    from preprocess.womd.tfrecord import iter_records

    fmt = detect_format(path)
    payloads = [r.data for r in iter_records(path)]
    parse_runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for data in payloads:
            parse_only(data, fmt)
        parse_runs.append((time.perf_counter() - t0) / max(len(payloads), 1))
    runs: list[tuple[float, Any]] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = process_file(path, work, config, fmt=None, overwrite=True)
        runs.append(((time.perf_counter() - t0) / max(report.records, 1), report))
        if report.status != "written":
            raise RuntimeError(f"{path}: benchmark run failed: {report.errors}")
    best_s, best = min(runs, key=lambda r: r[0])
    n = max(best.records, 1)
    decode = best.timings_s.get("decode", 0.0) / n
    build = best.timings_s.get("build", 0.0) / n
    return FileBench(
        path=str(path), format=fmt.value, records=best.records, samples=best.samples,
        parse_ms=1e3 * min(parse_runs), end_to_end_ms=1e3 * best_s, decode_ms=1e3 * decode,
        build_ms=1e3 * build, write_ms=1e3 * max(best_s - decode - build, 0.0),
        shard_bytes=0, data_bytes=0, data_bytes_no_bss=0,
        end_to_end_runs_ms=[1e3 * r[0] for r in runs],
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


def render_bench(results: list[FileBench], console: Any = None) -> None:
    """Print per-file figures, the totals and the ratios against the goals (DESIGN.md section 6)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(title="rap bench preprocess (ms per scenario, one core, best of runs)")
    cols = ("file", "fmt", "rec", "samples", "parse", "end-to-end", "ratio", "decode", "build",
            "write", "KB/sample", "KB/sample data", "BSS saves")  # fmt: skip
    for c in cols:
        table.add_column(c, justify="left" if c in ("file", "fmt") else "right", overflow="fold")
    for r in results:
        n = r.size_samples
        per = f"{r.shard_bytes / n / 1e3:.1f}" if n else "-"
        per_data = f"{r.data_bytes / n / 1e3:.1f}" if n else "-"
        saves = (
            f"{100 * (1 - r.data_bytes / r.data_bytes_no_bss):.1f}%" if r.data_bytes_no_bss else "-"
        )
        table.add_row(
            Path(r.path).name, r.format, str(r.records), str(r.samples), f"{r.parse_ms:.2f}",
            f"{r.end_to_end_ms:.2f}", f"{r.ratio:.1f}x", f"{r.decode_ms:.2f}", f"{r.build_ms:.2f}",
            f"{r.write_ms:.2f}", per, per_data, saves,
        )  # fmt: skip
    console.print(table)
    recs = sum(r.records for r in results)
    parse = sum(r.parse_ms * r.records for r in results) / max(recs, 1)
    e2e = sum(r.end_to_end_ms * r.records for r in results) / max(recs, 1)
    samples = sum(r.size_samples for r in results)
    data = sum(r.data_bytes for r in results if r.size_samples)
    shard = sum(r.shard_bytes for r in results if r.size_samples)
    console.print(
        f"all files: {recs} scenarios timed; parse-only {parse:.2f} ms/scenario, "
        f"end-to-end {e2e:.2f} ms/scenario, ratio {e2e / parse if parse else float('nan'):.1f}x "
        f"(goals: <= 15 ms, <= 5x); sizes over {samples} distinct samples: "
        f"{shard / max(samples, 1) / 1e3:.1f} KB/sample on disk, "
        f"{data / max(samples, 1) / 1e3:.1f} KB/sample in row groups (goal <= 100 KB)"
    )
    spread = [statistics.median(r.end_to_end_runs_ms) for r in results]
    console.print(f"median end-to-end per file (ms/scenario): {[round(s, 2) for s in spread]}")
