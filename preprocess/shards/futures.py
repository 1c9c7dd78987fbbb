"""futures.parquet: K re-simulated futures of each scene's predicted agent (known truth).

The format's writer (`rap synth generate --resample K`) and its one reader (Table 2's truth
columns, `rap view --futures`, the closed loop and the synth tests), kept beside the shard
schema it shares, below both `synth/` (which writes it) and `models/` (which reads it).

Layout (docs/synth.md, "Known future distributions"): one row per scene with scenario_id,
track_id (the predicted object of interest, agent row 0 of `rap preprocess --pairs
interactive`), ego_track_id, family, outcomes, outcome_probs, decisions (K,) int8 and
futures_xy_m (K, 80, 2) float64 world positions of steps 11..90. Schema metadata:
rap_futures_version, num_resamples, seed, dt_s.

Join with the shards on (scenario_id, agent_track_ids[:, 0]); map world positions into a
batch's frame with `frame_origin_xy_m` / `frame_yaw_rad` (`SampleBatch.to_world` is the
inverse). A sample whose row-0 agent is not `track_id` (roles swapped) has no truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from preprocess.womd.scenario import WOMD_DT_S, WOMD_NUM_FUTURE_STEPS
from rapio.atomic import atomic_path

FUTURES_VERSION: Final[str] = "1"


@dataclass(frozen=True)
class FutureSet:
    """The known future distribution of one scene's predicted agent.

    Attributes:
        decisions: (K,) int8 outcome index of each re-simulation.
        futures_xy_m: (K, 80, 2) float64 world positions, steps 11..90.
        outcomes: outcome names (index = decision code).
        outcome_probs: (O,) stated probability of each outcome.
        ego_track_id: track id of the scene's ego (-1 if unknown).
    """

    decisions: np.ndarray
    futures_xy_m: np.ndarray
    outcomes: tuple[str, ...]
    outcome_probs: np.ndarray
    ego_track_id: int = -1


def write_futures(path: str | Path, rows: list[dict[str, Any]], resamples: int, seed: int) -> None:
    """Write futures.parquet atomically (rows from `synth.generate`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    k = resamples
    steps = WOMD_NUM_FUTURE_STEPS
    dec_type = pa.fixed_shape_tensor(pa.int8(), (k,))
    xy_type = pa.fixed_shape_tensor(pa.float64(), (k, steps, 2))
    n = len(rows)
    decisions = (
        np.stack([r["decisions"] for r in rows]).astype(np.int8) if n else np.zeros((0, k), np.int8)
    )
    xy = np.stack([r["futures_xy_m"] for r in rows]) if n else np.zeros((0, k, steps, 2))
    table = pa.table(
        {
            "scenario_id": pa.array([r["scenario_id"] for r in rows], pa.string()),
            "track_id": pa.array([r["track_id"] for r in rows], pa.int64()),
            "ego_track_id": pa.array([r["ego_track_id"] for r in rows], pa.int64()),
            "family": pa.array([r["family"] for r in rows], pa.string()),
            "outcomes": pa.array([r["outcomes"] for r in rows], pa.list_(pa.string())),
            "outcome_probs": pa.array([r["outcome_probs"] for r in rows], pa.list_(pa.float64())),
            "decisions": pa.ExtensionArray.from_storage(
                dec_type, pa.FixedSizeListArray.from_arrays(pa.array(decisions.ravel()), k)
            ),
            "futures_xy_m": pa.ExtensionArray.from_storage(
                xy_type,
                pa.FixedSizeListArray.from_arrays(pa.array(xy.ravel()), k * steps * 2),
            ),
        }
    )
    meta = {
        b"rap_futures_version": FUTURES_VERSION.encode(),
        b"num_resamples": str(k).encode(),
        b"seed": str(seed).encode(),
        b"dt_s": str(WOMD_DT_S).encode(),
    }
    table = table.replace_schema_metadata(meta)
    with atomic_path(Path(path)) as tmp:
        pq.write_table(table, tmp, compression="zstd")


class FuturesFileError(ValueError):
    """A futures file that cannot be used (the message names the file and what is wrong)."""


REQUIRED_COLUMNS: Final[tuple[str, ...]] = (
    "scenario_id", "track_id", "ego_track_id", "decisions", "futures_xy_m",
)  # fmt: skip


def read_futures(path: str | Path) -> dict[tuple[str, int], FutureSet]:
    """Read and check futures.parquet: (scenario_id, track_id) -> `FutureSet`.

    Raises:
        FuturesFileError: missing file, not Parquet, another version, a missing column,
            futures not of shape (K, 80, 2), K differing between columns, non-finite values
            or a repeated (scenario, track); the message names the file.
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
    version = meta.get(b"rap_futures_version")
    if version != FUTURES_VERSION.encode():
        raise FuturesFileError(
            f"{file}: expected rap_futures_version = {FUTURES_VERSION} in the schema metadata,"
            f" got {version!r} (is this a futures file of `rap synth`?)"
        )
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise FuturesFileError(f"{file}: missing column(s) {missing}")
    steps = WOMD_NUM_FUTURE_STEPS
    futures = column_to_numpy(table.column("futures_xy_m")).astype(np.float64)
    decisions = column_to_numpy(table.column("decisions")).astype(np.int8)
    n = table.num_rows
    if futures.ndim != 4 or futures.shape[2:] != (steps, 2):
        raise FuturesFileError(
            f"{file}: futures_xy_m must be (K, {steps}, 2) per row, got {futures.shape[1:]}"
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
    names = table.column_names
    outcomes = table.column("outcomes").to_pylist() if "outcomes" in names else [None] * n
    probs = table.column("outcome_probs").to_pylist() if "outcome_probs" in names else [None] * n
    out: dict[tuple[str, int], FutureSet] = {}
    for i in range(n):
        key = (str(ids[i]), int(tracks[i]))
        if key in out:
            raise FuturesFileError(f"{file}: row {i} repeats scene {key[0]} track {key[1]}")
        out[key] = FutureSet(
            decisions=decisions[i],
            futures_xy_m=futures[i],
            outcomes=tuple(outcomes[i] or ()),
            outcome_probs=np.asarray(probs[i] or (), dtype=np.float64),
            ego_track_id=int(egos[i]),
        )
    return out
