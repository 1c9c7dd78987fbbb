"""Pieces of the biaser's objective (paper section 4, Algorithm 1).

The asymmetric risk loss rho, the penalty schedule of the risk weight alpha, and the samplers
of the risk level sigma.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any

import torch
from torch import Tensor

from rapio.errors import FieldError


class RhoForm(str, Enum):
    """Form of the asymmetric risk loss rho(e), e = r_hat - r, asymmetry s > 0.

    PAPER: s|e| if s e <= 1 else log(s e), as printed in the paper (section 4). At s e = 1 it
    jumps from 1 down to log(1) = 0, so a slightly larger over-estimate has a *lower* loss
    than the one just before the jump: the loss is not monotone in the over-estimate.
    CONTINUOUS (default): s|e| if s e <= 1 else 1 + log(s e). Same slopes on both sides,
    continuous and monotone for e >= 0, so the optimiser never sees that reward cliff.
    QUADRATIC: the continuous form with its kink at 0 replaced by a parabola, (s e)^2 / 2 for
    |s e| <= 1, s|e| - 1/2 below, 1/2 + log(s e) above (value and slope continuous at
    s e = +-1). Inside the band |e| <= 1 / s it is least squares, whose minimiser under
    zero-mean or skewed misfit is the mean, not the median: the per-scene errors of the
    continuous form's median fit can average far from 0 when their spread is skewed
    (docs/didactic.md). Beyond the band it keeps rho's asymmetry.
    """

    PAPER = "paper"
    CONTINUOUS = "continuous"
    QUADRATIC = "quadratic"


def asymmetric_risk_loss(
    error: Tensor, asymmetry: float, form: RhoForm = RhoForm.CONTINUOUS
) -> Tensor:
    """Asymmetric risk loss: linear for under-estimates, logarithmic for large over-estimates.

    Args:
        error: (...) signed risk error r_hat - r (biased mean cost minus reference risk).
        asymmetry: the scale s > 0 (reference: 200 didactic, 30 WOMD).
        form: paper form (discontinuous) or continuous form.

    Returns:
        (...) loss values.
    """
    if not asymmetry > 0:
        raise ValueError(f"asymmetry: must be > 0, got {asymmetry}")
    form = RhoForm(form)
    scaled = asymmetry * error
    linear = scaled.abs()
    # Clamp inside the log so the branch not taken stays finite (torch.where differentiates
    # both branches).
    log_part = torch.log(scaled.clamp(min=1.0))
    if form is RhoForm.PAPER:
        large = log_part
    elif form is RhoForm.CONTINUOUS:
        large = 1.0 + log_part
    elif form is RhoForm.QUADRATIC:
        inside = 0.5 * scaled * scaled
        return torch.where(scaled > 1.0, 0.5 + log_part,
                           torch.where(scaled < -1.0, linear - 0.5, inside))
    else:
        raise ValueError(f"form: unknown rho form {form!r}")
    return torch.where(scaled <= 1.0, linear, large)


@dataclass
class PenaltySchedule:
    """Penalty method for the risk constraint: the ratio alpha / beta grows each biaser epoch.

    ratio(epoch) = min(initial_ratio * growth ** epoch, max_ratio), alpha + beta = total, so
    alpha = total * ratio / (1 + ratio) and beta = total / (1 + ratio).
    Reference: initial ratio 3.33 and max 1e5 (didactic), 1 and 1e3 (WOMD), growth 1.5.

    Attributes:
        initial_ratio: alpha / beta at epoch 0.
        growth: factor applied to the ratio after every epoch (>= 1).
        max_ratio: cap of the ratio.
        total: alpha + beta, fixed.
    """

    initial_ratio: float = 3.33
    growth: float = 1.5
    max_ratio: float = 1e5
    total: float = 1.0

    def __post_init__(self) -> None:
        if not self.initial_ratio > 0:
            raise FieldError("PenaltySchedule", "initial_ratio",
                             f"PenaltySchedule.initial_ratio must be > 0, got {self.initial_ratio}")
        if not self.growth >= 1:
            raise FieldError("PenaltySchedule", "growth",
                             f"PenaltySchedule.growth must be >= 1, got {self.growth}")
        if not self.max_ratio >= self.initial_ratio:
            raise FieldError(
                "PenaltySchedule", "max_ratio",
                f"PenaltySchedule.max_ratio must be >= initial_ratio ({self.initial_ratio}), "
                f"got {self.max_ratio}"
            )
        if not self.total > 0:
            raise FieldError("PenaltySchedule", "total",
                             f"PenaltySchedule.total must be > 0, got {self.total}")

    def ratio(self, epoch: int) -> float:
        """Ratio alpha / beta after `epoch` completed epochs (epoch >= 0)."""
        if epoch < 0:
            raise ValueError(f"epoch: must be >= 0, got {epoch}")
        # Work in logs so huge epochs cannot overflow before the cap applies.
        log_ratio = math.log(self.initial_ratio) + epoch * math.log(self.growth)
        return min(math.exp(min(log_ratio, 700.0)), self.max_ratio)

    def alpha(self, epoch: int) -> float:
        """Weight of the risk loss at `epoch`."""
        r = self.ratio(epoch)
        return self.total * r / (1.0 + r)

    def beta(self, epoch: int) -> float:
        """Weight of the KL loss at `epoch`."""
        return self.total / (1.0 + self.ratio(epoch))

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the fields."""
        return asdict(self)


