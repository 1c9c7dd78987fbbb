"""Algorithm 1 of the paper (section 4): train a risk-biased encoder over a frozen CVAE.

Written once for every model family, against the small :class:`Algorithm1Adapter` protocol.
Per training batch:

1. sigma ~ p(sigma) (:class:`models.objectives.SigmaSampler`), one per scene;
2. the reference risk r = CVaR_sigma of K1 unbiased forecasts, read from a cache of sorted
   costs (:func:`unbiased_sorted_costs`, built once: the CVAE is frozen and each scene's
   robot trajectory fixed, so those costs depend neither on psi nor on sigma; CVaR at any
   sigma is then a gather and a suffix sum, :func:`models.risk.cvar_from_sorted`);
3. K2 latents from the biased encoder q_psi(z | x, sigma, y_robot), decoded by the frozen
   decoder, r_hat = the mean of their costs;
4. loss = alpha rho(r_hat - r) + beta KL(q_psi || q_phi1(z | x)), rho the asymmetric loss
   (:func:`models.objectives.asymmetric_risk_loss`), alpha / beta from the penalty schedule
   after ``epoch - 1`` completed epochs (:func:`penalty_weights`).

The context of a scene is encoded once (``encode_context``) and reused by its prior, its
biased encoder and every latent sample. Batches and contexts are opaque here: the adapter
reads them; sizes come from the adapter and from the tensors it returns. Nothing in the
step leaves the device (no ``.item()``, no ``.numpy()``); random numbers come from the
caller's ``torch.Generator`` (CPU by default) and are moved to the model's device, so a
seeded run draws the same numbers on any device. Costs, CVaR, rho and the KL are computed in
float32, also when the adapter's networks run under a bf16 autocast. The adapter's
``biased`` may call a DistributedDataParallel-wrapped module: the step only calls it.

The validation metric that picks ``best.pt`` is a risk error (:class:`BiaserSelection`),
never minFDE: this phase cannot change the unbiased model.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Final, Generic, Protocol, TypeVar

import torch
from torch import Tensor, nn

from models.evaluation import compute_risk_error
from models.latent.gaussian import LatentSampling, draw_latents, kl_diag_gaussians
from models.latent.mixture import (
    GaussianMixture,
    LatentDist,
    draw,
    draw_weighted,
    kl_latent,
    weighted_mean,
)
from models.objectives import (
    PenaltySchedule,
    RhoForm,
    SigmaSampler,
    asymmetric_risk_loss,
    sample_sigma,
)
from models.risk import cvar_from_sorted
from rapio.errors import FieldError
from rapio.progress import progress_bar

BatchT_contra = TypeVar("BatchT_contra", contravariant=True)
CtxT = TypeVar("CtxT")
B = TypeVar("B")
C = TypeVar("C")

VAL_RISK_SAMPLES: Final[int] = 4
"""Biased samples of the validation risk error: the risk error(4) of Tables 2 and 3."""


class Algorithm1Adapter(Protocol[BatchT_contra, CtxT]):
    """What a model family provides to Algorithm 1 (shapes: B scenes, S samples, Z latent).

    Batches (``BatchT_contra``) and contexts (``CtxT``) are the family's own types.
    """

    def batch_size(self, batch: BatchT_contra) -> int:
        """Return the number of scenes B in ``batch``."""
        ...

    def scene_ids(self, batch: BatchT_contra) -> Tensor:
        """(B,) int64 rows of the scenes in the K1 cost cache (0 <= id < n_scenes)."""
        ...

    def encode_context(self, batch: BatchT_contra) -> CtxT:
        """Encode the observation once per scene (frozen CVAE; reused by all samples)."""
        ...

    def prior(self, ctx: CtxT) -> LatentDist:
        """Inferred prior q_phi1(z | x): mu, logvar, each (B, Z), or a GaussianMixture."""
        ...

    def decode(self, ctx: CtxT, z: Tensor) -> Tensor:
        """Decode latents z (B, S, Z) -> forecasts (B, S, T, 2) (mixtures: [z, one-hot(c)])."""
        ...

    def biased(self, ctx: CtxT, batch: BatchT_contra, sigma: Tensor) -> LatentDist:
        """Biased encoder q_psi(z | x, sigma, y_robot), sigma (B,): the prior's form."""
        ...

    def cost(self, batch: BatchT_contra, forecasts: Tensor) -> Tensor:
        """Cost (B, S) of forecasts (B, S, T, 2) against the scene's robot trajectory."""
        ...


