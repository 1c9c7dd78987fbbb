"""A deterministic stand-in for WomdForecaster with hand-computable outputs, and test batches.

Sample s (0-based) of a scene is the predicted agent's ground-truth future shifted along the
batch-frame x axis by (s + 1) m (unbiased) or (s + 1) * (1 + BIAS_PER_SIGMA * sigma) m (biased);
the stub's cost of a forecast is its final-step x offset from the ground truth. So the
unbiased costs of S samples are 1, 2, ..., S, and every metric has a closed form.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from preprocess.data.loader import SampleBatch, TorchSampleBatch

BIAS_PER_SIGMA = 100.0
NUM_STEPS, NUM_PAST = 91, 11


class StubForecaster:
    """Deterministic forecaster implementing the WomdForecaster interface."""

    def __init__(self, has_biaser: bool = True) -> None:
        self.device = torch.device("cpu")
        self.has_biaser = has_biaser
        self.config = {"name": "stub"}
        self.encode_calls = 0

    def encode(self, batch: TorchSampleBatch) -> Any:
        self.encode_calls += 1
        return batch.agent_states[:, 0, NUM_PAST:, :2].float()

    def sample(self, ctx: Any, batch: TorchSampleBatch, num_samples: int,
               sigma: float | Tensor | None = None,
               generator: torch.Generator | None = None) -> Tensor:
        if sigma is not None and not self.has_biaser:
            raise ValueError("stub: no biaser")
        scale = 1.0 if sigma is None else 1.0 + BIAS_PER_SIGMA * float(sigma)
        shift = torch.zeros(num_samples, 1, 2)
        shift[:, 0, 0] = (torch.arange(num_samples, dtype=torch.float32) + 1.0) * scale
        return ctx[:, None] + shift[None]

    def cost(self, batch: TorchSampleBatch, forecasts: Tensor) -> Tensor:
        gt = batch.agent_states[:, 0, NUM_PAST:, :2].float()
        return forecasts[..., -1, 0] - gt[:, None, -1, 0]


def make_batch(n: int, invalid_final: tuple[int, ...] = (), seed: int = 0) -> SampleBatch:
    """A small batch: agent 0 drives along +x at 10 m/s, agent 1 (ego) along +y, 1 neighbour.

    Frames sit at distinct world origins and yaws so that world <-> frame maps are exercised.
    """
    rng = np.random.default_rng(seed)
    agents, chunks, points = 3, 2, 4
    t = (np.arange(NUM_STEPS) - (NUM_PAST - 1)) * 0.1
    states = np.zeros((n, agents, NUM_STEPS, 7), np.float32)
    states[:, 0, :, 0] = 10.0 * t
    states[:, 0, :, 3] = 10.0
    states[:, 1, :, 0] = 20.0
    states[:, 1, :, 1] = -20.0 + 5.0 * t
    states[:, 1, :, 2] = np.pi / 2
    states[:, 1, :, 4] = 5.0
    states[:, 2, :, 0:2] = 5.0
    states[:, :, :, 5:7] = (4.5, 2.0)
    valid = np.ones((n, agents, NUM_STEPS), bool)
    for b in invalid_final:
        valid[b, 0, -5:] = False
        states[b, 0, -5:] = 0.0
    map_points = rng.normal(size=(n, chunks, points, 2)).astype(np.float32) * 10
    return SampleBatch(
        scenario_id=[f"scene-{i}" for i in range(n)],
        record_index=np.arange(n, dtype=np.int32),
        agent_track_ids=np.array([[100, 200, 300]], np.int64) + np.arange(n)[:, None],
        agent_types=np.ones((n, agents), np.int8),
        agent_flags=np.zeros((n, agents), np.uint8),
        agent_states=states,
        agent_valid=valid,
        map_points=map_points,
        map_valid=np.ones((n, chunks, points), bool),
        map_types=np.array([[2, 15]] * n, np.int8),
        map_feature_ids=np.arange(n * chunks, dtype=np.int64).reshape(n, chunks),
        map_tl_state=-np.ones((n, chunks, NUM_PAST), np.int8),
        frame_origin_xy_m=rng.normal(size=(n, 2)) * 100.0,
        frame_yaw_rad=rng.uniform(-np.pi, np.pi, size=n),
        swapped=np.zeros(n, bool),
    )


def write_futures_file(path: Any, batch: SampleBatch, offsets_m: list[float],
                       skip: tuple[int, ...] = (), wrong_track: tuple[int, ...] = (),
                       version: bytes = b"1") -> None:
    """Write futures.parquet (FUTURES.md schema): future k = truth shifted by offsets_m[k] in x.

    Rows in ``skip`` get no futures row; rows in ``wrong_track`` get one for agent row 1.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    k = len(offsets_m)
    local = np.repeat(batch.agent_states[:, None, 0, NUM_PAST:, :2].astype(np.float64), k, 1)
    local[..., 0] += np.asarray(offsets_m)[None, :, None]
    world = batch.to_world(local)
    rows = [b for b in range(len(batch)) if b not in skip]
    track = [int(batch.agent_track_ids[b, 1 if b in wrong_track else 0]) for b in rows]
    tensor = pa.fixed_shape_tensor(pa.float64(), (k, 80, 2))
    dec_type = pa.fixed_shape_tensor(pa.int8(), (k,))
    table = pa.table({
        "scenario_id": [batch.scenario_id[b] for b in rows],
        "track_id": pa.array(track, pa.int64()),
        "ego_track_id": pa.array([int(batch.agent_track_ids[b, 1]) for b in rows], pa.int64()),
        "family": ["stub"] * len(rows),
        "outcomes": [["yield", "go"]] * len(rows),
        "outcome_probs": [[0.5, 0.5]] * len(rows),
        "decisions": pa.FixedShapeTensorArray.from_numpy_ndarray(
            np.zeros((len(rows), k), np.int8)).cast(dec_type),
        "futures_xy_m": pa.FixedShapeTensorArray.from_numpy_ndarray(
            np.ascontiguousarray(world[rows])).cast(tensor),
    })
    table = table.replace_schema_metadata({b"rap_futures_version": version,
                                           b"num_resamples": str(k).encode(), b"seed": b"0",
                                           b"dt_s": b"0.1"})
    pq.write_table(table, path)