class SigmaSampler(str, Enum):
    """Training distribution p(sigma) of the risk level.

    UNIFORM: sigma ~ U(0, 1).
    LOG_UNIFORM: the reference's "log-uniform", sigma = (4 - 4^U) / 3 with U ~ U(0, 1); its
    density 3 / ((4 - 3 sigma) ln 4) grows with sigma, so high risk levels are seen more often.
    """

    UNIFORM = "uniform"
    LOG_UNIFORM = "log-uniform"


def sample_sigma(
    shape: tuple[int, ...] | torch.Size,
    sampler: SigmaSampler = SigmaSampler.LOG_UNIFORM,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Draw risk levels in [0, 1].

    Args:
        shape: output shape, e.g. (B,).
        sampler: which p(sigma).
        generator: torch generator for reproducible draws.

    Returns:
        (*shape) float32 risk levels.
    """
    sampler = SigmaSampler(sampler)
    u = torch.rand(tuple(shape), generator=generator)
    if sampler is SigmaSampler.UNIFORM:
        return u
    elif sampler is SigmaSampler.LOG_UNIFORM:
        return (4.0 - torch.pow(4.0, u)) / 3.0
    else:
        raise ValueError(f"sampler: unknown sigma sampler {sampler!r}")


def expected_risk_loss(offset: float, noise_std: float, asymmetry: float,
                       form: RhoForm = RhoForm.CONTINUOUS, points: int = 4001) -> float:
    """E[rho(offset + e)] for Gaussian noise e ~ N(0, noise_std^2), by quadrature.

    Args:
        offset: the systematic error d of r_hat - r.
        noise_std: standard deviation of the noise of r_hat - r (>= 0).
        asymmetry: the scale s of rho.
        form: rho's form.
        points: trapezoid nodes over +-8 standard deviations (the kinks of rho at 0 and
            1 / s cost the rule its higher order, not its convergence).
    """
    if not noise_std >= 0:
        raise ValueError(f"noise_std: must be >= 0, got {noise_std}")
    if noise_std == 0:
        return float(asymmetric_risk_loss(torch.tensor(offset, dtype=torch.float64),
                                          asymmetry, form))
    u = torch.linspace(-8.0, 8.0, points, dtype=torch.float64)
    weight = torch.exp(-0.5 * u * u)
    values = asymmetric_risk_loss(offset + noise_std * u, asymmetry, form)
    return float(torch.trapezoid(values * weight, u) / torch.trapezoid(weight, u))


def risk_loss_bias(noise_std: float, asymmetry: float,
                   form: RhoForm = RhoForm.CONTINUOUS) -> float:
    """Return the systematic error d* = argmin_d E[rho(d + e)], e ~ N(0, noise_std^2).

    A biased encoder trained on rho(r_hat - r) whose r_hat - r carries zero-mean noise of
    this size (the finite K1 of the target, the finite K2 of r_hat, what the network cannot
    fit) settles, without the KL term, at r_hat - r = d* on average, not at 0: the noise
    below zero costs s per unit, above 1 / s only 1 / e. d* is 0 for noise far below
    1 / s (rho is then s |e|, whose minimiser is the median) and grows about linearly in
    the noise above it (s = 200: 0.26, 0.58, 1.16 noise standard deviations at 0.01, 0.02,
    0.05). Found by a grid over [-1, 8] standard deviations refined by golden section.

    Args:
        noise_std: standard deviation of the noise (>= 0).
        asymmetry: the scale s of rho (> 0).
        form: rho's form.

    Returns:
        d*, in the units of the risk.
    """
    if not asymmetry > 0:
        raise ValueError(f"asymmetry: must be > 0, got {asymmetry}")
    if not noise_std >= 0:
        raise ValueError(f"noise_std: must be >= 0, got {noise_std}")
    if noise_std == 0:
        return 0.0
    step = noise_std / 20.0
    grid = [-noise_std + i * step for i in range(181)]
    losses = [expected_risk_loss(d, noise_std, asymmetry, form) for d in grid]
    best = min(range(len(grid)), key=losses.__getitem__)
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(40):
        a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
        if (expected_risk_loss(a, noise_std, asymmetry, form)
                < expected_risk_loss(b, noise_std, asymmetry, form)):
            hi = b
        else:
            lo = a
    return 0.5 * (lo + hi)
