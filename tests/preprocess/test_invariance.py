"""A rigid motion of the whole scene leaves every stored agent-centric array unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from preprocess.build.frames import wrap_angle
from preprocess.build.samples import SampleArrays, build_samples
from preprocess.config import PairMode, PreprocessConfig
from preprocess.data.loader import RoleAssignment, SampleBatch, assign_roles
from tests.preprocess.scene_builders import make_scenario, transform_scenario

MOTIONS = [(0.7, (250.0, -80.0)), (np.pi, (-3000.0, 4500.0)), (-2.3, (0.0, 0.0)), (0.0, (1e4, 1e4))]
EXACT = (
    "agent_track_ids",
    "agent_types",
    "agent_flags",
    "agent_valid",
    "map_valid",
    "map_types",
    "map_feature_ids",
    "map_tl_state",
    "timestamps_s",
)


def _assert_same_local(a: SampleArrays, b: SampleArrays) -> None:
    for name in EXACT:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    sa, sb = a.agent_states, b.agent_states
    for k in (0, 1, 3, 4, 5, 6):  # x, y, vx, vy, length, width
        np.testing.assert_allclose(sa[..., k], sb[..., k], atol=1e-4, err_msg=f"feature {k}")
    # heading: equal as angles (a difference of 2 pi at the wrap point is the same heading)
    np.testing.assert_allclose(
        wrap_angle(sa[..., 2].astype(np.float64) - sb[..., 2]), 0.0, atol=1e-4
    )
    np.testing.assert_allclose(a.map_points, b.map_points, atol=1e-4)


@pytest.mark.parametrize(
    ("yaw", "shift"), MOTIONS, ids=["rot0.7", "rot_pi", "rot-2.3", "shift_only"]
)
@pytest.mark.parametrize("mode", [PairMode.INTERACTIVE, PairMode.SDC])
def test_rigid_motion_leaves_samples_unchanged(
    yaw: float, shift: tuple[float, float], mode: PairMode
) -> None:
    cfg = PreprocessConfig(pairs=mode)
    for seed in range(3):
        sc = make_scenario(seed=seed, num_tracks=30)
        base, _ = build_samples(sc, cfg)
        moved, _ = build_samples(transform_scenario(sc, yaw, shift), cfg)
        assert base.num_samples == moved.num_samples >= 1
        _assert_same_local(base, moved)
        # The stored frame moved with the scene: origin and yaw follow the rigid motion.
        c, s = np.cos(yaw), np.sin(yaw)
        expected_origin = base.frame_origin_xy_m @ np.array([[c, -s], [s, c]]).T + shift
        np.testing.assert_allclose(moved.frame_origin_xy_m, expected_origin, atol=1e-6)
        np.testing.assert_allclose(
            wrap_angle(moved.frame_yaw_rad - base.frame_yaw_rad - yaw), 0.0, atol=1e-6
        )


def _as_batch(s: SampleArrays) -> SampleBatch:
    n = s.num_samples
    return SampleBatch(
        scenario_id=[s.scenario_id] * n,
        record_index=np.zeros(n, np.int32),
        agent_track_ids=s.agent_track_ids,
        agent_types=s.agent_types,
        agent_flags=s.agent_flags,
        agent_states=s.agent_states,
        agent_valid=s.agent_valid.astype(bool),
        map_points=s.map_points,
        map_valid=s.map_valid.astype(bool),
        map_types=s.map_types,
        map_feature_ids=s.map_feature_ids,
        map_tl_state=s.map_tl_state,
        frame_origin_xy_m=s.frame_origin_xy_m,
        frame_yaw_rad=s.frame_yaw_rad,
        swapped=np.zeros(n, bool),
    )


def test_swapped_roles_are_invariant_too() -> None:
    sc = make_scenario(seed=4, num_tracks=30)
    cfg = PreprocessConfig()
    base = assign_roles(_as_batch(build_samples(sc, cfg)[0]), RoleAssignment.SWAPPED)
    moved = assign_roles(
        _as_batch(build_samples(transform_scenario(sc, 1.9, (40.0, 7.0)), cfg)[0]),
        RoleAssignment.SWAPPED,
    )
    np.testing.assert_allclose(base.agent_states[..., :2], moved.agent_states[..., :2], atol=1e-4)
    np.testing.assert_allclose(base.map_points, moved.map_points, atol=1e-4)
