"""Preprocessing benchmark, runnable without the CLI: same figures as `rap bench preprocess`.

    .venv/bin/python benchmarks/bench_preprocess.py [TFRECORD ...] [--pairs sdc] [--repeats 5]

Default inputs: the real WOMD samples if present (RAP_WOMD_SAMPLES or ../shared/womd-samples),
else the committed fixtures. Prints end-to-end CPU ms per scenario on one core beside a plain
protobuf parse of the same records measured in the same run, their ratio, the stages and bytes
per sample; by default for both pair modes, one after the other (`rap bench preprocess` runs
the one given by its --pairs).
"""

from __future__ import annotations

import argparse

from rich.console import Console

from preprocess.bench import render_bench, run_bench
from preprocess.config import PairMode, PreprocessConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", nargs="*", help="TFRecord files, directories or globs")
    parser.add_argument(
        "--pairs",
        nargs="*",
        default=[m.value for m in PairMode],
        choices=[m.value for m in PairMode],
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--replicate", type=int, default=20)
    args = parser.parse_args()
    for pairs in args.pairs:
        results = run_bench(
            args.inputs or None, PreprocessConfig(pairs=pairs), args.repeats, args.replicate
        )
        render_bench(results, Console(width=100))


if __name__ == "__main__":
    main()
