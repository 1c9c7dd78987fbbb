"""The paper's planning evaluation (Table 1, supplement figures).

Seeded episodes, CEM plans, ground-truth TTC cost of the optimised plan against the true
pedestrian future.

One row = (predictor, number of prediction samples, planner, sigma, pedestrian speed scale).
Every row uses the same episodes of its speed scale (same seed: common random numbers, so the
nominal and shifted episodes share pace draws) and the same control-sample seed. Episodes are
solved in batches sized so that a batch's (episodes x candidates x samples x steps) stays
under `chunk_elements`. Mean and 95% confidence interval (normal, 1.96 standard errors) of the
ground-truth TTC cost and of the tracking cost are reported per row.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Final, Protocol

import torch
from torch import Tensor

from planning.cem import CEMConfig, CEMPlanner, PlannerKind
from planning.predictor import OraclePredictor, Predictor
from planning.tracking import tracking_cost
from sim.config import SimConfig
from sim.dataset import DidacticData
from sim.kinematics import scene_ttc_cost
from sim.scenes import EvalScene, scene_episodes

SHIFT_SCALE: Final[float] = 0.75
"""The paper's test-time shift: both pedestrian speeds times 0.75 ("25% slower")."""


class PredictorKind(str, Enum):
    """Source of the planner's prediction samples."""

    CVAE = "cvae"  # unbiased CVAE samples
    RAP = "rap"  # risk-biased samples at the row's sigma
    ORACLE = "oracle"  # true model, knows the episode's favoured pace
    ORACLE_PRIOR = "oracle-prior"  # true model, favoured pace drawn from its prior


@dataclass(frozen=True)
class EvalRow:
    """One configuration of the prediction-planning stack.

    Attributes:
        predictor: sample source.
        n_samples: prediction samples per solve.
        planner: risk-neutral or risk-sensitive CEM.
        sigma: risk level (of the predictor for RAP, of the planner when risk-sensitive).
        speed_scale: pedestrian speed scale at test time (1 = as in training).
    """

    predictor: PredictorKind
    n_samples: int
    planner: PlannerKind
    sigma: float | None
    speed_scale: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "predictor", PredictorKind(self.predictor))
        object.__setattr__(self, "planner", PlannerKind(self.planner))
        if self.n_samples < 1:
            raise ValueError(f"EvalRow.n_samples must be >= 1, got {self.n_samples}")
        needs_sigma = self.predictor is PredictorKind.RAP or (
            self.planner is PlannerKind.RISK_SENSITIVE
        )
        if needs_sigma and self.sigma is None:
            raise ValueError(f"EvalRow: {self.predictor.value} / {self.planner.value} needs sigma")
        if self.sigma is not None and not 0 <= self.sigma <= 1:
            raise ValueError(f"EvalRow.sigma must lie in [0, 1], got {self.sigma}")
        if not self.speed_scale > 0:
            raise ValueError(f"EvalRow.speed_scale must be > 0, got {self.speed_scale}")

    @property
    def predictor_sigma(self) -> float | None:
        """Risk level given to the predictor (RAP only)."""
        return self.sigma if self.predictor is PredictorKind.RAP else None

    @property
    def planner_sigma(self) -> float | None:
        """Risk level of the planner (risk-sensitive only)."""
        return self.sigma if self.planner is PlannerKind.RISK_SENSITIVE else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        return {
            "predictor": self.predictor.value,
            "n_samples": self.n_samples,
            "planner": self.planner.value,
            "sigma": self.sigma,
            "speed_scale": self.speed_scale,
        }

    @classmethod
    def parse(cls, text: str) -> EvalRow:
        """Row from 'predictor,samples,planner,sigma,scale' ('-' for no sigma)."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 5:
            raise ValueError(f"row {text!r}: expected predictor,samples,planner,sigma,scale")
        sigma = None if parts[3] in ("-", "", "none") else float(parts[3])
        return cls(
            PredictorKind(parts[0]), int(parts[1]), PlannerKind(parts[2]), sigma, float(parts[4])
        )


def _row(p: str, n: int, k: str, s: float | None, scale: float) -> EvalRow:
    return EvalRow(PredictorKind(p), n, PlannerKind(k), s, scale)


TABLE1_ROWS: Final[list[EvalRow]] = [
    _row("cvae", 64, "risk-neutral", None, 1.0),
    _row("cvae", 64, "risk-neutral", None, SHIFT_SCALE),
    _row("cvae", 64, "risk-sensitive", 0.95, SHIFT_SCALE),
    _row("rap", 64, "risk-neutral", 0.95, SHIFT_SCALE),
    _row("cvae", 1, "risk-sensitive", 0.95, SHIFT_SCALE),
    _row("rap", 1, "risk-neutral", 0.95, SHIFT_SCALE),
]
"""The six rows of the paper's Table 1 (docs/design.md section 5)."""

