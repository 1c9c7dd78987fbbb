"""Config dataclasses of the didactic CVAE, its two training phases and its evaluation.

Every field is validated in ``__post_init__`` with an error that names the field and value.
Presets are JSON files in ``models/didactic/presets/`` (see :mod:`models.didactic.presets`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Any, Final

from models.algorithm1 import (
    Algorithm1Config,
    algorithm1_fields,
    algorithm1_from_fields,
)
from models.objectives import PenaltySchedule
from models.training.trainer import LRSchedule
from riskcore.cost import TTCCostConfig
from sim.config import DT_S, NUM_FUTURE, NUM_PAST

# The didactic time step and step counts are the simulator's (defined once, sim/config.py).
PAST_STEPS: Final[int] = NUM_PAST
FUTURE_STEPS: Final[int] = NUM_FUTURE


class PastEncoding(str, Enum):
    """What the networks see of the pedestrian past (``ModelConfig.past_encoding``)."""

    POSITIONS = "positions"
    DISPLACEMENTS = "displacements"


def _coerce_enum(config: Any, name: str, enum: type[Enum], label: str) -> None:
    """Replace the string in field ``name`` of a frozen config by its ``enum`` member.

    Raises:
        ValueError: naming ``label`` (e.g. ``biaser.rho_form``), the value and the choices.
    """
    value = getattr(config, name)
    try:
        member = enum(value)
    except ValueError as exc:
        choices = " or ".join(repr(m.value) for m in enum)
        raise ValueError(f"{label} must be {choices}, got {value!r}") from exc
    object.__setattr__(config, name, member)


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the small MLP CVAE (paper supplement, "Model architecture").

    Attributes:
        hidden_dim: width of every hidden layer.
        hidden_layers: hidden layers per MLP. The paper's "3 layers, hidden 64" gives its
            54.4K parameters only with 3 hidden layers (4 linear maps) per MLP: 54,438 here.
        latent_dim: latent size (2 in the paper, so the latent space can be plotted).
        past_steps: observed steps of the pedestrian.
        future_steps: predicted steps.
        agent_scale_m: pedestrian positions, relative to its current position, are divided
            by this before entering a network (and the decoder output multiplied by it).
        robot_scale_m: robot positions, relative to the pedestrian's current position, are
            divided by this before entering the biased encoder.
        min_logvar, max_logvar: clamp of every predicted log-variance (numerical safety).
        past_encoding: what the networks see of the past (same size, 2 x past_steps):
            "positions" (default): the positions relative to the current one, / agent_scale_m
            (the last of them is always 0); "displacements": the past_steps - 1 step
            displacements and their mean, / step_scale_m, i.e. the walking velocity (which
            carries the pedestrian's pace) at a scale near 1.
        step_scale_m: divides the displacements of ``past_encoding`` "displacements" (0.2 m =
            one fast step of 2 m/s at 10 Hz).
        latent: "gaussian" (the paper's diagonal Gaussian, default) or "mixture" (a
            categorical over ``components``, each with a diagonal Gaussian of ``latent_dim``;
            `models.latent.mixture`).
        components: K, the number of mixture components (1 for the Gaussian).
    """

    hidden_dim: int = 64
    hidden_layers: int = 3
    latent_dim: int = 2
    past_steps: int = PAST_STEPS
    future_steps: int = FUTURE_STEPS
    agent_scale_m: float = 2.0
    robot_scale_m: float = 20.0
    min_logvar: float = -12.0
    max_logvar: float = 6.0
    past_encoding: PastEncoding = PastEncoding.POSITIONS
    step_scale_m: float = 0.2
    latent: str = "gaussian"
    components: int = 1

    def __post_init__(self) -> None:
        from models.latent.mixture import check_components

        check_components(self.latent, self.components, "model.components")
        _coerce_enum(self, "past_encoding", PastEncoding, "model.past_encoding")
        _positive("model.step_scale_m", self.step_scale_m)
        if self.past_encoding is PastEncoding.DISPLACEMENTS and self.past_steps < 2:
            raise ValueError(
                f"model.past_steps must be >= 2 for past_encoding 'displacements', "
                f"got {self.past_steps!r}"
            )
        for name in ("hidden_dim", "hidden_layers", "latent_dim", "past_steps", "future_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"model.{name} must be an integer >= 1, got {value!r}")
        _positive("model.agent_scale_m", self.agent_scale_m)
        _positive("model.robot_scale_m", self.robot_scale_m)
        if not self.min_logvar < self.max_logvar:
            raise ValueError(
                f"model.min_logvar ({self.min_logvar}) must be < model.max_logvar "
                f"({self.max_logvar})"
            )


@dataclass(frozen=True)
class DataConfig:
    """Which didactic data sets to use (generated once by ``sim.dataset`` and cached).

    Attributes:
        train_size: training samples; None = the full split (100 000).
        val_size: validation samples; None = the full split (10 000).
        cache_dir: where ``sim.dataset.load_or_generate`` stores the generated splits.
    """

    train_size: int | None = None
    val_size: int | None = None
    cache_dir: str = "runs/didactic/data"

    def __post_init__(self) -> None:
        for name in ("train_size", "val_size"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"data.{name} must be None or an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class CVAETrainConfig:
    """Phase 1: the CVAE trained on the ELBO with the KL to the inferred prior.

    Attributes:
        epochs: passes over the training set.
        batch_size: samples per step.
        lr: Adam learning rate.
        kl_weight: weight of KL(q(z|x,y) || q(z|x)) (reference 0.3).
        free_bits: per latent dimension, the batch-mean KL below this is not penalised
            (reference 0.1 nat), which keeps the latent in use.
        seed: seeds initialisation, shuffling and latent noise.
        val_samples: samples per scene for the validation minFDE.
        lr_schedule: "constant" (default) or "cosine" decay of the lr over the whole run
            (per step, down to ``lr * lr_min_factor``; ``models.training.trainer``).
        lr_min_factor: final lr of the cosine as a fraction of ``lr``, in [0, 1].
        energy_weight: weight of the energy score of prior samples against the observed
            future added to the loss (0, the paper's loss, by default;
            ``DidacticCVAE.elbo_loss``).
        energy_samples: prior samples per scene for that term (per component of a
            mixture), >= 2.
    """

    epochs: int = 100
    batch_size: int = 512
    lr: float = 1e-4
    kl_weight: float = 0.3
    free_bits: float = 0.1
    seed: int = 0
    val_samples: int = 16
    lr_schedule: LRSchedule = LRSchedule.CONSTANT
    lr_min_factor: float = 0.0
    energy_weight: float = 0.0
    energy_samples: int = 8

    def __post_init__(self) -> None:
        _coerce_enum(self, "lr_schedule", LRSchedule, "cvae.lr_schedule")
        if not 0.0 <= self.lr_min_factor <= 1.0:
            raise ValueError(f"cvae.lr_min_factor must lie in [0, 1], got {self.lr_min_factor!r}")
        for name in ("epochs", "batch_size", "val_samples"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"cvae.{name} must be an integer >= 1, got {value!r}")
        _positive("cvae.lr", self.lr)
        _non_negative("cvae.kl_weight", self.kl_weight)
        _non_negative("cvae.free_bits", self.free_bits)
        _non_negative("cvae.energy_weight", self.energy_weight)
        if not isinstance(self.energy_samples, int) or self.energy_samples < 2:
            raise ValueError(f"cvae.energy_samples must be an integer >= 2, got "
                             f"{self.energy_samples!r}")


DIDACTIC_ALGORITHM1: Final[Algorithm1Config] = Algorithm1Config(
    k1=512, k2=256, asymmetry=200.0,
    schedule=PenaltySchedule(initial_ratio=3.33, growth=1.5, max_ratio=1e5, total=1.0),
    val_sigmas=(0.0, 0.5, 0.8, 0.95, 1.0),
)
"""The didactic family's Algorithm 1 defaults (the reference code's didactic settings)."""


BIASER_VAL_SPLITS: Final[tuple[str, ...]] = ("val", "test")
"""Simulator splits that can pick the biaser's ``best.pt`` (``BiaserTrainConfig.val_split``)."""


@dataclass(frozen=True)
class BiaserTrainConfig:
    """Phase 2: the risk-biased encoder trained by Algorithm 1 (CVAE frozen).

    In JSON (presets, saved configs) the fields of ``algorithm1`` sit flat in this section
    beside the others (``models.algorithm1.FLAT_FIELDS``: k1, k2, asymmetry, rho_form,
    sigma_sampler, ratio_start, ratio_growth, ratio_max, alpha_plus_beta, val_sigmas,
    latent_sampling, selection, val_risk_samples), or under ``"algorithm1"``.

    Attributes:
        epochs: passes over the training set.
        batch_size: samples per step.
        lr: Adam learning rate.
        algorithm1: K1 (unbiased samples per scene of the reference risk, cached once,
            sorted; reference 512), K2 (biased samples of r_hat; 256), the asymmetry s of rho
            (reference 200), rho's form ("continuous", default, 1 + log(s e) above s e = 1;
            "paper"; or "quadratic", least squares inside |s e| <= 1), the sigma sampler
            (reference "log-uniform": sigma = (4 - 4^U)/3), the
            penalty schedule (alpha / beta from 3.33, x 1.5 per epoch, at most 1e5; alpha +
            beta = 1), the validation risk levels, the latent sampling in training ("rqmc":
            randomised Sobol points, lower variance of r and r_hat, which the asymmetric loss
            would otherwise turn into a systematic over-estimate; or "iid", the paper's) and
            what picks ``best.pt``: "mean_abs_error" (default: the per-scene |risk error(4)|
            averaged over scenes and validation sigmas, dominated by the sampling noise of 4
            samples) or "max_abs_mean_error" (the largest |mean risk error(4)|: Table 3's
            risk error column and its target bound).
        val_size: validation scenes used per epoch (None = all of them).
        train_size: training scenes used by this phase (None = all): the K1 cache costs
            K1 decoder passes and cost evaluations per scene, the dominant CPU cost.
        seed: seeds initialisation, shuffling, sigma and latent noise.
        lr_schedule: "constant" (default) or "cosine" decay of the lr over the whole run
            (per step, down to ``lr * lr_min_factor``; ``models.training.trainer``).
        lr_min_factor: final lr of the cosine as a fraction of ``lr``, in [0, 1].
        val_split: the scenes that pick ``best.pt`` (their first ``val_size``): "val"
            (default), the validation split, whose scenes Table 3 also reports; or "test",
            the simulator's test split (its own seed), disjoint from the training and the
            Table 3 scenes, so the selection does not look at the reported scenes.
        sigma_gate: with ``residual``, the offset is multiplied by sigma, so sigma = 0 gives
            exactly the inferred prior (CVaR_0 is the mean: the prior is then the KL-minimal
            solution) and the offset must grow with sigma; without it the encoder learned
            an almost sigma-independent offset here (over-estimating at low sigma).
        residual: the biased encoder predicts an offset to the inferred prior,
            (mu_b, logvar_b) = (mu_x, logvar_x) + f_psi(x, sigma, y_robot), with its last layer
            zero-initialised, so training starts from the unbiased distribution (KL = 0,
            risk error = mean - CVaR). False: f_psi outputs (mu_b, logvar_b) directly, as
            the paper describes; from a random start that overshot the risk by +0.2-0.3 here.
    """

    epochs: int = 100
    batch_size: int = 512
    lr: float = 1e-4
    algorithm1: Algorithm1Config = field(default_factory=lambda: DIDACTIC_ALGORITHM1)
    val_size: int | None = None
    train_size: int | None = None
    seed: int = 0
    residual: bool = True
    sigma_gate: bool = True
    lr_schedule: LRSchedule = LRSchedule.CONSTANT
    lr_min_factor: float = 0.0
    val_split: str = "val"

    @classmethod
    def from_json_fields(cls, data: dict[str, Any], where: str) -> dict[str, Any]:
        """Fields by name from JSON: the flat Algorithm 1 settings become ``algorithm1``."""
        config, rest = algorithm1_from_fields(DIDACTIC_ALGORITHM1, data, where)
        return {**rest, "algorithm1": config}

    def to_json_fields(self) -> dict[str, Any]:
        """Return the JSON layout: this section's fields, ``algorithm1``'s flat beside them.

        ``val_split`` is written only when it is not "val", so a saved config of every other
        setting keeps the layout of the configs written before it could be set.
        """
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "algorithm1"
               and not (f.name == "val_split" and self.val_split == "val")}
        return {**out, **algorithm1_fields(self.algorithm1)}

    def __post_init__(self) -> None:
        _coerce_enum(self, "lr_schedule", LRSchedule, "biaser.lr_schedule")
        if not 0.0 <= self.lr_min_factor <= 1.0:
            raise ValueError(
                f"biaser.lr_min_factor must lie in [0, 1], got {self.lr_min_factor!r}"
            )
        for name in ("epochs", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"biaser.{name} must be an integer >= 1, got {value!r}")
        _positive("biaser.lr", self.lr)
        if self.val_split not in BIASER_VAL_SPLITS:
            raise ValueError(f"biaser.val_split must be one of {list(BIASER_VAL_SPLITS)}, got "
                             f"{self.val_split!r}")
        if not isinstance(self.algorithm1, Algorithm1Config):
            raise ValueError(f"biaser.algorithm1 must be an Algorithm1Config, got "
                             f"{type(self.algorithm1).__name__}")
        for name in ("val_size", "train_size"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"biaser.{name} must be None or an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class EvalConfig:
    """Table 3 evaluation (paper supplement, simulation results).

    Attributes:
        sigmas: risk levels of the RAP rows.
        min_fde_samples: K of minFDE(K) (16).
        fde_samples: samples averaged by FDE(1) (each sample's own FDE, averaged).
        risk_samples: biased samples whose mean cost is the risk estimate (4).
        reference_samples: unbiased samples of the reference CVaR (4096, as the paper's figure).
        val_size: validation scenes evaluated (None = all 10 000).
        batch_size: scenes per evaluation batch.
        seed: seeds every sample drawn.
    """

    sigmas: tuple[float, ...] = (0.0, 0.3, 0.5, 0.8, 0.95, 1.0)
    min_fde_samples: int = 16
    fde_samples: int = 1
    risk_samples: int = 4
    reference_samples: int = 4096
    val_size: int | None = None
    batch_size: int = 250
    seed: int = 1234

    def __post_init__(self) -> None:
        for name in ("min_fde_samples", "fde_samples", "risk_samples", "reference_samples",
                     "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"eval.{name} must be an integer >= 1, got {value!r}")
        for sigma in self.sigmas:
            if not 0.0 <= sigma <= 1.0:
                raise ValueError(f"eval.sigmas entries must lie in [0, 1], got {sigma!r}")
        if self.val_size is not None and self.val_size < 1:
            raise ValueError(f"eval.val_size must be None or >= 1, got {self.val_size!r}")


@dataclass(frozen=True)
class DidacticPreset:
    """Everything the didactic pipeline needs, as loaded from a preset JSON file.

    Attributes:
        family: the model family, always "didactic" (:mod:`models.registry`).
        name: preset name (file stem).
        description: one line shown by ``--help`` and in the docs.
        data: data sets.
        model: architecture.
        cvae: phase 1 training.
        biaser: phase 2 training.
        eval: Table 3 evaluation.
        cost: the TTC cost parameters (a JSON object of ``TTCCostConfig`` fields; missing
            fields take its defaults); its ``dt_s`` must be the simulator's time step.
        torch_threads: intra-op threads (this machine has 2 shared cores).
    """

    family: str = "didactic"
    name: str = "didactic"
    description: str = ""
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    cvae: CVAETrainConfig = field(default_factory=CVAETrainConfig)
    biaser: BiaserTrainConfig = field(default_factory=BiaserTrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    cost: TTCCostConfig = field(default_factory=TTCCostConfig)
    torch_threads: int = 2

    def __post_init__(self) -> None:
        if self.family != "didactic":
            raise ValueError(f"family must be 'didactic' for a DidacticPreset, got {self.family!r}")
        if not self.name:
            raise ValueError("name must be a non-empty string")
        if not isinstance(self.cost, TTCCostConfig):
            raise ValueError(f"cost must be a TTCCostConfig, got {type(self.cost).__name__}")
        if not math.isclose(self.cost.dt_s, DT_S):
            raise ValueError(f"cost.dt_s must be the didactic time step {DT_S} s, "
                             f"got {self.cost.dt_s!r}")
        if self.torch_threads < 1:
            raise ValueError(f"torch_threads must be >= 1, got {self.torch_threads!r}")
