"""Phase 1 of the didactic pipeline: train the CVAE on the ELBO (``rap train cvae``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from models.didactic.checkpoints import with_todays_defaults
from models.didactic.config import DidacticPreset
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TrajectoryData, head, load_splits, shuffled_batches
from models.evaluation import compute_fde, compute_min_fde
from models.training.config_io import to_jsonable
from models.training.trainer import (
    Selection,
    Trainer,
    TrainerConfig,
    TrainResult,
    seeded_setup,
)

CVAE_PHASE = "cvae"
VAL_SEED_OFFSET = 1_000_003  # validation noise: the same every epoch, apart from training's


def cvae_resolved_config(preset: DidacticPreset) -> dict[str, Any]:
    """Return the config saved beside CVAE checkpoints (and compared on resume / reuse)."""
    cfg = to_jsonable(preset)
    return {"phase": CVAE_PHASE, "name": cfg["name"], "data": cfg["data"],
            "model": cfg["model"], "cvae": cfg["cvae"], "torch_threads": cfg["torch_threads"]}


class CVAETask:
    """:class:`models.training.trainer.TrainTask` of the ELBO training."""

    def __init__(self, preset: DidacticPreset, train: TrajectoryData, val: TrajectoryData) -> None:
        self.preset = preset
        self.train = train
        self.val = val
        self.cvae = DidacticCVAE(preset.model)
        self.modules: dict[str, nn.Module] = {"cvae": self.cvae}

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Adam over the CVAE's parameters."""
        return torch.optim.Adam(self.cvae.parameters(), lr=self.preset.cvae.lr)

    def num_batches(self) -> int:
        """Batches per epoch."""
        return -(-len(self.train) // self.preset.cvae.batch_size)

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[Tensor]:
        """Shuffled index batches."""
        return shuffled_batches(len(self.train), self.preset.cvae.batch_size, generator)

    def train_step(
        self, batch: Tensor, epoch: int, generator: torch.Generator
    ) -> tuple[Tensor, dict[str, float]]:
        """Negative ELBO of one batch."""
        cfg = self.preset.cvae
        loss, parts = self.cvae.elbo_loss(self.train.agent_past[batch],
                                          self.train.agent_future[batch], cfg.kl_weight,
                                          cfg.free_bits, generator,
                                          energy_weight=cfg.energy_weight,
                                          energy_samples=cfg.energy_samples)
        return loss, {"loss": float(loss.detach()), **{k: float(v) for k, v in parts.items()}}

    def validate(self, epoch: int) -> dict[str, float]:
        """minFDE(K) and FDE of K unbiased samples on the validation set (fixed noise)."""
        cfg = self.preset.cvae
        generator = torch.Generator().manual_seed(cfg.seed + VAL_SEED_OFFSET)
        min_fde: list[Tensor] = []
        fde: list[Tensor] = []
        for start in range(0, len(self.val), 1024):
            sl = slice(start, start + 1024)
            context = self.cvae.encode_context(self.val.agent_past[sl])
            samples = self.cvae.sample_prior(context, cfg.val_samples, generator)
            min_fde.append(compute_min_fde(samples, self.val.agent_future[sl]))
            fde.append(compute_fde(samples, self.val.agent_future[sl]))
        return {f"min_fde_{cfg.val_samples}": float(torch.cat(min_fde).mean()),
                "fde_1": float(torch.cat(fde).mean())}


def train_cvae(
    preset: DidacticPreset,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    data: tuple[TrajectoryData, TrajectoryData] | None = None,
) -> TrainResult:
    """Train the didactic CVAE; writes ``last.pt``, ``best.pt`` (by minFDE), config, metrics.

    Args:
        preset: resolved preset.
        out_dir: output folder.
        resume: continue ``out_dir/last.pt`` (config must match; ``cvae.epochs`` may grow).
        progress: progress bars.
        data: (train, val) to use instead of loading the simulator's cached splits.
    """
    train, val = data if data is not None else load_splits(preset.data)
    train, val = head(train, preset.data.train_size), head(val, preset.data.val_size)
    generator = seeded_setup(preset.cvae.seed, preset.torch_threads)
    task = CVAETask(preset, train, val)
    trainer_cfg = TrainerConfig(
        out_dir=out_dir, epochs=preset.cvae.epochs, seed=preset.cvae.seed,
        selection_metric=f"val_min_fde_{preset.cvae.val_samples}", selection=Selection.MIN,
        resumable_fields=("cvae.epochs",), progress=progress,
        saved_config_defaults=with_todays_defaults,
        lr_schedule=preset.cvae.lr_schedule, lr_min_factor=preset.cvae.lr_min_factor,
    )
    trainer = Trainer(trainer_cfg, task, cvae_resolved_config(preset), generator)
    return trainer.fit(resume=resume)
