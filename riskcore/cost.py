"""Time-to-collision (TTC) cost between the robot and a human, batched over leading dims.

Paper supplement, section "Time-to-collision cost".

At every step, with relative position (dx, dy) and relative velocity (dvx, dvy) under a constant
velocity assumption:
    dv~ = max(|dv|, eps),  t* = -(dvx dx + dvy dy) / dv~^2,
    if t* >= 0: d*^2 = (dvx dy - dvy dx)^2 / dv~^2   (closest approach in the future)
    else:       t* = 0, d*^2 = dx^2 + dy^2            (moving apart: current distance)
    J_t = scale * exp(-t*^2 / (2 lambda_t) - d*^2 / (2 lambda_d)).

One deliberate deviation, only where |dv| < eps: there the paper's d*^2 (true cross product
over eps^2) goes to 0 at any distance as dv -> 0, i.e. two agents moving in parallel at the
same velocity 50 m apart would get the maximal cost. We use the squared distance at the clamped
time t*, |d + t* dv|^2, which equals the paper's value whenever |dv| >= eps and tends to the
current distance as dv -> 0.

The trajectory cost reduces J_t over time: the mean (the paper), or a mean discounted over
*time* (the reference discounted over samples, docs/design.md section 5).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import Enum
from typing import Any

import torch
from torch import Tensor


class CostReduction(str, Enum):
    """How per-step costs become a trajectory cost."""

    MEAN = "mean"
    DISCOUNTED = "discounted"


@dataclass
class TTCCostConfig:
    """Parameters of the TTC cost (reference values of the didactic experiment).

    Attributes:
        lambda_t: time bandwidth lambda_t in s^2 (the paper's cost-map figure uses 0.2).
        lambda_d: distance bandwidth lambda_d in m^2.
        min_relative_speed_mps: eps of dv~ = max(dv, eps) (0.03 didactic, 0.1 WOMD).
        scale: factor on the cost.
        reduction: mean over steps, or time-discounted mean.
        discount_per_s: discount factor per second of the discounted mean, in (0, 1].
        dt_s: step duration in seconds (used by the discounted mean only).
    """

    lambda_t: float = 0.5
    lambda_d: float = 2.0
    min_relative_speed_mps: float = 0.03
    scale: float = 10.0
    reduction: CostReduction = CostReduction.MEAN
    discount_per_s: float = 0.6
    dt_s: float = 0.1

    def __post_init__(self) -> None:
        self.reduction = CostReduction(self.reduction)
        for name in ("lambda_t", "lambda_d", "min_relative_speed_mps", "scale", "dt_s"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"TTCCostConfig.{name} must be > 0, got {value}")
        if not 0 < self.discount_per_s <= 1:
            raise ValueError(
                f"TTCCostConfig.discount_per_s must lie in (0, 1], got {self.discount_per_s}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the fields."""
        out = asdict(self)
        out["reduction"] = self.reduction.value
        return out


def ttc_cost_per_step(
    robot_pos_m: Tensor,
    robot_vel_mps: Tensor,
    agent_pos_m: Tensor,
    agent_vel_mps: Tensor,
    config: TTCCostConfig | None = None,
) -> Tensor:
    """Instantaneous TTC cost at every step.

    Args:
        robot_pos_m: (..., T, 2) robot positions.
        robot_vel_mps: (..., T, 2) robot velocities.
        agent_pos_m: (..., T, 2) human positions (leading dims broadcast with the robot's,
            e.g. robot (B, 1, T, 2) against samples (B, N, T, 2)).
        agent_vel_mps: (..., T, 2) human velocities.
        config: cost parameters (defaults when None).

    Returns:
        (..., T) cost per step, in [0, scale].
    """
    cfg = config if config is not None else TTCCostConfig()
    # Component-wise with addcmul: fewer full-size temporaries than (..., 2) products and
    # sums (this kernel dominates the planner's time), and still autograd-safe (no in-place).
    dx = robot_pos_m[..., 0] - agent_pos_m[..., 0]
    dy = robot_pos_m[..., 1] - agent_pos_m[..., 1]
    dvx = robot_vel_mps[..., 0] - agent_vel_mps[..., 0]
    dvy = robot_vel_mps[..., 1] - agent_vel_mps[..., 1]
    dot = torch.addcmul(dvx * dx, dvy, dy)
    speed_sq = torch.addcmul(dvx * dvx, dvy, dvy)
    dist_sq = torch.addcmul(dx * dx, dy, dy)
    min_speed_sq = cfg.min_relative_speed_mps**2
    speed_sq_clamped = speed_sq.clamp(min=min_speed_sq)
    t_closest = -dot / speed_sq_clamped
    cross = torch.addcmul(dvx * dy, dvy, dx, value=-1.0)
    d_closest_sq = torch.square(cross) / speed_sq_clamped
    # min() then one comparison: the same test as (speed_sq < eps^2).any(), measured ~5x
    # cheaper on this CPU (a bool reduction is not vectorised).
    if bool(speed_sq.min() < min_speed_sq):
        slow = speed_sq < min_speed_sq
        # For dv >= eps, d*^2 above is the paper's (dvx dy - dvy dx)^2 / dv^2. For dv < eps
        # the paper's formula keeps the true cross product over eps^2 and so tends to 0
        # (maximal cost) at ANY distance when dv -> 0; evaluating d^2(t) = |d + t dv|^2 at
        # the clamped t instead tends to the current distance.
        at_t = (dist_sq + t_closest * (2 * dot + t_closest * speed_sq)).clamp(min=0.0)
        d_closest_sq = torch.where(slow, at_t, d_closest_sq)
    # Moving apart (t* < 0): t* = 0 and the current distance.
    d_closest_sq = torch.where(t_closest >= 0, d_closest_sq, dist_sq)
    t_closest = t_closest.clamp(min=0.0)
    exponent = torch.addcmul(
        d_closest_sq * (-0.5 / cfg.lambda_d), t_closest, t_closest, value=-0.5 / cfg.lambda_t
    )
    # exp() of float32 arguments below about -87 (a denormal or zero result) takes a slow
    # path, measured 50-170x slower than normal arguments on the 2-core machine; far-apart
    # pairs hit it at almost every step. Below -80 the cost is < 2e-34 * scale, so clamping
    # changes nothing measurable (nor the gradient, ~0 there either).
    return cfg.scale * torch.exp(exponent.clamp(min=-80.0))


def reduce_over_time(per_step: Tensor, config: TTCCostConfig | None = None) -> Tensor:
    """Trajectory cost from per-step costs.

    Args:
        per_step: (..., T) per-step costs.
        config: gives the reduction and, for the discounted mean, discount_per_s and dt_s.

    Returns:
        (...) trajectory cost.
    """
    cfg = config if config is not None else TTCCostConfig()
    if cfg.reduction is CostReduction.MEAN:
        return per_step.mean(dim=-1)
    elif cfg.reduction is CostReduction.DISCOUNTED:
        steps = torch.arange(per_step.shape[-1], dtype=per_step.dtype, device=per_step.device)
        discount = torch.pow(
            torch.tensor(cfg.discount_per_s, dtype=per_step.dtype), steps * cfg.dt_s
        )
        return (per_step * discount).sum(dim=-1) / discount.sum()
    else:
        raise ValueError(f"TTCCostConfig.reduction: unknown reduction {cfg.reduction!r}")


def ttc_cost(
    robot_pos_m: Tensor,
    robot_vel_mps: Tensor,
    agent_pos_m: Tensor,
    agent_vel_mps: Tensor,
    config: TTCCostConfig | None = None,
) -> Tensor:
    """Trajectory TTC cost (per-step cost reduced over time).

    Args:
        robot_pos_m: (..., T, 2) robot positions.
        robot_vel_mps: (..., T, 2) robot velocities.
        agent_pos_m: (..., T, 2) human positions (broadcast with the robot's leading dims).
        agent_vel_mps: (..., T, 2) human velocities.
        config: cost parameters (defaults when None).

    Returns:
        (...) trajectory cost.
    """
    per_step = ttc_cost_per_step(robot_pos_m, robot_vel_mps, agent_pos_m, agent_vel_mps, config)
    return reduce_over_time(per_step, config)


def finite_difference_velocity(
    pos_m: Tensor, dt_s: float, first_velocity: Tensor | None = None
) -> Tensor:
    """Backward finite-difference velocities of a position sequence.

    v[t] = (p[t] - p[t-1]) / dt for t >= 1; v[0] = first_velocity when given (e.g. from the
    last past position: (y[0] - x[-1]) / dt), else a copy of v[1].

    Args:
        pos_m: (..., T, 2) positions, T >= 2 unless first_velocity is given.
        dt_s: step duration in seconds.
        first_velocity: (..., 2) velocity at the first step (broadcastable), or None.

    Returns:
        (..., T, 2) velocities in m/s.
    """
    if dt_s <= 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    steps = pos_m.shape[-2]
    diffs = (pos_m[..., 1:, :] - pos_m[..., :-1, :]) / dt_s
    if first_velocity is not None:
        first = first_velocity.to(pos_m.dtype).expand(*pos_m.shape[:-2], 2).unsqueeze(-2)
    elif steps >= 2:
        first = diffs[..., :1, :]
    else:
        raise ValueError(f"pos_m: need at least 2 steps without first_velocity, got {steps}")
    return torch.cat((first, diffs), dim=-2)
