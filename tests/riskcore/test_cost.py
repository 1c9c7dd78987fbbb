"""Known-answer tests of the TTC cost (models/cost.py), each case computed by hand."""

from __future__ import annotations

import math

import pytest
import torch

from riskcore.cost import (
    CostReduction,
    TTCCostConfig,
    finite_difference_velocity,
    ttc_cost,
    ttc_cost_per_step,
)

CFG = TTCCostConfig(lambda_t=0.5, lambda_d=2.0, min_relative_speed_mps=0.03, scale=10.0)


def _expected(t: float, d_sq: float) -> float:
    return 10.0 * math.exp(-t * t / (2 * 0.5) - d_sq / (2 * 2.0))


def _one(robot_p, robot_v, agent_p, agent_v, cfg: TTCCostConfig = CFG) -> float:
    def t(x: tuple[float, float]) -> torch.Tensor:
        return torch.tensor([x], dtype=torch.float64)  # (T=1, 2)

    return ttc_cost_per_step(t(robot_p), t(robot_v), t(agent_p), t(agent_v), cfg).item()


@pytest.mark.parametrize(
    ("robot_p", "robot_v", "agent_p", "agent_v", "t_star", "d_sq"),
    [
        # Head-on: 20 m apart closing at 20 m/s -> collision in 1 s at zero distance.
        ((0, 0), (10, 0), (20, 0), (-10, 0), 1.0, 0.0),
        # Crossing, collision: both reach (10, 0) at t = 1 s.
        ((0, 0), (10, 0), (10, -5), (0, 5), 1.0, 0.0),
        # Crossing, near miss: d = (-10, 6), dv = (10, -5): t* = 130/125, d*^2 = (60-50)^2/125.
        ((0, 0), (10, 0), (10, -6), (0, 5), 130 / 125, 100 / 125),
        # Parallel, different speeds, lateral offset 3 m, robot behind by 10 m:
        # t* = 10 * 5 / 25 = 2 s, closest distance 3 m.
        ((0, 0), (6, 0), (10, 3), (1, 0), 2.0, 9.0),
        # Receding: robot ahead and moving away -> t* < 0, fall back to current distance.
        ((1, 1), (10, 0), (0, 0), (0, 0), 0.0, 2.0),
        # Zero relative speed, 3 m apart: t* = 0 and the current distance (see module docs).
        ((0, 0), (1, 0), (0, 3), (1, 0), 0.0, 9.0),
    ],
    ids=[
        "head-on",
        "crossing-collision",
        "crossing-near-miss",
        "parallel-overtake",
        "receding",
        "zero-relative-speed",
    ],
)
def test_ttc_cost_hand_computed(robot_p, robot_v, agent_p, agent_v, t_star, d_sq) -> None:
    assert _one(robot_p, robot_v, agent_p, agent_v) == pytest.approx(
        _expected(t_star, d_sq), rel=1e-12, abs=1e-12
    )


def test_small_relative_speed_above_eps_matches_paper_formula() -> None:
    # dv = 0.05 > eps = 0.03: d = (-1, 2), dv = (0.05, 0): t* = 0.05 / 0.0025 = 20 s,
    # d*^2 = (0.05 * 2)^2 / 0.0025 = 4.
    assert _one((0, 0), (1.05, 0), (1, 2), (1, 0)) == pytest.approx(_expected(20.0, 4.0), rel=1e-9)


def test_relative_speed_below_eps_is_continuous_towards_distance_cost() -> None:
    # dv = 0.01 < eps: t* = 0.01 / 0.03^2 = 11.1 s, d*^2 = |d + t* dv|^2 = (-1 + 0.111)^2 + 4.
    t_star = 0.01 / 0.03**2
    d_sq = (-1 + 0.01 * t_star) ** 2 + 4.0
    assert _one((0, 0), (1.01, 0), (1, 2), (1, 0)) == pytest.approx(_expected(t_star, d_sq))


