"""CPU milliseconds per scene of each stage of `rap synth generate`, in one process.

    OMP_NUM_THREADS=1 nice python scripts/synth-stage-times.py [SCENES] [RESAMPLE]

Stages: plan (layout and agents), simulate (the recorded rollout and RESAMPLE re-simulations),
finish (conversion to a Scenario, labels, futures), encode (the Scenario record). Scenes
0..SCENES-1 of seed 0, all families, in chunks of 32 as the generator runs them. It uses only
functions that have existed since the generator landed, so running it in two checkouts back
to back compares them on the same machine load (docs/synth.md, "Speed").
"""

from __future__ import annotations

import sys
import time

import numpy as np

from preprocess.womd.scenario import SourceFormat
from synth.build import _finish, encode
from synth.families import FAMILIES
from synth.scene import SceneStreams, rollout_many


def main(scenes: int, resample: int) -> None:
    """Time the stages and print ms per scene."""
    fams = list(FAMILIES)
    spent = dict(plan=0.0, simulate=0.0, finish=0.0, encode=0.0)
    clock = time.process_time
    for lo in range(0, scenes, 32):
        idx = list(range(lo, min(scenes, lo + 32)))
        t0 = clock()
        plans, streams, places = [], [], []
        for i in idx:
            past, future, again, place = (
                np.random.default_rng(s) for s in np.random.SeedSequence(0, spawn_key=(i,)).spawn(4)
            )
            plans.append(FAMILIES[fams[i % len(fams)]](past))
            streams.append(SceneStreams(past, future, again))
            places.append(place)
        t1 = clock()
        rolls = rollout_many(plans, streams, resample)
        t2 = clock()
        done = [
            _finish(0, i, p, r, q) for i, p, r, q in zip(idx, plans, rolls, places, strict=True)
        ]
        t3 = clock()
        for g in done:
            encode(g.scenario, SourceFormat.SCENARIO)
        t4 = clock()
        for key, dt in zip(spent, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            spent[key] += dt
    total = sum(spent.values())
    parts = ", ".join(f"{k} {1e3 * v / scenes:.1f}" for k, v in spent.items())
    print(
        f"{scenes} scenes, resample {resample}: {1e3 * total / scenes:.1f} ms CPU per scene "
        f"({parts}); {scenes / total:.1f} scenes/s/core"
    )


if __name__ == "__main__":
    main(
        int(sys.argv[1]) if len(sys.argv) > 1 else 320, int(sys.argv[2]) if len(sys.argv) > 2 else 0
    )
