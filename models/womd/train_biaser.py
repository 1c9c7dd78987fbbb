"""Phase 2 on WOMD shards: the risk-biased encoder by Algorithm 1 (`rap train biaser`).

Algorithm 1 itself is `models.algorithm1` (one implementation for every family); this module
plugs the WOMD adapter, the shard streams and the generic trainer into it. The CVAE is frozen,
so the K1 unbiased costs of every training and validation sample are drawn once and cached
(`models.algorithm1.load_or_build_cache`, keyed by the CVAE's weights, K1, the seed, the cost
and the shard files), and each step encodes a scene once for its prior, its biased encoder and
all K2 samples. With random roles, each sample's role is drawn once from (seed, sample index)
(``ShardStream(fixed_roles=True)``), so that the cached costs stay those of the role trained on.
Under `torchrun` the biased encoder runs in DistributedDataParallel; rank 0 builds the cache
and writes every file, the other ranks wait and read it.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from models.algorithm1 import (
    Algorithm1Config,
    Algorithm1Task,
    load_or_build_cache,
    module_checksum,
    unbiased_sorted_costs,
)
from models.cost import TTCCostConfig
from models.training.config_io import to_jsonable
from models.training.distributed import DistContext, barrier, setup_distributed
from models.training.trainer import Trainer, TrainResult, seeded_setup
from models.womd.adapter import WomdAdapter
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.checkpoints import load_womd_cvae
from models.womd.config import FAMILY, WomdBiaserTrainConfig, WomdPreset
from models.womd.cvae import WomdCVAE
from models.womd.scene_cost import womd_cost_config
from models.womd.train_cvae import (
    RUN_FIELDS,
    DataArg,
    _paths,
    check_out_dir,
    rank_batch_size,
    require_full_batch,
    trainer_config,
    wrap_ddp,
)
from preprocess.data.loader import RoleAssignment
from preprocess.data.stream import IndexedBatch, ShardStream, stream_batches

BIASER_PHASE = "biaser"
K1_CACHE_NAME = "k1_costs.pt"
CACHE_SEED_OFFSET = 7_919
VAL_SEED_OFFSET = 1_000_003
CACHE_FORECASTS_PER_CHUNK = 4096
"""Scenes per cache batch = this // K1 (bounds the decoder's memory while caching)."""


def cvae_checksum(cvae: WomdCVAE) -> float:
    """Sum of the CVAE's parameters (float64): ties a biaser to the exact CVAE weights."""
    return module_checksum(cvae)


def algorithm1_config(cfg: WomdBiaserTrainConfig) -> Algorithm1Config:
    """Algorithm 1 settings of the preset's biaser section."""
    return cfg.algorithm1


def biaser_resolved_config(preset: WomdPreset, cost: TTCCostConfig, cvae_config: dict[str, Any],
                           cvae_path: Path, checksum: float, data: DataArg, val_data: DataArg,
                           world_size: int) -> dict[str, Any]:
    """Return the config saved beside biaser checkpoints (with the frozen CVAE's own config)."""
    cfg = to_jsonable(preset)
    return {"family": FAMILY, "phase": BIASER_PHASE, "name": cfg["name"], "model": cfg["model"],
            "data": cfg["data"], "biaser": cfg["biaser"], "cost": cost.to_dict(),
            "torch_threads": cfg["torch_threads"], "cvae_config": cvae_config,
            "cvae_checksum": checksum,
            RUN_FIELDS: {"train_data": _paths(data), "val_data": _paths(val_data),
                         "world_size": world_size, "cvae_checkpoint": str(cvae_path)}}


class DeviceBatches:
    """A re-iterable view of a stream's batches, moved to a device, optionally cut short."""

    def __init__(self, stream: ShardStream, device: torch.device,
                 max_batches: int | None = None) -> None:
        self.stream = stream
        self.device = device
        self.max_batches = max_batches

    def __iter__(self) -> Iterator[IndexedBatch]:
        """One pass over the stream (the stream's epoch 0 order)."""
        self.stream.set_epoch(0)
        for i, batch in enumerate(self.stream):
            if self.max_batches is not None and i >= self.max_batches:
                return
            yield batch.to(self.device)

    def num_samples(self) -> int:
        """Count the samples one pass visits."""
        if self.max_batches is None:
            return self.stream.num_samples
        return min(self.stream.num_samples, self.max_batches * self.stream.batch_size)


def _files_key(stream: ShardStream) -> list[list[Any]]:
    """Shard names, sizes, modification times and row ranges: what the cached rows refer to."""
    seen: dict[Path, list[Any]] = {}
    for unit in stream.units:
        if unit.path not in seen:
            stat = unit.path.stat()
            seen[unit.path] = [unit.path.name, stat.st_size, stat.st_mtime_ns]
    return [v for _, v in sorted(seen.items())] + [[u.first_index, u.num_rows]
                                                   for u in stream.units]


