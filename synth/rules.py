"""Small behaviour rules the families' controllers combine (all vectorised over B rollouts).

Stop positions are where an agent's *front* must stay behind; `hold` keeps the tightest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from synth.motion import DT_S, Controls, SimState
from synth.paths import Path, crossing
from synth.scene import CURRENT

# Gap acceptance (docs/sources.md section 1a): HCM base critical headways, two-way stop control.
HCM_LEFT_FROM_MAJOR_S: Final[float] = 4.1
HCM_THROUGH_FROM_MINOR_S: Final[float] = 6.5
HCM_FOLLOW_UP_S: Final[float] = 2.2
CONFLICT_BUFFER_M: Final[float] = 1.0
"""Clearance kept between two boxes at a conflict point, on top of their half sizes."""


def logistic(z: float) -> float:
    """Compute the logistic function 1 / (1 + exp(-z)) (numerically safe)."""
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


def hold(
    controls: Controls,
    state: SimState,
    agent: int,
    front_m: float | np.ndarray,
    length_m: float,
    where: np.ndarray | bool = True,
) -> None:
    """Keep `agent`'s front behind `front_m` in the rollouts `where` (B,) is True.

    Ignored in a rollout once the agent's front is already past the point by more than 0.5 m
    (it has committed: braking then would only stop it inside the conflict area).
    """
    if state.batch == 1:  # the recorded rollout: plain floats are 20x cheaper than numpy
        w = bool(np.asarray(where).reshape(-1)[0])
        fm = float(np.asarray(front_m).reshape(-1)[0])
        if w and float(state.s_m[0, agent]) + 0.5 * length_m <= fm + 0.5:
            controls.stop_front_m[0, agent] = min(float(controls.stop_front_m[0, agent]), fm)
        return
    front = state.s_m[:, agent] + 0.5 * length_m
    active = (front <= front_m + 0.5) & where
    col = controls.stop_front_m[:, agent]
    controls.stop_front_m[:, agent] = np.where(active, np.minimum(col, front_m), col)


def hold_many(
    controls: Controls,
    state: SimState,
    agents: np.ndarray,
    front_m: np.ndarray,
    half_length_m: np.ndarray,
    where: np.ndarray | bool = True,
) -> None:
    """`hold` for several distinct agents at once.

    Args:
        controls: the step's controls (stop positions updated).
        state: the state.
        agents: (N,) agent indices, all different.
        front_m: (N,) stop positions of their fronts.
        half_length_m: (N,) their half lengths.
        where: (B, N) rollouts and agents to hold (default all).
    """
    if agents.size == 0:
        return
    front = state.s_m[:, agents] + half_length_m
    cur = controls.stop_front_m[:, agents]
    controls.stop_front_m[:, agents] = np.where(
        (front <= front_m + 0.5) & where, np.minimum(cur, front_m), cur
    )


@dataclass(frozen=True)
class Yielders:
    """Agents that yield to one crossing agent, as arrays (one numpy step for all of them).

    Attributes:
        agents: (N,) the yielding agents (path b of each conflict).
        clear_a_m: (N,) where the crossing agent no longer blocks each of them.
        hold_b_m: (N,) where each of them holds its front.
        half_length_m: (N,) their half lengths.
    """

    agents: np.ndarray
    clear_a_m: np.ndarray
    hold_b_m: np.ndarray
    half_length_m: np.ndarray

    @staticmethod
    def of(agents: list[int], conflicts: list[Conflict], lengths_m: list[float]) -> Yielders:
        """Make the arrays from agent indices, their conflicts and their box lengths."""
        return Yielders(
            np.asarray(agents, dtype=np.int64),
            np.array([c.clear_a_m for c in conflicts]),
            np.array([c.hold_b_m for c in conflicts]),
            0.5 * np.asarray(lengths_m, dtype=np.float64),
        )

    def yield_to(
        self, controls: Controls, state: SimState, crosser: int, active: np.ndarray
    ) -> np.ndarray:
        """Hold the yielders the crosser has not cleared where `active` (B,); (B,) all clear."""
        gone = state.s_m[:, crosser, None] > self.clear_a_m  # (B, N)
        busy = active[:, None] & ~gone
        if busy.any():
            hold_many(controls, state, self.agents, self.hold_b_m, self.half_length_m, busy)
        return np.asarray(gone.all(axis=1))


def time_to(state: SimState, agent: int, s_m: float) -> np.ndarray:
    """(B,) time for `agent` to reach arc length `s_m` at its current speed (0 once past)."""
    dist = np.maximum(s_m - state.s_m[:, agent], 0.0)
    return dist / np.maximum(state.v_mps[:, agent], 0.5)


@dataclass(frozen=True)
class Conflict:
    """Where two paths cross, and the hold and clear positions that keep their boxes apart.

    Attributes:
        s_a_m, s_b_m: arc length of the crossing on path a and on path b.
        hold_a_m, hold_b_m: front positions at which a (b) waits for the other to pass.
        clear_a_m, clear_b_m: centre positions past which a (b) no longer blocks the other.
    """

    s_a_m: float
    s_b_m: float
    hold_a_m: float
    hold_b_m: float
    clear_a_m: float
    clear_b_m: float


def conflict(
    a: Path, size_a: tuple[float, float, float], b: Path, size_b: tuple[float, float, float]
) -> Conflict | None:
    """Find the conflict of two paths, or None when they do not cross.

    The distances along each path are half the other's width over sin(crossing angle) plus
    the buffer, plus the own half length: boxes that respect them cannot overlap.
    """
    hit = crossing(a, b)
    if hit is None:
        return None
    s_a, s_b, angle = hit
    sin = max(math.sin(angle), 0.35)
    cos = math.cos(angle)
    reach_a = (0.5 * size_b[1] + CONFLICT_BUFFER_M) / sin + 0.5 * size_b[0] * cos
    reach_b = (0.5 * size_a[1] + CONFLICT_BUFFER_M) / sin + 0.5 * size_a[0] * cos
    return Conflict(
        s_a_m=s_a,
        s_b_m=s_b,
        hold_a_m=s_a - reach_a,
        hold_b_m=s_b - reach_b,
        clear_a_m=s_a + reach_a + 0.5 * size_a[0],
        clear_b_m=s_b + reach_b + 0.5 * size_b[0],
    )


def passed(state: SimState, agent: int, s_m: float) -> np.ndarray:
    """(B,) True where `agent`'s centre is past arc length `s_m`."""
    return state.s_m[:, agent] > s_m


