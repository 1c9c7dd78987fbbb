"""Cross-entropy-method (CEM) planner of the didactic experiment.

Paper section 5.2 and supplement "Planning with a biased prediction".

Control: longitudinal acceleration of a double integrator over the 45 future steps. Objective
of a candidate plan y_robot, over n prediction samples Y_i of the pedestrian:
    L(y_robot) = R(J(y_robot, Y), sigma) + ||y_robot - y_ref||_Q^2
with J the TTC cost. Risk-neutral planner: R = sample mean; risk-sensitive planner: R = CVaR
(Hong et al. estimator) at sigma. Following the reference (open-loop evaluation, no warm
start), each solve starts from zero acceleration, draws the predictions ONCE, conditioned on
that initial plan (constant velocity from the current state), then runs the CEM iterations:
sample 100 control sequences around the mean, keep the 30 with the lowest objective, move
mean and std towards the elites' with smoothing 0.2 (new = 0.8 elite + 0.2 old).
Everything is batched over episodes (B) and candidates (K) with torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any

import torch
from torch import Tensor

from models.risk import RiskMeasure, compute_risk
from planning.dynamics import current_state, rollout
from planning.predictor import Predictor
from planning.tracking import tracking_cost
from riskcore.cost import TTCCostConfig, reduce_over_time, ttc_cost_per_step
from sim.kinematics import future_velocity


class PlannerKind(str, Enum):
    """How the planner turns cost samples into a risk."""

    RISK_NEUTRAL = "risk-neutral"
    RISK_SENSITIVE = "risk-sensitive"
    REFERENCE = "reference"  # no optimisation: follow y_ref (evaluation baseline only)


@dataclass
class CEMConfig:
    """CEM planner parameters (reference values, docs/design.md section 5).

    Attributes:
        num_control_samples: candidate control sequences per iteration.
        num_elites: candidates kept per iteration.
        num_iterations: CEM iterations per solve.
        smoothing: weight of the previous mean / std in the update, in [0, 1).
        accel_std_init_mps2: initial (longitudinal, lateral) acceleration std; 0 lateral keeps
            the robot in its lane.
        tracking_weight_longitudinal: Q eigenvalue along the reference velocity.
        tracking_weight_lateral: Q eigenvalue across it.
        risk_measure: risk measure of the risk-sensitive planner.
        dt_s: step duration.
        ttc: TTC cost parameters.
        resample_predictions: draw new predictions at every iteration, conditioned on the
            current mean plan (the reference's `resample_prediction` option; default off, the
            paper draws them once per solve).
    """

    num_control_samples: int = 100
    num_elites: int = 30
    num_iterations: int = 10
    smoothing: float = 0.2
    accel_std_init_mps2: tuple[float, float] = (5.0, 0.0)
    tracking_weight_longitudinal: float = 1e-2
    tracking_weight_lateral: float = 1.0
    risk_measure: RiskMeasure = RiskMeasure.CVAR
    dt_s: float = 0.1
    ttc: TTCCostConfig = field(default_factory=TTCCostConfig)
    resample_predictions: bool = False

    def __post_init__(self) -> None:
        self.risk_measure = RiskMeasure(self.risk_measure)
        self.accel_std_init_mps2 = (
            float(self.accel_std_init_mps2[0]),
            float(self.accel_std_init_mps2[1]),
        )
        if isinstance(self.ttc, dict):
            self.ttc = TTCCostConfig(**self.ttc)
        for name in ("num_control_samples", "num_elites", "num_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"CEMConfig.{name} must be an int >= 1, got {value!r}")
        if self.num_elites > self.num_control_samples:
            raise ValueError(
                f"CEMConfig.num_elites ({self.num_elites}) must be <= num_control_samples "
                f"({self.num_control_samples})"
            )
        if not 0 <= self.smoothing < 1:
            raise ValueError(f"CEMConfig.smoothing must lie in [0, 1), got {self.smoothing}")
        if min(self.accel_std_init_mps2) < 0:
            raise ValueError(
                f"CEMConfig.accel_std_init_mps2 must be >= 0, got {self.accel_std_init_mps2}"
            )
        if not self.dt_s > 0:
            raise ValueError(f"CEMConfig.dt_s must be > 0, got {self.dt_s}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary of the fields."""
        out = asdict(self)
        out["risk_measure"] = self.risk_measure.value
        out["ttc"] = self.ttc.to_dict()
        out["accel_std_init_mps2"] = list(self.accel_std_init_mps2)
        return out


