"""Phase 2: train the risk-biased encoder by Algorithm 1 with the CVAE frozen.

Per step: sigma ~ p(sigma); the reference risk r = CVaR_sigma of K1 unbiased samples (cached
once, sorted, see :mod:`models.didactic.risk_cache`); K2 biased latents from
f_psi(x, sigma, y_robot), decoded by the frozen decoder, r_hat = their mean TTC cost;
loss = alpha rho(r_hat - r) + beta KL(N(mu_b, Sigma_b) || N(mu_x, Sigma_x)), with the penalty
schedule raising alpha / beta after every epoch (alpha + beta fixed). The best checkpoint is
the one with the smallest validation risk |error| (mean over ``biaser.val_sigmas``), not the
smallest minFDE, which this phase cannot change for the unbiased model.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from models.cost import TTCCostConfig
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.checkpoints import load_cvae
from models.didactic.config import DidacticPreset
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TrajectoryData, head, load_splits, shuffled_batches
from models.didactic.gaussian import (
    kl_diag_gaussians,
    sample_diag_gaussian,
    sample_diag_gaussian_rqmc,
)
from models.didactic.risk_cache import cvar_from_sorted, unbiased_sorted_costs
from models.didactic.scene_cost import forecast_costs
from models.evaluation import compute_risk_error
from models.objectives import (
    PenaltySchedule,
    RhoForm,
    SigmaSampler,
    asymmetric_risk_loss,
    sample_sigma,
)
from models.training.config_io import to_jsonable
from models.training.trainer import (
    LRSchedule,
    Selection,
    Trainer,
    TrainerConfig,
    TrainResult,
    seeded_setup,
)

BIASER_PHASE = "biaser"
BIASER_SELECTION_METRICS = {
    "mean_abs_error": "val_risk_abs_error",
    "max_abs_mean_error": "val_risk_max_abs_mean_error",
}
"""``biaser.selection`` -> the validation metric that picks ``best.pt``."""
CACHE_SEED_OFFSET = 7_919
VAL_SEED_OFFSET = 1_000_003
VAL_RISK_SAMPLES = 4
K1_CACHE_NAME = "k1_costs.pt"  # the risk error(4) of Table 3


def cost_config_of(preset: DidacticPreset) -> TTCCostConfig:
    """Build the preset's TTC cost parameters (``cost`` section over the defaults)."""
    try:
        return TTCCostConfig(**preset.cost)  # type: ignore[arg-type]
    except TypeError as exc:
        raise ValueError(f"cost: {exc}") from exc


def biaser_resolved_config(preset: DidacticPreset, cvae_config: dict[str, Any],
                           cvae_path: Path) -> dict[str, Any]:
    """Return the config saved beside biaser checkpoints; includes the frozen CVAE's own config."""
    cfg = to_jsonable(preset)
    return {"phase": BIASER_PHASE, "name": cfg["name"], "data": cfg["data"],
            "model": cfg["model"], "biaser": cfg["biaser"],
            "cost": cost_config_of(preset).to_dict(), "torch_threads": cfg["torch_threads"],
            "cvae_checkpoint": str(cvae_path), "cvae_config": cvae_config}