def redraw_speed(
    state: SimState, rng: np.random.Generator, agents: list[int], spread: float = 0.1
) -> None:
    """Re-draw the desired speed of `agents` for the future: x U(1 - spread, 1 + spread)."""
    if not agents:
        return
    factor = rng.uniform(1.0 - spread, 1.0 + spread, size=(state.batch, len(agents)))
    state.v_des_mps[:, agents] = state.v_des_mps[:, agents] * factor


def first_pass(s_m: np.ndarray, at_m: float) -> np.ndarray:
    """(B,) first step at which arc lengths (B, T) reach `at_m` (T if never)."""
    reached = s_m >= at_m
    return np.where(reached.any(axis=1), reached.argmax(axis=1), s_m.shape[1])


def reaches_first(s_m: np.ndarray, a: int, b: int, c: Conflict) -> np.ndarray:
    """(B,) int8 1 where agent `a` reaches conflict `c` before agent `b` does.

    Args:
        s_m: (B, N, T) arc lengths of a rollout.
        a: agent on path a of `c`.
        b: agent on path b of `c`.
        c: the conflict of a's path with b's.
    """
    return (first_pass(s_m[:, a], c.s_a_m) < first_pass(s_m[:, b], c.s_b_m)).astype(np.int8)


def draw_gap_decision(
    state: SimState, rng: np.random.Generator, p_go: float, react_s: tuple[float, float]
) -> None:
    """Draw go (1) / yield (0) with P(go) `p_go` and a U(`react_s`) reaction time per rollout.

    Sets mem "decision" and "react_s", and resets "released" and "clear_t", the state that
    `release_after_gap` reads and updates.
    """
    b = state.batch
    state.mem["decision"] = (rng.random(b) < p_go).astype(np.int8)
    state.mem["react_s"] = rng.uniform(react_s[0], react_s[1], b)
    state.mem["released"] = np.zeros(b, dtype=bool)
    state.mem["clear_t"] = np.full(b, np.inf)


def regap(
    state: SimState,
    rng: np.random.Generator,
    p_go: float,
    now_s: float,
    react_s: tuple[float, float],
) -> np.ndarray:
    """Let a waiting agent that chose to yield check the gap again (closed-loop stepping).

    Where mem "decision" is yield (0) and the agent is not released yet, draw go with
    probability `p_go` (the family's stated probability for the situation now); an agent that
    goes now leaves a U(`react_s`) reaction time after `now_s` (the state `release_after_gap`
    reads). The recorded scenes never call it: their decision is drawn once.

    Returns:
        (B,) True where the decision turned to go.
    """
    mem = state.mem
    waiting = (mem["decision"] == 0) & ~mem["released"]
    u = rng.random(state.batch)
    react = rng.uniform(react_s[0], react_s[1], state.batch)
    flip = waiting & (u < p_go)
    mem["decision"] = np.where(flip, 1, mem["decision"]).astype(np.int8)
    mem["react_s"] = np.where(flip, now_s - CURRENT * DT_S + react, mem["react_s"])
    return np.asarray(flip)


