"""Config dataclasses of the WOMD forecaster (docs/womd.md, paper section 5.4 and supplement).

Every field is validated in ``__post_init__`` with an error naming the field and the value.
Presets are JSON files in ``models/womd/presets/`` (see :mod:`models.womd.presets`); the
resolved config is saved beside every checkpoint and used to rebuild the model.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, fields
from typing import Any, Final

from models.algorithm1 import Algorithm1Config, algorithm1_fields, algorithm1_from_fields
from models.objectives import PenaltySchedule
from preprocess.womd.scenario import WOMD_DT_S, WOMD_NUM_FUTURE_STEPS, WOMD_NUM_PAST_STEPS

FAMILY: Final[str] = "womd"
"""Family name written into every resolved config and checked on load."""
PAST_STEPS: Final[int] = WOMD_NUM_PAST_STEPS
FUTURE_STEPS: Final[int] = WOMD_NUM_FUTURE_STEPS
DT_S: Final[float] = WOMD_DT_S
NUM_AGENT_TYPES: Final[int] = 4
"""Type one-hot: vehicle, pedestrian, cyclist, other (UNSET counts as other)."""
NUM_MAP_TYPES: Final[int] = 20
"""Map-type one-hot over the tf.Example roadgraph codes 0..19 (`MapType`)."""
NUM_SIGNAL_CLASSES: Final[int] = 10
"""Traffic-light one-hot: no signal + the 9 `SignalState` values."""


class ReconForm(str, enum.Enum):
    """The CVAE's reconstruction term (see :meth:`models.womd.cvae.WomdCVAE.elbo_loss`).

    MEAN_SQUARED (the reference's, and the default of configs that predate the choice): the
    squared error averaged over the future steps. LEARNED_NOISE: the Gaussian log-likelihood
    summed over the steps with a learned noise scale (a calibrated decoder).
    """

    MEAN_SQUARED = "mean-squared"
    LEARNED_NOISE = "learned-noise"


class CVAESelection(str, enum.Enum):
    """What picks the CVAE's ``best.pt`` (``cvae.selection``); see WomdCVAETrainConfig."""

    MIN_FDE = "min_fde"
    ENERGY_SCORE = "energy_score"
    ENERGY_SCORE_FINAL = "energy_score_final"

    def metric(self, val_samples: int) -> str:
        """Return the validation log's key of this selection (without the ``val_`` prefix)."""
        if self is CVAESelection.MIN_FDE:
            return f"min_fde_{val_samples}"
        elif self is CVAESelection.ENERGY_SCORE:
            return "energy_score"
        elif self is CVAESelection.ENERGY_SCORE_FINAL:
            return "energy_score_final"
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"unknown selection {self!r}")


class DecoderOutput(str, enum.Enum):
    """What the decoder's 80 x 2 outputs mean.

    ACCELERATION (default): accelerations (m/s^2) integrated twice from the predicted agent's
    current position and velocity, so every forecast starts where and as fast as the agent
    is; forecasts are smooth and the velocities the TTC cost needs are consistent with the
    positions. POSITION: positions directly (each step its own output, frame metres / scale).
    LANE: accelerations along and across a candidate lane path chosen per latent sample among
    the map's lanes and the straight line (`models.womd.lane_paths`), integrated from the
    agent's current state in that path's frame, so that a forecast follows the lane it picks.
    """

    ACCELERATION = "acceleration"
    POSITION = "position"
    LANE = "lane"


def _positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _choice(name: str, value: Any, cls: type[enum.Enum]) -> None:
    allowed = [m.value for m in cls]
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")


