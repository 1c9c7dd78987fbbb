"""Re-simulated true futures (`futures.parquet` of `rap synth generate --resample K`) for Table 2.

A synthetic scene's simulator can replay the predicted agent's decision K times from the same
past; the empirical CVaR of those K futures' costs is the *true* risk that a forecaster's
estimate should match (docs/womd-eval.md). This module reads the file (schema: one row per
scene, `futures_xy_m (K, 80, 2)` in world coordinates, see docs/womd-eval.md), joins it with
loader batches on (scenario_id, track id of agent row 0) and maps the futures into each
sample's batch frame, where the forecaster's cost is computed.

It is a small reader of its own, written against the documented schema while `synth`'s reader
(synth/futures.py) is not on this branch; both read the same columns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np

from preprocess.data.loader import PREDICTED_ROW, SampleBatch
from preprocess.womd.scenario import WOMD_NUM_FUTURE_STEPS

FUTURES_VERSION: Final[bytes] = b"1"
META_VERSION: Final[bytes] = b"rap_futures_version"
REQUIRED_COLUMNS: Final[tuple[str, ...]] = (
    "scenario_id", "track_id", "ego_track_id", "decisions", "futures_xy_m",
)  # fmt: skip


class FuturesFileError(ValueError):
    """A futures file that cannot be used (message names the file and what is wrong)."""


@dataclass(frozen=True)
class FutureSet:
    """The re-simulated futures of one scene's predicted agent.

    Attributes:
        futures_xy_m: (K, 80, 2) float64 world positions at steps 11..90.
        decisions: (K,) int8 outcome index of each re-simulation.
        outcomes: names of the outcomes (empty when the file has none).
        outcome_probs: stated probability of each outcome (empty when absent).
        ego_track_id: track id of the ego of that scene.
    """

    futures_xy_m: np.ndarray
    decisions: np.ndarray
    outcomes: tuple[str, ...] = ()
    outcome_probs: tuple[float, ...] = ()
    ego_track_id: int = -1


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
    """Read and check a futures file.

    Args:
        path: the `futures.parquet` file.

    Returns:
        The future sets by (scenario_id, track_id).

    Raises:
        FuturesFileError: missing file, not Parquet, another version, a missing column,
            futures not of shape (K, 80, 2) or K differing between rows; the message names
            the file.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from preprocess.shards.schema import column_to_numpy

    file = Path(path)
    if not file.is_file():
        raise FuturesFileError(f"{file}: futures file not found")
    try:
        table = pq.read_table(file)
    except (pa.ArrowInvalid, OSError) as exc:
        raise FuturesFileError(f"{file}: not a readable Parquet file ({exc})") from exc
    meta = table.schema.metadata or {}
    version = meta.get(META_VERSION)
    if version != FUTURES_VERSION:
        raise FuturesFileError(
            f"{file}: expected {META_VERSION.decode()} = {FUTURES_VERSION.decode()} in the "
            f"schema metadata, got {version!r} (is this a futures file of `rap synth`?)"
        )
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise FuturesFileError(f"{file}: missing column(s) {missing}")
    futures = column_to_numpy(table.column("futures_xy_m")).astype(np.float64)
    decisions = column_to_numpy(table.column("decisions")).astype(np.int8)
    n = table.num_rows
    if futures.ndim != 4 or futures.shape[2:] != (WOMD_NUM_FUTURE_STEPS, 2):
        raise FuturesFileError(
            f"{file}: futures_xy_m must be (K, {WOMD_NUM_FUTURE_STEPS}, 2) per row, got "
            f"{futures.shape[1:]}"
        )
    if n == 0 or futures.shape[1] == 0:
        raise FuturesFileError(f"{file}: no futures (rows {n}, K {futures.shape[1]})")
    if decisions.shape != futures.shape[:2]:
        raise FuturesFileError(
            f"{file}: decisions {decisions.shape[1:]} and futures_xy_m {futures.shape[1:2]} "
            "disagree on K"
        )
    if not np.isfinite(futures).all():
        raise FuturesFileError(f"{file}: futures_xy_m holds non-finite values")
    ids = table.column("scenario_id").to_pylist()
    tracks = table.column("track_id").to_pylist()
    egos = table.column("ego_track_id").to_pylist()
    outcomes = table.column("outcomes").to_pylist() if "outcomes" in table.column_names else None
    probs = (
        table.column("outcome_probs").to_pylist()
        if "outcome_probs" in table.column_names
        else None
    )
    index = FuturesIndex(path=file, num_resamples=int(futures.shape[1]))
    for i in range(n):
        key = (str(ids[i]), int(tracks[i]))
        if key in index.sets:
            raise FuturesFileError(f"{file}: row {i} repeats scene {key[0]} track {key[1]}")
        index.sets[key] = FutureSet(
            futures_xy_m=futures[i],
            decisions=decisions[i],
            outcomes=tuple(outcomes[i] or ()) if outcomes is not None else (),
            outcome_probs=tuple(probs[i] or ()) if probs is not None else (),
            ego_track_id=int(egos[i]),
        )
    return index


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