def release_after_gap(
    state: SimState,
    now_s: float,
    ego: int,
    others: list[int],
    conflicts: list[Conflict],
    gap_s: float,
) -> np.ndarray:
    """(B,) True where a waiting agent (path a of `conflicts`) may go at time `now_s`.

    "go" (mem decision 1) releases it a reaction time after the current step; "yield" once
    the ego (`others[0]`, conflicts[0]) has cleared the conflict, a reaction time later and
    when every later agent of `others` has passed its conflict or is at least `gap_s` away.
    Updates mem "clear_t" (when the ego cleared); reads "decision" and "react_s".
    """
    mem = state.mem
    go = mem["decision"] == 1
    ego_clear = passed(state, ego, conflicts[0].clear_b_m)
    clear_t = mem["clear_t"]
    mem["clear_t"] = np.where(ego_clear & ~np.isfinite(clear_t), now_s, clear_t)
    start = np.where(go, CURRENT * DT_S, mem["clear_t"]) + mem["react_s"]
    if len(others) < 2:
        return now_s >= start
    rest = np.asarray(others[1:])
    s, v = state.s_m[:, rest], state.v_mps[:, rest]  # (B, N)
    clear_b = np.array([c.clear_b_m for c in conflicts[1:]])
    at_b = np.array([c.s_b_m for c in conflicts[1:]])
    # Each later agent has passed its conflict, or is at least gap_s away (`time_to`).
    away = np.maximum(at_b - s, 0.0) / np.maximum(v, 0.5) >= gap_s
    gap_ok = ((s > clear_b) | away).all(axis=1)
    return (now_s >= start) & (go | gap_ok)


@dataclass(frozen=True)
class GapReleaseGroup:
    """`release_after_gap` for S scenes at once, their later agents flattened to M columns.

    Attributes:
        ego: (S,) global index of each scene's ego (others[0]).
        ego_clear_b_m: (S,) where the ego has cleared its conflict.
        rest: (M,) global indices of the later agents of every scene.
        rest_scene: (M, S) float one-hot: which scene each later agent belongs to.
        rest_clear_b_m, rest_at_b_m: (M,) their clear and conflict positions.
        rest_gap_s: (M,) the gap each of them must leave (its scene's gap_s).
    """

    ego: np.ndarray
    ego_clear_b_m: np.ndarray
    rest: np.ndarray
    rest_scene: np.ndarray
    rest_clear_b_m: np.ndarray
    rest_at_b_m: np.ndarray
    rest_gap_s: np.ndarray

    @staticmethod
    def of(
        offsets: np.ndarray,
        others: list[list[int]],
        conflicts: list[list[Conflict]],
        gaps_s: list[float],
    ) -> GapReleaseGroup:
        """Build from each scene's agent offset, `others`, `conflicts` and gap."""
        off = offsets.astype(np.int64).tolist()
        rest = [o + a for o, oth in zip(off, others, strict=True) for a in oth[1:]]
        scene = [k for k, oth in enumerate(others) for _ in oth[1:]]
        onehot = np.zeros((len(rest), len(others)))
        onehot[np.arange(len(rest)), scene] = 1.0
        later = [c for cs in conflicts for c in cs[1:]]
        return GapReleaseGroup(
            np.array([o + oth[0] for o, oth in zip(off, others, strict=True)], dtype=np.int64),
            np.array([cs[0].clear_b_m for cs in conflicts]),
            np.asarray(rest, dtype=np.int64),
            onehot,
            np.array([c.clear_b_m for c in later]),
            np.array([c.s_b_m for c in later]),
            np.array([gaps_s[k] for k in scene]),
        )

    def release(self, state: SimState, mem: dict[str, np.ndarray], now_s: float) -> np.ndarray:
        """(B, S) where each scene's waiting agent may go (mem arrays (B, S), as one scene's)."""
        go = mem["decision"] == 1
        ego_clear = state.s_m[:, self.ego] > self.ego_clear_b_m
        clear_t = mem["clear_t"]
        mem["clear_t"] = np.where(ego_clear & ~np.isfinite(clear_t), now_s, clear_t)
        start = np.where(go, CURRENT * DT_S, mem["clear_t"]) + mem["react_s"]
        if self.rest.size == 0:
            return np.asarray(now_s >= start)
        s, v = state.s_m[:, self.rest], state.v_mps[:, self.rest]  # (B, M)
        away = np.maximum(self.rest_at_b_m - s, 0.0) / np.maximum(v, 0.5) >= self.rest_gap_s
        blocking = ~((s > self.rest_clear_b_m) | away)
        gap_ok = (blocking.astype(np.float64) @ self.rest_scene) == 0.0
        return (now_s >= start) & (go | gap_ok)


