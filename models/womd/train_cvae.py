"""Phase 1 on WOMD shards: the CVAE on the ELBO (`rap train cvae --preset womd-...`).

Runs on the generic :class:`models.training.trainer.Trainer` (checkpoints with everything for
an exact ``--resume``, the step count continued, metrics JSONL/CSV and console, best.pt by
validation minFDE, a clear stop on a non-finite loss keeping the last good checkpoint). What
this module adds: the streaming shard data (split by rank and worker, random role swap in
training only), AdamW, bf16 autocast on CUDA only, the device chosen automatically, and
DistributedDataParallel under `torchrun` (gradients averaged over ranks; rank 0 writes).
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from models.cost import TTCCostConfig
from models.evaluation import compute_fde, compute_min_fde
from models.latent.energy import energy_score
from models.latent.gaussian import sample_diag_gaussian
from models.latent.mixture import GaussianMixture, draw
from models.training.checkpoint import LAST_NAME, CheckpointError
from models.training.config_io import to_jsonable
from models.training.distributed import (
    DistContext,
    all_ranks_finite,
    all_reduce_sum,
    setup_distributed,
)
from models.training.trainer import (
    LRSchedule,
    Selection,
    Trainer,
    TrainerConfig,
    TrainResult,
    seeded_setup,
)
from models.womd.config import FAMILY, CVAESelection, ReconForm, WomdPreset
from models.womd.cvae import WomdCVAE, format_part_sizes
from models.womd.features import row_future
from models.womd.scene_cost import womd_cost_config
from preprocess.data.loader import PREDICTED_ROW, RoleAssignment, TorchSampleBatch
from preprocess.data.stream import IndexedBatch, ShardStream, stream_batches

CVAE_PHASE = "cvae"
VAL_SEED_OFFSET = 1_000_003
RUN_FIELDS = "run"
"""Resolved-config section of paths and process counts, allowed to differ on resume."""

DataArg = str | Path | Sequence[str | Path]


def autocast_context(device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """bf16 autocast on CUDA; nothing on the CPU (bf16 matmuls there are slow and lossy)."""
    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def _paths(data: DataArg) -> list[str]:
    items = [data] if isinstance(data, (str, Path)) else list(data)
    return [str(Path(p).resolve()) for p in items]  # compared on --resume: other data refused


def cvae_resolved_config(preset: WomdPreset, cost: TTCCostConfig, train_data: DataArg,
                         val_data: DataArg, world_size: int) -> dict[str, Any]:
    """Return the config saved beside CVAE checkpoints (compared on resume and on reuse)."""
    cfg = to_jsonable(preset)
    return {"family": FAMILY, "phase": CVAE_PHASE, "name": cfg["name"], "model": cfg["model"],
            "data": cfg["data"], "cvae": cfg["cvae"], "cost": cost.to_dict(),
            "torch_threads": cfg["torch_threads"],
            RUN_FIELDS: {"train_data": _paths(train_data), "val_data": _paths(val_data),
                         "world_size": world_size}}


def rank_batch_size(batch_size: int, ctx: DistContext, field: str) -> int:
    """Per-rank batch of a global batch.

    Raises:
        OptionError: the global batch does not split evenly over the ranks (more ranks than
            samples included); the CLI words it as one line per rank, exit 2.
    """
    from models.registry import OptionError

    if batch_size % ctx.world_size:
        raise OptionError("--preset", f"{field} {batch_size} does not split over "
                          f"{ctx.world_size} processes; choose a multiple of the process "
                          "count (torchrun --nproc-per-node)")
    return batch_size // ctx.world_size


def require_full_batch(stream: ShardStream, batch_size: int, field: str,
                       ctx: DistContext) -> None:
    """Refuse training data too small for one optimiser step per epoch (batches drop the rest).

    Raises:
        OptionError: of ``--data`` (one line, exit code 2), with its sample count and the
            batch option.
    """
    if stream.steps_per_epoch() > 0:
        return
    from models.registry import OptionError

    ranks = f" over {ctx.world_size} processes" if ctx.world_size > 1 else ""
    raise OptionError(
        "--data",
        f"{stream.num_samples} training samples make no full batch of {field} "
        f"{batch_size}{ranks}, so an epoch would take no step; give more data or a smaller "
        f"{field}")


def check_out_dir(out_dir: Path, resume: bool) -> None:
    """Refuse early (before any cache or file is written) what the trainer would refuse.

    Raises:
        CheckpointError: ``--out`` holds a checkpoint and ``resume`` is False, or ``resume``
            is True and it holds none.
    """
    last = out_dir / LAST_NAME
    if last.exists() and not resume:
        raise CheckpointError(f"{last}: a checkpoint already exists; pass --resume to continue "
                              "it or choose another --out directory")
    if resume and not last.is_file():
        raise CheckpointError(f"{last}: checkpoint not found, nothing to --resume")


class NoiseScale(nn.Module):
    """The learned log noise scale (metres) of the "learned-noise" reconstruction term."""

    def __init__(self, init_m: float) -> None:
        super().__init__()
        self.log_sigma = nn.Parameter(torch.tensor(math.log(init_m)))


class ElboLoss(nn.Module):
    """The CVAE's negative ELBO as a ``forward`` (what DistributedDataParallel wraps)."""

    def __init__(self, cvae: WomdCVAE, kl_weight: float, free_bits: float,
                 noise: NoiseScale | None = None, energy_weight: float = 0.0,
                 energy_samples: int = 8, lane_choice_weight: float = 1.0) -> None:
        super().__init__()
        self.cvae = cvae
        self.lane_choice_weight = lane_choice_weight
        self.kl_weight = kl_weight
        self.free_bits = free_bits
        self.noise = noise
        self.energy_weight = energy_weight
        self.energy_samples = energy_samples

    def forward(self, batch: TorchSampleBatch, generator: torch.Generator | None
                ) -> tuple[Tensor, dict[str, Tensor]]:
        """Loss and detached parts of one batch (see :meth:`WomdCVAE.elbo_loss`)."""
        log_noise = None if self.noise is None else self.noise.log_sigma
        return self.cvae.elbo_loss(batch, self.kl_weight, self.free_bits, generator, log_noise,
                                   self.energy_weight, self.energy_samples,
                                   self.lane_choice_weight)