class BiaserSelection(str, Enum):
    """What picks ``best.pt`` of the biaser phase on the validation scenes.

    MEAN_ABS_ERROR: the per-scene |risk error(4)| averaged over scenes and validation sigmas
    (dominated by the sampling noise of 4 samples). MAX_ABS_MEAN_ERROR: the largest
    |mean risk error(4)| over the validation sigmas (Table 3's risk error column).
    """

    MEAN_ABS_ERROR = "mean_abs_error"
    MAX_ABS_MEAN_ERROR = "max_abs_mean_error"

    @property
    def metric(self) -> str:
        """Key of :func:`validate_risk`'s output that this selection minimises."""
        if self is BiaserSelection.MEAN_ABS_ERROR:
            return "risk_abs_error"
        elif self is BiaserSelection.MAX_ABS_MEAN_ERROR:
            return "risk_max_abs_mean_error"
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"unknown selection {self!r}")


@dataclass(frozen=True)
class Algorithm1Config:
    """Settings of Algorithm 1 (family-independent).

    Attributes:
        k1: unbiased samples per scene of the reference risk (cached, sorted).
        k2: biased samples per scene of r_hat.
        asymmetry: s of rho (reference: 200 didactic, 30 WOMD).
        rho_form: continuous (default) or the paper's discontinuous rho.
        sigma_sampler: p(sigma) in training.
        schedule: penalty method, alpha / beta per completed epoch.
        latent_sampling: how the K1 and K2 latents are drawn in training.
        val_sigmas: risk levels of the validation risk error.
        val_risk_samples: biased samples of the validation risk error (4).
        selection: validation metric of ``best.pt``.
    """

    k1: int
    k2: int
    asymmetry: float
    rho_form: RhoForm = RhoForm.CONTINUOUS
    sigma_sampler: SigmaSampler = SigmaSampler.LOG_UNIFORM
    schedule: PenaltySchedule = field(default_factory=PenaltySchedule)
    latent_sampling: LatentSampling = LatentSampling.RQMC
    val_sigmas: tuple[float, ...] = (0.0, 0.5, 0.8, 0.95, 1.0)
    val_risk_samples: int = VAL_RISK_SAMPLES
    selection: BiaserSelection = BiaserSelection.MEAN_ABS_ERROR

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "val_risk_samples"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise FieldError("Algorithm1Config", name,
                                 f"Algorithm1Config.{name} must be an integer >= 1, "
                                 f"got {value!r}")
        if not self.asymmetry > 0:
            raise FieldError("Algorithm1Config", "asymmetry",
                             f"Algorithm1Config.asymmetry must be > 0, got {self.asymmetry!r}")
        for name, enum in (("rho_form", RhoForm), ("sigma_sampler", SigmaSampler),
                           ("latent_sampling", LatentSampling), ("selection", BiaserSelection)):
            try:
                object.__setattr__(self, name, enum(getattr(self, name)))
            except ValueError as exc:
                choices = [m.value for m in enum]
                raise FieldError("Algorithm1Config", name,
                                 f"Algorithm1Config.{name} must be one of {choices}, "
                                 f"got {getattr(self, name)!r}") from exc
        object.__setattr__(self, "val_sigmas", tuple(self.val_sigmas))
        if not self.val_sigmas:
            raise FieldError("Algorithm1Config", "val_sigmas",
                             "Algorithm1Config.val_sigmas must not be empty")
        for sigma in self.val_sigmas:
            if not 0.0 <= sigma <= 1.0:
                raise FieldError("Algorithm1Config", "val_sigmas",
                                 f"Algorithm1Config.val_sigmas entries must lie in [0, 1], "
                                 f"got {sigma!r}")


_OWN = "Algorithm1Config"
FLAT_FIELDS: Final[dict[str, tuple[str, str]]] = {
    "k1": ("Algorithm1Config", "k1"),
    "k2": ("Algorithm1Config", "k2"),
    "asymmetry": ("Algorithm1Config", "asymmetry"),
    "rho_form": ("Algorithm1Config", "rho_form"),
    "sigma_sampler": ("Algorithm1Config", "sigma_sampler"),
    "ratio_start": ("PenaltySchedule", "initial_ratio"),
    "ratio_growth": ("PenaltySchedule", "growth"),
    "ratio_max": ("PenaltySchedule", "max_ratio"),
    "alpha_plus_beta": ("PenaltySchedule", "total"),
    "latent_sampling": ("Algorithm1Config", "latent_sampling"),
    "val_sigmas": ("Algorithm1Config", "val_sigmas"),
    "val_risk_samples": ("Algorithm1Config", "val_risk_samples"),
    "selection": ("Algorithm1Config", "selection"),
}
"""How a family's biaser section names the Algorithm 1 settings in JSON (flat, beside its
own fields such as ``epochs``): name -> (class, field) of Algorithm1Config or its schedule."""


