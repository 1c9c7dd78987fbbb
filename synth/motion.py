"""Batched longitudinal traffic simulation: IDM car following, stop lines, jerk limits.

Every agent moves along its own `Path` (arc length s, speed v, acceleration a), optionally
shifted sideways by a smooth lane-change offset. B rollouts of the same scene run side by
side (B = 1 for the recorded scene, B = K for the re-simulated futures): every state array
is (B, A). A family's controller sets, before each step, each agent's leader (an agent on a
path with the same arc-length coordinate) and a stop position its front must not pass
(a red light, a stop sign, a yield line before a conflict point); the simulator does the rest.

Longitudinal model: the intelligent driver model (Treiber et al. 2000) with the parameter
ranges of docs/synth.md (docs/sources.md 1b: time headway about 1.5 s, minimum gap about 2 m,
maximum acceleration 1-2 m/s^2, comfortable deceleration 1.5-2 m/s^2), the desired speed
capped by a curve-speed profile (lateral acceleration at most `A_LAT_MAX_MPS2`), the command
clipped to [-8, 4] m/s^2 (emergency braking, docs/sources.md section 1c) and its rate of change to
the jerk limits below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

from synth.paths import Path

DT_S: Final[float] = 0.1
A_MIN_MPS2: Final[float] = -8.0
"""Emergency braking (docs/sources.md section 1c)."""
A_MAX_MPS2: Final[float] = 4.0
JERK_UP_MPS3: Final[float] = 3.0
"""Rate limit on increasing acceleration (comfortable, smooth pull-away)."""
JERK_DOWN_MPS3: Final[float] = 12.0
"""Rate limit on decreasing acceleration: braking builds up fast, as a driver's does."""
A_LAT_MAX_MPS2: Final[float] = 2.5
"""Lateral acceleration at which drivers cap their speed in curves."""
PROFILE_STEP_M: Final[float] = 1.0
CAP_GAIN_PER_S: Final[float] = 2.0
"""Gain of the speed tracking above the curve-speed cap (1/s)."""


@dataclass
class AgentModel:
    """Per-agent constants of the longitudinal model (A agents, numpy arrays of shape (A,)).

    Attributes:
        length_m: box length.
        a_max_mps2: IDM maximum acceleration.
        b_comf_mps2: IDM comfortable deceleration.
        headway_s: IDM time headway T.
        min_gap_m: IDM jam distance s0.
        static: agents that never move (parked cars, standing objects).
    """

    length_m: np.ndarray
    a_max_mps2: np.ndarray
    b_comf_mps2: np.ndarray
    headway_s: np.ndarray
    min_gap_m: np.ndarray
    static: np.ndarray

    def __post_init__(self) -> None:
        # Derived constants, computed once per scene (the step function is the hot loop).
        self.half_length_m = 0.5 * self.length_m
        self.inv_2sqrt_ab = 1.0 / (2.0 * np.sqrt(self.a_max_mps2 * self.b_comf_mps2))
        self.moving = (~self.static).astype(np.float64)
        self.any_leader = False


