"""Decode benchmark: per record, a plain protobuf parse beside our decoders, per stage.

    .venv/bin/python benchmarks/bench_decode.py [TFRECORD ...] [--repeats 7] [--loops 20]

Default inputs: the three real WOMD samples (RAP_WOMD_SAMPLES or ../shared/womd-samples),
else the committed fixtures. Times are CPU time of this process (time.process_time, best of
`repeats` runs of `loops` calls), so other processes on a shared machine disturb them less
than wall time would. Printed per record: parse-only, the full decode (`decode_record`: fast
path + checks), its ratio to parse-only, the generic protobuf-attribute decoder, and for
Scenario records the fast decoder's stages.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

from preprocess.womd import scenario_fast as fast
from preprocess.womd.checks import RecordPlace, check_scenario
from preprocess.womd.reader import decode_record, detect_format, parse_only
from preprocess.womd.scenario import SourceFormat
from preprocess.womd.scenario_proto import decode_scenario_generic
from preprocess.womd.tfrecord import RawRecord, iter_records

ROOT = Path(__file__).resolve().parents[1]


def best_ms(fn: Callable[[], object], repeats: int, loops: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(loops):
            fn()
        best = min(best, (time.process_time() - start) / loops * 1e3)
    return best


def default_inputs() -> list[Path]:
    env = os.environ.get("RAP_WOMD_SAMPLES")
    samples = Path(env) if env else ROOT.parent / "shared" / "womd-samples"
    if (samples / "scenario_interactive.tfrecord").is_file():
        return sorted(samples.glob("*.tfrecord"))
    return sorted((ROOT / "fixtures").glob("*.tfrecord"))


def scenario_stages(data: bytes, place: RecordPlace, repeats: int, loops: int) -> dict[str, float]:
    top = fast._walk_top(data)
    steps = sum(len(t) for t in top.timestamps)
    scenario = fast.decode_scenario_fast(data, place)
    return {
        "walk": best_ms(lambda: fast._walk_top(data), repeats, loops),
        "tracks": best_ms(
            lambda: fast._read_tracks(data, top.tracks, steps, place), repeats, loops
        ),
        "map": best_ms(lambda: fast._read_map(data, top.features), repeats, loops),
        "signals": best_ms(
            lambda: fast._read_signals(data, top.dynamic, steps, place), repeats, loops
        ),
        "checks": best_ms(lambda: check_scenario(scenario, place), repeats, loops),
    }


def time_record(
    path: Path, fmt: SourceFormat, record: RawRecord, repeats: int, loops: int
) -> tuple[float, float]:
    """Time and print one record; return (parse ms, decode ms)."""
    data = record.data
    place = RecordPlace(path, record.index, record.offset)
    parse = best_ms(lambda: parse_only(data, fmt), repeats, loops)
    decode = best_ms(
        lambda: decode_record(data, fmt, path, record.index, record.offset), repeats, loops
    )
    stages = ""
    generic = decode
    if fmt == SourceFormat.SCENARIO:
        generic = best_ms(lambda: decode_scenario_generic(data, place), max(2, repeats // 3), 2)
        parts = scenario_stages(data, place, repeats, loops)
        stages = "  " + " ".join(f"{k} {v:.2f}" for k, v in parts.items())
    print(f"{path.name[:34]:34} {record.index:>3} {len(data) / 1024:6.0f} {parse:6.2f} "
          f"{decode:7.2f} {decode / parse:5.1f}x {generic:8.2f}{stages}")  # fmt: skip
    return parse, decode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="*", type=Path)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--loops", type=int, default=20)
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}; CPU ms per record, best of {args.repeats} x "
          f"{args.loops}")  # fmt: skip
    header = (
        f"{'file':34} {'rec':>3} {'KB':>6} {'parse':>6} {'decode':>7} {'ratio':>6} {'generic':>8}"
    )
    print(header + "  stages (fast Scenario path)")
    parse_total = decode_total = 0.0
    for path in args.inputs or default_inputs():
        fmt = detect_format(path)
        for record in iter_records(path):
            parse, decode = time_record(path, fmt, record, args.repeats, args.loops)
            parse_total += parse
            decode_total += decode
    if parse_total:
        print(f"all records: parse {parse_total:.2f} ms, decode {decode_total:.2f} ms, "
              f"ratio {decode_total / parse_total:.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()
