"""Sample building: map resampling/chunking, frames, padding, signals (hand-computed answers)."""

from __future__ import annotations

import numpy as np
import pytest

from preprocess.build.polylines import chunk_polylines, resample_polylines
from preprocess.build.samples import FLAG_OBJECT_OF_INTEREST, BadScenarioError, build_samples
from preprocess.build.select import SkipReason
from preprocess.config import OnError, PairMode, PreprocessConfig
from preprocess.womd.scenario import MapType, Scenario, SignalState
from tests.preprocess.scene_builders import make_scenario


def test_resample_straight_line_and_end_point() -> None:
    pts = np.array([[0.0, 0.0], [10.5, 0.0]])
    out, off = resample_polylines(pts, np.array([0, 2]), np.array([False]), 1.0)
    assert off.tolist() == [0, 12]  # ceil(10.5) + 1 points, the end point kept
    np.testing.assert_allclose(out[:, 0], [*range(11), 10.5])
    np.testing.assert_allclose(out[:, 1], 0.0)


def test_resample_closed_square_single_point_and_empty() -> None:
    square = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]
    pts = np.array([*square, [7.0, 7.0]])
    off = np.array([0, 4, 4, 5])  # square, empty feature, single point
    out, res_off = resample_polylines(pts, off, np.array([True, False, False]), 1.0)
    assert res_off.tolist() == [0, 17, 17, 18]  # perimeter 16 -> 17 points, closed
    np.testing.assert_allclose(out[0], out[16])
    np.testing.assert_allclose(out[6], [4.0, 2.0])  # 6 m along: 4 m on the bottom, 2 m up
    np.testing.assert_allclose(out[17], [7.0, 7.0])


def test_chunks_share_end_points() -> None:
    pts, off = resample_polylines(
        np.array([[0.0, 0.0], [38.0, 0.0]]), np.array([0, 2]), np.array([False]), 1.0
    )
    chunks, valid, feat = chunk_polylines(pts, off, 20)
    assert chunks.shape == (2, 20, 2) and feat.tolist() == [0, 0]
    assert valid.all()
    np.testing.assert_allclose(chunks[0, :, 0], np.arange(20))
    np.testing.assert_allclose(chunks[1, :, 0], np.arange(19, 39))
    pts, off = resample_polylines(
        np.array([[0.0, 0.0], [21.0, 0.0]]), np.array([0, 2]), np.array([False]), 1.0
    )
    chunks, valid, _ = chunk_polylines(pts, off, 20)
    assert valid.sum(axis=1).tolist() == [20, 3]  # 22 points: 0..19, then 19..21
    np.testing.assert_allclose(chunks[1, :3, 0], [19, 20, 21])
    np.testing.assert_allclose(chunks[1, 3:], 0.0)


def _posed_pair_scenario() -> Scenario:
    """Predicted agent at (100, 200) heading +90 deg; ego 10 m north; both move north, 5 m/s."""
    sc = make_scenario(num_tracks=4, ooi_indices=(0, 1))
    tr = sc.tracks
    tr.valid[:] = True
    tr.xyz_m[0, :, :2] = [100.0, 200.0]
    tr.xyz_m[1, :, :2] = [100.0, 210.0]
    tr.heading_rad[:2] = np.pi / 2
    tr.velocity_mps[:2] = [0.0, 5.0]
    tr.xyz_m[2:, :, :2] = [5000.0, 5000.0]  # far away: no neighbours
    return sc


def test_sample_frame_known_pose() -> None:
    cfg = PreprocessConfig(max_neighbours=3)
    samples, skips = build_samples(_posed_pair_scenario(), cfg)
    assert skips == [] and samples.num_samples == 1
    s = samples.agent_states[0]
    np.testing.assert_allclose(s[0, 10, :5], [0, 0, 0, 5, 0], atol=1e-5)  # both move north
    np.testing.assert_allclose(s[1, 10, :5], [10, 0, 0, 5, 0], atol=1e-5)  # north -> +x
    np.testing.assert_allclose(s[1, 10, 5:], [4.5, 2.0])
    np.testing.assert_allclose(samples.frame_origin_xy_m[0], [100, 200])
    np.testing.assert_allclose(samples.frame_yaw_rad[0], np.pi / 2, atol=1e-7)
    assert samples.agent_track_ids[0].tolist() == [11, 18, -1, -1, -1]
    assert samples.agent_flags[0, 0] & FLAG_OBJECT_OF_INTEREST
    assert samples.agent_valid.shape == (1, 5, 91)
    assert samples.agent_valid[0, 2:].sum() == 0


