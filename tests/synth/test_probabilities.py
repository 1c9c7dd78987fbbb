"""Each family's stated decision probability, checked by hand at chosen situations.

The formulas are those of the families' docstrings; each case is worked out below with its
numbers, and every term of each formula is non-zero in some case, so a flipped sign in any
term changes an answer. (The left turn has its own test, with its hold-back rule.)
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from synth.families.all_way_stop import AllWayStopController
from synth.families.cut_in import CutInController
from synth.families.merge import MergeController
from synth.families.pedestrian import PedestrianController
from synth.rules import Conflict


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def _state(s_m: list[float], v_mps: list[float]) -> Any:
    return SimpleNamespace(s_m=np.array([s_m]), v_mps=np.array([v_mps]))


def _plan(lengths_m: list[float]) -> Any:
    return SimpleNamespace(agents=[SimpleNamespace(size_m=(n, 2.0, 1.5)) for n in lengths_m])


@pytest.mark.parametrize(
    ("s_m", "v_mps", "x"),
    [
        # tau = (105 - 100) / 10 = 0.5 s -> 1; dv = 12 - 10 = 2 m/s -> 1: x = 2
        ([105.0, 100.0], [12.0, 10.0], 2.0),
        # tau = -0.5 s -> -1; dv = 0: x = -1 (behind and level speed: mostly behind)
        ([95.0, 100.0], [10.0, 10.0], -1.0),
        # tau = 0; dv = -3 m/s -> -1.5 (level but slower)
        ([100.0, 100.0], [7.0, 10.0], -1.5),
        # ego at 0.5 m/s: tau is taken over max(v_ego, 1 m/s) = 1: tau = 2 s -> 4, dv = -0.5
        ([102.0, 100.0], [0.0, 0.5], 4.0 - 0.25),
    ],
    ids=["ahead-faster", "behind", "level-slower", "slow-ego"],
)
def test_merge_goes_ahead_with_the_stated_probability(s_m: list[float], v_mps: list[float],
                                                      x: float) -> None:
    """P(ahead) = logistic(tau / 0.5 s + dv / 2 m/s); merger 0, ego 1."""
    ctl = MergeController(merger=0, ego=1, ego_follower=-1, ego_leader=-1, ramp_end_m=170.0,
                          shift_m=3.5, ramp_others=[])
    got = ctl.probabilities(_plan([4.5, 4.5]), _state(s_m, v_mps))
    np.testing.assert_allclose(got, [1.0 - _sigmoid(x), _sigmoid(x)], rtol=1e-12)


@pytest.mark.parametrize(
    ("s_m", "v_mps", "x"),
    [
        # lag = 130 - 110 - (4 + 4) / 2 = 16 m, tau = 16 / 20 = 0.8 s -> 0; dv = 14 - 11.5
        # = 2.5 m/s -> (2.5 - 1) / 1.5 = 1: x = 1
        ([130.0, 110.0, 150.0], [14.0, 20.0, 11.5], 1.0),
        # lag 8 m, tau 0.4 s -> -1; dv = 1 m/s -> 0: x = -1 (a short gap keeps it in lane)
        ([122.0, 110.0, 150.0], [12.0, 20.0, 11.0], -1.0),
        # lag 24 m, tau 1.2 s -> 1; dv = -0.5 m/s -> -1: x = 0
        ([138.0, 110.0, 150.0], [10.0, 20.0, 10.5], 0.0),
        # ego at 0.2 m/s: tau over max(v, 1 m/s): lag 2 m, tau 2 s -> 3; dv = 2.5 -> 1: x = 4
        ([116.0, 110.0, 150.0], [14.0, 0.2, 11.5], 4.0),
    ],
    ids=["long-gap-incentive", "short-gap", "long-gap-no-incentive", "slow-ego"],
)
def test_cut_in_with_the_stated_probability(s_m: list[float], v_mps: list[float],
                                            x: float) -> None:
    """P(cut in) = logistic((tau - 0.8 s) / 0.4 s + (dv - 1 m/s) / 1.5 m/s), tau the lag gap
    time to the ego, dv the cutter's speed over its leader's; cutter 0, ego 1, leader 2."""
    ctl = CutInController(cutter=0, ego=1, cutter_leader=2, ego_leader=-1, cutter_follower=-1,
                          shift_m=3.5)
    got = ctl.probabilities(_plan([4.0, 4.0, 4.0]), _state(s_m, v_mps))
    np.testing.assert_allclose(got, [1.0 - _sigmoid(x), _sigmoid(x)], rtol=1e-12)


@pytest.mark.parametrize(
    ("ego_s_m", "ego_v_mps", "x"),
    [
        # h = (50 - 10) / 10 = 4 s = t_c: x = 0
        (10.0, 10.0, 0.0),
        # h = 4.8 s -> (4.8 - 4) / 0.8 = 1
        (2.0, 10.0, 1.0),
        # h = 3.2 s -> -1
        (18.0, 10.0, -1.0),
        # a standing ego: h over max(v, 0.5 m/s) = 40 / 0.5 = 80 s -> 95
        (10.0, 0.0, 95.0),
        # the ego past the crosswalk: h = 0 -> -5
        (60.0, 10.0, -5.0),
    ],
    ids=["at-critical-gap", "long-gap", "short-gap", "standing-ego", "ego-past"],
)
def test_pedestrian_crosses_with_the_stated_probability(ego_s_m: float, ego_v_mps: float,
                                                        x: float) -> None:
    """P(cross) = logistic((h - t_c) / 0.8 s), h the ego's time to the crosswalk at s_b."""
    c = Conflict(s_a_m=5.0, s_b_m=50.0, hold_a_m=3.0, hold_b_m=46.0, clear_a_m=8.0,
                 clear_b_m=54.0)
    ctl = PedestrianController(ped=0, ego=1, kerb_s_m=3.0, walk_mps=1.4, t_c_s=4.0,
                               vehicles=[1], conflicts=[c])
    got = ctl.probabilities(_plan([0.5, 4.5]), _state([0.0, ego_s_m], [1.4, ego_v_mps]))
    np.testing.assert_allclose(got, [1.0 - _sigmoid(x), _sigmoid(x)], rtol=1e-12)