def algorithm1_from_fields(base: Algorithm1Config, data: dict[str, Any],
                           where: str) -> tuple[Algorithm1Config, dict[str, Any]]:
    """Split a biaser section's JSON into its Algorithm 1 settings and the other fields.

    The settings are read by their flat names (:data:`FLAT_FIELDS`, the presets' layout) or
    from an ``"algorithm1"`` object of the same names; each given one replaces the family's
    default in ``base``.

    Args:
        base: the family's default settings.
        data: the section as read from JSON (or a saved config).
        where: the section's place, e.g. ``didactic.json.biaser`` (for error messages).

    Returns:
        The settings, and ``data`` without them.

    Raises:
        ValueError: naming ``where`` and the refused field, e.g. ``...biaser.k2: ...``.
    """
    rest = dict(data)
    nested = rest.pop("algorithm1", None)
    given = {k: rest.pop(k) for k in list(rest) if k in FLAT_FIELDS}
    if nested is not None:
        if not isinstance(nested, dict):
            raise ValueError(f"{where}.algorithm1: expected an object, got "
                             f"{type(nested).__name__}")
        if given:
            raise ValueError(f"{where}: give the Algorithm 1 settings {sorted(given)} either "
                             "flat or under algorithm1, not both")
        unknown = sorted(set(nested) - set(FLAT_FIELDS))
        if unknown:
            raise ValueError(f"{where}.algorithm1: unknown field(s) {unknown}; known: "
                             f"{sorted(FLAT_FIELDS)}")
        given, where = dict(nested), f"{where}.algorithm1"
    own = {FLAT_FIELDS[k][1]: v for k, v in given.items() if FLAT_FIELDS[k][0] == _OWN}
    sched = {FLAT_FIELDS[k][1]: v for k, v in given.items() if FLAT_FIELDS[k][0] != _OWN}
    if "val_sigmas" in own and isinstance(own["val_sigmas"], list):
        own["val_sigmas"] = tuple(own["val_sigmas"])
    try:
        config = dataclasses.replace(base, schedule=dataclasses.replace(base.schedule, **sched),
                                     **own)
    except FieldError as exc:
        flat = next(k for k, target in FLAT_FIELDS.items() if target == (exc.owner, exc.field))
        raise FieldError(exc.owner, exc.field, f"{where}.{flat}: {exc}") from exc
    return config, rest


def algorithm1_fields(config: Algorithm1Config) -> dict[str, Any]:
    """Return the JSON fields of ``config`` under their flat names (the reading's inverse).

    ``val_risk_samples`` is written only when it differs from its default, so a saved config
    keeps the layout of the configs written before it could be set.
    """
    out: dict[str, Any] = {}
    for flat, (owner, name) in FLAT_FIELDS.items():
        value = getattr(config if owner == _OWN else config.schedule, name)
        if flat == "val_risk_samples" and value == VAL_RISK_SAMPLES:
            continue
        out[flat] = list(value) if isinstance(value, tuple) else (
            value.value if isinstance(value, Enum) else value)
    return out


def penalty_weights(schedule: PenaltySchedule, epoch: int) -> tuple[float, float]:
    """(alpha, beta) of the 1-based training ``epoch``: the schedule after ``epoch - 1`` epochs.

    The Trainer counts epochs from 1; the penalty method raises alpha / beta *after* every
    epoch, so the first epoch trains at the schedule's initial ratio.
    """
    if epoch < 1:
        raise ValueError(f"epoch: must be >= 1 (1-based), got {epoch}")
    return schedule.alpha(epoch - 1), schedule.beta(epoch - 1)


@dataclass
class StepOutput:
    """One Algorithm 1 step.

    Attributes:
        loss: scalar to minimise (differentiable in the biased encoder's parameters).
        metrics: detached 0-d tensors (``loss``, ``risk_loss``, ``kl``, ``risk_error``: the
            batch means), left on the device so that the step never synchronises.
        alpha: weight of the risk loss this epoch.
        beta: weight of the KL this epoch.
    """

    loss: Tensor
    metrics: dict[str, Tensor]
    alpha: float
    beta: float


