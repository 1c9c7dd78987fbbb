"""Realism of generated scenes, per family.

Vectorised checks from `synth.checks`; no family is meant to end in a near miss, so no box
overlap is allowed anywhere. Re-simulated futures: decision frequencies within the 99 %
binomial interval of the stated probabilities, the past identical, the decisions visible.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from preprocess.womd.scenario import ObjectType
from synth.build import GeneratedScene, generate_scenes
from synth.checks import box_corners, boxes_overlap, kinematics, off_road, overlaps, validity
from synth.families import FAMILIES
from synth.scene import CURRENT, SceneStreams, positions, rollout_many

# 60 scenes per family keep this file near 30 s of CPU; SYNTH_REALISM_SCENES=300 runs the
# few-hundred-per-family version (docs/synth.md).
SCENES = int(os.environ.get("SYNTH_REALISM_SCENES", "60"))
RESAMPLED = 20
K = 32
Z99 = 2.5758


@pytest.fixture(scope="module", params=list(FAMILIES))
def family(
    request: pytest.FixtureRequest,
) -> tuple[str, list[GeneratedScene], list[GeneratedScene]]:
    name = request.param
    scenes = generate_scenes(0, list(range(SCENES)), [name])
    resampled = generate_scenes(1, list(range(RESAMPLED)), [name], resamples=K)
    return name, scenes, resampled


def test_overlap_check_itself() -> None:
    xy = np.array([[0.0, 0.0], [0.0, 2.5], [0.0, 1.5], [3.0, 3.0]])
    c = box_corners(xy, np.array([0.0, 0.0, 0.0, math.pi / 4]), np.full(4, 4.0), np.full(4, 2.0))
    assert not boxes_overlap(c[0], c[1])
    assert boxes_overlap(c[0], c[2])
    assert not boxes_overlap(c[0], c[3])  # a rotated box near the corner


def test_no_agent_boxes_overlap(family) -> None:
    _, scenes, _ = family
    bad = [v for g in scenes for v in overlaps(g.scenario)]
    assert not bad, bad[:5]


def test_vehicle_kinematics_are_feasible(family) -> None:
    _, scenes, _ = family
    bad = [v for g in scenes for v in kinematics(g.scenario)]
    assert not bad, bad[:5]


def test_agents_keep_to_lanes_and_sidewalks(family) -> None:
    _, scenes, _ = family
    bad = [v for g in scenes for v in off_road(g.scenario)]
    assert not bad, bad[:5]


def test_valid_masks_are_coherent(family) -> None:
    _, scenes, _ = family
    bad = [v for g in scenes for v in validity(g.scenario)]
    assert not bad, bad[:5]
    assert any((~g.scenario.tracks.valid[:, 0]).any() for g in scenes)  # late appearances
    assert any((~g.scenario.tracks.valid[:, -1]).any() for g in scenes)  # early exits


def test_five_to_twenty_neighbours_of_mixed_types(family) -> None:
    _, scenes, _ = family
    counts = [g.scenario.tracks.ids.shape[0] - 2 for g in scenes]
    assert 5 <= min(counts) and max(counts) <= 20
    kinds = set(np.concatenate([g.scenario.tracks.types for g in scenes]).tolist())
    assert {ObjectType.VEHICLE, ObjectType.PEDESTRIAN} <= kinds


def test_both_outcomes_in_ten_to_ninety_percent(family) -> None:
    _, scenes, _ = family
    share = np.mean([g.label.decision for g in scenes])
    assert 0.1 <= share <= 0.9, share


def test_decisions_show_in_the_trajectories(family) -> None:
    name, scenes, resampled = family
    agree = [
        (g.plan.controller.observed(g.plan, roll) == roll.decision).mean()
        for g in scenes + resampled
        for roll in (
            [g.rollouts.recorded] + ([g.rollouts.resampled] if g.rollouts.resampled else [])
        )
    ]
    # A pedestrian who decides to cross as the ego arrives, or a merger that cannot get
    # ahead before its lane ends, may still end up second: a few per cent.
    floor = 0.9 if name in ("pedestrian", "merge") else 0.99
    assert np.mean(agree) >= floor, np.mean(agree)


def test_resampled_decisions_match_the_stated_probabilities(family) -> None:
    _, _, resampled = family
    counts = np.array([(g.futures.decisions == 1).sum() for g in resampled])
    p = np.array([g.label.outcome_probs[1] for g in resampled])
    # Pooled over scenes: the total is a sum of binomials; its 99 % interval (normal approx).
    mean, sd = (K * p).sum(), math.sqrt((K * p * (1 - p)).sum())
    assert abs(counts.sum() - mean) <= Z99 * sd + 1, (counts.sum(), mean, sd)
    # Per scene: outside its own 99 % binomial interval in at most a few scenes.
    lo = K * p - Z99 * np.sqrt(K * p * (1 - p)) - 1
    hi = K * p + Z99 * np.sqrt(K * p * (1 - p)) + 1
    assert ((counts < lo) | (counts > hi)).mean() <= 0.1


def test_resimulations_share_the_recorded_past(family) -> None:
    name, _, resampled = family
    for g in resampled[:10]:
        recorded = positions(g.plan, g.rollouts.recorded, g.plan.predicted)[0]
        assert g.rollouts.resampled is not None
        again = positions(g.plan, g.rollouts.resampled, g.plan.predicted)
        np.testing.assert_array_equal(again[:, : CURRENT + 1], np.broadcast_to(
            recorded[: CURRENT + 1], again[:, : CURRENT + 1].shape))  # fmt: skip
        # The first re-simulated step continues from the recorded current state.
        step = np.linalg.norm(again[:, CURRENT + 1] - recorded[CURRENT], axis=-1)
        assert step.max() < 2.0
    # Independently: planning the same scene again and rolling it out with another future
    # stream changes the future, never the past.
    from synth.families import FAMILIES as PLANNERS

    seq = np.random.SeedSequence(7, spawn_key=(3,))
    futures = []
    for future_seed in (11, 12):
        past = np.random.default_rng(seq)
        plan = PLANNERS[name](past)
        streams = SceneStreams(past, np.random.default_rng(future_seed), np.random.default_rng(0))
        roll = rollout_many([plan], [streams])[0].recorded
        futures.append(roll.s_m[0])
    np.testing.assert_array_equal(futures[0][:, : CURRENT + 1], futures[1][:, : CURRENT + 1])
    assert not np.array_equal(futures[0], futures[1])


def test_pedestrian_checks_cover_the_straight_and_turning_variants(family) -> None:
    name, scenes, resampled = family
    if name != "pedestrian":
        pytest.skip("pedestrian variants only")
    from synth.families.pedestrian import TURN_PROB

    # Every check above ran on these scenes: all three variants must be among them, in
    # shares near the stated ones (straight 1 - TURN_PROB, right and left TURN_PROB / 2).
    turns = np.array([g.plan.params["turn"] for g in scenes])
    for value, share in ((0.0, 1 - TURN_PROB), (1.0, TURN_PROB / 2), (-1.0, TURN_PROB / 2)):
        count = int((turns == value).sum())
        sd = math.sqrt(len(turns) * share * (1 - share))
        assert abs(count - len(turns) * share) <= Z99 * sd + 1, (value, count)
    # The re-simulation checks see turning scenes too.
    assert sum(g.plan.params["turn"] != 0.0 for g in resampled) >= 3
