"""Phase 2: train the risk-biased encoder by Algorithm 1 with the CVAE frozen.

The algorithm itself (sigma sampling, the cached sorted K1 costs, the K2 biased samples, the
loss alpha rho(r_hat - r) + beta KL with its penalty schedule, the validation risk error) is
:mod:`models.algorithm1`, shared with every family; this module wires the didactic data,
networks (:mod:`models.didactic.adapter`) and preset into it. The K1 cache is saved beside
the checkpoints (``k1_costs.pt``) so that a resumed run does not rebuild it. The best
checkpoint is chosen by a validation risk error (``biaser.selection``), never by minFDE,
which this phase cannot change for the unbiased model.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import torch

from models.algorithm1 import (
    Algorithm1Config,
    Algorithm1Task,
    load_or_build_cache,
    module_checksum,
)
from models.cost import TTCCostConfig
from models.didactic.adapter import DidacticAdapter, SceneBatch, chunks, sorted_unbiased_costs
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.checkpoints import load_cvae, with_todays_defaults
from models.didactic.config import BiaserTrainConfig, DidacticPreset
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import (
    TrajectoryData,
    head,
    load_split,
    load_splits,
    shuffled_batches,
)
from models.training.config_io import to_jsonable
from models.training.trainer import (
    Selection,
    Trainer,
    TrainerConfig,
    TrainResult,
    seeded_setup,
)

BIASER_PHASE = "biaser"
CACHE_SEED_OFFSET = 7_919
VAL_SEED_OFFSET = 1_000_003
VAL_BATCH = 1024
K1_CACHE_NAME = "k1_costs.pt"
K1_CACHE_FORMAT = 2


def cost_config_of(preset: DidacticPreset) -> TTCCostConfig:
    """Return the preset's TTC cost parameters (validated when the preset was built)."""
    return preset.cost


def algorithm1_config_of(cfg: BiaserTrainConfig) -> Algorithm1Config:
    """Return the family-independent Algorithm 1 settings of a didactic biaser config."""
    return cfg.algorithm1


def biaser_resolved_config(preset: DidacticPreset, cvae_config: dict[str, Any],
                           cvae_path: Path) -> dict[str, Any]:
    """Return the config saved beside biaser checkpoints; includes the frozen CVAE's own config."""
    cfg = to_jsonable(preset)
    return {"phase": BIASER_PHASE, "name": cfg["name"], "data": cfg["data"],
            "model": cfg["model"], "biaser": cfg["biaser"],
            "cost": cost_config_of(preset).to_dict(), "torch_threads": cfg["torch_threads"],
            "cvae_checkpoint": str(cvae_path), "cvae_config": cvae_config}