def _device(dist: LatentDist) -> torch.device:
    return dist.mu.device if isinstance(dist, GaussianMixture) else dist[0].device


def _reference_rows(cache: Tensor, ids: Tensor, device: torch.device) -> Tensor:
    """Sorted K1 costs (B, K1) of the scenes ``ids`` of the cache, on ``device``."""
    return cache[ids.to(cache.device)].to(device)


def biased_costs(adapter: Algorithm1Adapter[B, C], batch: B, ctx: C, sigma: Tensor,
                 n_samples: int, generator: torch.Generator | None,
                 sampling: LatentSampling) -> tuple[Tensor, Tensor]:
    """Costs (B, n_samples) of equally weighted biased forecasts and their KL (B,) to the prior.

    Args:
        adapter: the model family.
        batch: scenes.
        ctx: ``adapter.encode_context(batch)``.
        sigma: (B,) risk levels on the model's device.
        n_samples: biased samples per scene.
        generator: seeds the latents.
        sampling: i.i.d. or RQMC latents.
    """
    prior = adapter.prior(ctx)
    biased = adapter.biased(ctx, batch, sigma)
    if isinstance(biased, GaussianMixture):
        z = draw(biased, n_samples, generator, sampling)
    else:
        z = draw_latents(biased[0], biased[1], n_samples, generator, sampling)
    costs = adapter.cost(batch, adapter.decode(ctx, z).float())
    return costs, _kl(biased, prior)


def _kl(q: LatentDist, p: LatentDist) -> Tensor:
    if isinstance(q, GaussianMixture) or isinstance(p, GaussianMixture):
        return kl_latent(q, p)
    return kl_diag_gaussians(q[0].float(), q[1].float(), p[0].float(), p[1].float()).sum(-1)


def biased_mean_cost(adapter: Algorithm1Adapter[B, C], batch: B, ctx: C, sigma: Tensor,
                     n_samples: int, generator: torch.Generator | None,
                     sampling: LatentSampling) -> tuple[Tensor, Tensor]:
    """r_hat (B,), the expected cost under the biased distribution, and the KL (B,).

    Gaussian: the plain mean of ``n_samples`` costs (the paper). Mixture: every component
    gets ``ceil(n_samples / K)`` latents and the costs are weighted by pi_c / n, so the
    expectation over components is an exact sum (Monte-Carlo in z only) and the gradient
    reaches the weights as well as the component means (`models.latent.mixture`).
    """
    prior = adapter.prior(ctx)
    biased = adapter.biased(ctx, batch, sigma)
    if isinstance(biased, GaussianMixture):
        z, weights = draw_weighted(biased, n_samples, generator, sampling)
    else:
        z, weights = draw_latents(biased[0], biased[1], n_samples, generator, sampling), None
    costs = adapter.cost(batch, adapter.decode(ctx, z).float())
    return weighted_mean(costs, weights), _kl(biased, prior)


def algorithm1_step(adapter: Algorithm1Adapter[B, C], batch: B, cache: Tensor,
                    config: Algorithm1Config, epoch: int,
                    generator: torch.Generator | None) -> StepOutput:
    """Loss of Algorithm 1 on one batch (the caller backpropagates and steps).

    Args:
        adapter: the model family (its CVAE frozen).
        batch: training scenes.
        cache: (N, K1) sorted unbiased costs of the training scenes
            (:func:`unbiased_sorted_costs`), rows addressed by ``adapter.scene_ids``.
        config: Algorithm 1 settings.
        epoch: 1-based training epoch (for the penalty schedule).
        generator: seeds sigma and the latents (drawn in this order).

    Returns:
        The loss and its parts.
    """
    sigma_cpu = sample_sigma((adapter.batch_size(batch),), config.sigma_sampler, generator)
    ctx = adapter.encode_context(batch)
    sigma = sigma_cpu.to(_device(adapter.prior(ctx)))
    r_hat, kl = biased_mean_cost(adapter, batch, ctx, sigma, config.k2, generator,
                                 config.latent_sampling)
    reference = cvar_from_sorted(_reference_rows(cache, adapter.scene_ids(batch), r_hat.device),
                                 sigma)
    error = r_hat - reference
    risk_loss = asymmetric_risk_loss(error, config.asymmetry, config.rho_form).mean()
    alpha, beta = penalty_weights(config.schedule, epoch)
    kl_mean = kl.mean()
    loss = alpha * risk_loss + beta * kl_mean
    metrics = {"loss": loss.detach(), "risk_loss": risk_loss.detach(), "kl": kl_mean.detach(),
               "risk_error": error.mean().detach()}
    return StepOutput(loss, metrics, alpha, beta)


