"""Loader: typed batches, role assignment re-centred on the predicted agent, schema checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from preprocess.build.frames import wrap_angle
from preprocess.config import PairMode, PreprocessConfig
from preprocess.data.loader import RoleAssignment, iter_batches, load_samples
from preprocess.pipeline import run_preprocess
from preprocess.shards.schema import (
    META_SCHEMA_VERSION,
    SCHEMA_VERSION,
    SchemaVersionError,
    column_to_numpy,
)
from preprocess.shards.tensor import TensorType
from preprocess.womd.tfrecord import write_records
from tests.preprocess.scene_builders import make_scenario, scenario_to_proto_bytes

SEEDS = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def shard_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("loader")
    write_records(
        root / "in" / "x.tfrecord", [scenario_to_proto_bytes(make_scenario(seed=s)) for s in SEEDS]
    )
    summary = run_preprocess(
        [root / "in"], root / "out", PreprocessConfig(pairs=PairMode.SDC), show_progress=False
    )
    assert summary.exit_code == 0 and summary.reports[0].samples == 12
    return root / "out"


def _world_positions(track_ids: np.ndarray, seeds: list[int]) -> np.ndarray:
    """(B, 2, 91, 2) world positions of rows 0 and 1 straight from the scenarios."""
    out = []
    for ids, seed in zip(track_ids, seeds, strict=True):
        sc = make_scenario(seed=seed)
        idx = [int(np.flatnonzero(sc.tracks.ids == i)[0]) for i in ids[:2]]
        out.append(sc.tracks.xyz_m[idx, :, :2])
    return np.stack(out)


@pytest.mark.parametrize(
    "roles", [RoleAssignment.STORED, RoleAssignment.SWAPPED], ids=["stored", "swapped"]
)
def test_batch_frame_is_the_predicted_agent_and_maps_back_to_world(
    shard_dir: Path, roles: RoleAssignment
) -> None:
    b = load_samples(shard_dir, roles=roles)
    assert len(b) == 12 and bool(b.swapped.all()) == (roles is RoleAssignment.SWAPPED)
    np.testing.assert_allclose(b.agent_states[:, 0, 10, :3], 0.0, atol=1e-4)  # x, y, heading
    seeds = [int(s.split("-")[1]) for s in b.scenario_id]
    world = _world_positions(b.agent_track_ids, seeds)
    back = b.to_world(b.agent_states[:, :2, :, :2])
    valid = b.agent_valid[:, :2]
    np.testing.assert_allclose(back[valid], world[valid], atol=1e-3)
    # Frame yaw is the predicted agent's world heading at the current step.
    sc_heading = [make_scenario(seed=s).tracks.heading_rad for s in seeds]
    pred_idx = [
        int(np.flatnonzero(make_scenario(seed=s).tracks.ids == i)[0])
        for s, i in zip(seeds, b.agent_track_ids[:, 0], strict=True)
    ]
    expected_yaw = np.array([h[i, 10] for h, i in zip(sc_heading, pred_idx, strict=True)])
    np.testing.assert_allclose(wrap_angle(b.frame_yaw_rad - expected_yaw), 0.0, atol=1e-6)


def test_swap_is_a_row_swap_and_an_involution(shard_dir: Path) -> None:
    stored = load_samples(shard_dir, roles=RoleAssignment.STORED)
    swapped = load_samples(shard_dir, roles=RoleAssignment.SWAPPED)
    np.testing.assert_array_equal(swapped.agent_track_ids[:, 0], stored.agent_track_ids[:, 1])
    np.testing.assert_array_equal(swapped.agent_track_ids[:, 2:], stored.agent_track_ids[:, 2:])
    np.testing.assert_array_equal(swapped.map_valid, stored.map_valid)
    from preprocess.data.loader import assign_roles

    back = assign_roles(swapped, RoleAssignment.SWAPPED)
    np.testing.assert_allclose(back.agent_states, stored.agent_states, atol=1e-3)
    np.testing.assert_allclose(back.map_points, stored.map_points, atol=1e-3)
    assert not back.swapped.any()
    # Distances are frame-independent: ego-to-predicted distance at every valid step.
    d_s = np.linalg.norm(
        stored.agent_states[:, 0, :, :2] - stored.agent_states[:, 1, :, :2], axis=-1
    )
    d_w = np.linalg.norm(
        swapped.agent_states[:, 0, :, :2] - swapped.agent_states[:, 1, :, :2], axis=-1
    )
    both = stored.agent_valid[:, 0] & stored.agent_valid[:, 1]
    np.testing.assert_allclose(d_s[both], d_w[both], atol=1e-3)


def test_random_roles_are_seeded(shard_dir: Path) -> None:
    a = load_samples(shard_dir, roles=RoleAssignment.RANDOM, seed=7)
    b = load_samples(shard_dir, roles=RoleAssignment.RANDOM, seed=7)
    c = load_samples(shard_dir, roles=RoleAssignment.RANDOM, seed=8)
    np.testing.assert_array_equal(a.swapped, b.swapped)
    np.testing.assert_array_equal(a.agent_states, b.agent_states)
    assert a.swapped.any() and not a.swapped.all()
    assert not np.array_equal(a.swapped, c.swapped)
    np.testing.assert_allclose(a.agent_states[:, 0, 10, :3], 0.0, atol=1e-4)


def test_iter_batches_sizes_and_torch(shard_dir: Path) -> None:
    import torch

    batches = list(iter_batches(shard_dir, batch_size=5))
    assert [len(b) for b in batches] == [5, 5, 2]
    t = batches[0].to("cpu")
    assert t.agent_states.shape == (5, 52, 91, 7) and t.agent_states.dtype == torch.float32
    assert t.agent_valid.dtype == torch.bool and t.map_valid.dtype == torch.bool
    assert t.map_points.shape == (5, 128, 20, 2)
    assert t.scenario_id == batches[0].scenario_id
    assert batches[0].past.shape == (5, 52, 11, 7) and batches[0].future.shape == (5, 52, 80, 7)


def test_wrong_schema_version_is_rejected_clearly(shard_dir: Path, tmp_path: Path) -> None:
    table = pq.read_table(shard_dir / "x.tfrecord.parquet")
    meta = dict(table.schema.metadata)
    meta[META_SCHEMA_VERSION] = b"999"
    bad = tmp_path / "old.parquet"
    pq.write_table(table.replace_schema_metadata(meta), bad)
    with pytest.raises(
        SchemaVersionError,
        match=rf"old.parquet: shard schema version 999, this reader expects {SCHEMA_VERSION}",
    ):
        next(iter_batches(bad))


def test_version_1_shard_is_rejected_clearly(shard_dir: Path, tmp_path: Path) -> None:
    """A shard as schema version 1 wrote it: fixed-shape tensor (fixed-size list) columns."""
    table = pq.read_table(shard_dir / "x.tfrecord.parquet")
    columns = []
    for name in table.column_names:
        column = table.column(name)
        if isinstance(column.type, TensorType):
            values = np.ascontiguousarray(column_to_numpy(column))
            column = pa.FixedShapeTensorArray.from_numpy_ndarray(values)
        columns.append(column)
    meta = {**table.schema.metadata, META_SCHEMA_VERSION: b"1"}
    old = pa.table(dict(zip(table.column_names, columns, strict=True)))
    pq.write_table(old.replace_schema_metadata(meta), tmp_path / "v1.parquet")
    with pytest.raises(
        SchemaVersionError,
        match=r"v1.parquet: shard schema version 1, this reader expects 2; re-run `rap preprocess",
    ):
        next(iter_batches(tmp_path / "v1.parquet"))