def wrap_ddp(module: nn.Module, ctx: DistContext) -> nn.Module:
    """DistributedDataParallel around ``module`` when distributed, else ``module`` itself."""
    if not ctx.distributed:
        return module
    from torch.nn.parallel import DistributedDataParallel

    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return DistributedDataParallel(module, device_ids=ids)


def mean_over_ranks(metrics: dict[str, float], ctx: DistContext) -> dict[str, float]:
    """Average scalar metrics over the ranks (identity in one process)."""
    if not ctx.distributed:
        return metrics
    keys = sorted(metrics)
    summed = all_reduce_sum(torch.tensor([metrics[k] for k in keys], dtype=torch.float64), ctx)
    return {k: float(v) / ctx.world_size for k, v in zip(keys, summed.tolist(), strict=True)}


@torch.no_grad()
def forecast_metrics(cvae: WomdCVAE, batches: Iterator[IndexedBatch], n_samples: int,
                     generator: torch.Generator, device: torch.device,
                     max_batches: int | None, ctx: DistContext) -> dict[str, float]:
    """minFDE(n), FDE(1) and energy scores of unbiased samples over agents with a valid final step.

    The energy scores (``energy_score`` over whole trajectories, ``energy_score_final`` on
    final positions; `models.latent.energy`, a proper scoring rule) are of the same n
    samples against the one recorded future; a whole trajectory counts only for agents
    whose 80 future steps are all valid. Agents whose last future step is invalid are left
    out (as WOMD's official metrics do) and counted in ``excluded``. Sums are added over
    ranks.
    """
    # min_fde, fde, counted, excluded, es_final, es_traj, counted_traj
    sums = torch.zeros(7, dtype=torch.float64)
    for i, indexed in enumerate(batches):
        if max_batches is not None and i >= max_batches:
            break
        batch = indexed.batch.to(device)
        encoding = cvae.encode(batch)
        prior = cvae.prior(encoding)
        z = (draw(prior, n_samples, generator) if isinstance(prior, GaussianMixture)
             else sample_diag_gaussian(prior[0], prior[1], n_samples, generator))
        samples = cvae.decode(encoding, z)
        future, valid = row_future(batch, PREDICTED_ROW)
        keep = valid[:, -1]
        if bool(keep.any()):
            kept = samples[keep].float()
            sums[0] += float(compute_min_fde(kept, future[keep]).sum())
            sums[1] += float(compute_fde(kept, future[keep]).sum())
            sums[4] += float(energy_score(kept[:, :, -1:], future[keep][:, -1:]).sum())
        whole = valid.all(-1)
        if bool(whole.any()):
            sums[5] += float(energy_score(samples[whole].float(), future[whole]).sum())
        sums[2] += float(keep.sum())
        sums[3] += float((~keep).sum())
        sums[6] += float(whole.sum())
    sums = all_reduce_sum(sums, ctx)
    count = max(float(sums[2]), 1.0)
    return {f"min_fde_{n_samples}": float(sums[0]) / count, "fde_1": float(sums[1]) / count,
            "energy_score_final": float(sums[4]) / count,
            "energy_score": float(sums[5]) / max(float(sums[6]), 1.0),
            "agents": float(sums[2]), "excluded": float(sums[3])}


