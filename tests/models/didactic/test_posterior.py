"""The didactic simulator's exact posterior predictive: closed forms, limits, calibration."""

from __future__ import annotations

import math

import pytest
import torch

from models.didactic.posterior import (
    floor_metrics,
    geometric_median,
    pace_posterior,
    past_pace_sequences,
    sample_posterior_predictive,
    sample_von_mises,
)
from sim.config import SimConfig
from sim.dataset import generate
from sim.pedestrian import step_speeds_mps


@pytest.mark.parametrize("kappa", [0.5, 5.0, 200.0])
def test_von_mises_mean_resultant_matches_bessel_ratio(kappa: float) -> None:
    gen = torch.Generator().manual_seed(0)
    n = 200_000
    mean = torch.full((n,), 1.0, dtype=torch.float64)
    draws = sample_von_mises(mean, torch.full((n,), kappa, dtype=torch.float64), gen)
    expected = float(torch.special.i1(torch.tensor(kappa, dtype=torch.float64))
                     / torch.special.i0(torch.tensor(kappa, dtype=torch.float64)))
    got = float(torch.cos(draws - 1.0).mean())
    assert abs(got - expected) < 4e-3
    assert abs(float(torch.sin(draws - 1.0).mean())) < 4e-3
    assert float(draws.min()) >= -math.pi and float(draws.max()) <= math.pi


def test_pace_posterior_matches_brute_force_integral_over_heading() -> None:
    cfg = SimConfig()
    data = generate(3, seed=7, config=cfg)
    post = pace_posterior(data.agent_past, cfg)
    std = cfg.position_noise_std_m
    seqs = past_pace_sequences(cfg)
    speeds = step_speeds_mps(seqs, cfg)
    speeds[:, 0] = 0.0
    dist = torch.cumsum(speeds * cfg.dt_s, -1)  # (C, P)
    theta = torch.linspace(-math.pi, math.pi, 20_001, dtype=torch.float64)[:-1]
    unit = torch.stack((torch.cos(theta), torch.sin(theta)), -1)  # (G, 2)
    q = cfg.p_change_pace
    for b in range(3):
        obs = data.agent_past[b].double()  # (P, 2)
        # residual of the best start for every (sequence, heading), summed directly
        pred = dist[:, None, :, None] * unit[None, :, None, :]  # (C, G, P, 2)
        resid = obs - pred
        resid = resid - resid.mean(-2, keepdim=True)
        log_lik = torch.logsumexp(-(resid**2).sum((-1, -2)) / (2 * std**2), dim=-1)  # (C,)
        n_fast = seqs[:, 1:].sum(-1).double()
        m = seqs.shape[1] - 1
        log_slow = n_fast * math.log(q) + (m - n_fast) * math.log(1 - q)
        log_fast = (m - n_fast) * math.log(q) + n_fast * math.log(1 - q)
        joint = torch.stack([log_slow, log_fast]) + log_lik
        joint = joint - torch.logsumexp(joint.flatten(), 0)
        assert torch.allclose(joint.exp(), post.log_weight[b].exp(), atol=1e-6)


def test_predictive_without_noise_or_pace_changes_reproduces_the_future() -> None:
    cfg = SimConfig(position_noise_std_m=1e-4, p_change_pace=0.0)
    data = generate(200, seed=3, config=cfg)
    draws = sample_posterior_predictive(data.agent_past, cfg, 4, torch.Generator().manual_seed(1))
    assert draws.shape == (200, 4, cfg.num_future, 2)
    err = (draws - data.agent_future[:, None]).norm(dim=-1)
    assert float(err.max()) < 0.01


def test_predictive_is_seeded() -> None:
    cfg = SimConfig()
    data = generate(20, seed=3, config=cfg)
    a = sample_posterior_predictive(data.agent_past, cfg, 8, torch.Generator().manual_seed(5))
    b = sample_posterior_predictive(data.agent_past, cfg, 8, torch.Generator().manual_seed(5))
    assert torch.equal(a, b)


def _radial_coverage(cfg_model: SimConfig, cfg_data: SimConfig) -> tuple[float, float]:
    """Share of true final distances from the last observed position below the predictive's
    median / inside its 10-90% band (a coordinate that needs no hidden heading)."""
    data = generate(4000, seed=11, config=cfg_data)
    draws = sample_posterior_predictive(data.agent_past, cfg_model, 200,
                                        torch.Generator().manual_seed(2))
    now = data.agent_past[:, -1]
    radial = (draws[:, :, -1] - now[:, None]).norm(dim=-1)  # (N, K)
    truth = (data.agent_future[:, -1] - now).norm(dim=-1)
    q10, q50, q90 = torch.quantile(radial, torch.tensor([0.1, 0.5, 0.9]), dim=1)
    inside = (truth > q10) & (truth < q90)
    return float((truth < q50).float().mean()), float(inside.float().mean())


@pytest.mark.slow
def test_predictive_is_calibrated_and_a_wrong_model_is_not() -> None:
    cfg = SimConfig()
    below, inside = _radial_coverage(cfg, cfg)
    assert abs(below - 0.5) < 0.03
    assert abs(inside - 0.8) < 0.03
    wrong = SimConfig(p_change_pace=0.02)  # believes paces rarely change: too narrow
    _, inside_wrong = _radial_coverage(wrong, cfg)
    assert inside_wrong < 0.7


def test_geometric_median_of_symmetric_points_is_their_centre() -> None:
    pts = torch.tensor([[[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [0.0, 0.0]]]) + 3.0
    assert torch.allclose(geometric_median(pts), torch.tensor([[3.0, 3.0]], dtype=torch.float64),
                          atol=1e-6)
    # a far outlier moves the mean, not the median of 5 collinear points
    line = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [100.0, 0.0]]])
    assert abs(float(geometric_median(line)[0, 0]) - 2.0) < 1e-3


def test_floor_metrics_order_point_below_sampler() -> None:
    cfg = SimConfig()
    data = generate(300, seed=5, config=cfg)
    m = floor_metrics(data.agent_past, data.agent_future, cfg, fde_samples=16, min_fde_sets=1,
                      median_samples=128, batch_size=150)
    assert m["min_fde16"]["mean"] < m["point_fde"]["mean"] < m["fde1"]["mean"]
    assert m["energy_score_final"]["mean"] < m["fde1"]["mean"]


@pytest.mark.parametrize("argv", [["--scenes", "0"], ["--noise", "0"], ["--median-samples", "0"]])
def test_cli_bad_values_exit_2_with_one_line(argv: list[str],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from models.didactic.posterior import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(argv[0])


def test_posterior_refuses_zero_noise() -> None:
    with pytest.raises(ValueError, match="position_noise_std_m"):
        pace_posterior(torch.zeros(1, 5, 2), SimConfig(position_noise_std_m=0.0))
