"""Pair and neighbour selection on scenarios built in code (hand-computed answers)."""

from __future__ import annotations

import numpy as np
import pytest

from preprocess.build.select import SkipReason, select_neighbours, select_pairs
from preprocess.config import PairMode, PreprocessConfig
from preprocess.womd.scenario import Scenario
from tests.preprocess.scene_builders import make_scenario


def test_interactive_pair_in_track_order() -> None:
    sc = make_scenario(ooi_indices=(3, 1))  # listed out of order on purpose
    pairs, skips = select_pairs(sc, PairMode.INTERACTIVE)
    assert skips == []
    assert [(p.predicted_index, p.ego_index) for p in pairs] == [(1, 3)]


@pytest.mark.parametrize("ooi", [(), (1,), (1, 2, 3)], ids=["none", "one", "three"])
def test_interactive_needs_exactly_two(ooi: tuple[int, ...]) -> None:
    pairs, skips = select_pairs(make_scenario(ooi_indices=ooi), PairMode.INTERACTIVE)
    assert pairs == []
    assert [s.reason for s in skips] == [SkipReason.OOI_NOT_TWO]
    assert skips[0].detail == f"{len(ooi)} objects_of_interest"


def test_interactive_ooi_missing_from_tracks() -> None:
    sc = make_scenario()
    sc.objects_of_interest = np.array([sc.tracks.ids[1], 99999])
    pairs, skips = select_pairs(sc, PairMode.INTERACTIVE)
    assert pairs == [] and skips[0].reason is SkipReason.OOI_NOT_IN_TRACKS


def test_sdc_mode_one_pair_per_track_to_predict() -> None:
    sc = make_scenario()  # tracks_to_predict 3, 1, 4; sdc = last track
    pairs, skips = select_pairs(sc, PairMode.SDC)
    assert skips == []
    assert [(p.predicted_index, p.ego_index) for p in pairs] == [(3, 11), (1, 11), (4, 11)]


def test_sdc_mode_skips_sdc_itself_and_invalid_current() -> None:
    sc = make_scenario()
    sc.tracks_to_predict = np.array([11, 1, 0])
    sc.tracks.valid[0, 10] = False
    pairs, skips = select_pairs(sc, PairMode.SDC)
    assert [(p.predicted_index, p.ego_index) for p in pairs] == [(1, 11)]
    assert [s.reason for s in skips] == [SkipReason.PREDICTED_IS_SDC, SkipReason.INVALID_AT_CURRENT]
    assert skips[1].detail == f"track {int(sc.tracks.ids[0])} invalid at current step 10"


def test_interactive_invalid_current_is_skipped_with_reason() -> None:
    sc = make_scenario(ooi_indices=(1, 3))
    sc.tracks.valid[3, 10] = False
    pairs, skips = select_pairs(sc, PairMode.INTERACTIVE)
    assert pairs == [] and skips[0].reason is SkipReason.INVALID_AT_CURRENT


def _line_scenario() -> Scenario:
    """Pair at x=0 and x=10; others on the x axis at chosen distances and speeds."""
    sc = make_scenario(num_tracks=8, ooi_indices=(0, 1))
    tr = sc.tracks
    tr.valid[:] = True
    xs = [0.0, 10.0, -29.0, 39.0, 59.0, -45.0, 55.0, 70.0]
    speeds = [0.0, 0.0, 0.0, 0.0, 5.0, 5.0, 5.0, 0.0]
    tr.xyz_m[:, :, 0] = np.array(xs)[:, None]
    tr.xyz_m[:, :, 1] = 0.0
    tr.velocity_mps[:] = 0.0
    tr.velocity_mps[:, :, 0] = np.array(speeds)[:, None]
    return sc


def test_neighbours_radii_and_order() -> None:
    sc = _line_scenario()
    pairs, _ = select_pairs(sc, PairMode.INTERACTIVE)
    got = select_neighbours(sc, pairs[0], PreprocessConfig())
    # Distances to the nearer pair agent: 2 -> 29 static (kept, <= 30); 3 -> 29 static (kept);
    # 4 -> 49 moving (kept, <= 50); 5 -> 45 moving (kept); 6 -> 45 moving (kept);
    # 7 -> 60 static (dropped). Order by distance, ties by track order: 2, 3, 5, 6, 4.
    assert got.tolist() == [2, 3, 5, 6, 4]


def test_neighbours_cap_and_static_radius() -> None:
    sc = _line_scenario()
    pairs, _ = select_pairs(sc, PairMode.INTERACTIVE)
    got = select_neighbours(sc, pairs[0], PreprocessConfig(max_neighbours=2, static_radius_m=28.0))
    assert got.tolist() == [5, 6]  # the static ones at 29 m are now out of range
    sc.tracks.valid[5, 10] = False  # invalid at the current step: never a neighbour
    got = select_neighbours(sc, pairs[0], PreprocessConfig(static_radius_m=28.0))
    assert got.tolist() == [6, 4]
