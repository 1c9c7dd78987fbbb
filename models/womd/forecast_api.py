"""Python API for planners: load a trained pair, forecast a batch, get world coordinates.

    from models.womd.forecast_api import forecast_world, load_forecaster, load_scene
    forecaster = load_forecaster("runs/cvae", "runs/biaser")      # biaser optional
    scene = load_scene("shards/", index=0)                        # a SampleBatch of one
    out = forecast_world(forecaster, scene, num_samples=16, sigma=0.95, seed=0)
    out.xy_m        # (1, 16, 80, 2) world metres, steps 0.1 s .. 8.0 s after the current one

`sigma=None` draws from the CVAE's inferred prior (the unbiased forecast); a sigma in [0, 1]
draws from the risk-biased encoder, whose plain sample mean of costs estimates CVaR_sigma
(paper section 4). Costs are the TTC cost against agent row 1's future in the batch (the
ego's logged future unless a planner writes its plan there). docs/womd-eval.md has more.

The forecaster is anything with the `Forecaster` protocol below (the trained
`models.womd.predictor.WomdForecaster`, or a test double).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Protocol

import numpy as np
import torch
from torch import Tensor

from preprocess.data.loader import (
    EGO_ROW,
    PREDICTED_ROW,
    SampleBatch,
    TorchSampleBatch,
    batch_from_table,
    shard_paths,
)
from preprocess.womd.scenario import WOMD_DT_S, WOMD_NUM_FUTURE_STEPS

FORECAST_JSON_VERSION: Final[int] = 1


class Forecaster(Protocol):
    """What the evaluation needs of a trained WOMD forecaster (see WomdForecaster)."""

    device: torch.device
    config: Any

    @property
    def has_biaser(self) -> bool:
        """Whether ``sample`` accepts a sigma (a biased encoder is loaded)."""
        ...

    def encode(self, batch: TorchSampleBatch) -> Any:
        """Scene context, computed once per scene and reused by every sample."""
        ...

    def sample(
        self,
        ctx: Any,
        batch: TorchSampleBatch,
        num_samples: int,
        sigma: float | Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """(B, S, 80, 2) future positions of agent row 0 in the batch frame."""
        ...

    def cost(self, batch: TorchSampleBatch, forecasts: Tensor) -> Tensor:
        """(B, S) TTC cost of each forecast against the ego's (row 1) future."""
        ...


class DataSourceError(ValueError):
    """Shards that cannot be read (message names the path)."""


def load_forecaster(
    cvae_dir: str | Path, biaser_dir: str | Path | None = None, device: str | None = None
) -> Forecaster:
    """Load a trained CVAE (and optionally its biased encoder) for inference.

    Args:
        cvae_dir: folder written by `rap train cvae` (a womd preset).
        biaser_dir: folder written by `rap train biaser`, or None for unbiased forecasts only.
        device: "cpu", "cuda", ... or None for CUDA when available.

    Raises:
        CheckpointError (from the predictor): a missing folder, not a womd run, a biaser
            folder given as the CVAE, a biaser trained on another CVAE.
    """
    from models.womd.predictor import WomdForecaster

    return WomdForecaster.load(cvae_dir, biaser_dir, device=device)


