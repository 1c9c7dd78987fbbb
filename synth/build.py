"""Scene i of a seed: its random streams, its plan, its record and its labels.

Scene i depends only on (seed, i): its streams are the children of
`SeedSequence(seed, spawn_key=(i,))` (the i-th child `SeedSequence(seed).spawn` would give,
made directly), so any split over files or workers writes the same scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from preprocess.womd.scenario import WOMD_NUM_FUTURE_STEPS, Scenario, SourceFormat
from synth.families import FAMILIES, OUTCOMES
from synth.scene import (
    CURRENT,
    STEPS,
    Placement,
    Rollout,
    ScenePlan,
    SceneRollouts,
    SceneStreams,
    positions,
    rollout_many,
    to_scenario,
)

TF_EXAMPLE_AGENT_SLOTS: Final[int] = 128
"""Agent slots of a tf.Example record (WOMD's 128)."""
TF_EXAMPLE_SIGNAL_SLOTS: Final[int] = 16


@dataclass(frozen=True)
class SceneLabel:
    """What the generator knows about a scene that the record does not say."""

    scenario_id: str
    index: int
    family: str
    outcomes: tuple[str, ...]
    outcome_probs: tuple[float, ...]
    decision: int
    predicted_track_id: int
    ego_track_id: int
    num_agents: int
    predicted_speed_now_mps: float
    predicted_travel_8s_m: float
    predicted_mean_future_speed_mps: float
    situation: dict[str, float]


@dataclass(frozen=True)
class FutureDraws:
    """K re-simulated futures of the predicted agent (world coordinates)."""

    decisions: np.ndarray  # (K,) int8
    futures_xy_m: np.ndarray  # (K, 80, 2) float64


@dataclass(frozen=True)
class GeneratedScene:
    """One scene: the decoded-form scenario, its labels, optional re-simulated futures."""

    scenario: Scenario
    label: SceneLabel
    futures: FutureDraws | None
    plan: ScenePlan
    rollouts: SceneRollouts
    track_ids: np.ndarray  # (A,) track ID of each plan agent
    placement: Placement | None = None  # the layout frame's world placement


def family_of(index: int, families: Sequence[str]) -> str:
    """Scenes cycle through the chosen families, so each gets an equal share."""
    return families[index % len(families)]


def scenario_id_of(seed: int, index: int) -> str:
    """Return the record's scenario_id (unique per seed and index)."""
    return f"synth-s{seed}-{index:07d}"


def generate_scene(
    seed: int, index: int, families: Sequence[str], resamples: int = 0
) -> GeneratedScene:
    """Generate scene `index` of `seed` (see `generate_scenes`)."""
    return generate_scenes(seed, [index], families, resamples)[0]


def generate_scenes(
    seed: int, indices: Sequence[int], families: Sequence[str], resamples: int = 0
) -> list[GeneratedScene]:
    """Generate the scenes `indices` of `seed`, simulated side by side (one numpy state).

    Args:
        seed: the dataset seed.
        indices: scene indices (global: an index gives the same scene in any batch or file).
        families: family names the scenes cycle through.
        resamples: K re-simulated futures of each predicted agent (0: none).

    Raises:
        ValueError: an unknown family name.
    """
    plans, streams, places = [], [], []
    for index in indices:
        family = family_of(index, families)
        if family not in FAMILIES:
            raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
        past, future, resample, place = (
            np.random.default_rng(s)
            for s in np.random.SeedSequence(seed, spawn_key=(index,)).spawn(4)
        )
        plans.append(FAMILIES[family](past))
        streams.append(SceneStreams(past, future, resample))
        places.append(place)
    out = []
    for index, plan, rolls, place in zip(
        indices, plans, rollout_many(plans, streams, resamples), places, strict=True
    ):
        out.append(_finish(seed, index, plan, rolls, place))
    return out


def _finish(
    seed: int, index: int, plan: ScenePlan, rolls: SceneRollouts, place: np.random.Generator
) -> GeneratedScene:
    placement = Placement.draw(place)
    n = len(plan.agents)
    ids = (1 + place.choice(8999, size=n, replace=False)).astype(np.int64)
    order = place.permutation(n)
    pos = np.argsort(order)
    if pos[plan.predicted] > pos[plan.ego]:  # the predicted agent comes first (agent row 0)
        a, b = pos[plan.predicted], pos[plan.ego]
        order[a], order[b] = order[b], order[a]
    micros = 100_000 * np.arange(STEPS, dtype=np.int64)
    micros[1:] += place.integers(-40, 41, size=STEPS - 1)
    sid = scenario_id_of(seed, index)
    scenario = to_scenario(plan, rolls.recorded, placement, sid, ids, order, micros)
    label = _label(plan, rolls.recorded, rolls.probs, sid, index, ids)
    futures = None
    if rolls.resampled is not None:
        local = positions(plan, rolls.resampled, plan.predicted)[:, CURRENT + 1 :]
        futures = FutureDraws(
            decisions=rolls.resampled.decision.astype(np.int8),
            futures_xy_m=placement.to_world(local),
        )
    return GeneratedScene(scenario, label, futures, plan, rolls, ids, placement)


def _label(
    plan: ScenePlan, roll: Rollout, probs: np.ndarray, sid: str, index: int, ids: np.ndarray
) -> SceneLabel:
    xy = positions(plan, roll, plan.predicted)[0]
    fut = xy[CURRENT:]
    travel = float(np.linalg.norm(np.diff(fut, axis=0), axis=1).sum())
    return SceneLabel(
        scenario_id=sid,
        index=index,
        family=plan.family,
        outcomes=OUTCOMES[plan.family],
        outcome_probs=tuple(float(p) for p in probs),
        decision=int(roll.decision[0]),
        predicted_track_id=int(ids[plan.predicted]),
        ego_track_id=int(ids[plan.ego]),
        num_agents=len(plan.agents),
        predicted_speed_now_mps=float(roll.v_mps[0, plan.predicted, CURRENT]),
        predicted_travel_8s_m=travel,
        predicted_mean_future_speed_mps=travel / (WOMD_NUM_FUTURE_STEPS * 0.1),
        situation={k: float(v) for k, v in plan.params.items()},
    )


def encode(scenario: Scenario, fmt: SourceFormat) -> bytes:
    """Serialize a generated scenario in `fmt` (WOMD slot counts for tf.Example)."""
    from preprocess.womd.tf_example import encode_tf_example
    from synth.fast_encode import encode_scenario_fast

    if fmt is SourceFormat.SCENARIO:
        # The same bytes as preprocess.womd.scenario_proto.encode_scenario_proto (tested).
        return encode_scenario_fast(scenario)
    if fmt is SourceFormat.TF_EXAMPLE:
        return encode_tf_example(
            scenario, agent_slots=TF_EXAMPLE_AGENT_SLOTS, signal_slots=TF_EXAMPLE_SIGNAL_SLOTS
        )
    raise ValueError(f"unknown format {fmt!r}")
