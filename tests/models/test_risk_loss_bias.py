"""The systematic over-estimate that rho's asymmetry makes of noise, against Monte Carlo."""

from __future__ import annotations

import pytest
import torch

from models.objectives import (
    RhoForm,
    asymmetric_risk_loss,
    expected_risk_loss,
    risk_loss_bias,
)


def _monte_carlo_loss(offset: float, std: float, s: float, form: RhoForm) -> float:
    gen = torch.Generator().manual_seed(0)
    e = torch.randn(400_000, generator=gen, dtype=torch.float64) * std
    return float(asymmetric_risk_loss(offset + e, s, form).mean())


@pytest.mark.parametrize("form", [RhoForm.CONTINUOUS, RhoForm.PAPER])
@pytest.mark.parametrize(("offset", "std"), [(0.0, 0.02), (0.03, 0.05), (-0.01, 0.003)])
def test_expected_loss_matches_monte_carlo(form: RhoForm, offset: float, std: float) -> None:
    found = expected_risk_loss(offset, std, 200.0, form)
    assert found == pytest.approx(_monte_carlo_loss(offset, std, 200.0, form), rel=0.01)


def test_expected_loss_without_noise_is_rho() -> None:
    assert expected_risk_loss(0.01, 0.0, 200.0) == pytest.approx(1.0 + torch.log(
        torch.tensor(2.0)).item())
    assert expected_risk_loss(-0.01, 0.0, 200.0) == pytest.approx(2.0)


def test_no_noise_no_bias() -> None:
    assert risk_loss_bias(0.0, 200.0) == 0.0


def test_noise_inside_the_linear_band_gives_the_median() -> None:
    # noise 0.001 << 1 / s = 0.005: rho is s |e| wherever the noise lives, minimised at 0
    assert abs(risk_loss_bias(0.001, 200.0)) < 1e-5


@pytest.mark.parametrize(("std", "s"), [(0.02, 200.0), (0.05, 200.0), (0.05, 50.0)])
def test_bias_is_the_monte_carlo_argmin(std: float, s: float) -> None:
    gen = torch.Generator().manual_seed(1)
    e = torch.randn(200_000, generator=gen, dtype=torch.float64) * std
    grid = torch.linspace(-std, 4 * std, 501, dtype=torch.float64)
    losses = torch.stack([asymmetric_risk_loss(d + e, s).mean() for d in grid])
    brute = float(grid[int(losses.argmin())])
    assert risk_loss_bias(std, s) == pytest.approx(brute, abs=0.03 * std)


def test_bias_grows_with_noise_and_with_asymmetry() -> None:
    values = [risk_loss_bias(std, 200.0) for std in (0.01, 0.02, 0.05)]
    assert 0 < values[0] < values[1] < values[2]
    assert risk_loss_bias(0.05, 20.0) < risk_loss_bias(0.05, 50.0) < risk_loss_bias(0.05, 200.0)


def test_bad_values_are_refused() -> None:
    with pytest.raises(ValueError, match="noise_std"):
        risk_loss_bias(-1.0, 200.0)
    with pytest.raises(ValueError, match="asymmetry"):
        risk_loss_bias(0.01, 0.0)
