"""Didactic tab callbacks: simulator-only view, and an untrained (seeded) CVAE + biaser."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from models.didactic.scene_cost import forecast_costs
from models.risk import cvar
from viewer.callbacks import Callbacks
from viewer.didactic_tab import (
    HISTOGRAM_SAMPLES,
    DidacticRequest,
    DidacticViewer,
    numbers_markdown,
    preset_starts,
)


def test_presets_are_the_evaluation_scenes() -> None:
    starts = preset_starts()
    assert starts["safer-slow"] == pytest.approx((64.4, 6.9))
    assert starts["safer-fast"] == pytest.approx((64.4, 2.4))


@pytest.mark.parametrize("bad, message", [
    ({"sigma": 1.5}, r"sigma must lie in \[0, 1\]"),
    ({"num_samples": 0}, r"samples must be an int in \[1, 256\]"),
    ({"start_x_m": float("nan")}, "start_x_m must be finite"),
], ids=["sigma", "samples", "start"])
def test_bad_requests_are_refused(bad: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        DidacticRequest(**({"start_x_m": 64.4, "start_y_m": 2.4} | bad))


def test_without_checkpoints_the_simulator_is_shown() -> None:
    viewer = DidacticViewer(None, truth_samples=64)
    request = DidacticRequest(64.4, 2.4, num_samples=8)
    view = viewer.render(request)
    assert list(view.forecasts_m) == ["simulator"]
    expected = viewer.episodes(request).agent_future[:8].numpy()
    np.testing.assert_array_equal(view.forecasts_m["simulator"], expected)
    assert "No didactic checkpoints given" in view.message
    assert view.scene_rgb.shape[2] == 3 and view.histogram_rgb.shape[2] == 3
    assert not any(k.startswith("plan") for k in view.numbers)


def test_biased_forecasts_are_the_planners_and_numbers_are_right(random_predictor: Any) -> None:
    viewer = DidacticViewer(None, truth_samples=64, predictor=random_predictor)
    request = DidacticRequest(64.4, 2.4, sigma=0.9, num_samples=16, seed=5)
    view = viewer.render(request)
    data = viewer.episodes(request)
    one = slice(0, 1)
    past, robot_past, ref = data.agent_past[one], data.robot_past[one], data.robot_future[one]
    # The planner draws its biased samples once, on the zero-acceleration plan (the reference).
    random_predictor.generator.manual_seed(request.seed + 1)
    expected = random_predictor.sample(past, robot_past, ref, 16, 0.9)[0].numpy()
    np.testing.assert_allclose(view.forecasts_m["biased"], expected, atol=1e-4)
    costs = forecast_costs(past, torch.from_numpy(view.forecasts_m["biased"])[None], robot_past,
                           ref, viewer.cost_config)[0].numpy()
    np.testing.assert_allclose(view.costs["biased"], costs, rtol=1e-5)
    # CVaR reference: of HISTOGRAM_SAMPLES unbiased samples drawn with the request's seed
    random_predictor.generator.manual_seed(request.seed)
    hist = random_predictor.sample(past, robot_past, ref, HISTOGRAM_SAMPLES, None)
    reference = float(cvar(forecast_costs(past, hist, robot_past, ref, viewer.cost_config)[0],
                           0.9))
    key = f"CVaR reference at sigma 0.9 ({HISTOGRAM_SAMPLES} unbiased)"
    assert view.numbers[key] == pytest.approx(reference, rel=1e-5)
    assert f"| {key} | {reference:.3f} |" in numbers_markdown(view)
    # the biased panel draws those forecasts; both plans are (45, 2) robot positions
    assert viewer._state is not None
    drawn = np.stack(viewer._state.handles["lines"].get_segments())
    np.testing.assert_allclose(drawn, view.forecasts_m["biased"], rtol=1e-6)
    assert set(view.plan_m) == {"unbiased", "biased"}
    assert all(p.shape == (45, 2) for p in view.plan_m.values())


def test_sigma_move_redraws_only_the_biased_part(random_predictor: Any) -> None:
    viewer = DidacticViewer(None, truth_samples=64, predictor=random_predictor)
    first = viewer.render(DidacticRequest(64.4, 2.4, sigma=0.0))
    state = viewer._state
    moved = viewer.render(DidacticRequest(64.4, 2.4, sigma=1.0))
    assert viewer._state is state  # start unchanged: nothing sigma-independent recomputed
    assert not np.array_equal(first.scene_rgb, moved.scene_rgb)
    assert not np.array_equal(first.histogram_rgb, moved.histogram_rgb)
    np.testing.assert_array_equal(first.forecasts_m["unbiased"], moved.forecasts_m["unbiased"])
    again = viewer.render(DidacticRequest(64.4, 2.4, sigma=0.0))
    np.testing.assert_array_equal(again.scene_rgb, first.scene_rgb)
    viewer.render(DidacticRequest(30.0, 6.0, sigma=0.0))
    assert viewer._state is not state


def test_didactic_callback_reports_errors(random_predictor: Any) -> None:
    callbacks = Callbacks(DidacticViewer(None, 32, random_predictor), womd=None)  # type: ignore[arg-type]
    scene, hist, numbers, error = callbacks.didactic_view(64.4, 2.4, 225, 1.5, 16, 0)
    assert scene is None and error == "**Error:** sigma must lie in [0, 1], got 1.5"
    scene, hist, numbers, error = callbacks.didactic_view(64.4, 2.4, 225, 0.5, 2.5, 0)
    assert error == "**Error:** samples must be a whole number, got 2.5"
    scene, hist, numbers, error = callbacks.didactic_view(64.4, 2.4, 225, 0.5, 4, 0)
    assert error == "" and scene is not None and "mean cost, biased" in numbers
