"""Paired differences between rows of closed-loop runs, matched by episode (scene index).

    .venv/bin/python scripts/closed-loop-paired.py RUN_A/closed-loop-episodes.csv "ROW A" \
        RUN_B/closed-loop-episodes.csv "ROW B" [RUN_C/... "ROW C" ...]

Prints, for the first row against each of the others: the mean difference (first - other)
of the collision rate, the realised TTC cost and the progress, with its 95% interval (1.96
standard errors of the per-episode differences), over the episodes both rows ran and per
family, beside each row's own mean and 95% interval on those episodes. Rows of separate runs
pair up because every run meets the same humans on the same scenes (common random numbers).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from planning.closed_loop.table import (
    PAIRED_METRICS,
    ScenesSourceError,
    paired_difference,
    read_episodes_csv,
)


def _mean_ci(vals: list[float]) -> str:
    v = np.asarray(vals, dtype=np.float64)
    ci = 1.96 * v.std(ddof=1) / math.sqrt(v.size) if v.size > 1 else float("nan")
    return f"{v.mean():.3f} +- {ci:.3f}"


def main() -> None:
    """Parse the CSV / row pairs and print the differences."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="+", help="CSV ROW CSV ROW ...")
    args = parser.parse_args()
    if len(args.pairs) < 4 or len(args.pairs) % 2:
        parser.error("give at least two CSV ROW pairs")
    rows = []
    for csv_path, label in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        try:
            table = read_episodes_csv(Path(csv_path))
        except ScenesSourceError as exc:  # a missing or foreign file: one line, exit 2
            parser.error(str(exc))
        if label not in table:
            parser.error(f"{csv_path}: no row {label!r} (rows: {', '.join(table)})")
        rows.append((label, table[label]))
    first, eps = rows[0]
    for label, other in rows[1:]:
        print(f"\n{first}  -  {label}")
        both = {int(e["index"]) for e in eps} & {int(e["index"]) for e in other}
        mine = [e for e in eps if int(e["index"]) in both]
        theirs = [e for e in other if int(e["index"]) in both]
        for m in PAIRED_METRICS:
            d = paired_difference(eps, other, m)
            fams = "  ".join(
                f"{f} {x['mean']:+.3f} +- {x['ci95']:.3f}" for f, x in d["families"].items()
            )
            print(f"  {m}: {d['mean']:+.3f} +- {d['ci95']:.3f} over {d['episodes']} "
                  f"(rows on those: {_mean_ci([e[m] for e in mine])} / "
                  f"{_mean_ci([e[m] for e in theirs])})"
                  f"\n    per family: {fams}")  # fmt: skip


if __name__ == "__main__":
    main()
