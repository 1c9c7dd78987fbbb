"""Known-answer tests of the CEM planner's joins: the mean / std update and the risk objective.

The behaviour tests in test_planner.py cannot see these: with swapped smoothing weights, a
std that is never updated or the risk-sensitive objective replaced by the mean, the planner
still slows down for a pedestrian. Here the update is checked against a transcription of the
supplement's CEM step on a stub objective, and the objectives against hand-built costs.
"""

from __future__ import annotations

import torch

from models.cost import TTCCostConfig, ttc_cost
from models.risk import RiskMeasure, compute_risk
from planning.cem import CEMConfig, CEMPlanner, PlannerKind
from planning.dynamics import current_state, rollout
from planning.tracking import tracking_cost

DT_S = 0.1
STEPS = 45


class _FixedPredictor:
    """Returns the same futures whatever the plan (B, N, T, 2)."""

    def __init__(self, futures_m: torch.Tensor) -> None:
        self.futures_m = futures_m

    def sample(
        self,
        agent_past: torch.Tensor,
        robot_past: torch.Tensor,
        robot_plan: torch.Tensor,
        n_samples: int,
        sigma: float | None,
    ) -> torch.Tensor:
        return self.futures_m[:, :n_samples]


class _SpeedTargetPlanner(CEMPlanner):
    """CEM with a stub objective: squared distance of the velocity profile to a target speed."""

    TARGET_MPS = 10.0

    def objective(self, positions_m, velocities_mps, *args, **kwargs):  # type: ignore[no-untyped-def, override]
        return _speed_score(velocities_mps)


def _speed_score(velocities_mps: torch.Tensor) -> torch.Tensor:
    return (velocities_mps[..., 0] - _SpeedTargetPlanner.TARGET_MPS).square().sum(dim=-1)


def _robot_past(batch: int) -> torch.Tensor:
    """(B, 5, 2) robot past at 14 m/s along x."""
    x = torch.arange(-4, 1, dtype=torch.float32) * 14.0 * DT_S
    return torch.stack((x, torch.zeros(5)), dim=-1).expand(batch, 5, 2).clone()


def _far_futures(batch: int, n: int) -> torch.Tensor:
    return torch.full((batch, n, STEPS, 2), 500.0)


def _reference_cem(config: CEMConfig, robot_past: torch.Tensor, seed: int) -> torch.Tensor:
    """The supplement's CEM step written out: sample, keep elites, smooth mean AND std."""
    generator = torch.Generator().manual_seed(seed)
    b = robot_past.shape[0]
    pos0, vel0 = current_state(robot_past, config.dt_s)
    mean = torch.zeros(b, STEPS, 2)
    std = torch.tensor(config.accel_std_init_mps2).expand(b, STEPS, 2)
    s = config.smoothing
    for _ in range(config.num_iterations):
        noise = torch.randn(b, config.num_control_samples, STEPS, 2, generator=generator)
        controls = mean[:, None] + std[:, None] * noise
        _, velocities = rollout(pos0[:, None], vel0[:, None], controls, config.dt_s)
        scores = _speed_score(velocities)
        idx = torch.argsort(scores, dim=1)[:, : config.num_elites]
        elites = torch.stack([controls[i, idx[i]] for i in range(b)])
        mean = (1.0 - s) * elites.mean(dim=1) + s * mean  # new = 0.8 elite + 0.2 old
        std = (1.0 - s) * elites.std(dim=1) + s * std
    return mean


def test_cem_update_matches_the_written_out_step() -> None:
    # Three iterations: the std of iteration k shapes the samples of iteration k + 1, so a
    # std that is never updated changes the result; so do swapped smoothing weights.
    config = CEMConfig(num_control_samples=40, num_elites=8, num_iterations=3, smoothing=0.2)
    past = _robot_past(2)
    planner = _SpeedTargetPlanner(config)
    result = planner.solve(
        _FixedPredictor(_far_futures(2, 1)), past, past, torch.zeros(2, STEPS, 2), 1,
        generator=torch.Generator().manual_seed(7),
    )  # fmt: skip
    expected = _reference_cem(config, past, seed=7)
    torch.testing.assert_close(result.accel_mps2, expected, rtol=1e-5, atol=1e-5)