TABLE1_PAPER: Final[dict[EvalRow, tuple[float, float]]] = dict(
    zip(
        TABLE1_ROWS,
        [(0.23, 0.01), (0.44, 0.02), (0.37, 0.02), (0.34, 0.02), (0.46, 0.02), (0.34, 0.02)],
        strict=True,
    )
)
"""Paper value (mean, +-) of each Table 1 row."""

ORACLE_ROWS: Final[list[EvalRow]] = [
    _row("oracle", 64, "risk-neutral", None, 1.0),
    _row("oracle", 64, "risk-neutral", None, SHIFT_SCALE),
    _row("oracle", 64, "risk-sensitive", 0.95, SHIFT_SCALE),
    _row("oracle", 1, "risk-sensitive", 0.95, SHIFT_SCALE),
    _row("oracle-prior", 64, "risk-neutral", None, SHIFT_SCALE),
    _row("oracle-prior", 64, "risk-sensitive", 0.95, SHIFT_SCALE),
    _row("oracle-prior", 1, "risk-sensitive", 0.95, SHIFT_SCALE),
]
"""Reference rows with the simulator's own model (no learned predictor)."""


def sweep_rows(
    samples: Iterable[int], sigma: float, speed_scale: float, with_rap: bool = True
) -> list[EvalRow]:
    """Rows of the cost-vs-samples figure: CVAE neutral, CVAE risk-sensitive, RAP neutral."""
    rows: list[EvalRow] = []
    for n in samples:
        rows.append(_row("cvae", n, "risk-neutral", None, speed_scale))
        rows.append(_row("cvae", n, "risk-sensitive", sigma, speed_scale))
        if with_rap:
            rows.append(_row("rap", n, "risk-neutral", sigma, speed_scale))
    return rows


class PredictorFactory(Protocol):
    """Builds the predictor of a row for one batch of episodes."""

    def __call__(
        self, kind: PredictorKind, episodes: DidacticData, sim_config: SimConfig, seed: int
    ) -> Predictor:
        """Predictor for `episodes` (drawn with `sim_config`), seeded with `seed`."""
        ...


def make_factory(learned: Callable[[int], Predictor] | None = None) -> PredictorFactory:
    """Build a factory serving the oracles itself and CVAE / RAP rows from `learned(seed)`.

    Args:
        learned: builds the trained (unbiased + biased) predictor with a given seed, or None
            when no checkpoints are available (CVAE / RAP rows then raise).
    """

    def factory(
        kind: PredictorKind, episodes: DidacticData, sim_config: SimConfig, seed: int
    ) -> Predictor:
        if kind is PredictorKind.ORACLE:
            return OraclePredictor.for_episodes(episodes, sim_config, know_pace=True, seed=seed)
        elif kind is PredictorKind.ORACLE_PRIOR:
            return OraclePredictor.for_episodes(episodes, sim_config, know_pace=False, seed=seed)
        elif kind in (PredictorKind.CVAE, PredictorKind.RAP):
            if learned is None:
                raise ValueError(
                    f"predictor {kind.value}: no trained checkpoints given "
                    "(pass --cvae and --biaser)"
                )
            return learned(seed)
        else:
            raise ValueError(f"predictor: unknown kind {kind!r}")

    return factory


