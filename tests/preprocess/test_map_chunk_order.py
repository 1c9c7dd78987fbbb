"""The kept map chunks are the nearest to the pair, nearest first (preprocess/build/polylines.py).

Stop signs make one-point chunks at hand-placed distances, so the expected order is known
without computing any distance in the test.
"""

from __future__ import annotations

import numpy as np

from preprocess.build.polylines import MapChunks, nearest_chunks
from preprocess.build.samples import build_samples
from preprocess.config import PreprocessConfig
from preprocess.womd.scenario import MapFeatures, MapType, Scenario
from tests.preprocess.scene_builders import make_scenario

PREDICTED_XY = (0.0, 0.0)
EGO_XY = (10.0, 0.0)
# (feature id, local position): distance to the nearer of the pair, in the id's order below.
SIGNS = [
    (501, (5.0, 30.0)),  # 30.4 m from the predicted agent
    (502, (-8.0, 0.0)),  # 8 m
    (503, (10.0, -2.0)),  # 2 m from the ego
    (504, (30.0, 0.0)),  # 20 m from the ego
    (505, (0.0, 5.0)),  # 5 m
    (506, (200.0, 0.0)),  # beyond map_radius_m (80 m)
]
NEAREST_FIRST = [503, 505, 502, 504, 501]


def _chunks(origin: np.ndarray) -> MapChunks:
    pts = np.zeros((len(SIGNS), 3, 2))
    valid = np.zeros((len(SIGNS), 3), bool)
    for i, (_, xy) in enumerate(SIGNS):
        pts[i, 0] = origin + xy
        valid[i, 0] = True
    return MapChunks(
        points_xy_m=pts,
        valid=valid,
        types=np.full(len(SIGNS), int(MapType.STOP_SIGN), np.int8),
        feature_ids=np.array([f for f, _ in SIGNS], np.int64),
        tl_states=np.full((len(SIGNS), 11), -1, np.int8),
    )


def test_nearest_chunks_nearest_first() -> None:
    origin = np.array([1200.0, -3400.0])
    chunks = _chunks(origin)
    centres = np.array([origin + PREDICTED_XY, origin + EGO_XY])
    ids = chunks.feature_ids
    assert ids[nearest_chunks(chunks, centres, 8, 80.0)].tolist() == NEAREST_FIRST
    assert ids[nearest_chunks(chunks, centres, 3, 80.0)].tolist() == NEAREST_FIRST[:3]


def _scene_with_signs() -> Scenario:
    sc = make_scenario(seed=0)
    origin = np.array([1200.0, -3400.0])
    predicted, ego = 1, 3  # the first object of interest in track order is the predicted one
    for row, xy in ((predicted, PREDICTED_XY), (ego, EGO_XY)):
        sc.tracks.xyz_m[row, :, :2] = origin + xy
        sc.tracks.velocity_mps[row] = 0.0
        sc.tracks.heading_rad[row] = 0.0
        sc.tracks.valid[row] = True
    pts = np.array([[*(origin + xy), 0.0] for _, xy in SIGNS])
    sc.map = MapFeatures(
        ids=np.array([f for f, _ in SIGNS], np.int64),
        types=np.full(len(SIGNS), int(MapType.STOP_SIGN), np.int8),
        point_offsets=np.arange(len(SIGNS) + 1, dtype=np.int64),
        points_m=pts,
    )
    return sc


def test_sample_map_chunks_nearest_first_then_padding() -> None:
    config = PreprocessConfig(max_map_chunks=4)
    samples, _ = build_samples(_scene_with_signs(), config)
    assert samples.num_samples == 1
    assert samples.map_feature_ids[0].tolist() == NEAREST_FIRST[:4]
    assert samples.map_types[0].tolist() == [int(MapType.STOP_SIGN)] * 4
    wide = PreprocessConfig(max_map_chunks=8)
    samples, _ = build_samples(_scene_with_signs(), wide)
    assert samples.map_feature_ids[0].tolist() == NEAREST_FIRST + [-1, -1, -1]
    assert samples.map_types[0, 5:].tolist() == [-1, -1, -1]
    # The frame is the predicted agent's (at the origin, heading 0), so each kept sign sits
    # at its hand-placed position: the order of points and of ids is the same order.
    assert samples.agent_track_ids[0, 0] == _scene_with_signs().tracks.ids[1]
    placed = dict(SIGNS)
    np.testing.assert_allclose(
        samples.map_points[0, :5, 0], [placed[f] for f in NEAREST_FIRST], atol=1e-4
    )