def test_symmetric_in_the_two_agents() -> None:
    a = _one((0, 0), (10, 0), (10, -6), (0, 5))
    b = _one((10, -6), (0, 5), (0, 0), (10, 0))
    assert a == pytest.approx(b, rel=1e-12)


def test_mean_and_discounted_reductions() -> None:
    # Two steps: head-on (t*=1, d=0) then receding at distance^2 2.
    robot_p = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    robot_v = torch.tensor([[10.0, 0.0], [10.0, 0.0]], dtype=torch.float64)
    agent_p = torch.tensor([[20.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    agent_v = torch.tensor([[-10.0, 0.0], [0.0, 0.0]], dtype=torch.float64)
    c0, c1 = _expected(1.0, 0.0), _expected(0.0, 2.0)
    assert ttc_cost(robot_p, robot_v, agent_p, agent_v, CFG).item() == pytest.approx((c0 + c1) / 2)
    disc = TTCCostConfig(reduction=CostReduction.DISCOUNTED, discount_per_s=0.5, dt_s=1.0)
    expected = (c0 + 0.5 * c1) / 1.5  # weights 0.5^0 and 0.5^1 (over time, not samples)
    assert ttc_cost(robot_p, robot_v, agent_p, agent_v, disc).item() == pytest.approx(expected)
    # steps of 0.25 s: the second step is discounted by 0.5^0.25 (per second, not per step)
    quarter = TTCCostConfig(reduction=CostReduction.DISCOUNTED, discount_per_s=0.5, dt_s=0.25)
    weight = 0.5**0.25
    assert ttc_cost(robot_p, robot_v, agent_p, agent_v, quarter).item() == pytest.approx(
        (c0 + weight * c1) / (1 + weight))


def test_broadcasts_robot_against_samples() -> None:
    gen = torch.Generator().manual_seed(0)
    b, n, t = 3, 5, 7
    robot_p, robot_v = (
        torch.randn(b, 1, t, 2, generator=gen),
        torch.randn(b, 1, t, 2, generator=gen),
    )
    agent_p, agent_v = (
        torch.randn(b, n, t, 2, generator=gen),
        torch.randn(b, n, t, 2, generator=gen),
    )
    out = ttc_cost(robot_p, robot_v, agent_p, agent_v, CFG)
    assert out.shape == (b, n)
    loop = ttc_cost(robot_p[1, 0], robot_v[1, 0], agent_p[1, 3], agent_v[1, 3], CFG)
    torch.testing.assert_close(out[1, 3], loop)


def test_finite_difference_velocity() -> None:
    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 1.0]])
    vel = finite_difference_velocity(pos, 0.5)
    torch.testing.assert_close(vel, torch.tensor([[2.0, 0.0], [2.0, 0.0], [4.0, 2.0]]))
    vel0 = finite_difference_velocity(pos, 0.5, first_velocity=torch.tensor([7.0, -1.0]))
    torch.testing.assert_close(vel0[0], torch.tensor([7.0, -1.0]))
    torch.testing.assert_close(vel0[1:], vel[1:])


@pytest.mark.parametrize(
    "kwargs",
    [{"lambda_t": 0.0}, {"scale": -1.0}, {"discount_per_s": 1.5}, {"reduction": "max"}],
    ids=["lambda_t", "scale", "discount", "reduction"],
)
def test_config_validation(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        TTCCostConfig(**kwargs)


def test_gradients_match_finite_differences() -> None:
    gen = torch.Generator().manual_seed(4)
    agent_p = (torch.randn(3, 6, 2, generator=gen, dtype=torch.float64) * 3).requires_grad_()
    agent_v = torch.randn(3, 6, 2, generator=gen, dtype=torch.float64).requires_grad_()
    robot_p = torch.randn(1, 6, 2, generator=gen, dtype=torch.float64)
    robot_v = torch.tensor([[[5.0, 0.0]]], dtype=torch.float64).expand(1, 6, 2)

    def f(p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return ttc_cost(robot_p, robot_v, p, v, CFG)

    assert torch.autograd.gradcheck(f, (agent_p, agent_v))
