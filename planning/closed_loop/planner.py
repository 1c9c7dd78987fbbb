"""The CEM planner on a route: a longitudinal plan along the ego's path, batched over scenes.

Control: the ego's acceleration along its path over the horizon (80 steps of 0.1 s), held
over blocks of `knot_steps` (0.5 s), the speed kept in [0, v_max] (no reversing). Candidate
plans are drawn and refined by the didactic planner's CEM loop (`planning.cem.cem_search`,
same settings by default); a plan's positions and velocities come from the path (a table of
points every 0.5 m, linearly interpolated). Objective of a candidate, over n forecasts Y_i
of the predicted agent:

    L = R(J(plan, Y)) + sum_m J(plan, c_m) + tracking + comfort

- J: the TTC cost (`riskcore.cost`) with the forecaster's cost settings (WOMD: min relative
  speed 0.1 m/s, scale 10), per step then mean over the horizon;
- R: mean over the samples (risk-neutral) or CVaR at sigma (risk-sensitive, `models.risk`);
- c_m: up to `max_others` other agents within `others_radius_m`, each moving on at its
  current velocity (no forecaster for them; the route-following baseline ignores them too);
- tracking: the didactic quadratic cost (`planning.tracking`, q_long 1e-2) against a
  reference that leaves the current position at the desired speed;
- comfort: mean squared acceleration and jerk, weighted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from models.risk import compute_risk
from planning.cem import CEMConfig, PlannerKind, cem_search
from planning.tracking import reference_directions
from riskcore.cost import TTCCostConfig, reduce_over_time, ttc_cost_per_step
from synth.paths import Path

CHUNK_ELEMENTS: int = 96_000
"""Candidate x agent x step elements of one TTC pass (see `RoutePlanner.ttc_costs`)."""
TABLE_STEP_M: float = 0.5
"""Spacing of the path tables the candidates are evaluated on."""
CELL_FLOATS: int = 8
"""float32 per path-table cell (six used, padded to 32 bytes)."""


@dataclass
class RoutePlannerConfig:
    """Settings of the route planner (defaults: the didactic CEM's, plus what a road needs).

    Attributes:
        cem: the CEM settings (100 candidates, 30 elites, 10 iterations, smoothing 0.2, an
            initial acceleration std of 5 m/s^2; the lateral std and weight are unused).
        horizon_steps: plan length (80 steps = 8 s).
        knot_steps: the plan's acceleration is held over blocks of this many steps (5 =
            0.5 s, the replanning period): CEM searches 16 values instead of 80, so its
            candidates are smooth enough for a jerk cost to rank them.
        warm_std_mps2: initial std of a solve warm-started from the previous plan (the
            first solve of an episode starts from zero acceleration with the CEM's std).
        accel_min_mps2, accel_max_mps2: bounds on the candidates' accelerations (the synth
            engine's emergency braking and maximum acceleration).
        max_speed_mps: speed cap.
        accel_weight: weight of the mean squared acceleration.
        jerk_weight: weight of the mean squared jerk.
        ttc_weight: weight of the TTC terms against tracking and comfort.
        max_others: other agents costed at constant velocity (0: the predicted one only).
        others_radius_m: how near (to the ego, now) an agent must be to count.
        ttc: TTC cost settings (the forecaster's when it has them).
    """

    cem: CEMConfig = field(default_factory=CEMConfig)
    horizon_steps: int = 80
    knot_steps: int = 5
    warm_std_mps2: float = 1.0
    accel_min_mps2: float = -8.0
    accel_max_mps2: float = 4.0
    max_speed_mps: float = 20.0
    accel_weight: float = 1e-2
    jerk_weight: float = 1e-3
    ttc_weight: float = 10.0
    max_others: int = 2
    others_radius_m: float = 40.0
    ttc: TTCCostConfig = field(
        default_factory=lambda: TTCCostConfig(min_relative_speed_mps=0.1, scale=10.0)
    )

    def __post_init__(self) -> None:
        if isinstance(self.cem, dict):
            self.cem = CEMConfig(**self.cem)
        if isinstance(self.ttc, dict):
            self.ttc = TTCCostConfig(**self.ttc)
        if self.knot_steps < 1:
            raise ValueError(f"knot_steps must be >= 1, got {self.knot_steps}")
        if self.horizon_steps < 2:
            raise ValueError(f"horizon_steps must be >= 2, got {self.horizon_steps}")
        if not self.accel_min_mps2 < 0 < self.accel_max_mps2:
            raise ValueError("accel bounds must satisfy accel_min < 0 < accel_max")
        if not self.max_speed_mps > 0:
            raise ValueError(f"max_speed_mps must be > 0, got {self.max_speed_mps}")
        names = ("accel_weight", "jerk_weight", "others_radius_m", "warm_std_mps2", "ttc_weight")
        for name in names:
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.max_others < 0:
            raise ValueError(f"max_others must be >= 0, got {self.max_others}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dictionary."""
        out = asdict(self)
        out["cem"] = self.cem.to_dict()
        out["ttc"] = self.ttc.to_dict()
        return out


@dataclass
class PathTables:
    """Each scene's ego path sampled every TABLE_STEP_M from s_lo_m (torch).

    `cells` packs, per table point, what a lookup needs in one gather: the point, the step to
    the next point and the unit heading, padded to eight float32 (32 bytes, a size numpy's
    take copies with one move per item): (S, G, 8) = (x, y, x1 - x, y1 - y, cos, sin, 0, 0).
    """

    s_lo_m: Tensor  # (S,)
    xy_m: Tensor  # (S, G, 2)
    unit: Tensor  # (S, G, 2)
    cells: Tensor = field(init=False)  # (S, G, 8)

    def __post_init__(self) -> None:
        step = torch.zeros_like(self.xy_m)
        step[:, :-1] = self.xy_m[:, 1:] - self.xy_m[:, :-1]
        pad = torch.zeros_like(self.xy_m)
        self.cells = torch.cat([self.xy_m, step, self.unit, pad], -1).contiguous()
        rows = self.cells.reshape(-1, CELL_FLOATS).numpy()
        self._items = rows.view(np.dtype((np.void, rows.itemsize * CELL_FLOATS))).reshape(-1)
        self._lo = self.s_lo_m.numpy()

    @staticmethod
    def of(paths: list[Path], s_now_m: np.ndarray, span_m: float) -> PathTables:
        """Tables from 2 m behind each ego to span_m ahead (paths extrapolate at the ends)."""
        g = int(np.ceil((span_m + 2.0) / TABLE_STEP_M)) + 2
        lo = np.asarray(s_now_m, dtype=np.float64) - 2.0
        grid = lo[:, None] + TABLE_STEP_M * np.arange(g)[None]
        xy = np.stack([p.xy_at(grid[k]) for k, p in enumerate(paths)])
        head = np.stack([p.heading_at(grid[k]) for k, p in enumerate(paths)])
        unit = np.stack([np.cos(head), np.sin(head)], axis=-1)
        return PathTables(
            torch.from_numpy(lo).float(),
            torch.from_numpy(xy).float(),
            torch.from_numpy(unit).float(),
        )

    def gather(self, flat: np.ndarray) -> Tensor:
        """(E, 8) cells at flat indices into (S * G): `cells.reshape(-1, 8)[flat]`.

        Each cell's eight float32 are moved as one 32-byte item by numpy's take (a size it
        copies with one move per item; 24-byte items take a generic copy, 1.7x slower here).
        """
        picked = self._items.take(flat)
        return torch.from_numpy(picked.view(np.float32).reshape(-1, CELL_FLOATS))

    def evaluate(self, s_m: Tensor, v_mps: Tensor) -> tuple[Tensor, Tensor]:
        """Positions and velocities (S, ..., T, 2) at arc lengths / speeds (S, ..., T).

        Linear interpolation between the two table points around each arc length (clamped
        to the table), the velocity along the heading of the point below. The index
        arithmetic runs in numpy (float32, the same operations as torch's, so the same
        values), the interpolation in torch's addcmul. The results are views of one
        (2, S, ..., T) block per output, x then y: each component is contiguous, which the
        TTC kernel and the tracking term read one at a time.
        """
        s_m, v_mps = s_m.detach().float(), v_mps.detach().float()  # the tables' float32
        s, g = s_m.shape[0], self.xy_m.shape[1]
        lead = s_m.shape[1:]
        rel = s_m.numpy() - self._lo.reshape(s, *([1] * len(lead)))
        rel /= TABLE_STEP_M
        np.clip(rel, 0.0, g - 1.001, out=rel)
        rel = rel.reshape(s, -1)
        i0 = np.floor(rel)
        frac = torch.from_numpy(np.subtract(rel, i0, out=rel).reshape(-1))
        flat = i0.astype(np.intp)
        flat += g * np.arange(s)[:, None]
        cell = self.gather(flat.reshape(-1))
        e = cell.shape[0]
        pos = torch.empty(2, e)
        vel = torch.empty(2, e)
        speed = v_mps.reshape(-1)
        torch.addcmul(cell[:, 0], frac, cell[:, 2], out=pos[0])
        torch.addcmul(cell[:, 1], frac, cell[:, 3], out=pos[1])
        torch.mul(cell[:, 4], speed, out=vel[0])
        torch.mul(cell[:, 5], speed, out=vel[1])
        shape = (2, *s_m.shape)
        order = (*range(1, len(shape)), 0)
        return pos.view(shape).permute(order), vel.view(shape).permute(order)


def longitudinal_rollout(
    s0_m: Tensor, v0_mps: Tensor, accel_mps2: Tensor, dt_s: float, v_max_mps: float
) -> tuple[Tensor, Tensor, Tensor]:
    """Arc lengths, speeds and effective accelerations (..., T) from accelerations (..., T).

    Semi-implicit Euler as the synth engine (v += a dt, then s += v dt), the speed clipped to
    [0, v_max] (the effective acceleration is the speed change over dt).
    """
    v = (v0_mps.unsqueeze(-1) + dt_s * torch.cumsum(accel_mps2, dim=-1)).clamp(0.0, v_max_mps)
    s = s0_m.unsqueeze(-1) + dt_s * torch.cumsum(v, dim=-1)
    prev = torch.cat([v0_mps.unsqueeze(-1), v[..., :-1]], dim=-1)
    return s, v, (v - prev) / dt_s


@dataclass
class PlanInputs:
    """What one replanning step of S scenes gives the planner (layout frame, torch float32).

    Attributes:
        paths: each scene's ego path tables.
        s0_m, v0_mps, a0_mps2: (S,) ego state now.
        v_ref_mps: (S,) desired speed.
        forecasts_m, forecast_vel_mps: (S, N, T, 2) predicted-agent samples, or None.
        others_m, others_vel_mps: (S, M, T, 2) constant-velocity others, or None.
        others_valid: (S, M) bool.
    """

    paths: PathTables
    s0_m: Tensor
    v0_mps: Tensor
    a0_mps2: Tensor
    v_ref_mps: Tensor
    forecasts_m: Tensor | None = None
    forecast_vel_mps: Tensor | None = None
    others_m: Tensor | None = None
    others_vel_mps: Tensor | None = None
    others_valid: Tensor | None = None


class RoutePlanner:
    """Batched CEM over longitudinal plans (see module docs)."""

    def __init__(self, config: RoutePlannerConfig | None = None) -> None:
        self.config = config if config is not None else RoutePlannerConfig()

    def reference(self, inputs: PlanInputs) -> Tensor:
        """(S, T, 2) reference positions: from the ego now, at the desired speed."""
        cfg = self.config
        dt = cfg.cem.dt_s
        steps = torch.arange(1, cfg.horizon_steps + 1, dtype=torch.float32) * dt
        s_ref = inputs.s0_m[:, None] + inputs.v_ref_mps[:, None] * steps[None]
        pos, _ = inputs.paths.evaluate(s_ref, inputs.v_ref_mps[:, None].expand_as(s_ref))
        return pos

    def objective(
        self,
        inputs: PlanInputs,
        accel: Tensor,
        kind: PlannerKind,
        sigma: float | None,
        reference_m: Tensor,
        direction: Tensor | None = None,
    ) -> Tensor:
        """(S, K) objective of candidate accelerations (S, K, T).

        `direction`: the reference's directions (`planning.tracking.reference_directions`),
        computed here when not given.
        """
        if direction is None:
            direction = reference_directions(reference_m, self.config.cem.dt_s)
        total, pos, vel = self.route_terms(inputs, accel, reference_m, direction)
        cfg = self.config
        if kind is PlannerKind.REFERENCE:
            return total
        agents, agents_vel, n = [], [], 0
        if inputs.forecasts_m is not None:
            assert inputs.forecast_vel_mps is not None
            agents.append(inputs.forecasts_m)
            agents_vel.append(inputs.forecast_vel_mps)
            n = inputs.forecasts_m.shape[1]
        if inputs.others_m is not None:
            assert inputs.others_vel_mps is not None and inputs.others_valid is not None
            agents.append(inputs.others_m)
            agents_vel.append(inputs.others_vel_mps)
        if not agents:
            return total
        # One pass over the forecasts and the constant-velocity others together.
        costs = self.ttc_costs(pos, vel, torch.cat(agents, 1), torch.cat(agents_vel, 1))
        if n:
            if kind is PlannerKind.RISK_SENSITIVE:
                if sigma is None:
                    raise ValueError("sigma: the risk-sensitive planner needs a risk level")
                risk = compute_risk(costs[..., :n], sigma, cfg.cem.risk_measure)
            else:
                risk = costs[..., :n].mean(-1)
            total = total + cfg.ttc_weight * risk
        if inputs.others_m is not None:
            assert inputs.others_valid is not None
            other = (costs[..., n:] * inputs.others_valid[:, None].float()).sum(-1)
            total = total + cfg.ttc_weight * other
        return total

    def route_terms(
        self, inputs: PlanInputs, accel: Tensor, reference_m: Tensor, direction: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Tracking + comfort (S, K) of accelerations (S, K, T), positions, velocities (S, K, T, 2).

        `longitudinal_rollout`, `PathTables.evaluate`, `tracking_cost_along` and the comfort
        terms with the same float32 operations in the same order, most of them in place
        (where the plain expressions allocate a tensor per step), and per component: the
        same values (tested).
        """
        cfg = self.config
        dt = cfg.cem.dt_s
        v0 = inputs.v0_mps[:, None, None]
        # rollout: v = clamp(v0 + dt cumsum(a)), s = s0 + dt cumsum(v), a_eff = dv / dt
        v = torch.cumsum(accel, -1).mul_(dt).add_(v0).clamp_(0.0, cfg.max_speed_mps)
        s = torch.cumsum(v, -1).mul_(dt).add_(inputs.s0_m[:, None, None])
        a_eff = torch.empty_like(v)
        torch.sub(v[..., :1], v0, out=a_eff[..., :1])
        torch.sub(v[..., 1:], v[..., :-1], out=a_eff[..., 1:])
        a_eff.div_(dt)
        pos, vel = inputs.paths.evaluate(s, v)
        # tracking (planning.tracking.tracking_cost_along), per component
        r, d = reference_m[:, None], direction[:, None]
        ex = torch.sub(pos[..., 0], r[..., 0])
        ey = torch.sub(pos[..., 1], r[..., 1])
        dx, dy = d[..., 0], d[..., 1]
        lon = torch.mul(ex, dx).add_(torch.mul(ey, dy, out=s))
        lat = torch.mul(ey, dx, out=ey).sub_(ex.mul_(dy))
        per_step = lon.square_().mul_(cfg.cem.tracking_weight_longitudinal)
        per_step.add_(lat.square_().mul_(cfg.cem.tracking_weight_lateral))
        total = per_step.mean(-1)
        # comfort: mean squared acceleration and jerk
        jerk = v
        torch.sub(a_eff[..., :1], inputs.a0_mps2[:, None, None], out=jerk[..., :1])
        torch.sub(a_eff[..., 1:], a_eff[..., :-1], out=jerk[..., 1:])
        jerk.div_(dt)
        total = total + cfg.accel_weight * a_eff.square_().mean(-1)
        total = total + cfg.jerk_weight * jerk.square_().mean(-1)
        return total, pos, vel

    def ttc_costs(self, pos: Tensor, vel: Tensor, agent: Tensor, agent_vel: Tensor) -> Tensor:
        """(S, K, N) TTC costs of candidates (S, K, T, 2) against agents (S, N, T, 2).

        Computed a few scenes, or a few agents of one scene, at a time (about CHUNK_ELEMENTS
        candidate x agent x step elements): the per-step temporaries of a chunk stay in the
        core's cache, which measured about 2x faster than a whole scene's 16 forecasts in
        one pass on this CPU (and 1.7x faster than one (S, K, N, T) pass). With the
        candidates' x and y blocks contiguous (`PathTables.evaluate`), 96 000 elements
        measured 10-15% faster than 48 000 for one forecast and two neighbours (four scenes a
        pass) and 5-10% for 16 forecasts; 144 000 was slower for both. The chunks change the
        time only: the costs are the same, bit for bit, whatever the chunk (tested).
        """
        s, k, n, t = pos.shape[0], pos.shape[1], agent.shape[1], pos.shape[2]
        per_agent = max(k * t, 1)
        group = max(1, min(n, CHUNK_ELEMENTS // per_agent))  # agents per pass
        per = max(1, CHUNK_ELEMENTS // (per_agent * n)) if group == n else 1  # scenes per pass
        rows = []
        for lo in range(0, s, per):
            sl = slice(lo, lo + per)
            p, v = pos[sl].unsqueeze(2), vel[sl].unsqueeze(2)
            parts = []
            for a0 in range(0, n, group):
                per_step = ttc_cost_per_step(
                    p,
                    v,
                    agent[sl, a0 : a0 + group].unsqueeze(1),
                    agent_vel[sl, a0 : a0 + group].unsqueeze(1),
                    self.config.ttc,
                )  # (s, K, group, T)
                parts.append(reduce_over_time(per_step, self.config.ttc))
            rows.append(parts[0] if len(parts) == 1 else torch.cat(parts, -1))
        return rows[0] if len(rows) == 1 else torch.cat(rows, 0)

    def solve(
        self,
        inputs: PlanInputs,
        init_accel: Tensor,
        kind: PlannerKind,
        sigma: float | None,
        generator: torch.Generator | None = None,
        warm: bool = False,
    ) -> Tensor:
        """(S, T) optimised accelerations, starting from `init_accel` (S, T).

        `warm`: the initial mean is the previous plan (its std is `warm_std_mps2`).
        """
        cfg = self.config
        kind = PlannerKind(kind)
        reference = self.reference(inputs)
        lo, hi = cfg.accel_min_mps2, cfg.accel_max_mps2

        knot = cfg.knot_steps
        steps = init_accel.shape[-1]

        def expand(knots: Tensor) -> Tensor:
            return knots.repeat_interleave(knot, dim=-1)[..., :steps].clamp(lo, hi)

        direction = reference_directions(reference, cfg.cem.dt_s)

        def score(iteration: int, mean: Tensor, controls: Tensor) -> Tensor:
            accel = expand(controls[..., 0])
            return self.objective(inputs, accel, kind, sigma, reference, direction)

        init = init_accel[:, ::knot].unsqueeze(-1)
        std0 = cfg.cem.accel_std_init_mps2[0] if not warm else cfg.warm_std_mps2
        std = torch.full_like(init, std0)
        mean = cem_search(score, init, std, cfg.cem, generator)
        return expand(mean[..., 0])
