"""Re-simulated true futures (`futures.parquet` of `rap synth generate --resample K`) for Table 2.

A synthetic scene's simulator can replay the predicted agent's decision K times from the same
past; the empirical CVaR of those K futures' costs is the *true* risk that a forecaster's
estimate should match (docs/womd-eval.md). This module reads the file (schema: one row per
scene, `futures_xy_m (K, 80, 2)` in world coordinates, see docs/womd-eval.md), joins it with
loader batches on (scenario_id, track id of agent row 0) and maps the futures into each
sample's batch frame, where the forecaster's cost is computed.

The file itself is read and checked by `preprocess.shards.futures.read_futures`, the
format's one reader.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from preprocess.data.loader import PREDICTED_ROW, SampleBatch
from preprocess.shards.futures import FutureSet, FuturesFileError
from preprocess.shards.futures import read_futures as read_future_sets
from preprocess.womd.scenario import WOMD_NUM_FUTURE_STEPS

__all__ = ["FuturesFileError", "FutureSet", "FuturesIndex", "check_futures_match", "join_truth",
           "read_futures"]

@dataclass
class FuturesIndex:
    """All future sets of a file, by (scenario_id, track_id), and the file's K."""

    path: Path
    num_resamples: int
    sets: dict[tuple[str, int], FutureSet] = field(default_factory=dict)

    def scenario_ids(self) -> set[str]:
        """Scenario ids that have a row."""
        return {key[0] for key in self.sets}


def read_futures(path: str | Path) -> FuturesIndex:
    """Read and check a futures file with `preprocess.shards.futures.read_futures` (the one reader).

    Raises:
        FuturesFileError: the file cannot be used; the message names it.
    """
    sets = read_future_sets(path)
    k = next(iter(sets.values())).futures_xy_m.shape[0]
    return FuturesIndex(path=Path(path), num_resamples=int(k), sets=sets)


def check_futures_match(index: FuturesIndex, shards: Sequence[Path]) -> int:
    """Count the agents of ``shards`` (scenario id, track id of row 0) that have futures.

    Read before an evaluation, so that a futures file of another set stops it at once
    instead of giving an empty truth table.

    Raises:
        FuturesFileError: naming the file when none of the shards' agents has a row in it.
    """
    from preprocess.shards.reader import iter_shard_batches
    from preprocess.shards.schema import column_to_numpy

    agents = matched = 0
    for path in shards:
        for batch in iter_shard_batches(path, 4096, ["scenario_id", "agent_track_ids"]):
            ids = batch.column("scenario_id").to_pylist()
            tracks = column_to_numpy(batch.column("agent_track_ids"))[:, PREDICTED_ROW]
            agents += len(ids)
            matched += sum((sid, int(t)) in index.sets for sid, t in zip(ids, tracks,
                                                                          strict=True))
    if matched == 0:
        raise FuturesFileError(
            f"{index.path}: none of its {len(index.sets)} future sets belongs to one of the "
            f"{agents} agents of the data (scenario id and predicted agent's track id); "
            "give the futures.parquet of the set these shards were made from")
    return matched


def world_to_batch_frame(batch: SampleBatch, points_xy_m: np.ndarray) -> np.ndarray:
    """Map world points into each sample's frame (the inverse of `SampleBatch.to_world`).

    Args:
        batch: gives frame_origin_xy_m (B, 2) and frame_yaw_rad (B,).
        points_xy_m: (B, ..., 2) world points.

    Returns:
        (B, ..., 2) float64 points in the batch frames.
    """
    extra = (1,) * (points_xy_m.ndim - 2)
    c = np.cos(batch.frame_yaw_rad).reshape(-1, *extra)
    s = np.sin(batch.frame_yaw_rad).reshape(-1, *extra)
    rel = points_xy_m.astype(np.float64) - batch.frame_origin_xy_m.reshape(-1, *extra, 2)
    x, y = rel[..., 0], rel[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


@dataclass
class TruthJoin:
    """Futures of one batch in its frames, and why rows have none.

    Attributes:
        futures_xy_m: (B, K, 80, 2) float64 futures in the batch frames, zeros where absent.
        has_truth: (B,) bool.
        role_mismatch: (B,) bool, the scene has futures but for another agent than row 0
            (e.g. the roles were swapped).
        no_row: (B,) bool, the scene has no row in the file.
    """

    futures_xy_m: np.ndarray
    has_truth: np.ndarray
    role_mismatch: np.ndarray
    no_row: np.ndarray


def join_truth(batch: SampleBatch, index: FuturesIndex) -> TruthJoin:
    """Look up each sample's futures by (scenario_id, track id of agent row 0).

    Args:
        batch: a loader batch.
        index: the file's future sets.

    Returns:
        The joined futures in the batch frames and the row masks.
    """
    n, k = len(batch), index.num_resamples
    world = np.zeros((n, k, WOMD_NUM_FUTURE_STEPS, 2), np.float64)
    has = np.zeros(n, bool)
    known = index.scenario_ids()
    for b in range(n):
        key = (batch.scenario_id[b], int(batch.agent_track_ids[b, PREDICTED_ROW]))
        found = index.sets.get(key)
        if found is not None:
            world[b] = found.futures_xy_m
            has[b] = True
    no_row = np.array([sid not in known for sid in batch.scenario_id], bool)
    local = world_to_batch_frame(batch, world)
    local[~has] = 0.0
    return TruthJoin(local, has, ~has & ~no_row, no_row)