def cached_costs(adapter: WomdAdapter, train_cache: ShardStream, val: DeviceBatches,
                 cfg: WomdBiaserTrainConfig, cost: TTCCostConfig, checksum: float,
                 device: torch.device, path: Path | None, ctx: DistContext,
                 progress: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """K1 sorted unbiased costs of the training and validation samples (built once, cached).

    Rank 0 builds (or reuses) the file; the other ranks wait for it and read it.
    """
    key = {"k1": cfg.algorithm1.k1, "seed": cfg.seed,
           "sampling": cfg.algorithm1.latent_sampling.value,
           "cost": cost.to_dict(), "cvae_checksum": checksum,
           "roles": train_cache.roles.value, "train": _files_key(train_cache),
           "val": _files_key(val.stream), "val_samples": val.num_samples()}
    sampling = cfg.algorithm1.latent_sampling

    def build() -> dict[str, torch.Tensor]:
        generator = torch.Generator().manual_seed(cfg.seed + CACHE_SEED_OFFSET)
        train = unbiased_sorted_costs(adapter, DeviceBatches(train_cache, device),
                                      train_cache.num_samples, cfg.algorithm1.k1, generator,
                                      sampling,
                                      progress=progress, desc="K1 costs (train)")
        val_costs = unbiased_sorted_costs(adapter, val, val.num_samples(), cfg.algorithm1.k1,
                                          generator,
                                          sampling, progress=progress, desc="K1 costs (val)")
        return {"train": train, "val": val_costs}

    if ctx.is_main:
        tensors = load_or_build_cache(path, key, build)
    barrier(ctx)
    if not ctx.is_main:
        tensors = load_or_build_cache(path, key, build)
    return tensors["train"], tensors["val"]


def train_womd_biaser(
    preset: WomdPreset,
    cvae_dir: Path,
    data: DataArg,
    val_data: DataArg,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    device: str | torch.device | None = None,
) -> TrainResult:
    """Train the WOMD biased encoder on a frozen CVAE (``best.pt`` of ``cvae_dir``).

    Args:
        preset: resolved WOMD preset (its ``model`` must equal the CVAE's).
        cvae_dir: folder of `rap train cvae` (a biaser folder is refused by name).
        data: training shard folder(s) or files.
        val_data: validation shards.
        out_dir: output folder (refused if it holds a checkpoint and ``resume`` is False).
        resume: continue ``out_dir/last.pt`` (same config; ``biaser.epochs`` may grow).
        progress: progress bars (rank 0 only).
        device: force a device (default: CUDA when available, else the CPU).
    """
    out = Path(out_dir)
    check_out_dir(out, resume)
    ctx = setup_distributed(device)
    cfg = preset.biaser
    cost = womd_cost_config(preset.cost)
    cvae, cvae_config, cvae_path = load_womd_cvae(Path(cvae_dir), expect_model=preset.model)
    cvae.to(ctx.device)
    checksum = cvae_checksum(cvae)
    per_rank = rank_batch_size(cfg.batch_size, ctx, "biaser.batch_size")
    roles = RoleAssignment.RANDOM if preset.data.random_roles else RoleAssignment.STORED
    stream_args = {"shuffle_buffer": preset.data.shuffle_buffer, "roles": roles,
                   "seed": cfg.seed, "fixed_roles": True}
    train = ShardStream(data, per_rank, rank=ctx.rank, world_size=ctx.world_size,
                        num_workers=preset.data.num_workers, **stream_args)  # type: ignore[arg-type]
    require_full_batch(train, cfg.batch_size, "biaser.batch_size", ctx)
    train_cache = ShardStream(data, max(1, CACHE_FORECASTS_PER_CHUNK // cfg.algorithm1.k1),
                              shuffle=False, drop_last=False, **stream_args)  # type: ignore[arg-type]
    val_stream = ShardStream(val_data, per_rank, preset.data.shuffle_buffer,
                             RoleAssignment.STORED, cfg.seed, shuffle=False, drop_last=False)
    val = DeviceBatches(val_stream, ctx.device, cfg.val_max_batches)

    generator = seeded_setup(cfg.seed, preset.torch_threads, ctx.rank)
    biaser = WomdBiasedEncoder(preset.model, cfg.condition_on_ego_plan).to(ctx.device)
    if ctx.is_main:
        count = sum(p.numel() for p in biaser.parameters())
        print(f"biased encoder parameters: {count:,}", file=sys.stderr, flush=True)
    adapter = WomdAdapter(cvae, wrap_ddp(biaser, ctx), cost, ctx.device)
    train_costs, val_costs = cached_costs(adapter, train_cache, val, cfg, cost, checksum,
                                          ctx.device, out / K1_CACHE_NAME, ctx, progress)
    alg = algorithm1_config(cfg)

    def train_batches(epoch: int, gen: torch.Generator) -> Iterator[IndexedBatch]:
        return (b.to(ctx.device) for b in stream_batches(train, epoch))

    task = Algorithm1Task(
        adapter, alg, {"biaser": biaser},
        make_optimizer=lambda: torch.optim.AdamW(biaser.parameters(), lr=cfg.lr,
                                                 weight_decay=cfg.weight_decay),
        train_batches=train_batches, num_batches=train.steps_per_epoch(), val_batches=val,
        train_costs=train_costs, val_costs=val_costs, val_seed=cfg.seed + VAL_SEED_OFFSET)
    metric = "val_" + cfg.algorithm1.selection.metric
    trainer_cfg = trainer_config(cfg, out, metric, ("biaser.epochs", f"{RUN_FIELDS}.world_size"),
                                 progress, ctx, train)
    resolved = biaser_resolved_config(preset, cost, cvae_config, cvae_path, checksum, data,
                                      val_data, ctx.world_size)
    quiet = None if ctx.is_main else (lambda message: None)  # rank 0 alone logs
    return Trainer(trainer_cfg, task, resolved, generator, log=quiet).fit(resume=resume)