@pytest.mark.parametrize(
    ("s_m", "v_mps", "right_of_way", "x"),
    [
        # fronts reach their lines (30 - 2 = 28, 40 - 2 = 38) in t_p = (28 - 14) / 7 = 2 s
        # and t_e = (38 - 17) / 7 = 3 s: (3 - 2) / 0.7 + 0.5 * 1
        ([14.0, 17.0], [7.0, 7.0], 1.0, 1.0 / 0.7 + 0.5),
        # the same arrival with the right of way to the ego
        ([14.0, 17.0], [7.0, 7.0], -1.0, 1.0 / 0.7 - 0.5),
        # the predicted agent arrives later: t_p = 4 s, t_e = 3 s, no right of way
        ([0.0, 17.0], [7.0, 7.0], 0.0, -1.0 / 0.7),
    ],
    ids=["earlier-with-right-of-way", "earlier-yielding", "later"],
)
def test_all_way_stop_first_with_the_stated_probability(s_m: list[float], v_mps: list[float],
                                                        right_of_way: float, x: float) -> None:
    """P(first) = logistic((t_e - t_p) / 0.7 s + 0.5 right_of_way), arrival times of the
    fronts at the stop lines; predicted 0, ego 1, both 4 m long."""
    c = Conflict(s_a_m=35.0, s_b_m=45.0, hold_a_m=30.0, hold_b_m=40.0, clear_a_m=40.0,
                 clear_b_m=50.0)
    ctl = AllWayStopController(pred=0, ego=1, stop_pred_m=30.0, stop_ego_m=40.0, conflict=c,
                               right_of_way=right_of_way, waiting=[])
    got = ctl.probabilities(_plan([4.0, 4.0]), _state(s_m, v_mps))
    np.testing.assert_allclose(got, [1.0 - _sigmoid(x), _sigmoid(x)], rtol=1e-12)
