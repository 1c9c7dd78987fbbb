"""Builders for the background agents every family adds: queues, walkers, parked cars."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from preprocess.womd.scenario import ObjectType
from synth.paths import Path
from synth.scene import (
    CAR_SIZE,
    CYCLIST_IDM,
    CYCLIST_SIZE,
    PEDESTRIAN_SIZE,
    STEPS,
    WALKER_IDM,
    AgentSpec,
    driver_idm,
)

if TYPE_CHECKING:  # layouts builds roads; neighbours only walks along them
    from synth.layouts import Corridor


def car_size(rng: np.random.Generator) -> tuple[float, float, float]:
    """Draw a passenger car's (length, width, height), metres: 4.6 x 1.9 x 1.6 +- a little."""
    f = float(rng.uniform(0.9, 1.1))
    return (round(CAR_SIZE[0] * f, 2), round(CAR_SIZE[1] * (0.95 + 0.05 * f), 2), CAR_SIZE[2])


def vehicle(
    rng: np.random.Generator,
    path: Path,
    s0_m: float,
    v0_mps: float,
    v_des_mps: float,
    leader: int = -1,
    cyclist_prob: float = 0.0,
) -> AgentSpec:
    """Make a lane-following car (or, with `cyclist_prob`, a cyclist at 4-6.5 m/s)."""
    if rng.random() < cyclist_prob:
        v = float(rng.uniform(4.0, 6.5))
        return AgentSpec(
            ObjectType.CYCLIST,
            CYCLIST_SIZE,
            path,
            s0_m,
            min(v0_mps, v),
            v,
            CYCLIST_IDM,
            leader=leader,
            noise_std=0.04,
        )
    return AgentSpec(
        ObjectType.VEHICLE,
        car_size(rng),
        path,
        s0_m,
        v0_mps,
        v_des_mps,
        driver_idm(rng),
        leader=leader,
    )


def queue_behind(
    agents: list[AgentSpec],
    rng: np.random.Generator,
    leader: int,
    count: int,
    path: Path | None = None,
    cyclist_prob: float = 0.1,
) -> list[int]:
    """Append `count` followers behind agent `leader` on its path, each following the one ahead.

    Gaps are the IDM equilibrium gap at the leader's speed times 1-2 (plus the jam gap), so
    followers start calm.
    """
    out = []
    ahead = leader
    for _ in range(count):
        lead = agents[ahead]
        v = lead.v0_mps * float(rng.uniform(0.9, 1.05))
        spec = vehicle(
            rng,
            path or lead.path,
            0.0,
            v,
            max(lead.v_des_mps, 0.1) * float(rng.uniform(1.0, 1.15)),
            ahead,
            cyclist_prob,
        )
        gap = spec.idm.min_gap_m + v * spec.idm.headway_s * float(rng.uniform(1.1, 2.0)) + 1.0
        spec.s0_m = lead.s0_m - 0.5 * (lead.size_m[0] + spec.size_m[0]) - gap
        spec.v0_mps = min(spec.v0_mps, spec.v_des_mps)
        agents.append(spec)
        ahead = len(agents) - 1
        out.append(ahead)
    return out


def walker(
    rng: np.random.Generator, path: Path, s0_m: float, speed_mps: float | None = None
) -> AgentSpec:
    """Make a walker along `path` (0.9-1.8 m/s, docs/sources.md section 1d) who stops at its end."""
    v = float(rng.uniform(0.9, 1.8)) if speed_mps is None else speed_mps
    size = (PEDESTRIAN_SIZE[0], PEDESTRIAN_SIZE[1], round(float(rng.uniform(1.55, 1.9)), 2))
    return AgentSpec(
        ObjectType.PEDESTRIAN, size, path, s0_m, v, v, WALKER_IDM, noise_std=0.08, stop_at_end=True
    )


def parked(rng: np.random.Generator, path: Path, s_m: float) -> AgentSpec:
    """Make a parked car at arc length `s_m` of `path`."""
    return AgentSpec(
        ObjectType.VEHICLE,
        car_size(rng),
        path,
        s_m,
        0.0,
        0.0,
        driver_idm(rng),
        static=True,
        noise_std=0.0,
    )


def sensor_range(rng: np.random.Generator, spec: AgentSpec, prob: float = 0.2) -> None:
    """With probability `prob`, make `spec` appear late or leave early (sensor range)."""
    if rng.random() >= prob:
        return
    if rng.random() < 0.5:
        spec.valid = (int(rng.integers(1, 30)), STEPS)
    else:
        spec.valid = (0, int(rng.integers(60, STEPS)))


def spread_on(
    rng: np.random.Generator, length_m: float, count: int, min_gap_m: float
) -> list[float]:
    """`count` positions in [0, length_m] at least `min_gap_m` apart (fewer if they do not fit)."""
    out: list[float] = []
    for _ in range(20 * count):
        if len(out) == count:
            break
        s = float(rng.uniform(0.0, length_m))
        if all(abs(s - o) >= min_gap_m for o in out):
            out.append(s)
    return sorted(out)


def pick_tracks_to_predict(
    rng: np.random.Generator, agents: list[AgentSpec], pair: list[int]
) -> list[int]:
    """Pick the pair plus up to two moving neighbours valid at every step."""
    pool = [
        i
        for i in range(len(agents))
        if i not in pair and not agents[i].static and agents[i].valid == (0, STEPS)
    ]
    extra = rng.permutation(pool)[: int(rng.integers(0, 3))].tolist() if pool else []
    return pair + sorted(int(i) for i in extra)


WALK_LINES_M: tuple[float, ...] = (-0.8, 0.0, 0.8)
"""Lateral lines of a sidewalk: walkers on one sidewalk keep 0.8 m apart sideways, so
they pass each other (and walkers coming the other way) without touching."""


def free_walk_line(
    rng: np.random.Generator, used: dict[object, list[float]], key: object
) -> float | None:
    """Hand out a sidewalk line of `key` nobody uses yet (None when all are taken)."""
    taken = used.setdefault(key, [])
    free = [x for x in WALK_LINES_M if x not in taken]
    if not free:
        return None
    shift = float(free[int(rng.integers(0, len(free)))])
    taken.append(shift)
    return shift


def sidewalk_walkers(
    rng: np.random.Generator,
    road: Corridor,
    agents: list[AgentSpec],
    extra_high: int,
    right_edge_m: float,
    kerb_gap_m: float,
) -> None:
    """Append 2 to `extra_high` - 1 walkers (up to 7 agents in all) along a corridor's sidewalks.

    Each walks a free sidewalk line (see `free_walk_line`), `kerb_gap_m` outside the road
    (right of `right_edge_m`, or left of the reference line), either way along it.
    """
    used: dict[object, list[float]] = {}
    target = len(agents) + int(rng.integers(2, extra_high))
    for _ in range(12):
        if len(agents) >= max(target, 7):
            break
        right = bool(rng.random() < 0.5)
        shift = free_walk_line(rng, used, right)
        if shift is None:
            continue
        lat = right_edge_m + kerb_gap_m + shift if right else -kerb_gap_m - shift
        pts = road.centre(lat)[5:-5]
        path = Path.from_points(pts if rng.random() < 0.5 else pts[::-1])
        agents.append(walker(rng, path, float(rng.uniform(0.0, path.length_m - 20.0))))