@torch.no_grad()
def unbiased_sorted_costs(
    adapter: Algorithm1Adapter[B, C],
    batches: Iterable[B],
    n_scenes: int,
    n_samples: int,
    generator: torch.Generator | None,
    sampling: LatentSampling = LatentSampling.IID,
    progress: bool = True,
    desc: str = "unbiased costs",
    total: int | None = None,
) -> Tensor:
    """Cache of Algorithm 1: ``n_samples`` unbiased forecasts per scene, their sorted costs.

    Args:
        adapter: the model family (frozen CVAE).
        batches: every scene once; row ``adapter.scene_ids(batch)`` of the result is filled.
        n_scenes: N, rows of the result.
        n_samples: K1 (or the reference samples of an evaluation).
        generator: seeds the latents.
        sampling: i.i.d. or RQMC latents.
        progress: show a progress bar.
        desc: its label.
        total: number of batches, for the progress bar.

    Returns:
        (N, n_samples) float32 costs on the CPU, sorted ascending per scene.

    Raises:
        ValueError: when some scene of ``range(n_scenes)`` was in no batch.
    """
    out = torch.zeros((n_scenes, n_samples), dtype=torch.float32)
    filled = torch.zeros(n_scenes, dtype=torch.bool)
    for batch in progress_bar(batches, desc, total=total, enabled=progress):
        ctx = adapter.encode_context(batch)
        prior = adapter.prior(ctx)
        z = (draw(prior, n_samples, generator, sampling) if isinstance(prior, GaussianMixture)
             else draw_latents(prior[0], prior[1], n_samples, generator, sampling))
        forecasts = adapter.decode(ctx, z)
        costs = adapter.cost(batch, forecasts.float())
        ids = adapter.scene_ids(batch).cpu()
        out[ids] = torch.sort(costs, dim=-1).values.float().cpu()
        filled[ids] = True
    missing = (~filled).nonzero()
    if missing.numel():
        raise ValueError(f"unbiased_sorted_costs: {missing.numel()} of {n_scenes} scenes had "
                         f"no batch (first: {int(missing[0])})")
    return out


@torch.no_grad()
def validate_risk(
    adapter: Algorithm1Adapter[B, C],
    batches: Iterable[B],
    cache: Tensor,
    sigmas: tuple[float, ...],
    n_samples: int,
    generator: torch.Generator | None,
) -> dict[str, float]:
    """Compute the validation risk error(n_samples) per sigma against the cached reference.

    Args:
        adapter: the model family.
        batches: validation scenes; iterated once per sigma (a list or a re-iterable loader).
        cache: (N, K1) sorted unbiased costs of the validation scenes.
        sigmas: risk levels.
        n_samples: biased samples per scene (4).
        generator: seeds the latents; pass a freshly seeded one so that every epoch sees
            the same noise.

    Returns:
        ``risk_error_{sigma:g}`` (mean signed error), ``risk_abs_error_{sigma:g}`` (mean
        |error|), ``risk_abs_error`` (the latter averaged over sigmas) and
        ``risk_max_abs_mean_error`` (the largest |mean signed error|).
    """
    out: dict[str, float] = {}
    abs_errors: list[float] = []
    for sigma_value in sigmas:
        errors: list[Tensor] = []
        for batch in batches:
            ctx = adapter.encode_context(batch)
            sigma = torch.full((adapter.batch_size(batch),), float(sigma_value),
                               device=_device(adapter.prior(ctx)))
            costs, _ = biased_costs(adapter, batch, ctx, sigma, n_samples, generator,
                                    LatentSampling.IID)
            reference = cvar_from_sorted(
                _reference_rows(cache, adapter.scene_ids(batch), costs.device), sigma)
            errors.append(compute_risk_error(costs, reference))
        err = torch.cat(errors)
        out[f"risk_error_{sigma_value:g}"] = float(err.mean())  # once per sigma, not per batch
        abs_errors.append(float(err.abs().mean()))
        out[f"risk_abs_error_{sigma_value:g}"] = abs_errors[-1]
    out["risk_abs_error"] = sum(abs_errors) / len(abs_errors)
    out["risk_max_abs_mean_error"] = max(abs(out[f"risk_error_{s:g}"]) for s in sigmas)
    return out