def test_invalid_steps_are_zero_and_masked() -> None:
    samples, _ = build_samples(make_scenario(ooi_indices=(0, 1)), PreprocessConfig())
    assert samples.agent_track_ids[0, 0] == 11  # track 0: invalid for steps 0-4
    assert samples.agent_valid[0, 0, :5].sum() == 0 and samples.agent_valid[0, 0, 5:].all()
    np.testing.assert_array_equal(samples.agent_states[0, 0, :5], 0.0)


def test_map_chunks_types_padding_and_signals() -> None:
    cfg = PreprocessConfig(max_map_chunks=64)
    samples, _ = build_samples(make_scenario(), cfg)
    types, ids = samples.map_types[0], samples.map_feature_ids[0]
    used = types >= 0
    # lane_x 120 m -> 121 points -> 7 chunks; lane_y 80 m -> 5; edge 120 m -> 7;
    # crosswalk perimeter 22 m -> 23 points -> 2; stop sign -> 1: 22 chunks within 80 m.
    assert used.sum() == 22
    assert (ids[used] == 100).sum() == 7 and (ids[used] == 400).sum() == 2
    assert set(types[used].tolist()) == {
        MapType.LANE_SURFACE_STREET,
        MapType.ROAD_EDGE_BOUNDARY,
        MapType.CROSSWALK,
        MapType.STOP_SIGN,
    }
    assert (types[~used] == -1).all() and samples.map_valid[0][~used].sum() == 0
    stop = samples.map_valid[0][types == MapType.STOP_SIGN]
    assert stop.sum() == 1
    expected = [SignalState.STOP] * 6 + [SignalState.GO] * 5
    assert (samples.map_tl_state[0][ids == 100] == expected).all()
    assert (samples.map_tl_state[0][used & (ids != 100)] == -1).all()


def test_map_keeps_nearest_m() -> None:
    full, _ = build_samples(make_scenario(), PreprocessConfig(max_map_chunks=64))
    few, _ = build_samples(make_scenario(), PreprocessConfig(max_map_chunks=5))
    # Nearest first: the first 5 chunks of the full selection are the 5 kept.
    np.testing.assert_array_equal(few.map_points[0], full.map_points[0, :5])


def test_sdc_mode_samples_and_roles() -> None:
    samples, skips = build_samples(make_scenario(), PreprocessConfig(pairs=PairMode.SDC))
    assert samples.num_samples == 3 and skips == []
    sc = make_scenario()
    assert samples.agent_track_ids[:, 0].tolist() == sc.tracks.ids[[3, 1, 4]].tolist()
    assert (samples.agent_track_ids[:, 1] == sc.tracks.ids[11]).all()


def test_no_pair_gives_empty_samples_with_reason() -> None:
    samples, skips = build_samples(make_scenario(ooi_indices=()), PreprocessConfig())
    assert samples.num_samples == 0 and samples.agent_states.shape == (0, 52, 91, 7)
    assert skips[0].reason is SkipReason.OOI_NOT_TWO


def test_nan_coordinates_raise_with_track_and_step() -> None:
    sc = make_scenario()
    sc.tracks.xyz_m[2, 7, 0] = np.nan
    with pytest.raises(BadScenarioError, match=r"NaN coordinates: track id 25 \(index 2\) step 7"):
        build_samples(sc, PreprocessConfig())
    sc = make_scenario()
    sc.map.points_m[3, 1] = np.nan
    with pytest.raises(BadScenarioError, match="map feature id 100 point 3"):
        build_samples(sc, PreprocessConfig())


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"pairs": "bogus"}, "PreprocessConfig.pairs must be one of interactive, sdc, got 'bogus'"),
        (
            {"max_map_chunks": 0},
            "PreprocessConfig.max_map_chunks must be a positive integer, got 0",
        ),
        ({"moving_radius_m": -1.0}, r"PreprocessConfig.moving_radius_m must be > 0, got -1.0"),
        ({"chunk_points": 1}, "PreprocessConfig.chunk_points must be an integer >= 2, got 1"),
    ],
    ids=["pairs", "max_map_chunks", "radius", "chunk_points"],
)
def test_config_validation_names_field_and_value(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PreprocessConfig(**kwargs)


def test_config_hash_ignores_layout_only_fields() -> None:
    base = PreprocessConfig()
    assert PreprocessConfig(on_error=OnError.SKIP, row_group_size=8).hash == base.hash
    assert PreprocessConfig(max_map_chunks=64).hash != base.hash
    assert PreprocessConfig.from_dict(base.to_dict()) == base
