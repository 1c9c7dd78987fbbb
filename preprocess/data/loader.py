"""Read sample shards into typed batches for the models, with a chosen role assignment.

Every batch is expressed in the frame of its *predicted* agent at the current step (origin at
its position, x axis along its heading), whichever agent of the pair plays that role: the
stored assignment (agent row 0 predicted, row 1 ego), the swapped one (the shard's ego becomes
the predicted agent and the sample is re-centred and rotated on it), or a seeded random choice
per sample (the reference swaps with probability 0.5 in training, docs/design.md section 5).

Agent rows of a batch: 0 = predicted agent, 1 = ego, 2.. = neighbours. torch is imported only
inside `to_torch` / `to`, so numpy-only users never load it.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from preprocess.build.frames import wrap_angle
from preprocess.shards.reader import check_shard_set, iter_shard_batches
from preprocess.shards.schema import column_to_numpy
from preprocess.womd.scenario import WOMD_NUM_PAST_STEPS

PREDICTED_ROW = 0
EGO_ROW = 1


class RoleAssignment(str, enum.Enum):
    """Which agent of the stored pair is the predicted one in a batch."""

    STORED = "stored"
    SWAPPED = "swapped"
    RANDOM = "random"


@dataclass
class SampleBatch:
    """A batch of samples, numpy arrays, in each sample's predicted-agent frame.

    B = batch, A = agent rows, T = 91 steps, M = map chunks, K = points per chunk, P = 11.

    Attributes:
        scenario_id: (B,) scenario ids.
        record_index: (B,) int32 record index in the source file.
        agent_track_ids: (B, A) int64, -1 for padding rows.
        agent_types: (B, A) int8 `ObjectType`.
        agent_flags: (B, A) uint8 (1 sdc, 2 tracks_to_predict, 4 object_of_interest).
        agent_states: (B, A, T, 7) float32 x, y (m), heading (rad), vx, vy (m/s), length,
            width (m) in the predicted-agent frame; 0 where invalid.
        agent_valid: (B, A, T) bool.
        map_points: (B, M, K, 2) float32 metres, predicted-agent frame; 0 where invalid.
        map_valid: (B, M, K) bool.
        map_types: (B, M) int8 `MapType`, -1 for padding chunks.
        map_feature_ids: (B, M) int64 map feature (e.g. lane) ID of each chunk, -1 padding.
        map_tl_state: (B, M, P) int8 `SignalState` per past step, -1 = no signal.
        frame_origin_xy_m: (B, 2) float64 world position of the frame origin.
        frame_yaw_rad: (B,) float64 world yaw of the frame x axis.
        swapped: (B,) bool, True where the shard's ego is the predicted agent here.
    """

    scenario_id: list[str]
    record_index: np.ndarray
    agent_track_ids: np.ndarray
    agent_types: np.ndarray
    agent_flags: np.ndarray
    agent_states: np.ndarray
    agent_valid: np.ndarray
    map_points: np.ndarray
    map_valid: np.ndarray
    map_types: np.ndarray
    map_feature_ids: np.ndarray
    map_tl_state: np.ndarray
    frame_origin_xy_m: np.ndarray
    frame_yaw_rad: np.ndarray
    swapped: np.ndarray

    def __len__(self) -> int:
        return int(self.agent_states.shape[0])

    @property
    def past(self) -> np.ndarray:
        """(B, A, 11, 7) past states including the current step."""
        return self.agent_states[:, :, :WOMD_NUM_PAST_STEPS]

    @property
    def future(self) -> np.ndarray:
        """(B, A, 80, 7) future states."""
        return self.agent_states[:, :, WOMD_NUM_PAST_STEPS:]

    def to_world(self, points_xy_m: np.ndarray) -> np.ndarray:
        """Map points of this batch's frames back to world coordinates.

        Args:
            points_xy_m: (B, ..., 2) points in each sample's frame (e.g. forecasts).

        Returns:
            (B, ..., 2) float64 world points.
        """
        c, s = np.cos(self.frame_yaw_rad), np.sin(self.frame_yaw_rad)
        extra = (1,) * (points_xy_m.ndim - 2)
        c = c.reshape(-1, *extra)
        s = s.reshape(-1, *extra)
        x, y = points_xy_m[..., 0].astype(np.float64), points_xy_m[..., 1].astype(np.float64)
        origin = self.frame_origin_xy_m.reshape(-1, *extra, 2)
        return np.stack([c * x - s * y, s * x + c * y], axis=-1) + origin

    def to_torch(self) -> TorchSampleBatch:
        """Convert to torch tensors on the CPU (masks as bool; read-only Arrow buffers copied)."""
        import torch

        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                if value.dtype == np.uint8 and f.name != "agent_flags":
                    value = value.astype(bool)
                value = np.ascontiguousarray(value)
                if not value.flags.writeable:  # zero-copy Arrow buffers are read-only
                    value = value.copy()
                out[f.name] = torch.from_numpy(value)
            else:
                out[f.name] = value
        return TorchSampleBatch(**out)

    def to(self, device: Any) -> TorchSampleBatch:
        """Convert with `to_torch()` and move to `device` (e.g. "cuda")."""
        return self.to_torch().to(device)


@dataclass
class TorchSampleBatch:
    """`SampleBatch` with torch tensors (same fields and shapes; masks as bool tensors)."""

    scenario_id: list[str]
    record_index: Any
    agent_track_ids: Any
    agent_types: Any
    agent_flags: Any
    agent_states: Any
    agent_valid: Any
    map_points: Any
    map_valid: Any
    map_types: Any
    map_feature_ids: Any
    map_tl_state: Any
    frame_origin_xy_m: Any
    frame_yaw_rad: Any
    swapped: Any

    def to(self, device: Any) -> TorchSampleBatch:
        """Move every tensor to `device`."""
        out = {
            f.name: (v.to(device) if hasattr(v, "to") else v)
            for f in fields(self)
            for v in [getattr(self, f.name)]
        }
        return TorchSampleBatch(**out)


_COLUMNS = (
    "scenario_id", "record_index", "agent_track_ids", "agent_types", "agent_flags",
    "agent_states", "agent_valid", "map_points", "map_valid", "map_types", "map_feature_ids",
    "map_tl_state",
    "frame_origin_xy_m", "frame_yaw_rad",
)  # fmt: skip


def batch_from_table(table: Any) -> SampleBatch:
    """Build a stored-role `SampleBatch` from an Arrow table or record batch of a shard."""
    arrays: dict[str, Any] = {}
    for name in _COLUMNS:
        column = table.column(name)
        if name == "scenario_id":
            arrays[name] = column.to_pylist()
        else:
            arrays[name] = column_to_numpy(column)
    for name in ("agent_valid", "map_valid"):
        arrays[name] = arrays[name].astype(bool)
    arrays["swapped"] = np.zeros(len(arrays["scenario_id"]), bool)
    return SampleBatch(**arrays)


def assign_roles(
    batch: SampleBatch, roles: RoleAssignment, rng: np.random.Generator | None = None
) -> SampleBatch:
    """Apply a role assignment: swap rows 0/1 where chosen and re-centre on the new predicted agent.

    Args:
        batch: a batch in stored roles (swapped all False).
        roles: stored, swapped, or random (probability 0.5 per sample, needs `rng`).
        rng: generator for RANDOM.

    Returns:
        A new batch (the input is not modified).
    """
    n = len(batch)
    if roles is RoleAssignment.STORED:
        swap = np.zeros(n, bool)
    elif roles is RoleAssignment.SWAPPED:
        swap = np.ones(n, bool)
    elif roles is RoleAssignment.RANDOM:
        if rng is None:
            raise ValueError("RoleAssignment.RANDOM needs an rng (seeded numpy Generator)")
        swap = rng.random(n) < 0.5
    else:
        raise ValueError(f"unknown role assignment {roles!r}")
    if not swap.any():
        return batch
    return _swap_rows(batch, swap)


def _swap_rows(batch: SampleBatch, swap: np.ndarray) -> SampleBatch:
    """Swap agent rows 0 and 1 where `swap`, re-expressing those samples in the new row-0 frame."""
    from preprocess.womd.scenario import WOMD_CURRENT_INDEX

    idx = np.flatnonzero(swap)
    order = np.arange(batch.agent_states.shape[1])
    order[[PREDICTED_ROW, EGO_ROW]] = [EGO_ROW, PREDICTED_ROW]

    def swap_agents(arr: np.ndarray) -> np.ndarray:
        out = arr.copy()
        out[idx] = arr[idx][:, order]
        return out

    states = swap_agents(batch.agent_states)
    valid = swap_agents(batch.agent_valid)
    # New frame: the new predicted agent's pose at the current step, in the old frame.
    pose = states[idx, PREDICTED_ROW, WOMD_CURRENT_INDEX]  # (S, 7)
    o = pose[:, :2].astype(np.float64)
    h = pose[:, 2].astype(np.float64)
    c, s = np.cos(h), np.sin(h)

    def rot(xy: np.ndarray, extra: int) -> np.ndarray:
        cc = c.reshape(-1, *(1,) * extra)
        ss = s.reshape(-1, *(1,) * extra)
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([cc * x + ss * y, -ss * x + cc * y], axis=-1)

    sub = states[idx].astype(np.float64)  # (S, A, T, 7)
    sub[..., 0:2] = rot(sub[..., 0:2] - o[:, None, None, :], 2)
    sub[..., 2] = wrap_angle(sub[..., 2] - h[:, None, None])
    sub[..., 3:5] = rot(sub[..., 3:5], 2)
    sub[~valid[idx]] = 0.0
    states[idx] = sub.astype(np.float32)

    map_points = batch.map_points.copy()
    mp = map_points[idx].astype(np.float64)
    mp = rot(mp - o[:, None, None, :], 2)
    mp[~batch.map_valid[idx]] = 0.0
    map_points[idx] = mp.astype(np.float32)

    origin = batch.frame_origin_xy_m.copy()
    yaw = batch.frame_yaw_rad.copy()
    wc, ws = np.cos(yaw[idx]), np.sin(yaw[idx])
    origin[idx] = origin[idx] + np.stack(
        [wc * o[:, 0] - ws * o[:, 1], ws * o[:, 0] + wc * o[:, 1]], 1
    )
    yaw[idx] = wrap_angle(yaw[idx] + h)
    swapped = batch.swapped.copy()
    swapped[idx] = ~swapped[idx]
    return SampleBatch(
        scenario_id=list(batch.scenario_id),
        record_index=batch.record_index.copy(),
        agent_track_ids=swap_agents(batch.agent_track_ids),
        agent_types=swap_agents(batch.agent_types),
        agent_flags=swap_agents(batch.agent_flags),
        agent_states=states,
        agent_valid=valid,
        map_points=map_points,
        map_valid=batch.map_valid.copy(),
        map_types=batch.map_types.copy(),
        map_feature_ids=batch.map_feature_ids.copy(),
        map_tl_state=batch.map_tl_state.copy(),
        frame_origin_xy_m=origin,
        frame_yaw_rad=yaw,
        swapped=swapped,
    )


def shard_paths(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """Shard files of a directory (sorted `*.parquet`), or the given files."""
    items = [source] if isinstance(source, (str, Path)) else list(source)
    out: list[Path] = []
    for item in items:
        path = Path(item)
        out.extend(sorted(path.glob("*.parquet")) if path.is_dir() else [path])
    return out


def iter_batches(
    source: str | Path | Sequence[str | Path],
    batch_size: int = 64,
    roles: RoleAssignment = RoleAssignment.STORED,
    seed: int = 0,
) -> Iterator[SampleBatch]:
    """Stream batches from shards (one Arrow batch in memory at a time).

    Batches do not cross shard boundaries (the last batch of a shard may be smaller). Every
    footer is read before the first batch: shards of another schema version or of different
    preprocessing configs are refused up front, never mixed into one stream.

    Args:
        source: a shard directory, a shard file, or a list of them.
        batch_size: samples per batch.
        roles: role assignment (RANDOM is seeded by `seed`, reproducible run to run).
        seed: seed for RANDOM.

    Raises:
        SchemaVersionError: a shard of another schema version (message names the file).
        MixedConfigError: shards made with different configs (names them per config hash).
        CorruptShardError: a shard whose pages cannot be read back (names the file).
    """
    paths = shard_paths(source)
    check_shard_set(paths)
    rng = np.random.default_rng(seed)
    for path in paths:
        for record_batch in iter_shard_batches(path, batch_size=batch_size):
            yield assign_roles(batch_from_table(record_batch), roles, rng)


def load_samples(
    source: str | Path | Sequence[str | Path],
    roles: RoleAssignment = RoleAssignment.STORED,
    seed: int = 0,
) -> SampleBatch:
    """Read every sample of the shards into one batch (small data: tests, inspection, plots).

    Raises:
        ValueError: no shard found; and whatever `iter_batches` raises.
    """
    paths = shard_paths(source)
    if not paths:
        raise ValueError(f"{source}: no shard files")
    batches = list(iter_batches(paths, batch_size=1 << 16, roles=roles, seed=seed))
    return concat_batches(batches)


def concat_batches(batches: Sequence[SampleBatch]) -> SampleBatch:
    """Concatenate batches along the sample axis."""
    out: dict[str, Any] = {}
    for f in fields(SampleBatch):
        values = [getattr(b, f.name) for b in batches]
        out[f.name] = sum(values, []) if f.name == "scenario_id" else np.concatenate(values)
    return SampleBatch(**out)