@dataclass(frozen=True)
class WomdModelConfig:
    """Architecture (docs/womd.md "Model").

    Attributes:
        width: model width d of agent, polyline and context vectors (paper: the CG blocks'
            hidden size 256 is "twice the input dimension", so d = 128).
        mlp_hidden: hidden size of every MLP module (paper: 256).
        mlp_layers: hidden ReLU layers per MLP module, each followed by a linear output layer
            (the didactic family reads the paper's "3 layers" the same way).
        element_hidden: hidden size of the per-step (agents) and per-point (map) MLPs before
            their max pools; None = ``mlp_hidden``. These MLPs run on every point of every
            chunk (B x M x K rows), the bulk of the memory traffic, so the CPU presets shrink
            them first.
        element_layers: hidden layers of those per-element MLPs; None = ``mlp_layers``.
        cg_blocks: context-gating blocks per multi-context-gating stack (paper: 3).
        latent_dim: latent size (paper: 16).
        max_agents: agent rows used (predicted, ego, then the nearest neighbours).
        max_map_chunks: map chunks used (the shards store them nearest first).
        decoder_output: see :class:`DecoderOutput`.
        position_scale_m: positions are divided by this before entering a network.
        velocity_scale_mps: velocities are divided by this.
        size_scale_m: agent length / width are divided by this.
        accel_scale_mps2: the decoder's acceleration outputs are multiplied by this.
        min_logvar: lower clamp of every predicted log-variance (numerical safety).
        max_logvar: upper clamp.
        latent: "gaussian" (the paper's diagonal Gaussian, the default) or "mixture" (a
            categorical over ``components`` with a diagonal Gaussian of ``latent_dim`` per
            component; `models.latent.mixture`, docs/design.md "The latent").
        components: K, the number of mixture components (1 for the Gaussian).
        decoder_hidden: hidden size of the decoder MLP; None = ``mlp_hidden``. The decoder
            turns [scene encoding, z] into all 80 x 2 outputs, so its width bounds how much
            of a scene's future it can express.
        decoder_layers: hidden layers of the decoder MLP; None = ``mlp_layers``.
        lane_candidates: with the lane decoder, the nearest lane chunks whose paths are
            candidates (besides the straight line); ignored by the other decoders.
        lane_max_offset_m: with the lane decoder, the largest lateral offset (metres) of the
            agent from a usable candidate path.
    """

    width: int = 128
    mlp_hidden: int = 256
    mlp_layers: int = 3
    element_hidden: int | None = None
    element_layers: int | None = None
    cg_blocks: int = 3
    latent_dim: int = 16
    max_agents: int = 52
    max_map_chunks: int = 128
    decoder_output: str = DecoderOutput.ACCELERATION.value
    position_scale_m: float = 20.0
    velocity_scale_mps: float = 10.0
    size_scale_m: float = 5.0
    accel_scale_mps2: float = 2.0
    min_logvar: float = -10.0
    max_logvar: float = 5.0
    latent: str = "gaussian"
    components: int = 1
    decoder_hidden: int | None = None
    decoder_layers: int | None = None
    lane_candidates: int = 16
    lane_max_offset_m: float = 6.0

    def __post_init__(self) -> None:
        from models.latent.mixture import check_components

        check_components(self.latent, self.components, "model.components")
        for name in ("width", "mlp_hidden", "mlp_layers", "cg_blocks", "latent_dim",
                     "max_map_chunks"):
            _positive_int(f"model.{name}", getattr(self, name))
        for name in ("element_hidden", "element_layers", "decoder_hidden", "decoder_layers"):
            if getattr(self, name) is not None:
                _positive_int(f"model.{name}", getattr(self, name))
        _positive_int("model.max_agents", self.max_agents)
        if self.max_agents < 2:
            raise ValueError(f"model.max_agents must be >= 2 (predicted + ego), "
                             f"got {self.max_agents!r}")
        _choice("model.decoder_output", self.decoder_output, DecoderOutput)
        _positive_int("model.lane_candidates", self.lane_candidates)
        if isinstance(self.lane_max_offset_m, bool) or not isinstance(
                self.lane_max_offset_m, (int, float)) or not math.isfinite(
                self.lane_max_offset_m):
            raise ValueError(f"model.lane_max_offset_m must be a finite number > 0, "
                             f"got {self.lane_max_offset_m!r}")
        for name in ("position_scale_m", "velocity_scale_mps", "size_scale_m",
                     "accel_scale_mps2", "lane_max_offset_m"):
            _positive(f"model.{name}", getattr(self, name))
        if not self.min_logvar < self.max_logvar:
            raise ValueError(f"model.min_logvar must be < model.max_logvar, got "
                             f"{self.min_logvar!r} and {self.max_logvar!r}")