def check_data_source(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """Shard files of a folder or file list, checked before any model is loaded.

    Raises:
        DataSourceError: a path that does not exist, or a folder without `*.parquet`.
        SchemaVersionError: a shard of another schema version (names the file).
    """
    from preprocess.shards.schema import check_schema_version, read_shard_metadata

    items = [source] if isinstance(source, (str, Path)) else list(source)
    for item in items:
        if not Path(item).exists():
            raise DataSourceError(f"{item}: no such shard folder or file")
    paths = shard_paths(items)
    if not paths:
        raise DataSourceError(f"{source}: no shard files (*.parquet) found")
    for path in paths:  # footers only: cheap even for many shards
        check_schema_version(read_shard_metadata(path))
    return paths


def load_scene(source: str | Path | Sequence[str | Path], index: int) -> SampleBatch:
    """Read the sample at position ``index`` of the shards (file order) as a batch of one.

    Args:
        source: shard folder, file, or list of them.
        index: 0-based sample position over all files.

    Raises:
        DataSourceError: no shards, or ``index`` out of range (message gives the count).
    """
    from preprocess.shards.reader import open_shard, read_row_group
    from preprocess.shards.schema import check_schema_version, read_shard_metadata

    paths = check_data_source(source)
    if index < 0:
        raise DataSourceError(f"--index: must be >= 0, got {index}")
    offset = 0
    for path in paths:
        check_schema_version(read_shard_metadata(path))
        file = open_shard(path)  # page CRCs checked: a corrupt shard is named, not read
        rows = file.metadata.num_rows
        if index < offset + rows:
            start = offset
            for group in range(file.num_row_groups):
                group_rows = file.metadata.row_group(group).num_rows
                if index < start + group_rows:
                    table = read_row_group(file, path, group).slice(index - start, 1)
                    return batch_from_table(table)
                start += group_rows
        offset += rows
    raise DataSourceError(f"--index: {index} is out of range, the shards hold {offset} samples")


def make_generator(device: torch.device, seed: int) -> torch.Generator:
    """Make a seeded generator on ``device`` (CUDA sampling needs a CUDA generator)."""
    return torch.Generator(device=device).manual_seed(int(seed))


@dataclass
class WorldForecasts:
    """Forecasts of the predicted agent (row 0) of each scene, in world coordinates.

    Attributes:
        scenario_id: (B,) scenario ids.
        agent_track_id: (B,) int64 track id of the forecast agent.
        ego_track_id: (B,) int64 track id of the ego (row 1).
        sigma: risk level of the biased encoder, None for unbiased samples.
        xy_m: (B, S, 80, 2) float64 world positions.
        cost: (B, S) float64 TTC cost of each sample against row 1's future.
        time_s: (80,) time of each step after the current one (0.1 .. 8.0 s).
    """

    scenario_id: list[str]
    agent_track_id: np.ndarray
    ego_track_id: np.ndarray
    sigma: float | None
    xy_m: np.ndarray
    cost: np.ndarray
    time_s: np.ndarray

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-friendly nested dict: one entry per scene, one list of samples each."""
        scenes = []
        for b, sid in enumerate(self.scenario_id):
            samples = [
                {"sample": s, "cost": float(self.cost[b, s]),
                 "xy_m": np.round(self.xy_m[b, s], 4).tolist()}
                for s in range(self.xy_m.shape[1])
            ]  # fmt: skip
            scenes.append({"scenario_id": sid, "agent_track_id": int(self.agent_track_id[b]),
                           "ego_track_id": int(self.ego_track_id[b]), "samples": samples})
        return {"version": FORECAST_JSON_VERSION, "frame": "world", "sigma": self.sigma,
                "time_s": np.round(self.time_s, 6).tolist(), "scenes": scenes}


@torch.no_grad()
def forecast_batch_frame(
    forecaster: Forecaster,
    batch: TorchSampleBatch,
    num_samples: int,
    sigma: float | None = None,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Draw samples and their costs in the batch frame (the context is encoded once).

    Args:
        forecaster: trained forecaster.
        batch: batch on ``forecaster.device``.
        num_samples: S.
        sigma: None (unbiased) or a risk level in [0, 1] (needs the biased encoder).
        generator: seeded generator on ``forecaster.device``.

    Returns:
        (B, S, 80, 2) positions and (B, S) costs.
    """
    check_sigma(sigma, forecaster)
    if num_samples < 1:
        raise ValueError(f"num_samples: must be >= 1, got {num_samples}")
    ctx = forecaster.encode(batch)
    forecasts = forecaster.sample(ctx, batch, num_samples, sigma=sigma, generator=generator)
    return forecasts, forecaster.cost(batch, forecasts)


def check_sigma(sigma: float | None, forecaster: Forecaster) -> None:
    """Reject a sigma outside [0, 1] or a sigma without a biased encoder (names --sigma)."""
    if sigma is None:
        return
    if not 0.0 <= float(sigma) <= 1.0:
        raise ValueError(f"--sigma: must lie in [0, 1], got {sigma}")
    if not forecaster.has_biaser:
        raise ValueError(f"--sigma {sigma}: biased forecasts need --biaser (a trained biaser)")


def forecast_world(
    forecaster: Forecaster,
    batch: SampleBatch,
    num_samples: int = 16,
    sigma: float | None = None,
    seed: int = 0,
) -> WorldForecasts:
    """Forecast the predicted agent of every scene of ``batch`` in world coordinates.

    Args:
        forecaster: trained forecaster (`load_forecaster`).
        batch: a numpy loader batch (`load_scene`, `iter_batches`), stored roles or not.
        num_samples: samples per scene.
        sigma: None for unbiased samples, else the risk level of the biased encoder.
        seed: seed of the latent samples (same seed, same forecasts).

    Returns:
        The forecasts and their costs.
    """
    tbatch = batch.to(forecaster.device)
    generator = make_generator(forecaster.device, seed)
    forecasts, costs = forecast_batch_frame(forecaster, tbatch, num_samples, sigma, generator)
    world = batch.to_world(forecasts.float().cpu().numpy())
    steps = np.arange(1, WOMD_NUM_FUTURE_STEPS + 1, dtype=np.float64) * WOMD_DT_S
    return WorldForecasts(
        scenario_id=list(batch.scenario_id),
        agent_track_id=batch.agent_track_ids[:, PREDICTED_ROW].astype(np.int64),
        ego_track_id=batch.agent_track_ids[:, EGO_ROW].astype(np.int64),
        sigma=None if sigma is None else float(sigma),
        xy_m=world,
        cost=costs.double().cpu().numpy(),
        time_s=steps,
    )


def write_forecasts(forecasts: WorldForecasts, path: str | Path) -> Path:
    """Write forecasts as JSON (nested) or Parquet (one row per sample), atomically.

    Parquet columns: scenario_id, agent_track_id, ego_track_id, sample, sigma (null when
    unbiased), cost, xy_m (fixed-shape tensor (80, 2) float64, world metres).

    Raises:
        ValueError: a suffix other than .json or .parquet (names --out).
    """
    from rapio.atomic import atomic_path, atomic_write_json

    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".json", ".parquet"):
        raise ValueError(f"--out: {out} must end in .json or .parquet")
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".json":
        atomic_write_json(out, forecasts.to_json_dict())
        return out
    import pyarrow as pa
    import pyarrow.parquet as pq

    b, s = forecasts.xy_m.shape[:2]
    tensor_type = pa.fixed_shape_tensor(pa.float64(), (WOMD_NUM_FUTURE_STEPS, 2))
    flat = np.ascontiguousarray(forecasts.xy_m.reshape(b * s, WOMD_NUM_FUTURE_STEPS, 2))
    table = pa.table({
        "scenario_id": pa.array(np.repeat(np.array(forecasts.scenario_id, dtype=object), s)),
        "agent_track_id": pa.array(np.repeat(forecasts.agent_track_id, s)),
        "ego_track_id": pa.array(np.repeat(forecasts.ego_track_id, s)),
        "sample": pa.array(np.tile(np.arange(s, dtype=np.int32), b)),
        "sigma": pa.array([forecasts.sigma] * (b * s), type=pa.float64()),
        "cost": pa.array(forecasts.cost.reshape(-1)),
        "xy_m": pa.FixedShapeTensorArray.from_numpy_ndarray(flat).cast(tensor_type),
    })  # fmt: skip
    table = table.replace_schema_metadata({b"rap_forecasts_version": b"1", b"frame": b"world",
                                           b"dt_s": str(WOMD_DT_S).encode()})
    with atomic_path(out) as tmp:
        pq.write_table(table, tmp)
    return out
