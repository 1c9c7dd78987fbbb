"""The synthetic generator's wiring: IDM constants into the engine, re-simulations from the
recorded current state, and one scene per (seed, index) with no collisions between pairs.
"""

from __future__ import annotations

import numpy as np
import pytest

from synth.build import family_of, generate_scenes, scenario_id_of
from synth.families import FAMILIES
from synth.motion import A_MAX_MPS2, A_MIN_MPS2, DT_S
from synth.scene import CURRENT, _Engine

ALL = sorted(FAMILIES)


def _plans(seed: int, indices: list[int]) -> list:  # type: ignore[type-arg]
    out = []
    for index in indices:
        past = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)).spawn(4)[0])
        out.append(FAMILIES[family_of(index, ALL)](past))
    return out


def test_every_agents_idm_constants_reach_the_batched_engine_under_their_own_names() -> None:
    plans = _plans(3, list(range(10)))
    engine = _Engine(plans)
    agents = [a for p in plans for a in p.agents]
    for name in ("a_max_mps2", "b_comf_mps2", "headway_s", "min_gap_m"):
        want = np.array([getattr(a.idm, name) for a in agents])
        np.testing.assert_array_equal(getattr(engine.model, name), want, err_msg=name)
    np.testing.assert_array_equal(engine.model.length_m, [a.size_m[0] for a in agents])
    # the four constants differ between agents and from each other, so a swap would show
    values = np.stack([getattr(engine.model, n) for n in ("a_max_mps2", "b_comf_mps2",
                                                          "headway_s", "min_gap_m")])
    assert len({tuple(v) for v in values}) == 4


def test_re_simulations_start_from_the_recorded_state_at_the_current_step() -> None:
    """Each re-simulated future's first step continues the recorded state at CURRENT.

    The engine integrates s_{t+1} = s_t + dt (v_t + v_{t+1}) / 2 with |v_{t+1} - v_t| <= 8 m/s^2
    dt; a re-simulation started from another state breaks that at the first step.
    """
    scenes = generate_scenes(5, list(range(10)), ALL, resamples=6)
    for g in scenes:
        rec, res = g.rollouts.recorded, g.rollouts.resampled
        assert res is not None
        s_now, v_now = rec.s_m[0, :, CURRENT], rec.v_mps[0, :, CURRENT]
        np.testing.assert_array_equal(res.s_m[:, :, :CURRENT + 1],
                                      np.broadcast_to(rec.s_m[0, :, :CURRENT + 1],
                                                      res.s_m[:, :, :CURRENT + 1].shape))
        v_next, s_next = res.v_mps[:, :, CURRENT + 1], res.s_m[:, :, CURRENT + 1]
        np.testing.assert_allclose(s_next, s_now + 0.5 * DT_S * (v_now + v_next), atol=1e-9,
                                   err_msg=g.label.family)
        step_limit = max(A_MAX_MPS2, -A_MIN_MPS2) * DT_S + 1e-9
        assert np.abs(v_next - v_now).max() <= step_limit, g.label.family
        # and the recorded future obeys the same step from the same state
        np.testing.assert_allclose(rec.s_m[0, :, CURRENT + 1],
                                   s_now + 0.5 * DT_S * (v_now + rec.v_mps[0, :, CURRENT + 1]),
                                   atol=1e-9)


def test_scenario_ids_are_unique_over_seeds_and_indices() -> None:
    ids = {scenario_id_of(seed, index) for seed in range(25) for index in range(25)}
    assert len(ids) == 25 * 25
    assert scenario_id_of(1, 11) != scenario_id_of(11, 1)


@pytest.mark.parametrize(("a", "b"), [((0, 5), (5, 0)), ((1, 10), (2, 5)), ((0, 7), (1, 6))],
                         ids=["swapped", "product", "sum"])
def test_different_seed_index_pairs_give_different_scenes(a: tuple[int, int],
                                                          b: tuple[int, int]) -> None:
    """Pairs that a sum, a product or a swap of seed and index would merge into one stream."""
    families = ["merge"]  # one family, so the scenes differ by their streams only
    (ga,) = generate_scenes(a[0], [a[1]], families)
    (gb,) = generate_scenes(b[0], [b[1]], families)
    assert ga.label.scenario_id != gb.label.scenario_id
    assert ga.label.situation != gb.label.situation
    assert not np.array_equal(ga.rollouts.recorded.s_m[0, 0], gb.rollouts.recorded.s_m[0, 0])


def test_scene_streams_are_the_documented_children_of_the_seed() -> None:
    """Scene i of seed S plans from the first child of SeedSequence(S).spawn(i + 1)[i]."""
    seed, index = 9, 4
    child = np.random.SeedSequence(seed).spawn(index + 1)[index]
    past = np.random.default_rng(child.spawn(4)[0])
    plan = FAMILIES[family_of(index, ALL)](past)
    (g,) = generate_scenes(seed, [index], ALL)
    assert g.label.situation == {k: float(v) for k, v in plan.params.items()}
