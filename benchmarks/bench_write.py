"""Shard-write benchmark on distinct samples: zstd levels and codecs, CPU ms and KB per sample.

    .venv/bin/python benchmarks/bench_write.py [TFRECORD ...] [--pairs sdc] [--repeats 15]

`rap bench preprocess` repeats each record 20 times to amortise per-file costs, so its row
groups hold identical rows, which zstd at level 3 compresses unusually fast (it finds the
repeats). Here the samples of all input files (default: the real WOMD samples, else the
fixtures), each once, are written as one row group with the writer's settings and only the
codec and level varied: the cost per sample of a real shard, whose rows all differ. CPU time
of this process (time.process_time), best of `repeats` writes.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq

from preprocess.bench import default_inputs
from preprocess.build.samples import build_samples
from preprocess.config import PairMode, PreprocessConfig
from preprocess.shards.schema import arrow_schema, to_record_batch
from preprocess.shards.writer import STATISTICS_COLUMNS, ShardWriter
from preprocess.womd.reader import decode_record, detect_format
from preprocess.womd.tfrecord import iter_records

LEVELS = (3, 1)
CODECS = ("lz4", "none")


def _best_cpu_s(fn: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="*", type=Path)
    parser.add_argument("--pairs", default=PairMode.SDC.value, choices=[m.value for m in PairMode])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    config = PreprocessConfig(pairs=args.pairs)
    samples = []
    for path in args.inputs or default_inputs():
        fmt = detect_format(path)
        for record in iter_records(path):
            scenario = decode_record(record.data, fmt, path, record.index, record.offset)
            samples.append(build_samples(scenario, config)[0])
    rows = sum(s.num_samples for s in samples)
    print(f"{rows} distinct samples (--pairs {args.pairs}), one row group, load "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; CPU ms per sample, best of "
          f"{args.repeats}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="rap-bench-write-") as tmp:
        out = Path(tmp) / "w.parquet"
        for level in LEVELS:  # the shard writer itself (its settings, digest and rename)
            data = {**config.to_dict(), "compression_level": level, "row_group_size": rows}
            cfg = PreprocessConfig.from_dict(data)

            def write(cfg: PreprocessConfig = cfg) -> None:
                with ShardWriter(out, cfg, "scenario", {}) as writer:
                    for index, part in enumerate(samples):
                        writer.add(part, index)
                    writer.commit({})

            took = _best_cpu_s(write, args.repeats)
            _report(f"ShardWriter zstd {level}", took, out, rows)
        schema = arrow_schema(config, {})
        batch = to_record_batch(schema, samples, list(range(len(samples))), "scenario")
        for codec in CODECS:  # other codecs, same Parquet settings (pyarrow directly)

            def write_codec(codec: str = codec) -> None:
                with pq.ParquetWriter(
                    out, schema, compression=codec,
                    use_dictionary=["scenario_id", "source_format"],
                    write_statistics=list(STATISTICS_COLUMNS), write_page_checksum=True,
                ) as writer:  # fmt: skip
                    writer.write_batch(batch, row_group_size=rows)

            _report(f"pyarrow {codec}", _best_cpu_s(write_codec, args.repeats), out, rows)


def _report(name: str, seconds: float, path: Path, rows: int) -> None:
    kb = path.stat().st_size / rows / 1e3
    print(f"{name:22} {1e3 * seconds / rows:6.2f} ms/sample {kb:7.1f} KB/sample")


if __name__ == "__main__":
    main()