class BiaserTask(Algorithm1Task[SceneBatch, Any]):
    """Algorithm 1 (:class:`models.algorithm1.Algorithm1Task`) on the didactic data."""

    def __init__(self, preset: DidacticPreset, cvae: DidacticCVAE, train: TrajectoryData,
                 val: TrajectoryData, progress: bool = True,
                 cache_file: Path | None = None) -> None:
        cfg = preset.biaser
        self.preset = preset
        self.cvae = cvae
        self.train = train
        self.val = val
        self.cost_config = cost_config_of(preset)
        self.biaser = BiasedEncoder(preset.model, residual=cfg.residual,
                                    sigma_gate=cfg.sigma_gate)
        config = algorithm1_config_of(cfg)
        train_costs, val_costs = self._cached_costs(config, cache_file, progress)
        super().__init__(
            DidacticAdapter(cvae, self.biaser, self.cost_config), config,
            modules={"biaser": self.biaser},
            make_optimizer=lambda: torch.optim.Adam(self.biaser.parameters(), lr=cfg.lr),
            train_batches=self._train_batches, num_batches=-(-len(train) // cfg.batch_size),
            val_batches=list(chunks(val, VAL_BATCH)), train_costs=train_costs,
            val_costs=val_costs, val_seed=cfg.seed + VAL_SEED_OFFSET)

    def _train_batches(self, epoch: int, generator: torch.Generator):  # noqa: ANN202
        for index in shuffled_batches(len(self.train), self.preset.biaser.batch_size,
                                      generator):
            yield SceneBatch.take(self.train, index)

    def _cached_costs(self, config: Algorithm1Config, cache_file: Path | None,
                      progress: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """K1 sorted unbiased costs of train and val; reused from ``cache_file`` if it matches.

        The file is keyed by the CVAE's weights (a checksum), K1, the seed and the sizes, so
        a resumed run does not redo the most expensive step and never reuses a stale cache.
        """
        cfg = self.preset.biaser
        sampling = config.latent_sampling
        key = {"format": K1_CACHE_FORMAT, "k1": config.k1, "seed": cfg.seed,
               "sampling": sampling.value, "n_train": len(self.train), "n_val": len(self.val),
               "cost": self.cost_config.to_dict(), "cvae_checksum": module_checksum(self.cvae),
               "data_checksum": float(self.train.agent_past.double().sum()
                                      + self.val.agent_past.double().sum())}

        def build() -> dict[str, torch.Tensor]:
            gen = torch.Generator().manual_seed(cfg.seed + CACHE_SEED_OFFSET)
            return {name: sorted_unbiased_costs(self.cvae, data, config.k1, self.cost_config,
                                                gen, progress=progress,
                                                desc=f"K1 costs ({name})", sampling=sampling)
                    for name, data in (("train", self.train), ("val", self.val))}

        tensors = load_or_build_cache(cache_file, key, build)
        return tensors["train"], tensors["val"]


def train_biaser(
    preset: DidacticPreset,
    cvae_dir: Path,
    out_dir: Path,
    resume: bool = False,
    progress: bool = True,
    data: tuple[TrajectoryData, TrajectoryData] | None = None,
) -> TrainResult:
    """Train the biased encoder on a frozen CVAE (best.pt of ``cvae_dir``).

    Args:
        preset: resolved preset (its ``model`` must equal the CVAE's).
        cvae_dir: folder of ``rap train cvae``.
        out_dir: output folder.
        resume: continue ``out_dir/last.pt`` (config must match; ``biaser.epochs`` may grow).
        progress: progress bars.
        data: (train, val) to use instead of the simulator's cached splits; with
            ``biaser.val_split`` "test" the selection scenes still come from the simulator's
            test split.
    """
    cvae, cvae_config, cvae_path = load_cvae(cvae_dir, expect_model=preset.model)
    train, val = data if data is not None else load_splits(preset.data)
    train = head(head(train, preset.data.train_size), preset.biaser.train_size)
    if preset.biaser.val_split != "val":  # the simulator's own split, also when data is given
        val = load_split(preset.data, preset.biaser.val_split, preset.biaser.val_size)
    else:
        val = head(head(val, preset.data.val_size), preset.biaser.val_size)
    generator = seeded_setup(preset.biaser.seed, preset.torch_threads)
    print(f"caching K1={preset.biaser.algorithm1.k1} unbiased costs for {len(train)} + "
          f"{len(val)} scenes",
          file=sys.stderr, flush=True)
    task = BiaserTask(preset, cvae, train, val, progress=progress,
                      cache_file=out_dir / K1_CACHE_NAME)
    trainer_cfg = TrainerConfig(
        out_dir=out_dir, epochs=preset.biaser.epochs, seed=preset.biaser.seed,
        selection_metric="val_" + preset.biaser.algorithm1.selection.metric,
        selection=Selection.MIN,
        resumable_fields=("biaser.epochs", "cvae_checkpoint"), progress=progress,
        saved_config_defaults=with_todays_defaults,
        lr_schedule=preset.biaser.lr_schedule,
        lr_min_factor=preset.biaser.lr_min_factor,
    )
    resolved = biaser_resolved_config(preset, cvae_config, cvae_path)
    return Trainer(trainer_cfg, task, resolved, generator).fit(resume=resume)
