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


def test_quadratic_form_values_and_continuity() -> None:
    s = 10.0
    e = torch.tensor([-0.3, -0.1, -0.05, 0.0, 0.05, 0.1, 0.3], dtype=torch.float64)
    expected = torch.tensor([2.5, 0.5, 0.125, 0.0, 0.125, 0.5,
                             0.5 + float(torch.log(torch.tensor(3.0)))], dtype=torch.float64)
    assert torch.allclose(asymmetric_risk_loss(e, s, RhoForm.QUADRATIC), expected)
    for edge in (-0.1, 0.1):  # value and slope continuous at s e = +-1
        x = torch.tensor([edge - 1e-7, edge + 1e-7], dtype=torch.float64, requires_grad=True)
        y = asymmetric_risk_loss(x, s, RhoForm.QUADRATIC)
        y.sum().backward()
        assert abs(float(y[1] - y[0])) < 1e-5
        assert x.grad is not None and abs(float(x.grad[1] - x.grad[0])) < 1e-4


def test_quadratic_form_fits_the_mean_of_a_skewed_misfit_where_continuous_fits_the_median() \
        -> None:
    # per-scene misfits inside the band |e| < 1 / s: 70% at -0.02, 30% at +0.06 (mean 0.004,
    # median -0.02). The offset d minimising mean rho(d + e) is minus the mean for the
    # quadratic form (least squares) and minus the median for the continuous form (L1).
    e = torch.tensor([-0.02] * 7 + [0.06] * 3, dtype=torch.float64)
    grid = torch.linspace(-0.05, 0.05, 10_001, dtype=torch.float64)
    for form, expected in ((RhoForm.QUADRATIC, -0.004), (RhoForm.CONTINUOUS, 0.02)):
        losses = asymmetric_risk_loss(grid[:, None] + e[None, :], 10.0, form).mean(-1)
        assert float(grid[int(losses.argmin())]) == pytest.approx(expected, abs=2e-5)
