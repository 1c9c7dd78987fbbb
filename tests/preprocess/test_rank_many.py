"""The batched rankings and lookups of the sample builder against their references.

`nearest_from_distance2_many` and `NeighbourScene.rank_many` rank all samples of a scenario
at once (preprocessing speed); the per-row functions are the reference. Distances
are drawn on a 0.1 m grid so that many ties at the ranking resolution occur, and the
tie-break by index is exercised.
"""

from __future__ import annotations

import numpy as np
import pytest

from preprocess.build import polylines
from preprocess.build.polylines import (
    chunk_traffic_lights,
    first_per_row,
    nearest_from_distance2,
    nearest_from_distance2_many,
)
from preprocess.build.select import NeighbourScene, PairSelection
from preprocess.womd.scenario import TrafficLights


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("keep", [1, 7, 500])
def test_nearest_many_equals_per_row(seed: int, keep: int) -> None:
    rng = np.random.default_rng(seed)
    d2 = (rng.integers(0, 1200, size=(6, 300)) * 0.1) ** 2  # 0-120 m on a 0.1 m grid
    d2[2] = np.inf  # a sample without any chunk in range
    d2[3, ::5] = np.nan  # NaN never ranks (d2 <= r^2 is False)
    got, counts = nearest_from_distance2_many(d2, keep, 80.0)
    want = [nearest_from_distance2(row, keep, 80.0) for row in d2]
    assert counts.tolist() == [w.shape[0] for w in want]
    assert got.tolist() == np.concatenate(want).tolist()
    assert counts[2] == 0


def test_first_per_row_packed_and_lexsort_paths_agree() -> None:
    rng = np.random.default_rng(3)
    rows = np.sort(rng.integers(0, 5, 400))
    key = rng.integers(0, 20, 400)
    index = rng.permutation(1000)[:400]
    packed = first_per_row(rows, key, index, 5, 1000, 30)
    # Keys this large overflow the packed int64 and take the lexsort path.
    huge = first_per_row(rows, key * 2**50, index, 5, 1000, 30)
    order = np.lexsort((index, key, rows))
    want = [index[order][rows[order] == r][:30] for r in range(5)]
    for got_index, got_counts in (packed, huge):
        assert got_counts.tolist() == [w.shape[0] for w in want]
        assert got_index.tolist() == np.concatenate(want).tolist()


def test_rank_many_equals_rank() -> None:
    rng = np.random.default_rng(4)
    num = 40
    xy = rng.integers(-600, 600, size=(num, 2)) * 0.1  # ties in distance on purpose
    scene = NeighbourScene(
        xy_m=xy,
        radius_m=np.where(rng.random(num) < 0.5, 50.0, 30.0),
        valid=rng.random(num) < 0.8,
    )
    pairs = [PairSelection(int(p), 39) for p in (0, 5, 17, 39 - 1)]
    dist = np.stack(
        [
            np.minimum(scene.distance_m(p.predicted_index), scene.distance_m(p.ego_index))
            for p in pairs
        ]
    )
    for keep in (3, 50):
        got, counts = scene.rank_many(pairs, dist, keep)
        want = [scene.rank(p, dist[i], keep) for i, p in enumerate(pairs)]
        assert counts.tolist() == [w.shape[0] for w in want]
        assert got.tolist() == np.concatenate(want).tolist()


def test_quantise_is_the_ranking_key() -> None:
    # The packed sort relies on non-negative integer keys.
    assert polylines.quantise_distance(np.array([0.0, 0.04, 0.05, 79.99])).tolist() == [
        0,
        0,
        0,
        800,
    ]


def test_chunk_traffic_lights_known_answer() -> None:
    # Two past steps, three slots. Step 0: lane 7 GO (slot 0), lane 9 STOP (slot 1), an
    # invalid slot naming lane 7. Step 1: lane 7 twice (CAUTION, then STOP: the later slot
    # is kept), a slot with lane -1. Chunks: lane 7 (two chunks), lane 9, a road edge with
    # id 7 (not a lane: never gets a signal), lane 5 (no signal).
    lights = TrafficLights(
        lane_ids=np.array([[7, 9, 7], [7, 7, -1]]),
        states=np.array([[6, 4, 8], [5, 4, 6]], np.int8),
        stop_points_m=np.zeros((2, 3, 3)),
        valid=np.array([[True, True, False], [True, True, True]]),
    )
    types = np.array([2, 2, 1, 15, 2], np.int8)  # MapType codes: 2 surface lane, 15 edge
    ids = np.array([7, 7, 9, 7, 5])
    got = chunk_traffic_lights(types, ids, lights, np.array([0, 1]))
    assert got.tolist() == [[6, 4], [6, 4], [4, -1], [-1, -1], [-1, -1]]