@dataclass
class SimState:
    """Dynamic state of B rollouts of A agents (all arrays (B, A) unless said otherwise).

    Attributes:
        s_m, v_mps, a_mps2: arc length along the own path, speed, acceleration.
        v_des_mps: desired speed (a driver's choice; re-drawn per rollout at the current step).
        noise: AR(1) relative speed noise (walkers' and drivers' speed fluctuation).
        lc_s0_m, lc_len_m, lc_d0_m, lc_d1_m: lane change start position, length, offsets.
        mem: a controller's own per-rollout arrays (leading axis B), forked with the state.
    """

    s_m: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    v_des_mps: np.ndarray
    noise: np.ndarray
    lc_s0_m: np.ndarray
    lc_len_m: np.ndarray
    lc_d0_m: np.ndarray
    lc_d1_m: np.ndarray
    mem: dict[str, np.ndarray] = field(default_factory=dict)
    lane_changes: bool = False

    def start_lane_change(
        self, agent: int, where: np.ndarray, length_m: float | np.ndarray, to_m: float | np.ndarray
    ) -> None:
        """Start a lane change of `agent` in the rollouts `where` (B,).

        Its offset goes from the current one to `to_m` over the next `length_m` of travel
        (quintic smoothstep in distance, so a car that slows down also slows sideways).
        """
        if not np.any(where):
            return
        now = self.lateral_m()[:, agent] if self.lane_changes else 0.0
        self.lc_d0_m[:, agent] = np.where(where, now, self.lc_d0_m[:, agent])
        self.lc_d1_m[:, agent] = np.where(where, to_m, self.lc_d1_m[:, agent])
        self.lc_s0_m[:, agent] = np.where(where, self.s_m[:, agent], self.lc_s0_m[:, agent])
        self.lc_len_m[:, agent] = np.where(where, length_m, self.lc_len_m[:, agent])
        self.lane_changes = True

    def start_lane_changes(
        self, cols: np.ndarray, where: np.ndarray, length_m: np.ndarray, to_m: np.ndarray
    ) -> None:
        """`start_lane_change` for distinct agents `cols` (N,) at once: where, length (B, N).

        Used on a state shared by several scenes, whose `lane_changes` flags the caller sets on
        the scenes' views. The offset it starts from is `lateral_cols`, which is exactly 0
        where no lane change ever ran (what `start_lane_change` assumes without the flag).
        """
        now = self.lateral_cols(cols)
        self.lc_d0_m[:, cols] = np.where(where, now, self.lc_d0_m[:, cols])
        self.lc_d1_m[:, cols] = np.where(where, to_m, self.lc_d1_m[:, cols])
        self.lc_s0_m[:, cols] = np.where(where, self.s_m[:, cols], self.lc_s0_m[:, cols])
        self.lc_len_m[:, cols] = np.where(where, length_m, self.lc_len_m[:, cols])

    def lateral_cols(self, cols: np.ndarray) -> np.ndarray:
        """(B, N) `lateral_m` of the agents `cols` only."""
        s0 = self.lc_s0_m[:, cols]
        with np.errstate(invalid="ignore"):
            u = np.minimum(np.maximum((self.s_m[:, cols] - s0) / self.lc_len_m[:, cols], 0.0), 1.0)
        u = np.where(np.isfinite(s0), u, 0.0)
        smooth = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        d0 = self.lc_d0_m[:, cols]
        return d0 + (self.lc_d1_m[:, cols] - d0) * smooth

    def progress_cols(self, cols: np.ndarray) -> np.ndarray:
        """(B, N) `lane_change_progress` of the agents `cols`."""
        s0 = self.lc_s0_m[:, cols]
        u = (self.s_m[:, cols] - s0) / self.lc_len_m[:, cols]
        return np.where(np.isfinite(s0), np.clip(u, 0.0, 1.0), 0.0)

    def lane_change_progress(self, agent: int) -> np.ndarray:
        """(B,) fraction of `agent`'s lane change done (0 before or without one)."""
        u = (self.s_m[:, agent] - self.lc_s0_m[:, agent]) / self.lc_len_m[:, agent]
        return np.where(np.isfinite(self.lc_s0_m[:, agent]), np.clip(u, 0.0, 1.0), 0.0)

    @property
    def batch(self) -> int:
        """Number of rollouts B."""
        return int(self.s_m.shape[0])

    def fork(self, copies: int) -> SimState:
        """Repeat a B = 1 state `copies` times (the same past for every rollout)."""
        if self.batch != 1:
            raise ValueError(f"fork needs a single rollout, got {self.batch}")

        def rep(x: np.ndarray) -> np.ndarray:
            return np.repeat(x, copies, axis=0)

        return SimState(
            rep(self.s_m),
            rep(self.v_mps),
            rep(self.a_mps2),
            rep(self.v_des_mps),
            rep(self.noise),
            rep(self.lc_s0_m),
            rep(self.lc_len_m),
            rep(self.lc_d0_m),
            rep(self.lc_d1_m),
            {k: rep(v) for k, v in self.mem.items()},
            self.lane_changes,
        )

    def lateral_m(self) -> np.ndarray:
        """(B, A) lateral offset now (quintic smoothstep in distance between d0 and d1)."""
        with np.errstate(invalid="ignore"):
            u = np.minimum(np.maximum((self.s_m - self.lc_s0_m) / self.lc_len_m, 0.0), 1.0)
        u = np.where(np.isfinite(self.lc_s0_m), u, 0.0)
        smooth = u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
        return self.lc_d0_m + (self.lc_d1_m - self.lc_d0_m) * smooth


class SpeedProfile:
    """Curve-speed caps of every agent's path on a 1 m grid, gathered in one array.

    The cap at s is the highest speed from which the driver can still slow, at half its
    comfortable deceleration, to sqrt(A_LAT_MAX / curvature) at every point ahead.
    """

    def __init__(self, paths: list[Path], b_comf_mps2: np.ndarray, ahead_m: float = 200.0) -> None:
        caps, offsets, sizes = [], [0], []
        local_of: dict[int, tuple[np.ndarray, bool]] = {}  # queues share their leader's path
        for path, b in zip(paths, b_comf_mps2.tolist(), strict=True):
            key = id(path)
            if key not in local_of:
                local_of[key] = _local_caps(path, ahead_m)
            local, flat = local_of[key]
            if flat:  # no curve: the cap is the same everywhere, nothing to brake for
                caps.append(local)
                sizes.append(local.size)
                offsets.append(offsets[-1] + local.size)
                continue
            # Backward pass: v(s)^2 <= v(s + ds)^2 + 2 b ds.
            # v(s_i)^2 = min_j (v_local(s_j)^2 + 2 b (s_j - s_i)): a reversed running minimum.
            # Half the comfortable deceleration: drivers ease into a curve early.
            ramp = b * PROFILE_STEP_M * np.arange(local.size)
            best = np.minimum.accumulate((local * local + ramp)[::-1])[::-1]
            cap = np.sqrt(np.maximum(best - ramp, 0.0))
            caps.append(cap)
            sizes.append(cap.size)
            offsets.append(offsets[-1] + cap.size)
        self._caps = np.concatenate(caps)
        self._offsets = np.asarray(offsets[:-1], dtype=np.int64)
        self._last = np.asarray(sizes, dtype=np.int64) - 1

    def at(self, s_m: np.ndarray) -> np.ndarray:
        """(B, A) speed caps at arc lengths (B, A)."""
        idx = np.clip(np.floor(s_m).astype(np.int64), 0, self._last[None, :])
        return self._caps[self._offsets[None, :] + idx]


