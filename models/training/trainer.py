"""A generic trainer: seeded setup -> fit -> validate, with checkpoints, resume and a log.

A model plugs in through :class:`TrainTask`; the trainer owns the loop, the random state,
the optimiser's state, ``last.pt``/``best.pt`` (each with the resolved config),
``config.json``, ``metrics.jsonl``/``metrics.csv`` and the progress bar. All randomness of a
task must come from the ``generator`` it is handed, so that a resumed run continues exactly
as an uninterrupted one would.

Under DistributedDataParallel every rank draws from its own stream (:func:`rank_seed`: rank 0
keeps the seed, so one process is unchanged), as one process drawing the whole global batch
would; the checkpoints hold every rank's generator state, so each rank resumes its own.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor, nn

from models.training.checkpoint import (
    BEST_NAME,
    CONFIG_NAME,
    LAST_NAME,
    CheckpointError,
    check_config,
    load_checkpoint,
    save_checkpoint,
)
from models.training.config_io import to_jsonable
from models.training.distributed import DistContext, all_gather_tensor
from models.training.metrics_log import MetricsLog
from rapio.atomic import atomic_write_json
from rapio.progress import progress_bar


class NonFiniteLossError(RuntimeError):
    """A training loss became NaN or infinite; the run stopped, ``last.pt`` is the last good one."""


class Selection(str, Enum):
    """How the validation metric picks ``best.pt``."""

    MIN = "min"
    MIN_ABS = "min_abs"

    def score(self, value: float) -> float:
        """Lower is better."""
        if self is Selection.MIN:
            return value
        elif self is Selection.MIN_ABS:
            return abs(value)
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"unknown selection {self!r}")


class LRSchedule(str, Enum):
    """Learning-rate schedule applied by :class:`Trainer` on top of the optimiser's lr."""

    CONSTANT = "constant"
    COSINE = "cosine"

    def factor(self, progress: float, min_factor: float) -> float:
        """Multiplier of the base lr at ``progress`` in [0, 1] of the whole run.

        Args:
            progress: optimiser steps done / total steps of the run.
            min_factor: the cosine's final multiplier (ignored by ``constant``).
        """
        if self is LRSchedule.CONSTANT:
            return 1.0
        elif self is LRSchedule.COSINE:
            return min_factor + (1.0 - min_factor) * 0.5 * (1.0 + math.cos(math.pi * progress))
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"unknown lr schedule {self!r}")