@dataclass(frozen=True)
class StreamConfig:
    """How training batches are streamed from the shards (:mod:`preprocess.data.stream`).

    Attributes:
        shuffle_buffer: samples held by each worker's shuffle buffer (bounds memory).
        num_workers: DataLoader worker processes per rank (0 = read in the main process).
        random_roles: swap the pair's roles with probability 0.5 in training (reference).
    """

    shuffle_buffer: int = 512
    num_workers: int = 0
    random_roles: bool = True

    def __post_init__(self) -> None:
        _positive_int("data.shuffle_buffer", self.shuffle_buffer)
        if isinstance(self.num_workers, bool) or not isinstance(self.num_workers, int) \
                or self.num_workers < 0:
            raise ValueError(f"data.num_workers must be an integer >= 0, got {self.num_workers!r}")


@dataclass(frozen=True)
class WomdCVAETrainConfig:
    """Phase 1: the CVAE on the ELBO with the KL to the inferred prior.

    Attributes:
        epochs: passes over the training shards.
        batch_size: samples per optimiser step, over all ranks together.
        lr: AdamW learning rate (reference 3e-4).
        weight_decay: AdamW weight decay.
        grad_clip_norm: gradient-norm clip (None: no clipping).
        lr_schedule: "constant" or "cosine" (over the whole run, per step).
        lr_min_factor: final lr of the cosine as a fraction of ``lr``.
        kl_weight: weight of the KL term (reference 1.0).
        free_bits: nats per latent dimension not penalised (reference 0.01).
        recon: the reconstruction term: "mean-squared" (the reference's: squared error
            averaged over the future steps) or "learned-noise" (the Gaussian log-likelihood
            summed over the steps, with a learned noise scale; see WomdCVAE.elbo_loss).
        noise_init_m: the learned noise scale's initial value (metres), with "learned-noise".
        seed: seeds initialisation, the stream order, role swaps and latent noise.
        val_samples: samples per scene for the validation minFDE and energy scores.
        val_max_batches: validation batches per epoch (None: the whole validation data).
        selection: the validation metric that picks ``best.pt``: "min_fde" (minFDE of
            ``val_samples``, the reference's; it rewards over-dispersed forecasts),
            "energy_score" (the energy score of the samples against the ground truth over
            whole trajectories, a proper scoring rule) or "energy_score_final" (the same on
            final positions). All are logged whichever picks.
        energy_weight: weight of the prior-sample energy score added to the ELBO (metres;
            0, the default, is the paper's loss): decoded draws from the inferred prior
            scored against the recorded future by a proper scoring rule, so the prior and
            the decoder are trained on what a forecast samples (WomdCVAE.elbo_loss).
        energy_samples: prior draws per scene for that term (per component for a mixture).
        lane_choice_weight: with the lane decoder, weight of the cross-entropy of the lane
            choice (given the posterior latent) against the candidate that fits the recorded
            future best (WomdCVAE.elbo_loss); ignored by the other decoders.
    """

    epochs: int = 200
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    grad_clip_norm: float | None = 1.0
    lr_schedule: str = "cosine"
    lr_min_factor: float = 0.05
    kl_weight: float = 1.0
    free_bits: float = 0.01
    recon: str = ReconForm.MEAN_SQUARED.value
    noise_init_m: float = 1.0
    seed: int = 0
    val_samples: int = 16
    val_max_batches: int | None = None
    selection: str = "min_fde"
    energy_weight: float = 0.0
    energy_samples: int = 8
    lane_choice_weight: float = 1.0

    def __post_init__(self) -> None:
        _positive("cvae.lane_choice_weight", self.lane_choice_weight)
        if not math.isfinite(self.lane_choice_weight):
            raise ValueError(f"cvae.lane_choice_weight must be finite, "
                             f"got {self.lane_choice_weight!r}")
        _choice("cvae.selection", self.selection, CVAESelection)
        if isinstance(self.energy_weight, bool) or not isinstance(
                self.energy_weight, (int, float)) or not self.energy_weight >= 0 \
                or not math.isfinite(self.energy_weight):
            raise ValueError(f"cvae.energy_weight must be a finite number >= 0, "
                             f"got {self.energy_weight!r}")
        _positive_int("cvae.energy_samples", self.energy_samples)
        if self.energy_samples < 2:
            raise ValueError(f"cvae.energy_samples must be >= 2 (the energy score's spread "
                             f"term needs two draws), got {self.energy_samples!r}")
        _check_train("cvae", self.epochs, self.batch_size, self.lr, self.weight_decay,
                     self.grad_clip_norm, self.lr_schedule, self.lr_min_factor)
        _positive("cvae.kl_weight", self.kl_weight)
        if not self.free_bits >= 0:
            raise ValueError(f"cvae.free_bits must be >= 0, got {self.free_bits!r}")
        _choice("cvae.recon", self.recon, ReconForm)
        _positive("cvae.noise_init_m", self.noise_init_m)
        _positive_int("cvae.val_samples", self.val_samples)
        if self.val_max_batches is not None:
            _positive_int("cvae.val_max_batches", self.val_max_batches)


