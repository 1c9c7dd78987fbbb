"""WOMD TTC cost: the ego's ground-truth future against forecasts, invalid ego steps left out."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from models.cost import ttc_cost_per_step
from models.womd.scene_cost import forecast_costs, womd_cost_config
from preprocess.data.loader import load_samples


@pytest.fixture(scope="module")
def batch(womd_shards: Path):  # type: ignore[no-untyped-def]
    return load_samples(womd_shards).to_torch()


def _straight_line(batch, speed_mps: float, y_m: float):  # type: ignore[no-untyped-def]
    """(B, 1, 80, 2) forecasts at constant speed along +x from (0, y_m)."""
    n = batch.agent_states.shape[0]
    t = torch.arange(1, 81, dtype=torch.float32) * 0.1
    xy = torch.stack([speed_mps * t, torch.full_like(t, y_m)], -1)
    return xy.expand(n, 1, 80, 2).clone()


def test_defaults_are_the_reference_womd_settings() -> None:
    cfg = womd_cost_config({})
    assert cfg.min_relative_speed_mps == 0.1 and cfg.scale == 10.0
    with pytest.raises(ValueError, match="cost:"):
        womd_cost_config({"no_such_field": 1})


def test_cost_is_the_mean_over_valid_ego_steps_by_hand(batch) -> None:  # type: ignore[no-untyped-def]
    cfg = womd_cost_config({})
    forecasts = _straight_line(batch, 5.0, 0.0)
    valid = batch.agent_valid.clone()
    valid[:, 1, 11:51] = False  # the ego's first 40 future steps unknown
    masked = dataclasses.replace(batch, agent_valid=valid)
    got = forecast_costs(masked, forecasts, cfg)
    # By hand: forecast velocity 5 m/s along x at every step (first step from the current
    # position (0, 0)); ego's recorded states; mean of the per-step cost over steps 40..79.
    ego = batch.agent_states[:, 1, 11:]
    vel = torch.tensor([5.0, 0.0]).expand(ego.shape[0], 80, 2)
    per_step = ttc_cost_per_step(ego[..., 0:2], ego[..., 3:5], forecasts[:, 0], vel, cfg)
    w = valid[:, 1, 11:].float()
    expected = (per_step * w).sum(-1) / w.sum(-1).clamp(min=1)
    expected = torch.where(w.sum(-1) > 0, expected, torch.zeros_like(expected))
    torch.testing.assert_close(got[:, 0], expected)


def test_no_valid_ego_step_costs_zero_and_far_agents_cost_nothing(batch) -> None:  # type: ignore[no-untyped-def]
    cfg = womd_cost_config({})
    valid = batch.agent_valid.clone()
    valid[:, 1, 11:] = False
    got = forecast_costs(dataclasses.replace(batch, agent_valid=valid),
                         _straight_line(batch, 5.0, 0.0), cfg)
    assert bool((got == 0).all())
    far = forecast_costs(batch, _straight_line(batch, 0.0, 5000.0), cfg)
    assert float(far.max()) < 1e-6


def test_cost_lies_in_zero_scale_and_has_one_value_per_sample(batch) -> None:  # type: ignore[no-untyped-def]
    cfg = womd_cost_config({"scale": 10.0})
    forecasts = torch.cat([_straight_line(batch, s, 0.0) for s in (0.0, 3.0, 8.0)], dim=1)
    got = forecast_costs(batch, forecasts, cfg)
    assert got.shape == (batch.agent_states.shape[0], 3)
    assert bool(((got >= 0) & (got <= 10.0)).all())
