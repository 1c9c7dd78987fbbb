"""The left turner's hold-back rule: it never goes in front of an ego that cannot stop."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from synth.build import generate_scenes
from synth.checks import overlaps
from synth.families.left_turn import EGO_STOP_MPS2, REACT_S, LeftTurnController
from synth.rules import HCM_LEFT_FROM_MAJOR_S, Conflict, logistic


def _controller() -> LeftTurnController:
    c = Conflict(s_a_m=20.0, s_b_m=104.0, hold_a_m=15.0, hold_b_m=100.0,
                 clear_a_m=30.0, clear_b_m=110.0)  # fmt: skip
    return LeftTurnController(0, 1, 10.0, [1], [c], [], 24.0, [])


def _at(ego_s_m: float, ego_v_mps: float) -> tuple[Any, Any]:
    plan = SimpleNamespace(agents=[None, SimpleNamespace(size_m=(4.0, 2.0, 1.5))])
    state = SimpleNamespace(s_m=np.array([[5.0, ego_s_m]]), v_mps=np.array([[0.0, ego_v_mps]]))
    return plan, state


def test_go_probability_is_zero_exactly_when_the_ego_cannot_stop() -> None:
    ctl = _controller()
    assert REACT_S[1] == 1.0 and EGO_STOP_MPS2 == 4.0  # the hand computation below uses them
    # v = 10 m/s, front = s + 2 m: after 1 s the distance left is 100 - s - 2 - 10 = 88 - s,
    # and 10^2 / (2 (88 - s)) <= 4 m/s^2 holds while s <= 75.5 m.
    for s_m, can in ((75.0, True), (75.5, True), (76.0, False), (95.0, False)):
        plan, state = _at(s_m, 10.0)
        assert ctl.ego_can_stop(plan, state) is can, s_m
        h = (104.0 - s_m) / 10.0
        want = logistic((h - HCM_LEFT_FROM_MAJOR_S) / 0.6) if can else 0.0
        np.testing.assert_allclose(ctl.probabilities(plan, state), [1.0 - want, want])
    plan, state = _at(0.0, 0.0)  # a standing ego can always stop
    assert ctl.ego_can_stop(plan, state)


def test_scene_275_of_seed_0_no_longer_touches() -> None:
    # It used to draw "go" at P(go) = 0.04 with the ego too close to stop (docs/synth.md).
    (g,) = generate_scenes(0, [275], ["left_turn"])
    assert g.label.outcome_probs[1] == 0.0 and g.label.decision == 0
    assert not overlaps(g.scenario)
    # Scenes where the rule applies are common among short gaps; none of them goes.
    scenes = generate_scenes(0, list(range(40)), ["left_turn"])
    held = [g for g in scenes if g.label.outcome_probs[1] == 0.0]
    assert held and all(g.label.decision == 0 for g in held)