WOMD_ALGORITHM1: Final[Algorithm1Config] = Algorithm1Config(
    k1=32, k2=16, asymmetry=30.0,
    schedule=PenaltySchedule(initial_ratio=1.0, growth=1.5, max_ratio=1e3, total=1.0),
    val_sigmas=(0.0, 0.5, 0.95),
)
"""The WOMD family's Algorithm 1 defaults (the reference code's WOMD settings)."""


@dataclass(frozen=True)
class WomdBiaserTrainConfig:
    """Phase 2: the risk-biased encoder by Algorithm 1 (CVAE frozen).

    In JSON (presets, saved configs) the fields of ``algorithm1`` sit flat in this section
    beside the others (``models.algorithm1.FLAT_FIELDS``: k1, k2, asymmetry, ...), or under
    ``"algorithm1"``.

    Attributes:
        epochs: passes over the training shards.
        batch_size: samples per step (all ranks together).
        lr: AdamW learning rate.
        weight_decay: AdamW weight decay.
        grad_clip_norm: gradient-norm clip (None: no clipping).
        lr_schedule: "constant" or "cosine".
        lr_min_factor: final lr of the cosine as a fraction of ``lr``.
        algorithm1: the Algorithm 1 settings (``models.algorithm1.Algorithm1Config``): K1
            unbiased samples per scene of the reference risk (reference 32), K2 biased
            samples of the mean cost (16), the asymmetry s of rho (30), rho's form
            ("continuous", default, or "paper"), the sigma sampler ("log-uniform",
            reference, or "uniform"), the penalty schedule (alpha / beta from 1, x 1.5 per
            epoch, at most 1e3; alpha + beta = 1), the validation risk levels (0, 0.5,
            0.95), the latents' sampling in training ("rqmc": randomised Sobol points, lower
            variance of r and r_hat; or "iid") and what picks ``best.pt``
            ("mean_abs_error": per-scene |risk error(4)| averaged over scenes and
            validation sigmas; or "max_abs_mean_error").
        val_max_batches: validation batches per epoch (None: all).
        condition_on_ego_plan: the biased encoder also sees the ego's future (ground truth
            in training and evaluation: the plan), not only its past (paper: past only).
        seed: seeds initialisation, the stream order, sigma and latent noise.
    """

    epochs: int = 100
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-4
    grad_clip_norm: float | None = 1.0
    lr_schedule: str = "constant"
    lr_min_factor: float = 0.0
    algorithm1: Algorithm1Config = field(default_factory=lambda: WOMD_ALGORITHM1)
    val_max_batches: int | None = None
    condition_on_ego_plan: bool = False
    seed: int = 0

    @classmethod
    def from_json_fields(cls, data: dict[str, Any], where: str) -> dict[str, Any]:
        """Fields by name from JSON: the flat Algorithm 1 settings become ``algorithm1``."""
        config, rest = algorithm1_from_fields(WOMD_ALGORITHM1, data, where)
        return {**rest, "algorithm1": config}

    def to_json_fields(self) -> dict[str, Any]:
        """Return the JSON layout: this section's fields, ``algorithm1``'s flat beside them."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "algorithm1"}
        return {**out, **algorithm1_fields(self.algorithm1)}

    def __post_init__(self) -> None:
        _check_train("biaser", self.epochs, self.batch_size, self.lr, self.weight_decay,
                     self.grad_clip_norm, self.lr_schedule, self.lr_min_factor)
        if not isinstance(self.algorithm1, Algorithm1Config):
            raise ValueError(f"biaser.algorithm1 must be an Algorithm1Config, got "
                             f"{type(self.algorithm1).__name__}")
        if self.val_max_batches is not None:
            _positive_int("biaser.val_max_batches", self.val_max_batches)
        if not isinstance(self.condition_on_ego_plan, bool):
            raise ValueError(f"biaser.condition_on_ego_plan must be true or false, "
                             f"got {self.condition_on_ego_plan!r}")


def _check_train(section: str, epochs: Any, batch_size: Any, lr: Any, weight_decay: Any,
                 grad_clip_norm: Any, lr_schedule: Any, lr_min_factor: Any) -> None:
    _positive_int(f"{section}.epochs", epochs)
    _positive_int(f"{section}.batch_size", batch_size)
    _positive(f"{section}.lr", lr)
    if not weight_decay >= 0:
        raise ValueError(f"{section}.weight_decay must be >= 0, got {weight_decay!r}")
    if grad_clip_norm is not None:
        _positive(f"{section}.grad_clip_norm", grad_clip_norm)
    if lr_schedule not in ("constant", "cosine"):
        raise ValueError(f"{section}.lr_schedule must be 'constant' or 'cosine', "
                         f"got {lr_schedule!r}")
    if not 0.0 <= lr_min_factor <= 1.0:
        raise ValueError(f"{section}.lr_min_factor must lie in [0, 1], got {lr_min_factor!r}")


@dataclass(frozen=True)
class WomdPreset:
    """A complete WOMD preset: model, data stream, both training phases, cost.

    Attributes:
        name: preset name.
        family: must be "womd".
        description: one line for humans.
        model: architecture.
        data: streaming settings.
        cvae: phase 1.
        biaser: phase 2.
        cost: overrides of `models.cost.TTCCostConfig` (WOMD default eps 0.1 m/s, scale 10).
        torch_threads: torch intra-op threads on the CPU (None: torch's default).
    """

    name: str
    family: str = FAMILY
    description: str = ""
    model: WomdModelConfig = field(default_factory=WomdModelConfig)
    data: StreamConfig = field(default_factory=StreamConfig)
    cvae: WomdCVAETrainConfig = field(default_factory=WomdCVAETrainConfig)
    biaser: WomdBiaserTrainConfig = field(default_factory=WomdBiaserTrainConfig)
    cost: dict[str, Any] = field(default_factory=dict)
    torch_threads: int | None = None

    def __post_init__(self) -> None:
        if self.family != FAMILY:
            raise ValueError(f"family must be {FAMILY!r} for a WOMD preset, got {self.family!r}")
        if self.torch_threads is not None:
            _positive_int("torch_threads", self.torch_threads)