@dataclass
class PlanResult:
    """Outcome of one batched solve.

    Attributes:
        accel_mps2: (B, T, 2) optimised acceleration sequence (the final CEM mean).
        positions_m: (B, T, 2) planned robot positions.
        velocities_mps: (B, T, 2) planned robot velocities.
        predictions_m: (B, N, T, 2) the prediction samples the solve used.
        objective: (B,) planner objective of the final plan on those samples.
    """

    accel_mps2: Tensor
    positions_m: Tensor
    velocities_mps: Tensor
    predictions_m: Tensor
    objective: Tensor


ScoreFn = Callable[[int, Tensor, Tensor], Tensor]
"""score(iteration, current mean (B, T, D), candidate controls (B, K, T, D)) -> (B, K)."""


def cem_search(
    score: ScoreFn,
    mean: Tensor,
    std: Tensor,
    config: CEMConfig,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Run the CEM iterations, for any control dimension D and any objective.

    Each iteration draws `num_control_samples` candidates around the mean, keeps the
    `num_elites` with the lowest score and moves mean and std towards the elites'
    (new = (1 - smoothing) elite + smoothing old).

    Args:
        score: objective of the candidates (see `ScoreFn`).
        mean: (B, T, D) initial mean controls.
        std: (B, T, D) initial standard deviations.
        config: sample counts, iterations, smoothing.
        generator: torch generator of the candidates.

    Returns:
        (B, T, D) the final mean.
    """
    cfg = config
    b, steps, dim = mean.shape
    batch_idx = torch.arange(b).unsqueeze(-1)
    for iteration in range(cfg.num_iterations):
        noise = torch.randn(
            b, cfg.num_control_samples, steps, dim, generator=generator, dtype=mean.dtype
        )
        controls = mean.unsqueeze(1) + std.unsqueeze(1) * noise  # (B, K, T, D)
        scores = score(iteration, mean, controls)
        elite_idx = torch.topk(scores, cfg.num_elites, dim=1, largest=False).indices
        elites = controls[batch_idx, elite_idx]  # (B, E, T, D)
        elite_std = elites.std(dim=1) if cfg.num_elites > 1 else torch.zeros_like(mean)
        mean = (1 - cfg.smoothing) * elites.mean(dim=1) + cfg.smoothing * mean
        std = (1 - cfg.smoothing) * elite_std + cfg.smoothing * std
    return mean


class CEMPlanner:
    """Batched CEM planner (see module docs).

    Args:
        config: planner parameters.
    """

    def __init__(self, config: CEMConfig | None = None) -> None:
        self.config = config if config is not None else CEMConfig()

    def objective(
        self,
        positions_m: Tensor,
        velocities_mps: Tensor,
        reference_m: Tensor,
        agent_m: Tensor,
        agent_vel_mps: Tensor,
        kind: PlannerKind,
        sigma: float | None,
    ) -> Tensor:
        """Planner objective of candidate plans.

        Args:
            positions_m: (B, K, T, 2) candidate robot positions.
            velocities_mps: (B, K, T, 2) candidate robot velocities.
            reference_m: (B, T, 2) reference positions.
            agent_m: (B, N, T, 2) prediction samples.
            agent_vel_mps: (B, N, T, 2) their velocities.
            kind: risk-neutral (mean) or risk-sensitive (risk measure at sigma).
            sigma: risk level of the risk-sensitive planner.

        Returns:
            (B, K) objective.
        """
        cfg = self.config
        per_step = ttc_cost_per_step(
            positions_m.unsqueeze(2),
            velocities_mps.unsqueeze(2),
            agent_m.unsqueeze(1),
            agent_vel_mps.unsqueeze(1),
            cfg.ttc,
        )  # (B, K, N, T)
        costs = reduce_over_time(per_step, cfg.ttc)  # (B, K, N)
        if kind is PlannerKind.RISK_NEUTRAL:
            risk = costs.mean(dim=-1)
        elif kind is PlannerKind.RISK_SENSITIVE:
            if sigma is None:
                raise ValueError("sigma: the risk-sensitive planner needs a risk level")
            risk = compute_risk(costs, sigma, cfg.risk_measure)
        else:
            raise ValueError(f"kind: unknown planner kind {kind!r}")
        track = tracking_cost(
            positions_m,
            reference_m.unsqueeze(1),
            cfg.tracking_weight_longitudinal,
            cfg.tracking_weight_lateral,
            cfg.dt_s,
        )
        return risk + track

    def _predict(
        self,
        predictor: Predictor,
        agent_past_m: Tensor,
        robot_past_m: Tensor,
        pos0: Tensor,
        vel0: Tensor,
        mean: Tensor,
        n_samples: int,
        predictor_sigma: float | None,
    ) -> tuple[Tensor, Tensor]:
        """Prediction samples (B, N, T, 2) for the mean plan, and their velocities."""
        plan, _ = rollout(pos0, vel0, mean, self.config.dt_s)
        with torch.no_grad():
            predictions = predictor.sample(
                agent_past_m, robot_past_m, plan, n_samples, predictor_sigma
            ).to(mean.dtype)
        agent_vel = future_velocity(agent_past_m.unsqueeze(1), predictions, self.config.dt_s)
        return predictions, agent_vel

    def solve(
        self,
        predictor: Predictor,
        agent_past_m: Tensor,
        robot_past_m: Tensor,
        reference_m: Tensor,
        n_samples: int,
        kind: PlannerKind = PlannerKind.RISK_NEUTRAL,
        planner_sigma: float | None = None,
        predictor_sigma: float | None = None,
        generator: torch.Generator | None = None,
    ) -> PlanResult:
        """Optimise the robot's plan for a batch of episodes.

        Args:
            predictor: source of prediction samples.
            agent_past_m: (B, P, 2) observed pedestrian past.
            robot_past_m: (B, P, 2) robot past (the last step is the current state).
            reference_m: (B, T, 2) reference trajectory of the future steps.
            n_samples: prediction samples per episode.
            kind: risk-neutral or risk-sensitive planner.
            planner_sigma: risk level of the risk-sensitive planner.
            predictor_sigma: risk level passed to the predictor (RAP), None for unbiased.
            generator: torch generator of the control samples.

        Returns:
            The optimised plans.
        """
        cfg = self.config
        kind = PlannerKind(kind)
        if kind is PlannerKind.REFERENCE:
            raise ValueError("kind: the reference plan is not optimised; evaluate y_ref directly")
        b, steps = reference_m.shape[0], reference_m.shape[1]
        pos0, vel0 = current_state(robot_past_m, cfg.dt_s)
        mean = torch.zeros(b, steps, 2, dtype=reference_m.dtype)
        std = torch.tensor(cfg.accel_std_init_mps2, dtype=reference_m.dtype).expand(b, steps, 2)
        # Predictions drawn once, conditioned on the initial plan (zero acceleration), unless
        # resample_predictions redraws them for the current mean plan at every iteration.
        predictions, agent_vel = self._predict(
            predictor, agent_past_m, robot_past_m, pos0, vel0, mean, n_samples, predictor_sigma
        )
        state = {"predictions": predictions, "agent_vel": agent_vel}

        def score(iteration: int, mean_now: Tensor, controls: Tensor) -> Tensor:
            if cfg.resample_predictions and iteration > 0:
                state["predictions"], state["agent_vel"] = self._predict(
                    predictor,
                    agent_past_m,
                    robot_past_m,
                    pos0,
                    vel0,
                    mean_now,
                    n_samples,
                    predictor_sigma,
                )
            positions, velocities = rollout(
                pos0.unsqueeze(1), vel0.unsqueeze(1), controls, cfg.dt_s
            )
            return self.objective(
                positions,
                velocities,
                reference_m,
                state["predictions"],
                state["agent_vel"],
                kind,
                planner_sigma,
            )

        mean = cem_search(score, mean, std, cfg, generator)
        predictions, agent_vel = state["predictions"], state["agent_vel"]
        positions, velocities = rollout(pos0, vel0, mean, cfg.dt_s)
        final = self.objective(
            positions.unsqueeze(1),
            velocities.unsqueeze(1),
            reference_m,
            predictions,
            agent_vel,
            kind,
            planner_sigma,
        ).squeeze(1)
        return PlanResult(mean, positions, velocities, predictions, final)