class WomdCVAETask:
    """:class:`models.training.trainer.TrainTask` of the ELBO on streamed shards."""

    def __init__(self, preset: WomdPreset, train: ShardStream, val: ShardStream,
                 ctx: DistContext) -> None:
        cfg = preset.cvae
        self.preset = preset
        self.train = train
        self.val = val
        self.ctx = ctx
        self.cvae = WomdCVAE(preset.model).to(ctx.device)
        self.modules: dict[str, nn.Module] = {"cvae": self.cvae}
        self.noise: NoiseScale | None = None
        if ReconForm(cfg.recon) is ReconForm.LEARNED_NOISE:
            self.noise = NoiseScale(cfg.noise_init_m).to(ctx.device)
            self.modules["recon_noise"] = self.noise
        self.loss = wrap_ddp(ElboLoss(self.cvae, cfg.kl_weight, cfg.free_bits, self.noise,
                                      cfg.energy_weight, cfg.energy_samples,
                                      cfg.lane_choice_weight), ctx)
        self._steps = train.steps_per_epoch()  # read per step by the lr schedule: cached

    def make_optimizer(self) -> torch.optim.Optimizer:
        """AdamW over the CVAE's parameters (and the learned noise scale, not decayed)."""
        cfg = self.preset.cvae
        groups: list[dict[str, Any]] = [{"params": list(self.cvae.parameters())}]
        if self.noise is not None:
            groups.append({"params": list(self.noise.parameters()), "weight_decay": 0.0})
        return torch.optim.AdamW(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)

    def num_batches(self) -> int:
        """Optimiser steps per epoch (equal on every rank; that of the current epoch)."""
        return self._steps

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[IndexedBatch]:
        """Stream this rank's batches of the epoch (order, role swaps: seed and epoch)."""
        self.train.set_epoch(epoch)
        self._steps = self.train.steps_per_epoch()
        return stream_batches(self.train, epoch, self._steps)

    def train_step(self, indexed: IndexedBatch, epoch: int, generator: torch.Generator
                   ) -> tuple[Tensor, dict[str, float]]:
        """Negative ELBO of one batch (this rank's share of the global batch)."""
        batch = indexed.batch.to(self.ctx.device)
        with autocast_context(self.ctx.device):
            loss, parts = self.loss(batch, generator)
        metrics = {"loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}}
        return loss, mean_over_ranks(metrics, self.ctx)

    def validate(self, epoch: int) -> dict[str, float]:
        """minFDE(K), FDE(1) of K unbiased samples on the validation shards (fixed noise)."""
        cfg = self.preset.cvae
        generator = torch.Generator().manual_seed(cfg.seed + VAL_SEED_OFFSET + self.ctx.rank)
        self.val.set_epoch(0)
        return forecast_metrics(self.cvae, iter(self.val), cfg.val_samples, generator,
                                self.ctx.device, cfg.val_max_batches, self.ctx)


def make_streams(preset: WomdPreset, batch_size: int, seed: int, train_data: DataArg,
                 val_data: DataArg, ctx: DistContext) -> tuple[ShardStream, ShardStream]:
    """Training stream (shuffled, random roles if configured) and validation stream.

    Raises:
        DataSourceError, SchemaVersionError: bad data folders (named), before anything is
            written.
    """
    data = preset.data
    roles = RoleAssignment.RANDOM if data.random_roles else RoleAssignment.STORED
    train = ShardStream(train_data, batch_size, data.shuffle_buffer, roles, seed, ctx.rank,
                        ctx.world_size, data.num_workers, shuffle=True, drop_last=True)
    val = ShardStream(val_data, batch_size, data.shuffle_buffer, RoleAssignment.STORED, seed,
                      ctx.rank, ctx.world_size, 0, shuffle=False, drop_last=False)
    return train, val


def trainer_config(preset_section: Any, out_dir: Path, metric: str, resumable: tuple[str, ...],
                   progress: bool, ctx: DistContext, train: ShardStream | None = None
                   ) -> TrainerConfig:
    """Build the generic loop's settings shared by both WOMD phases.

    ``train``, the training stream, gives the samples every epoch leaves out (metrics rows).
    """
    return TrainerConfig(
        out_dir=out_dir, epochs=preset_section.epochs, seed=preset_section.seed,
        selection_metric=metric, selection=Selection.MIN, resumable_fields=resumable,
        progress=progress and ctx.is_main, grad_clip_norm=preset_section.grad_clip_norm,
        lr_schedule=LRSchedule(preset_section.lr_schedule),
        lr_min_factor=preset_section.lr_min_factor, stop_on_nonfinite_loss=True,
        loss_is_finite=lambda loss: all_ranks_finite(loss, ctx),
        write_outputs=ctx.is_main, record_steps=True, dist=ctx,
        skipped_samples=None if train is None else train.skipped_samples,
    )


def train_womd_cvae(
    preset: WomdPreset,
    data: DataArg,
    val_data: DataArg,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    device: str | torch.device | None = None,
) -> TrainResult:
    """Train the WOMD CVAE; writes last.pt, best.pt (by ``cvae.selection``), config, metrics.

    Args:
        preset: resolved WOMD preset.
        data: training shard folder(s) or files.
        val_data: validation shard folder(s) or files.
        out_dir: output folder (refused if it holds a checkpoint and ``resume`` is False).
        resume: continue ``out_dir/last.pt`` (same config; ``cvae.epochs`` may grow).
        progress: progress bars (rank 0 only).
        device: force a device (default: CUDA when available, else the CPU).
    """
    check_out_dir(Path(out_dir), resume)
    ctx = setup_distributed(device)
    cfg = preset.cvae
    cost = womd_cost_config(preset.cost)
    train, val = make_streams(preset, rank_batch_size(cfg.batch_size, ctx, "cvae.batch_size"),
                              cfg.seed, data, val_data, ctx)
    require_full_batch(train, cfg.batch_size, "cvae.batch_size", ctx)
    generator = seeded_setup(cfg.seed, preset.torch_threads, ctx.rank)
    task = WomdCVAETask(preset, train, val, ctx)
    if ctx.is_main:
        print(f"CVAE {format_part_sizes(task.cvae.part_sizes())}", file=sys.stderr, flush=True)
    metric = CVAESelection(cfg.selection).metric(cfg.val_samples)
    trainer_cfg = trainer_config(cfg, Path(out_dir), f"val_{metric}",
                                 ("cvae.epochs", f"{RUN_FIELDS}.world_size"), progress, ctx,
                                 train)
    resolved = cvae_resolved_config(preset, cost, data, val_data, ctx.world_size)
    quiet = None if ctx.is_main else (lambda message: None)  # rank 0 alone logs
    return Trainer(trainer_cfg, task, resolved, generator, log=quiet).fit(resume=resume)