def module_checksum(module: nn.Module) -> float:
    """Sum of every parameter in float64: a cheap key that changes with the weights."""
    return float(sum(float(p.detach().double().sum()) for p in module.parameters()))


def load_or_build_cache(path: Path | None, key: dict[str, Any],
                        build: Callable[[], dict[str, Tensor]]) -> dict[str, Tensor]:
    """Return the tensors of ``build()``, reused from ``path`` when its saved ``key`` is equal.

    The key should hold everything the tensors depend on (K1, seed, sizes, cost config, a
    checksum of the frozen CVAE and of the data), so that a resumed run does not redo the
    most expensive step and never reuses a stale cache. Written atomically.
    """
    from models.training.checkpoint import (
        CheckpointError,
        UnsafeCheckpointError,
        load_tensor_file,
    )
    from rapio.atomic import atomic_path

    if path is not None and path.is_file():
        try:
            payload = load_tensor_file(path, "cost cache")
        except UnsafeCheckpointError:
            raise  # never overwrite a planted file silently: the user should look at it
        except CheckpointError as exc:
            print(f"{exc}; rebuilding it", file=sys.stderr, flush=True)
            payload = None
        if isinstance(payload, dict) and payload.get("key") == key and "tensors" in payload:
            print(f"reusing cached costs from {path}", file=sys.stderr, flush=True)
            return dict(payload["tensors"])
    tensors = build()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            torch.save({"key": key, "tensors": tensors}, tmp)
    return tensors


class Algorithm1Task(Generic[B, C]):
    """:class:`models.training.trainer.TrainTask` of Algorithm 1, for any family.

    Args:
        adapter: the model family (CVAE frozen).
        config: Algorithm 1 settings.
        modules: modules checkpointed by the trainer (the biased encoder at least).
        make_optimizer: builds the optimiser over the trainable parameters.
        train_batches: ``(epoch, generator) -> iterator`` of training batches.
        num_batches: training batches per epoch.
        val_batches: validation batches (re-iterable).
        train_costs: (N_train, K1) sorted unbiased costs.
        val_costs: (N_val, K1) sorted unbiased costs.
        val_seed: seeds the validation latents (the same noise every epoch).
    """

    def __init__(self, adapter: Algorithm1Adapter[B, C], config: Algorithm1Config,
                 modules: dict[str, nn.Module],
                 make_optimizer: Callable[[], torch.optim.Optimizer],
                 train_batches: Callable[[int, torch.Generator], Iterator[B]],
                 num_batches: int, val_batches: Iterable[B], train_costs: Tensor,
                 val_costs: Tensor, val_seed: int) -> None:
        self.adapter = adapter
        self.config = config
        self.modules = modules
        self._make_optimizer = make_optimizer
        self._train_batches = train_batches
        self._num_batches = num_batches
        self.val_batches = val_batches
        self.train_costs = train_costs
        self.val_costs = val_costs
        self.val_seed = val_seed

    def make_optimizer(self) -> torch.optim.Optimizer:
        """Build the optimiser of the biased encoder."""
        return self._make_optimizer()

    def num_batches(self) -> int:
        """Training batches per epoch."""
        return self._num_batches

    def batches(self, epoch: int, generator: torch.Generator) -> Iterator[B]:
        """Training batches of one epoch."""
        return self._train_batches(epoch, generator)

    def train_step(self, batch: B, epoch: int,
                   generator: torch.Generator) -> tuple[Tensor, dict[str, float]]:
        """:func:`algorithm1_step`; the metrics as floats (the trainer's contract)."""
        step = algorithm1_step(self.adapter, batch, self.train_costs, self.config, epoch,
                               generator)
        metrics = {k: float(v) for k, v in step.metrics.items()}
        metrics["alpha"] = step.alpha
        return step.loss, metrics

    def validate(self, epoch: int) -> dict[str, float]:
        """:func:`validate_risk` at ``config.val_sigmas`` with fixed noise."""
        generator = torch.Generator().manual_seed(self.val_seed)
        return validate_risk(self.adapter, self.val_batches, self.val_costs,
                             self.config.val_sigmas, self.config.val_risk_samples, generator)