@dataclass
class PlanEvalConfig:
    """Settings of a planning evaluation.

    Attributes:
        n_episodes: episodes per row (the paper: 500).
        seed: seed of the episodes, of the control samples and of the predictors.
        scene: evaluation scene (the paper's robustness experiment: "safer fast").
        chunk_elements: cap on episodes x candidates x samples x steps per batch.
        cem: planner parameters.
        sim: simulator parameters (each row overrides the pedestrian speed scale).
    """

    n_episodes: int = 500
    seed: int = 0
    scene: EvalScene = EvalScene.SAFER_FAST
    chunk_elements: int = 300_000
    cem: CEMConfig = field(default_factory=CEMConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        self.scene = EvalScene(self.scene)
        if self.n_episodes < 2:
            raise ValueError(f"PlanEvalConfig.n_episodes must be >= 2, got {self.n_episodes}")
        if self.chunk_elements < 1:
            raise ValueError(
                f"PlanEvalConfig.chunk_elements must be >= 1, got {self.chunk_elements}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        return {
            "n_episodes": self.n_episodes,
            "seed": self.seed,
            "scene": self.scene.value,
            "chunk_elements": self.chunk_elements,
            "cem": self.cem.to_dict(),
            "sim": self.sim.to_dict(),
        }


@dataclass
class RowResult:
    """Outcome of one row.

    Attributes:
        row: the configuration.
        ttc_cost: (E,) ground-truth TTC cost of each episode's optimised plan.
        tracking: (E,) tracking cost of each plan.
        wall_s: wall time of the row (solves and predictor calls).
        scene: the evaluation scene (the paper's values are those of "safer fast").
    """

    row: EvalRow
    ttc_cost: Tensor
    tracking: Tensor
    wall_s: float
    scene: EvalScene = EvalScene.SAFER_FAST

    @staticmethod
    def _mean_ci(x: Tensor) -> tuple[float, float]:
        x64 = x.double()
        return float(x64.mean()), 1.96 * float(x64.std()) / math.sqrt(x64.numel())

    @property
    def ttc_mean_ci(self) -> tuple[float, float]:
        """Mean and 95% CI half-width of the ground-truth TTC cost."""
        return self._mean_ci(self.ttc_cost)

    @property
    def tracking_mean_ci(self) -> tuple[float, float]:
        """Mean and 95% CI half-width of the tracking cost."""
        return self._mean_ci(self.tracking)

    def summary(self) -> dict[str, Any]:
        """Row, statistics, wall time and the paper's value where it has one."""
        ttc, ttc_ci = self.ttc_mean_ci
        trk, trk_ci = self.tracking_mean_ci
        paper = TABLE1_PAPER.get(self.row) if self.scene is EvalScene.SAFER_FAST else None
        return {
            **self.row.to_dict(),
            "scene": self.scene.value,
            "n_episodes": int(self.ttc_cost.numel()),
            "ttc_cost": ttc,
            "ttc_cost_ci95": ttc_ci,
            "tracking_cost": trk,
            "tracking_cost_ci95": trk_ci,
            "wall_s": self.wall_s,
            "ms_per_episode": 1e3 * self.wall_s / max(1, self.ttc_cost.numel()),
            "paper_ttc_cost": paper[0] if paper else None,
            "paper_ttc_cost_pm": paper[1] if paper else None,
        }


def evaluate_row(
    row: EvalRow,
    config: PlanEvalConfig,
    factory: PredictorFactory,
    on_chunk: Callable[[int], None] | None = None,
) -> RowResult:
    """Run one row over the seeded episodes of its speed scale.

    Args:
        row: the configuration.
        config: evaluation settings.
        factory: builds the row's predictor.
        on_chunk: called with the number of episodes done after each batch (progress bars).

    Returns:
        Per-episode costs and the wall time.
    """
    sim_cfg = config.sim.shifted(row.speed_scale)
    episodes = scene_episodes(config.scene, config.n_episodes, config.seed, sim_cfg)
    cem = config.cem
    per_episode = cem.num_control_samples * row.n_samples * sim_cfg.num_future
    chunk = max(1, config.chunk_elements // per_episode)
    planner = CEMPlanner(cem)
    generator = torch.Generator().manual_seed(config.seed)
    learned_box: list[Predictor] = []
    ttc_parts, track_parts = [], []
    start = time.perf_counter()
    for first in range(0, len(episodes), chunk):
        batch = episodes.subset(slice(first, first + chunk))
        if row.planner is PlannerKind.REFERENCE:
            # Baseline: the robot follows its reference; no predictor, no optimisation.
            positions = batch.robot_future
        else:
            positions = _plan(
                row, batch, sim_cfg, config, factory, planner, generator, first, learned_box
            )
        ttc_parts.append(
            scene_ttc_cost(
                batch.robot_past,
                positions,
                batch.agent_past,
                batch.agent_future,
                sim_cfg.dt_s,
                cem.ttc,
            )
        )
        track_parts.append(
            tracking_cost(
                positions,
                batch.robot_future,
                cem.tracking_weight_longitudinal,
                cem.tracking_weight_lateral,
                cem.dt_s,
            )
        )
        if on_chunk is not None:
            on_chunk(len(batch))
    wall = time.perf_counter() - start
    return RowResult(row, torch.cat(ttc_parts), torch.cat(track_parts), wall, config.scene)


def _plan(
    row: EvalRow,
    batch: DidacticData,
    sim_cfg: SimConfig,
    config: PlanEvalConfig,
    factory: PredictorFactory,
    planner: CEMPlanner,
    generator: torch.Generator,
    first: int,
    learned_box: list[Predictor],
) -> Tensor:
    """Optimised positions (B, T, 2) of one batch of episodes."""
    predictor: Predictor
    if row.predictor in (PredictorKind.CVAE, PredictorKind.RAP):
        # One learned predictor per row (its generator runs on across batches).
        if not learned_box:
            learned_box.append(factory(row.predictor, batch, sim_cfg, config.seed))
        predictor = learned_box[0]
    else:
        predictor = factory(row.predictor, batch, sim_cfg, config.seed + first)
    plan = planner.solve(
        predictor,
        batch.agent_past,
        batch.robot_past,
        batch.robot_future,
        row.n_samples,
        row.planner,
        row.planner_sigma,
        row.predictor_sigma,
        generator,
    )
    return plan.positions_m


def evaluate_rows(
    rows: list[EvalRow],
    config: PlanEvalConfig,
    factory: PredictorFactory,
    progress: bool = True,
) -> list[RowResult]:
    """Run several rows with a progress bar (episodes of all rows).

    Args:
        rows: configurations.
        config: evaluation settings.
        factory: builds each row's predictor.
        progress: show a rich progress bar.

    Returns:
        One result per row, in order.
    """
    from rich.progress import Progress

    results: list[RowResult] = []
    with Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task("planning episodes", total=len(rows) * config.n_episodes)
        for row in rows:
            bar.update(task, description=_label(row))
            results.append(evaluate_row(row, config, factory, lambda n: bar.advance(task, n)))
    return results


def _label(row: EvalRow) -> str:
    sigma = "-" if row.sigma is None else f"{row.sigma:g}"
    return (
        f"{row.predictor.value} x{row.n_samples} {row.planner.value} s={sigma} "
        f"v*{row.speed_scale:g}"
    )


def summaries(results: list[RowResult]) -> list[dict[str, Any]]:
    """Summary dictionary of every row."""
    return [r.summary() for r in results]


__all__ = [
    "ORACLE_ROWS",
    "SHIFT_SCALE",
    "TABLE1_PAPER",
    "TABLE1_ROWS",
    "EvalRow",
    "PlanEvalConfig",
    "PredictorFactory",
    "PredictorKind",
    "RowResult",
    "evaluate_row",
    "evaluate_rows",
    "make_factory",
    "summaries",
    "sweep_rows",
]
