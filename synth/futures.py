"""futures.parquet: K re-simulated futures of each scene's predicted agent (known truth).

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
    """

    decisions: np.ndarray
    futures_xy_m: np.ndarray
    outcomes: tuple[str, ...]
    outcome_probs: np.ndarray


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


def read_futures(path: str | Path) -> dict[tuple[str, int], FutureSet]:
    """Read futures.parquet: (scenario_id, track_id) -> `FutureSet`.

    Raises:
        ValueError: not a futures file of a known version (the message names the file).
    """
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    version = meta.get(b"rap_futures_version")
    if version != FUTURES_VERSION.encode():
        raise ValueError(
            f"{path}: not a futures.parquet of version {FUTURES_VERSION} "
            f"(rap_futures_version={version!r})"
        )
    k = int(meta[b"num_resamples"])
    steps = WOMD_NUM_FUTURE_STEPS
    n = table.num_rows
    dec = table.column("decisions").combine_chunks().storage.flatten().to_numpy()
    xy = table.column("futures_xy_m").combine_chunks().storage.flatten().to_numpy()
    dec = dec.reshape(n, k)
    xy = xy.reshape(n, k, steps, 2)
    ids = table.column("scenario_id").to_pylist()
    tracks = table.column("track_id").to_pylist()
    outcomes = table.column("outcomes").to_pylist()
    probs = table.column("outcome_probs").to_pylist()
    return {
        (ids[i], int(tracks[i])): FutureSet(
            decisions=dec[i],
            futures_xy_m=xy[i],
            outcomes=tuple(outcomes[i]),
            outcome_probs=np.asarray(probs[i], dtype=np.float64),
        )
        for i in range(n)
    }