class WaitYieldGroup:
    """The wait / go / yield rules of `left_turn` and `pedestrian` for S scenes at once.

    Per scene: a waiting agent held at `hold_s_m` in the past and until `release_after_gap`
    lets it go; vehicles that yield to it once released (`Yielders`); optionally the first
    follower of the waiting agent, which follows it until it is past `release_m`. The same
    numbers as the scenes' own controllers, in one numpy step per step for all of them.
    """

    def __init__(
        self,
        views: list[SimState],
        offsets: np.ndarray,
        waiters: list[tuple[int, float, float]],
        others: list[list[int]],
        conflicts: list[list[Conflict]],
        lengths_m: list[list[float]],
        gaps_s: list[float],
        followers: list[tuple[int, float] | None],
    ) -> None:
        """Gather the scenes.

        Args:
            views: each scene's state view (its mem holds the decision from the current step).
            offsets: (S,) offset of each scene's agents on the shared agent axis.
            waiters: per scene (waiting agent, its hold position, its box length).
            others: per scene the agents it waits for, the ego first (`release_after_gap`).
            conflicts: per scene the waiting agent's conflict with each of `others`.
            lengths_m: per scene the box lengths of `others` (they yield to it).
            gaps_s: per scene the gap the later agents must leave.
            followers: per scene (first follower, release position) or None.
        """
        off = offsets.astype(np.int64)
        self.views = views
        self.waiter_l = np.array([w[0] for w in waiters], dtype=np.int64)
        self.waiter_g = off + self.waiter_l
        self.hold_s = np.array([w[1] for w in waiters])
        self.half = 0.5 * np.array([w[2] for w in waiters])
        self.gap = GapReleaseGroup.of(offsets, others, conflicts, gaps_s)
        scene = [k for k, oth in enumerate(others) for _ in oth]
        self.y_scene = np.asarray(scene, dtype=np.int64)
        self.y_agents = np.array(
            [o + a for o, oth in zip(off.tolist(), others, strict=True) for a in oth],
            dtype=np.int64,
        )
        flat = [c for cs in conflicts for c in cs]
        self.y_clear_a = np.array([c.clear_a_m for c in flat])
        self.y_hold_b = np.array([c.hold_b_m for c in flat])
        self.y_half = 0.5 * np.array([x for ls in lengths_m for x in ls])
        has = [k for k, f in enumerate(followers) if f is not None]
        self.f_scene = np.asarray(has, dtype=np.int64)
        self.f_agents = np.array([off[k] + followers[k][0] for k in has], dtype=np.int64)  # type: ignore[index]
        self.f_release = np.array([followers[k][1] for k in has])  # type: ignore[index]
        self.mem: dict[str, np.ndarray] | None = None

    def control(self, t: int, state: SimState, controls: Controls) -> None:
        """Hold and release the waiting agents; the others yield to released ones."""
        if t < CURRENT:
            hold_many(controls, state, self.waiter_g, self.hold_s, self.half)
            return
        if self.mem is None:
            keys = ("decision", "react_s", "released", "clear_t")
            self.mem = {k: np.stack([v.mem[k] for v in self.views], axis=1) for k in keys}
        mem = self.mem
        released = mem["released"] | self.gap.release(state, mem, t * DT_S)
        mem["released"] = released
        hold_many(controls, state, self.waiter_g, self.hold_s, self.half, ~released)
        gone = state.s_m[:, self.waiter_g[self.y_scene]] > self.y_clear_a  # (B, M)
        busy = released[:, self.y_scene] & ~gone
        if busy.any():
            hold_many(controls, state, self.y_agents, self.y_hold_b, self.y_half, busy)
        if self.f_agents.size:
            past = state.s_m[:, self.waiter_g[self.f_scene]] > self.f_release
            controls.leader[:, self.f_agents] = np.where(past, -1, self.waiter_l[self.f_scene])
