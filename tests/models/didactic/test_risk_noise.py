"""The noise-and-bias measurement of Algorithm 1's risk error on a tiny untrained pair."""

from __future__ import annotations

import math
from typing import Any

import pytest
import torch

from models.algorithm1 import Algorithm1Config
from models.cost import TTCCostConfig
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.config import ModelConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TensorData
from models.didactic.risk_noise import empirical_bias, main, measure
from models.objectives import risk_loss_bias


@pytest.fixture(scope="module")
def rows() -> list[dict[str, Any]]:
    from sim.dataset import generate

    torch.manual_seed(0)
    d = generate(60, seed=5)
    data = TensorData(d.agent_past, d.agent_future, d.robot_past, d.robot_future)
    model = ModelConfig()
    cvae, biaser = DidacticCVAE(model).eval(), BiasedEncoder(model).eval()
    config = Algorithm1Config(k1=64, k2=16, asymmetry=200.0)
    return measure(cvae, biaser, data, TTCCostConfig(), config, [0.0, 0.9],
                   reference_samples=512, seed=3)


def test_the_prior_is_unbiased_at_sigma_zero(rows: list[dict[str, Any]]) -> None:
    # the zero-initialised residual biaser is the prior: at sigma 0 both sides estimate the
    # mean cost, so the systematic error is zero up to the reference draws' noise
    row = rows[0]
    assert abs(row["error_mean"]) <= 4 * row["error_mean_stderr"] + 1e-6
    assert row["noise_std"] == pytest.approx(math.hypot(row["target_std"],
                                                        row["estimate_std"]))


def test_the_prior_under_estimates_the_cvar(rows: list[dict[str, Any]]) -> None:
    # still the prior at sigma 0.9: its mean cost lies below CVaR_0.9 wherever costs vary
    assert rows[1]["error_mean"] < 0
    assert rows[1]["predicted_bias"] == pytest.approx(
        risk_loss_bias(rows[1]["noise_std"], 200.0))


def test_empirical_bias_of_gaussian_draws_is_the_closed_form() -> None:
    e = torch.randn(100_000, generator=torch.Generator().manual_seed(2)) * 0.03
    config = Algorithm1Config(k1=8, k2=8, asymmetry=200.0)
    assert empirical_bias(e, 200.0, config) == pytest.approx(risk_loss_bias(0.03, 200.0),
                                                             abs=0.002)


def test_bad_input_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--cvae", "/nonexistent/c", "--biaser", "/nonexistent/b"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["--cvae", "c", "--biaser", "b", "--scenes", "0"]) == 2
    assert main(["--cvae", "c", "--biaser", "b", "--sigma", "1.5"]) == 2