class TrainTask(Protocol):
    """What a model provides to :class:`Trainer`."""

    modules: dict[str, nn.Module]
    """Modules whose state is checkpointed (trainable and frozen alike)."""

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Build the optimiser over the trainable parameters."""
        ...

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[Any]:
        """Training batches of one epoch (shuffled with ``generator``)."""
        ...

    def num_batches(self) -> int:
        """Return the number of batches per epoch (for the progress bar)."""
        ...

    def train_step(
        self, batch: Any, epoch: int, generator: torch.Generator
    ) -> tuple[Tensor, dict[str, float]]:
        """Scalar loss to minimise and detached metrics of one batch."""
        ...

    def validate(self, epoch: int) -> dict[str, float]:
        """Compute validation metrics after an epoch (seeded internally, same noise every epoch)."""
        ...


@dataclass(frozen=True)
class TrainerConfig:
    """Loop settings.

    Attributes:
        out_dir: where checkpoints, config and metrics go.
        epochs: total epochs (a resumed run continues up to this number).
        seed: seeds parameter initialisation (via :func:`seeded_setup`) and the loop.
        selection_metric: key of :meth:`TrainTask.validate` that picks ``best.pt``.
        selection: how that metric is scored.
        resumable_fields: dotted config fields allowed to differ on resume.
        progress: show a progress bar per epoch (`rapio.progress`).
        grad_clip_norm: clip the gradient norm (None = no clipping).
        lr_schedule: "constant" (the optimiser's lr throughout) or "cosine": per optimiser
            step, lr = base * (f + (1 - f) (1 + cos(pi p)) / 2) with p = steps done / (epochs x
            batches per epoch) and f = ``lr_min_factor``. The lr is a function of the step
            number only, so a resumed run continues the same schedule; extending a run
            (more ``epochs``) stretches what is left of it.
        lr_min_factor: final lr of the cosine as a fraction of the base lr, in [0, 1].
        saved_config_defaults: applied to a checkpoint's saved config before it is compared
            on resume (e.g. filling fields added since with today's defaults); None = as is.
        stop_on_nonfinite_loss: raise :class:`NonFiniteLossError` (before the optimiser
            step, so ``last.pt`` of the previous epoch stays the last good checkpoint) when a
            loss is not finite, instead of training on.
        loss_is_finite: the test used for that (default: this process's loss is finite);
            under DistributedDataParallel pass one that agrees over all ranks, so that every
            rank stops at the same step and none waits forever in a collective.
        write_outputs: write checkpoints, config and metrics (False on the non-main ranks
            of a distributed run, which train and validate but leave the files to rank 0).
        record_steps: add the optimiser-step count (``step``, continued by a resume) to
            every metrics row.
        dist: the process group (default: one process). Distributed, the generator states
            of all ranks are gathered into every checkpoint (a collective each epoch) and
            each rank restores its own on resume.
        skipped_samples: training samples an epoch leaves out (e.g. the remainder of the
            last batches, :meth:`preprocess.data.stream.ShardStream.skipped_samples`); when
            given, every metrics row and epoch line carries it as ``skipped_samples``.
    """

    out_dir: Path
    epochs: int
    seed: int
    selection_metric: str
    selection: Selection = Selection.MIN
    resumable_fields: tuple[str, ...] = ()
    progress: bool = True
    grad_clip_norm: float | None = None
    lr_schedule: LRSchedule = LRSchedule.CONSTANT
    lr_min_factor: float = 0.0
    saved_config_defaults: Callable[[dict[str, Any], str], dict[str, Any]] | None = None
    stop_on_nonfinite_loss: bool = False
    loss_is_finite: Callable[[Tensor], bool] | None = None
    write_outputs: bool = True
    record_steps: bool = False
    dist: DistContext = field(default_factory=DistContext)
    skipped_samples: Callable[[], int] | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs!r}")
        if not isinstance(self.lr_schedule, LRSchedule):
            raise ValueError(f"lr_schedule must be an LRSchedule, got {self.lr_schedule!r}")
        if not 0.0 <= self.lr_min_factor <= 1.0:
            raise ValueError(f"lr_min_factor must lie in [0, 1], got {self.lr_min_factor!r}")


@dataclass
class TrainResult:
    """What :meth:`Trainer.fit` returns."""

    best_epoch: int
    best_value: float
    epochs_run: int
    history: list[dict[str, Any]] = field(default_factory=list)


def rank_seed(seed: int, rank: int, *extra: int) -> int:
    """Return the seed of a rank's loop generator.

    ``seed`` itself on rank 0 (without ``extra``), else a seed derived from
    ``(seed, rank, *extra)`` by numpy's SeedSequence: every rank has a stream of its own, and
    one process keeps the stream it always had.
    """
    if rank < 0:
        raise ValueError(f"rank must be >= 0, got {rank!r}")
    if rank == 0 and not extra:
        return seed
    entropy = [seed % 2**64, rank, *(int(e) % 2**64 for e in extra)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint64)[0] >> 1)


def seeded_setup(seed: int, threads: int | None = None, rank: int = 0) -> torch.Generator:
    """Seed torch's global RNG and return this rank's loop generator.

    Args:
        seed: the run's seed.
        threads: torch's intra-op threads (None: unchanged).
        rank: the process's rank. The global RNG (parameter initialisation) gets ``seed`` on
            every rank, so all ranks build the same modules; the loop generator gets
            :func:`rank_seed` ``(seed, rank)``, so the ranks draw different noise, sigmas and
            latents for their shares of a global batch.
    """
    if threads is not None:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(rank_seed(seed, rank))


class Trainer:
    """Runs a :class:`TrainTask` for ``config.epochs`` epochs with checkpoints and a log."""

    def __init__(
        self,
        config: TrainerConfig,
        task: TrainTask,
        resolved_config: dict[str, Any],
        generator: torch.Generator,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self.task = task
        self.resolved_config = resolved_config
        self.generator = generator
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.optimizer = task.make_optimizer()
        self.base_lrs = [float(group["lr"]) for group in self.optimizer.param_groups]
        self.metrics = MetricsLog(config.out_dir)
        self.start_epoch = 0
        self.best_value = math.inf
        self.best_epoch = 0
        self.global_step = 0

    # -- checkpoints ----------------------------------------------------------------------
    def _rank_generators(self) -> list[Tensor] | None:
        """Every rank's generator state (a collective: all ranks call it), None in one process."""
        if not self.config.dist.distributed:
            return None
        return all_gather_tensor(self.generator.get_state(), self.config.dist)

    def _payload(self, epoch: int, row: dict[str, Any],
                 rank_generators: list[Tensor] | None) -> dict[str, Any]:
        return {
            "epoch": epoch,
            "config": self.resolved_config,
            "modules": {name: m.state_dict() for name, m in self.task.modules.items()},
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "best": {"value": self.best_value, "epoch": self.best_epoch},
            "metrics": row,
            "step": self.global_step,
            "rank_generators": rank_generators,
        }

    def _restore(self, path: Path) -> None:
        payload = load_checkpoint(path)
        saved = payload["config"]
        if self.config.saved_config_defaults is not None:
            saved = self.config.saved_config_defaults(saved, str(path))
        check_config(path, saved, self.resolved_config, self.config.resumable_fields)
        for name, module in self.task.modules.items():
            if name not in payload["modules"]:
                raise CheckpointError(f"{path}: no state for module {name!r}")
            module.load_state_dict(payload["modules"][name])
        self.optimizer.load_state_dict(payload["optimizer"])
        self._restore_generator(payload, path)
        torch.set_rng_state(payload["torch_rng"])
        self.start_epoch = int(payload["epoch"])
        self.best_value = float(payload["best"]["value"])
        self.best_epoch = int(payload["best"]["epoch"])
        self.global_step = int(payload.get("step", 0))
        if self.config.write_outputs:
            self.metrics.load(self.start_epoch)
        self.log(f"resumed from {path} after epoch {self.start_epoch}")

    def _restore_generator(self, payload: dict[str, Any], path: Path) -> None:
        rank = self.config.dist.rank
        saved = payload.get("rank_generators")
        if rank == 0:
            self.generator.set_state(payload["generator"])
        elif saved is not None and rank < len(saved):
            self.generator.set_state(saved[rank])
        else:
            # the run had fewer processes: a fresh stream of this rank's own, not rank 0's
            start = int(payload["epoch"])
            self.generator.manual_seed(rank_seed(self.config.seed, rank, start))
            self.log(f"rank {rank}: {path} holds no generator state of this rank; "
                     f"drawing a fresh stream from (seed, rank, epoch {start})")

    # -- loop -----------------------------------------------------------------------------
    def fit(self, resume: bool = False) -> TrainResult:
        """Train, validating and checkpointing after every epoch.

        Args:
            resume: continue from ``out_dir/last.pt`` (its config must match).

        Raises:
            CheckpointError: when resuming without a checkpoint, or when ``out_dir``
                already holds one and ``resume`` is False (nothing is overwritten).
        """
        out = self.config.out_dir
        last = out / LAST_NAME
        if resume:
            self._restore(last)
        elif last.exists():
            raise CheckpointError(
                f"{last}: a checkpoint already exists; pass --resume to continue it "
                "or choose another --out directory"
            )
        writes = self.config.write_outputs
        if writes:
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(out / CONFIG_NAME, to_jsonable(self.resolved_config))
        if not resume and writes:
            self.metrics.load(0)

        for epoch in range(self.start_epoch + 1, self.config.epochs + 1):
            row = self._run_epoch(epoch)
            value = row[self.config.selection_metric]
            score = self.config.selection.score(float(value))
            states = self._rank_generators()
            if score < self.best_value:
                self.best_value, self.best_epoch = score, epoch
                if writes:
                    save_checkpoint(out / BEST_NAME, self._payload(epoch, row, states))
            row["best_epoch"] = self.best_epoch
            if writes:
                self.metrics.append(row)
                save_checkpoint(last, self._payload(epoch, row, states))
            else:
                self.metrics.rows.append(row)
            shown = ", ".join(
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()
            )
            self.log(f"epoch {epoch}/{self.config.epochs}: {shown}")
        return TrainResult(self.best_epoch, self.best_value,
                           self.config.epochs - self.start_epoch, list(self.metrics.rows))

    def _run_epoch(self, epoch: int) -> dict[str, Any]:
        for module in self.task.modules.values():
            module.train()
        sums: dict[str, float] = {}
        n_batches = 0
        start = time.perf_counter()
        bar = progress_bar(self.task.batches(epoch, self.generator),
                           f"epoch {epoch}/{self.config.epochs}", total=self.task.num_batches(),
                           enabled=self.config.progress)
        total_steps = self.config.epochs * max(self.task.num_batches(), 1)
        for step, batch in enumerate(bar):
            if self.config.lr_schedule is not LRSchedule.CONSTANT:
                done = (epoch - 1) * self.task.num_batches() + step
                factor = self.config.lr_schedule.factor(min(done / total_steps, 1.0),
                                                        self.config.lr_min_factor)
                for group, base in zip(self.optimizer.param_groups, self.base_lrs, strict=True):
                    group["lr"] = base * factor
            loss, metrics = self.task.train_step(batch, epoch, self.generator)
            if self.config.stop_on_nonfinite_loss:
                check = self.config.loss_is_finite or (
                    lambda value: bool(torch.isfinite(value.detach()).all()))
                if not check(loss):
                    raise NonFiniteLossError(
                        f"epoch {epoch}, step {self.global_step + 1}: training loss is "
                        f"{float(loss.detach())}; stopped before the update, "
                        f"{self.config.out_dir / LAST_NAME} (if any) is the last good "
                        "checkpoint (resume it with --resume, e.g. with a lower lr)")
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if self.config.grad_clip_norm is not None:
                params = [p for g in self.optimizer.param_groups for p in g["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.config.grad_clip_norm)
            self.optimizer.step()
            self.global_step += 1
            for key, value in metrics.items():
                sums[key] = sums.get(key, 0.0) + float(value)
            n_batches += 1
            if self.config.progress:
                bar.note(f"loss {float(loss.detach()):.4g}")
        train_s = time.perf_counter() - start
        for module in self.task.modules.values():
            module.eval()
        with torch.no_grad():
            val = self.task.validate(epoch)
        row: dict[str, Any] = {"epoch": epoch}
        if self.config.record_steps:
            row["step"] = self.global_step
        row.update({f"train_{k}": v / max(n_batches, 1) for k, v in sums.items()})
        row.update({f"val_{k}": float(v) for k, v in val.items()})
        if self.config.skipped_samples is not None:
            row["skipped_samples"] = int(self.config.skipped_samples())
        row["train_s"] = round(train_s, 3)
        row["val_s"] = round(time.perf_counter() - start - train_s, 3)
        if self.config.selection_metric not in row:
            raise KeyError(
                f"selection metric {self.config.selection_metric!r} not among {sorted(row)}"
            )
        return row