class BiaserTask:
    """:class:`models.training.trainer.TrainTask` of Algorithm 1."""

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
        self.modules: dict[str, nn.Module] = {"biaser": self.biaser}
        self.schedule = PenaltySchedule(cfg.ratio_start, cfg.ratio_growth, cfg.ratio_max,
                                        cfg.alpha_plus_beta)
        self.train_costs, self.val_costs = self._cached_costs(cache_file, progress)

    def _cached_costs(self, cache_file: Path | None, progress: bool) -> tuple[Tensor, Tensor]:
        """K1 sorted unbiased costs of train and val; reused from ``cache_file`` if it matches.

        The file is keyed by the CVAE's weights (a checksum), K1, the seed and the sizes, so
        a resumed run does not redo the most expensive step and never reuses a stale cache.
        """
        cfg = self.preset.biaser
        rqmc = cfg.latent_sampling == "rqmc"
        key = {"k1": cfg.k1, "seed": cfg.seed, "rqmc": rqmc, "n_train": len(self.train),
               "n_val": len(self.val), "cost": self.cost_config.to_dict(),
               "cvae_checksum": float(sum(p.double().sum() for p in self.cvae.parameters())),
               "data_checksum": float(self.train.agent_past.double().sum()
                                      + self.val.agent_past.double().sum())}
        if cache_file is not None and cache_file.is_file():
            payload = torch.load(cache_file, weights_only=False)
            if payload.get("key") == key:
                print(f"reusing K1 costs from {cache_file}", file=sys.stderr, flush=True)
                return payload["train"], payload["val"]
        cache_gen = torch.Generator().manual_seed(cfg.seed + CACHE_SEED_OFFSET)
        train_costs = unbiased_sorted_costs(self.cvae, self.train, cfg.k1, self.cost_config,
                                            cache_gen, progress=progress,
                                            desc="K1 costs (train)", rqmc=rqmc)
        val_costs = unbiased_sorted_costs(self.cvae, self.val, cfg.k1, self.cost_config,
                                          cache_gen, progress=progress, desc="K1 costs (val)",
                                          rqmc=rqmc)
        if cache_file is not None:
            cache_file.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache_file.with_name(f".{cache_file.name}.tmp")
            torch.save({"key": key, "train": train_costs, "val": val_costs}, tmp)
            os.replace(tmp, cache_file)
        return train_costs, val_costs

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Adam over the biased encoder only (theta, phi frozen)."""
        return torch.optim.Adam(self.biaser.parameters(), lr=self.preset.biaser.lr)

    def num_batches(self) -> int:
        """Batches per epoch."""
        return -(-len(self.train) // self.preset.biaser.batch_size)

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[Tensor]:
        """Shuffled index batches."""
        return shuffled_batches(len(self.train), self.preset.biaser.batch_size, generator)

    def biased_costs(self, data: TrajectoryData, index: Tensor | slice, sigma: Tensor,
                     n_samples: int, generator: torch.Generator,
                     rqmc: bool = False) -> tuple[Tensor, Tensor]:
        """Costs (B, n_samples) of biased forecasts and the KL (B,) to the inferred prior."""
        context = self.cvae.encode_context(data.agent_past[index])
        mu_b, logvar_b = self.biaser(context, sigma, data.robot_future[index])
        draw = sample_diag_gaussian_rqmc if rqmc else sample_diag_gaussian
        z = draw(mu_b, logvar_b, n_samples, generator)
        futures = self.cvae.decode(context, z)
        costs = forecast_costs(data.agent_past[index], futures, data.robot_past[index],
                               data.robot_future[index], self.cost_config)
        kl = kl_diag_gaussians(mu_b, logvar_b, context.prior_mu, context.prior_logvar).sum(-1)
        return costs, kl

    def train_step(
        self, batch: Tensor, epoch: int, generator: torch.Generator
    ) -> tuple[Tensor, dict[str, float]]:
        """Algorithm 1 on one batch; alpha, beta from the schedule after ``epoch - 1`` epochs."""
        cfg = self.preset.biaser
        sigma = sample_sigma((batch.shape[0],), SigmaSampler(cfg.sigma_sampler), generator)
        costs, kl = self.biased_costs(self.train, batch, sigma, cfg.k2, generator,
                                      rqmc=cfg.latent_sampling == "rqmc")
        reference = cvar_from_sorted(self.train_costs[batch], sigma)
        error = costs.mean(-1) - reference
        risk_loss = asymmetric_risk_loss(error, cfg.asymmetry, RhoForm(cfg.rho_form)).mean()
        alpha, beta = self.schedule.alpha(epoch - 1), self.schedule.beta(epoch - 1)
        loss = alpha * risk_loss + beta * kl.mean()
        return loss, {"loss": float(loss.detach()), "risk_loss": float(risk_loss.detach()),
                      "kl": float(kl.mean().detach()), "risk_error": float(error.mean().detach()),
                      "alpha": alpha}

    def validate(self, epoch: int) -> dict[str, float]:
        """Risk error(4) per validation sigma against the cached K1 reference (fixed noise)."""
        cfg = self.preset.biaser
        generator = torch.Generator().manual_seed(cfg.seed + VAL_SEED_OFFSET)
        out: dict[str, float] = {}
        abs_errors: list[float] = []
        for sigma_value in cfg.val_sigmas:
            errors: list[Tensor] = []
            for start in range(0, len(self.val), 1024):
                sl = slice(start, start + 1024)
                n = self.val_costs[sl].shape[0]
                sigma = torch.full((n,), float(sigma_value))
                costs, _ = self.biased_costs(self.val, sl, sigma, VAL_RISK_SAMPLES, generator)
                reference = cvar_from_sorted(self.val_costs[sl], sigma)
                errors.append(compute_risk_error(costs, reference))
            err = torch.cat(errors)
            out[f"risk_error_{sigma_value:g}"] = float(err.mean())
            abs_errors.append(float(err.abs().mean()))
            out[f"risk_abs_error_{sigma_value:g}"] = abs_errors[-1]
        out["risk_abs_error"] = sum(abs_errors) / len(abs_errors)
        out["risk_max_abs_mean_error"] = max(abs(out[f"risk_error_{s:g}"])
                                             for s in cfg.val_sigmas)
        return out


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
        data: (train, val) to use instead of the simulator's cached splits.
    """
    cvae, cvae_config, cvae_path = load_cvae(cvae_dir, expect_model=preset.model)
    train, val = data if data is not None else load_splits(preset.data)
    train = head(head(train, preset.data.train_size), preset.biaser.train_size)
    val = head(head(val, preset.data.val_size), preset.biaser.val_size)
    generator = seeded_setup(preset.biaser.seed, preset.torch_threads)
    print(f"caching K1={preset.biaser.k1} unbiased costs for {len(train)} + {len(val)} scenes",
          file=sys.stderr, flush=True)
    task = BiaserTask(preset, cvae, train, val, progress=progress,
                      cache_file=out_dir / K1_CACHE_NAME)
    trainer_cfg = TrainerConfig(
        out_dir=out_dir, epochs=preset.biaser.epochs, seed=preset.biaser.seed,
        selection_metric=BIASER_SELECTION_METRICS[preset.biaser.selection],
        selection=Selection.MIN,
        resumable_fields=("biaser.epochs", "cvae_checkpoint"), progress=progress,
        lr_schedule=LRSchedule(preset.biaser.lr_schedule),
        lr_min_factor=preset.biaser.lr_min_factor,
    )
    resolved = biaser_resolved_config(preset, cvae_config, cvae_path)
    return Trainer(trainer_cfg, task, resolved, generator).fit(resume=resume)