def test_cem_converges_to_the_target_speed() -> None:
    # From 14 m/s towards 10 m/s: the elite mean must decelerate and the std shrink, so
    # after 10 iterations the final speed is close to the target (a std stuck at 5 m/s^2
    # leaves the mean of 30 elites far noisier than this).
    config = CEMConfig(num_iterations=10)
    past = _robot_past(4)
    result = _SpeedTargetPlanner(config).solve(
        _FixedPredictor(_far_futures(4, 1)), past, past, torch.zeros(4, STEPS, 2), 1,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    mean_speed = result.velocities_mps[..., 0].mean(dim=1)
    assert float((mean_speed - _SpeedTargetPlanner.TARGET_MPS).abs().max()) < 0.3, mean_speed


def _one_collision_futures(n: int) -> torch.Tensor:
    """(1, n, T, 2): sample 0 stands in the robot's lane 30 m ahead, the others are far away."""
    futures = _far_futures(1, n)
    futures[0, 0, :, 0] = 30.0
    futures[0, 0, :, 1] = 0.0
    return futures


def test_objectives_are_mean_and_cvar_of_the_sample_costs() -> None:
    n = 4
    futures = _one_collision_futures(n)
    past = _robot_past(1)
    pos0, vel0 = current_state(past, DT_S)
    accel = torch.zeros(1, 2, STEPS, 2)
    accel[0, 1, :, 0] = -3.0  # second candidate brakes
    positions, velocities = rollout(pos0[:, None], vel0[:, None], accel, DT_S)
    reference, _ = rollout(pos0, vel0, torch.zeros(1, STEPS, 2), DT_S)
    agent_vel = torch.zeros_like(futures)
    planner = CEMPlanner(CEMConfig())
    ttc = TTCCostConfig()
    costs = ttc_cost(positions[:, :, None], velocities[:, :, None], futures[:, None],
                     agent_vel[:, None], ttc)  # (1, K=2, N)  # fmt: skip
    assert float(costs[0, :, 1:].max()) < 1e-6 < float(costs[0, :, 0].min())
    track = tracking_cost(positions, reference[:, None], 1e-2, 1.0, DT_S)
    neutral = planner.objective(
        positions, velocities, reference, futures, agent_vel, PlannerKind.RISK_NEUTRAL, None
    )
    sensitive = planner.objective(
        positions, velocities, reference, futures, agent_vel, PlannerKind.RISK_SENSITIVE, 0.9
    )
    # Hand-computed: the mean is a quarter of the colliding sample's cost; CVaR at 0.9 of
    # four equally weighted samples is the largest one.
    torch.testing.assert_close(neutral, track + costs[0, :, 0] / n)
    torch.testing.assert_close(sensitive, track + costs[0, :, 0])
    torch.testing.assert_close(sensitive, track + compute_risk(costs, 0.9, RiskMeasure.CVAR))


def _crossing_scene(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Agent past (1, 5, 2) and futures (1, n, T, 2): in sample 0 the pedestrian crosses the
    robot's lane at x = 40 m just when the robot, at 14 m/s, gets there (t = 2.5 s); in the
    others it stands 30 m off the road."""
    t = torch.arange(1, STEPS + 1) * DT_S
    futures = torch.zeros(1, n, STEPS, 2)
    futures[..., 0] = 40.0
    futures[..., 1] = -30.0
    futures[0, 0, :, 1] = -5.0 + 2.0 * t
    past_t = torch.arange(-4, 1) * DT_S
    agent_past = torch.stack((torch.full((5,), 40.0), -5.0 + 2.0 * past_t), dim=-1)[None]
    return agent_past, futures


def test_risk_sensitive_planner_slows_for_a_rare_crossing_the_mean_ignores() -> None:
    # 1 of 16 samples crosses in front of the robot. The mean sees 1/16 of its cost, CVaR at
    # 0.95 all of it. Same control-sample seed for both: were the risk-sensitive objective the
    # mean, both plans would be identical.
    from sim.kinematics import future_velocity

    n = 16
    past = _robot_past(1)
    agent_past, futures = _crossing_scene(n)
    reference, _ = rollout(*current_state(past, DT_S), torch.zeros(1, STEPS, 2), DT_S)
    predictor = _FixedPredictor(futures)
    planner = CEMPlanner()
    plans = {
        kind: planner.solve(
            predictor, agent_past, past, reference, n, kind, sigma, None,
            torch.Generator().manual_seed(0),
        )
        for kind, sigma in ((PlannerKind.RISK_NEUTRAL, None), (PlannerKind.RISK_SENSITIVE, 0.95))
    }  # fmt: skip
    agent_vel = future_velocity(agent_past.unsqueeze(1), futures, DT_S)

    def score(plan_kind: PlannerKind, kind: PlannerKind) -> float:
        plan = plans[plan_kind]
        sigma = 0.95 if kind is PlannerKind.RISK_SENSITIVE else None
        value = planner.objective(
            plan.positions_m[:, None], plan.velocities_mps[:, None], reference, futures,
            agent_vel, kind, sigma,
        )  # fmt: skip
        return float(value)

    neutral_x = float(plans[PlannerKind.RISK_NEUTRAL].positions_m[0, -1, 0])
    sensitive_x = float(plans[PlannerKind.RISK_SENSITIVE].positions_m[0, -1, 0])
    assert sensitive_x < neutral_x - 3.0, (sensitive_x, neutral_x)  # measured 56.0 vs 63.2
    # Each plan is the better one by its own planner's criterion (measured CVaR 0.97 vs 1.79,
    # mean 0.12 vs 0.45).
    cvar, mean = PlannerKind.RISK_SENSITIVE, PlannerKind.RISK_NEUTRAL
    assert score(cvar, cvar) < score(mean, cvar) - 0.3
    assert score(mean, mean) < score(cvar, mean)
