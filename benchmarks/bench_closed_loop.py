"""Closed-loop planning time per step: RAP @1 against CVaR @16, measured in the same run.

    .venv/bin/python benchmarks/bench_closed_loop.py --scenes data/synth-v1/val \
        --cvae runs/synth-v1-small/cvae --biaser runs/synth-v1-small/biaser

Runs the first --episodes scenes (families mixed) under RAP risk-neutral @1, unbiased
risk-neutral @1 and unbiased CVaR @16 (shifted behaviour, the table's planner settings), the
rows taking turns for --rounds rounds, and prints the plan time per step of each (forecast +
solve, the closed-loop table's column) with its ratio to CVaR @16.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from planning.closed_loop.bench import bench_closed_loop, default_bench_rows, render_bench
from planning.closed_loop.episode import ClosedLoopConfig
from planning.closed_loop.table import episodes_from_folder, learned_factory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=Path, required=True)
    parser.add_argument("--cvae", type=Path, required=True)
    parser.add_argument("--biaser", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--batch", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    episodes = episodes_from_folder(args.scenes, args.episodes)
    result = bench_closed_loop(
        default_bench_rows(samples=args.samples),
        episodes,
        ClosedLoopConfig(batch_scenes=args.batch),
        learned_factory(args.cvae, args.biaser),
        rounds=args.rounds,
    )
    print(render_bench(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result.to_dict(), indent=2))


if __name__ == "__main__":
    main()