def _local_caps(path: Path, ahead_m: float) -> tuple[np.ndarray, bool]:
    """Speed allowed by the curvature alone on the 1 m grid, and whether it is constant."""
    grid = np.arange(0.0, path.length_m + ahead_m, PROFILE_STEP_M)
    kappa = np.interp(grid, path.s_m, path.curvature(), right=0.0)
    kappa[:-1] = np.maximum(kappa[:-1], kappa[1:])  # peaks between grid points
    kappa[1:] = np.maximum(kappa[1:], kappa[:-1])
    local = np.sqrt(A_LAT_MAX_MPS2 / np.maximum(kappa, 1e-4))
    return local, bool(local.min() == local.max())


@dataclass
class Controls:
    """What a controller sets before each step (B, A): leader index (-1 none), stop position."""

    leader: np.ndarray
    stop_front_m: np.ndarray


def idm_step(
    model: AgentModel,
    profile: SpeedProfile,
    state: SimState,
    controls: Controls,
) -> None:
    """Advance `state` by one step of DT_S in place.

    IDM: a = a_max (1 - (v / v0)^4 - (s* / gap)^2), s* = s0 + max(0, v T + v dv / (2 sqrt(a b))),
    the minimum over the leader and the stop position (a standing obstacle, jam gap 0.5 m).

    Args:
        model: per-agent constants.
        profile: curve-speed caps.
        state: (B, A) state, updated.
        controls: leaders and stop positions for this step.
    """
    s, v = state.s_m, state.v_mps
    cap = profile.at(s)
    v0 = np.minimum(state.v_des_mps * (1.0 + state.noise), cap)
    np.maximum(v0, 0.05, out=v0)
    r = v / v0
    r *= r
    free = 1.0 - r * r
    acc = free
    vt = v * model.headway_s
    front = s + model.half_length_m
    lead = controls.leader
    if model.any_leader or (lead >= 0).any():
        has_lead = lead >= 0
        rows = np.arange(s.shape[0])[:, None]
        idx = np.where(has_lead, lead, 0)
        gap = s[rows, idx] - model.half_length_m[idx] - front
        dv = v - v[rows, idx]
        s_star = model.min_gap_m + np.maximum(0.0, vt + v * dv * model.inv_2sqrt_ab)
        z = s_star / np.maximum(gap, 0.05)
        acc = np.where(has_lead, np.minimum(acc, free - z * z), acc)
    stop = controls.stop_front_m
    has_stop = stop < np.inf
    if has_stop.any():
        gap = np.where(has_stop, stop - front, 1e6) + 0.5
        s_star = 0.5 + vt + v * v * model.inv_2sqrt_ab
        z = s_star / np.maximum(gap, 0.05)
        acc = np.minimum(acc, free - z * z)
    acc = acc * model.a_max_mps2
    # Above the curve-speed cap, track it within about half a second (the IDM free term
    # alone brakes at most a_max x ((v / v0)^4 - 1), too gently when the cap drops fast).
    acc = np.minimum(acc, (cap - v) * CAP_GAIN_PER_S)
    lo = np.maximum(state.a_mps2 - JERK_DOWN_MPS3 * DT_S, A_MIN_MPS2)
    hi = np.minimum(state.a_mps2 + JERK_UP_MPS3 * DT_S, A_MAX_MPS2)
    acc = np.minimum(np.maximum(acc, lo), hi) * model.moving
    v_new = v + acc * DT_S
    if (v_new <= 0.0).any():
        stopped = v_new <= 0.0
        # Standstill: a stopped agent holds zero acceleration instead of pushing backwards.
        acc = np.where(stopped, np.where(v > 0.0, -v / DT_S, 0.0), acc)
        v_new = np.where(stopped, 0.0, v_new)
    # In place: controllers hold views of these arrays (several scenes share one state).
    state.s_m += 0.5 * (v + v_new) * DT_S
    state.v_mps[...] = v_new
    state.a_mps2[...] = acc


def ar1_noise(state: SimState, eps: np.ndarray, std: np.ndarray, rho: float = 0.95) -> None:
    """Update the AR(1) relative speed noise in place: n <- rho n + sqrt(1 - rho^2) std eps.

    Args:
        state: the state (noise updated in place).
        eps: (B, A) standard normal draws (each scene draws its own from its own stream).
        std: (A,) stationary standard deviation per agent.
        rho: AR(1) coefficient per step (0.95: a correlation time of about 2 s).
    """
    state.noise *= rho
    state.noise += np.sqrt(1.0 - rho * rho) * std * eps
