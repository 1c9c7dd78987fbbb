"""Algorithm 1 (models.algorithm1) on a stub family with hand-computable answers.

The stub's latent is 1-D and its "forecast" of a latent z is z itself (every step, both
coordinates); its cost is the forecast's first coordinate, so a sample's cost is its latent.
The biased encoder returns a fixed mean per scene with a negligible variance, so r_hat is
that mean, and the KL to the N(0, 1) prior has a closed form.
"""

from __future__ import annotations

import math

import pytest
import torch
from torch import Tensor, nn

from models.algorithm1 import (
    Algorithm1Config,
    BiaserSelection,
    algorithm1_step,
    biased_mean_cost,
    penalty_weights,
    unbiased_sorted_costs,
    validate_risk,
)
from models.latent.gaussian import LatentSampling
from models.latent.mixture import GaussianMixture, shift_mixture
from models.objectives import PenaltySchedule, RhoForm, SigmaSampler
from models.risk import cvar

LOGVAR_TINY = -30.0  # std 3e-7: the biased samples are the mean up to 1e-6


class StubAdapter:
    """Batches are (B,) scene-id tensors; context = the ids; forecasts (B, S, 3, 2) = z."""

    def __init__(self, biased_mu: Tensor) -> None:
        self.biased_mu = biased_mu  # (N,) one biased mean per scene
        self.biased_calls = 0

    def batch_size(self, batch: Tensor) -> int:
        return int(batch.shape[0])

    def scene_ids(self, batch: Tensor) -> Tensor:
        return batch

    def encode_context(self, batch: Tensor) -> Tensor:
        return batch

    def prior(self, ctx: Tensor) -> tuple[Tensor, Tensor]:
        zeros = torch.zeros(ctx.shape[0], 1)
        return zeros, zeros.clone()

    def decode(self, ctx: Tensor, z: Tensor) -> Tensor:
        return z[..., None, :].expand(*z.shape[:2], 3, 1).expand(*z.shape[:2], 3, 2)

    def biased(self, ctx: Tensor, batch: Tensor, sigma: Tensor) -> tuple[Tensor, Tensor]:
        self.biased_calls += 1
        mu = self.biased_mu[batch].unsqueeze(-1)
        return mu, torch.full_like(mu, LOGVAR_TINY)

    def cost(self, batch: Tensor, forecasts: Tensor) -> Tensor:
        return forecasts[..., 0, 0]


def _config(**kw) -> Algorithm1Config:
    base = {"k1": 4, "k2": 3, "asymmetry": 2.0, "sigma_sampler": SigmaSampler.UNIFORM,
            "latent_sampling": LatentSampling.IID}
    base.update(kw)
    return Algorithm1Config(**base)


CACHE = torch.tensor([[0.0, 1.0, 2.0, 3.0], [-1.0, 0.0, 0.5, 4.0], [1.0, 1.0, 1.0, 1.0]])


def test_cache_rows_follow_the_scene_ids_and_are_sorted_draws() -> None:
    adapter = StubAdapter(torch.zeros(4))
    batches = [torch.tensor([2, 0]), torch.tensor([3, 1])]
    cache = unbiased_sorted_costs(adapter, batches, 4, 5, torch.Generator().manual_seed(3),
                                  LatentSampling.IID, progress=False)
    g = torch.Generator().manual_seed(3)
    first = torch.randn(2, 5, 1, generator=g)[..., 0].sort(-1).values
    second = torch.randn(2, 5, 1, generator=g)[..., 0].sort(-1).values
    torch.testing.assert_close(cache[[2, 0]], first, rtol=0, atol=0)
    torch.testing.assert_close(cache[[3, 1]], second, rtol=0, atol=0)
    with pytest.raises(ValueError, match="1 of 5 scenes had no batch"):
        unbiased_sorted_costs(adapter, batches, 5, 5, None, progress=False)


@pytest.mark.parametrize("epoch", [1, 2, 4])
@pytest.mark.parametrize("form", [RhoForm.CONTINUOUS, RhoForm.PAPER])
def test_step_loss_is_alpha_rho_plus_beta_kl(epoch: int, form: RhoForm) -> None:
    mu = torch.tensor([0.5, 3.5, 1.0])
    adapter = StubAdapter(mu)
    config = _config(rho_form=form)
    step = algorithm1_step(adapter, torch.arange(3), CACHE, config, epoch,
                           torch.Generator().manual_seed(7))
    sigma = torch.rand(3, generator=torch.Generator().manual_seed(7))  # drawn first
    reference = cvar(CACHE, sigma)  # the sorting estimator, independent of the cache path
    error = mu - reference
    scaled = 2.0 * error
    large = torch.log(scaled.clamp(min=1.0)) + (1.0 if form is RhoForm.CONTINUOUS else 0.0)
    rho = torch.where(scaled <= 1.0, scaled.abs(), large).mean()
    kl = (0.5 * (math.exp(LOGVAR_TINY) + mu**2 - 1.0 - LOGVAR_TINY)).mean()
    ratio = 3.33 * 1.5 ** (epoch - 1)  # the schedule after epoch - 1 completed epochs
    alpha, beta = ratio / (1 + ratio), 1 / (1 + ratio)
    assert step.alpha == pytest.approx(alpha, rel=1e-12)
    assert step.beta == pytest.approx(beta, rel=1e-12)
    torch.testing.assert_close(step.metrics["risk_error"], error.mean(), atol=1e-5, rtol=0)
    torch.testing.assert_close(step.metrics["kl"], kl, atol=1e-4, rtol=1e-6)
    torch.testing.assert_close(step.loss, alpha * rho + beta * kl, atol=1e-4, rtol=1e-6)
    assert adapter.biased_calls == 1  # r_hat came from the biased encoder


def test_step_gradient_reaches_the_biased_mean_with_the_hand_computed_value() -> None:
    # Under-estimates in the linear part of rho: d loss / d mu_b = (alpha s sign(e) + beta mu_b) / B
    mu = nn.Parameter(torch.tensor([0.25, -0.5, 0.75]))
    cache = torch.tensor([[1.0, 1.0, 1.0, 1.0]]).expand(3, 4)  # CVaR = 1 at every sigma
    step = algorithm1_step(StubAdapter(mu), torch.arange(3), cache, _config(), 1,
                           torch.Generator().manual_seed(0))
    step.loss.backward()
    assert mu.grad is not None
    expected = (step.alpha * 2.0 * -1.0 + step.beta * mu.detach()) / 3
    torch.testing.assert_close(mu.grad, expected, atol=1e-5, rtol=0)


def test_penalty_weights_start_at_the_initial_ratio_in_epoch_one() -> None:
    schedule = PenaltySchedule(initial_ratio=1.0, growth=2.0, max_ratio=10.0, total=3.0)
    assert penalty_weights(schedule, 1) == (1.5, 1.5)
    assert penalty_weights(schedule, 2) == (2.0, 1.0)
    assert penalty_weights(schedule, 10) == pytest.approx((3.0 * 10 / 11, 3.0 / 11))
    with pytest.raises(ValueError, match="1-based"):
        penalty_weights(schedule, 0)


def test_validation_errors_per_sigma_are_the_hand_computed_ones() -> None:
    mu = torch.tensor([2.0, 0.0, 1.0])
    sigmas = (0.0, 0.5, 1.0)
    out = validate_risk(StubAdapter(mu), [torch.tensor([0, 1]), torch.tensor([2])], CACHE,
                        sigmas, 4, torch.Generator().manual_seed(0))
    # CVaR rows: sigma 0 = means (1.5, 0.875, 1); 0.5 = mean of the top half (2.5, 2.25, 1);
    # 1 = max (3, 4, 1).
    expected = {0.0: mu - torch.tensor([1.5, 0.875, 1.0]),
                0.5: mu - torch.tensor([2.5, 2.25, 1.0]),
                1.0: mu - torch.tensor([3.0, 4.0, 1.0])}
    for sigma, err in expected.items():
        assert out[f"risk_error_{sigma:g}"] == pytest.approx(float(err.mean()), abs=1e-5)
        assert out[f"risk_abs_error_{sigma:g}"] == pytest.approx(float(err.abs().mean()),
                                                                 abs=1e-5)
    assert out["risk_abs_error"] == pytest.approx(
        sum(float(e.abs().mean()) for e in expected.values()) / 3, abs=1e-5)
    assert out["risk_max_abs_mean_error"] == pytest.approx(
        max(abs(float(e.mean())) for e in expected.values()), abs=1e-5)
    assert BiaserSelection.MAX_ABS_MEAN_ERROR.metric in out
    assert BiaserSelection.MEAN_ABS_ERROR.metric in out


def test_config_coerces_strings_to_enums_and_names_bad_fields() -> None:
    config = _config(rho_form="paper", sigma_sampler="log-uniform", latent_sampling="rqmc",
                     selection="max_abs_mean_error")
    assert config.rho_form is RhoForm.PAPER
    assert config.sigma_sampler is SigmaSampler.LOG_UNIFORM
    assert config.latent_sampling is LatentSampling.RQMC
    assert config.selection is BiaserSelection.MAX_ABS_MEAN_ERROR
    with pytest.raises(ValueError, match="Algorithm1Config.rho_form .*'cliff'"):
        _config(rho_form="cliff")
    with pytest.raises(ValueError, match="Algorithm1Config.k2 .* got 0"):
        _config(k2=0)
    with pytest.raises(ValueError, match="val_sigmas .* got 1.5"):
        _config(val_sigmas=(0.5, 1.5))


def test_task_step_trains_epoch_one_at_the_initial_ratio() -> None:
    from models.algorithm1 import Algorithm1Task

    mu = nn.Parameter(torch.tensor([0.5, 3.5, 1.0]))
    schedule = PenaltySchedule(initial_ratio=2.0, growth=3.0, max_ratio=100.0, total=1.0)
    task = Algorithm1Task(
        StubAdapter(mu), _config(schedule=schedule), {"biaser": nn.Module()},
        lambda: torch.optim.SGD([mu], lr=0.1), lambda epoch, g: iter([torch.arange(3)]), 1,
        [torch.arange(3)], CACHE, CACHE, val_seed=0)
    alphas = [task.train_step(torch.arange(3), epoch, torch.Generator().manual_seed(1))[1][
        "alpha"] for epoch in (1, 2, 3)]
    assert alphas == pytest.approx([2 / 3, 6 / 7, 18 / 19])


class LinearAdapter(StubAdapter):
    """The stub with small linear networks, so that autocast changes their dtypes."""

    def __init__(self) -> None:
        super().__init__(torch.zeros(3))
        torch.manual_seed(0)
        self.encoder = nn.Linear(1, 2)
        self.decoder = nn.Linear(1, 6)

    def biased(self, ctx: Tensor, batch: Tensor, sigma: Tensor) -> tuple[Tensor, Tensor]:
        out = self.encoder(sigma.unsqueeze(-1))
        return out[:, :1], out[:, 1:] - 2.0

    def decode(self, ctx: Tensor, z: Tensor) -> Tensor:
        return self.decoder(z).view(*z.shape[:2], 3, 2)


def test_step_under_bf16_autocast_computes_the_loss_in_float32() -> None:
    adapter = LinearAdapter()
    config = _config()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert adapter.decoder(torch.zeros(1, 1)).dtype == torch.bfloat16
        step = algorithm1_step(adapter, torch.arange(3), CACHE, config, 1,
                               torch.Generator().manual_seed(2))
    assert step.loss.dtype == torch.float32 and bool(torch.isfinite(step.loss))
    step.loss.backward()
    assert adapter.encoder.weight.grad is not None
    assert adapter.encoder.weight.grad.dtype == torch.float32
    # the same step without autocast agrees to bf16 precision
    plain = algorithm1_step(adapter, torch.arange(3), CACHE, config, 1,
                            torch.Generator().manual_seed(2))
    assert float(step.loss) == pytest.approx(float(plain.loss), rel=0.05, abs=0.05)


class MixtureStubAdapter:
    """A mixture latent (K = 3, D = 1) whose decoded cost is the component's cost plus z.

    The prior puts weights (0.5, 0.3, 0.2) on components of mean 0; the biased encoder
    adds sigma x (fixed logit offsets, fixed mean shift) with a tiny variance, so the biased
    mean cost has the closed form sum_c pi_b,c (cost_c + shift_c).
    """

    COSTS = torch.tensor([0.0, 1.0, 5.0])

    def __init__(self, delta_logits: Tensor, shift: Tensor) -> None:
        self.delta_logits = delta_logits
        self.shift = shift

    def batch_size(self, batch: Tensor) -> int:
        return int(batch.shape[0])

    def scene_ids(self, batch: Tensor) -> Tensor:
        return batch

    def encode_context(self, batch: Tensor) -> Tensor:
        return batch

    def prior(self, ctx: Tensor) -> GaussianMixture:
        n = ctx.shape[0]
        return GaussianMixture(torch.log(torch.tensor([[0.5, 0.3, 0.2]])).expand(n, 3),
                               torch.zeros(n, 3, 1), torch.full((n, 3, 1), LOGVAR_TINY))

    def biased(self, ctx: Tensor, batch: Tensor, sigma: Tensor) -> GaussianMixture:
        delta = GaussianMixture(self.delta_logits.expand(len(batch), 3),
                                self.shift.view(1, 3, 1).expand(len(batch), 3, 1),
                                torch.zeros(len(batch), 3, 1))
        return shift_mixture(self.prior(ctx), delta, sigma, -40.0, 5.0)

    def decode(self, ctx: Tensor, z: Tensor) -> Tensor:
        cost = z[..., 0] + z[..., 1:] @ self.COSTS  # (B, S)
        return cost[..., None, None].expand(*cost.shape, 3, 2)

    def cost(self, batch: Tensor, forecasts: Tensor) -> Tensor:
        return forecasts[..., 0, 0]


def test_biased_mixture_mean_cost_is_the_exact_sum_over_components() -> None:
    delta_logits = torch.tensor([[0.0, 1.0, 2.0]], requires_grad=True)
    shift = torch.tensor([0.5, -0.25, 1.0])
    adapter = MixtureStubAdapter(delta_logits, shift)
    batch = torch.tensor([0, 1])
    ctx = adapter.encode_context(batch)
    sigma = torch.tensor([1.0, 0.5])
    r_hat, kl = biased_mean_cost(adapter, batch, ctx, sigma, 6, torch.Generator().manual_seed(0),
                                 LatentSampling.IID)
    prior_logits = torch.log(torch.tensor([0.5, 0.3, 0.2]))
    for b, s in enumerate((1.0, 0.5)):
        pi = torch.softmax(prior_logits + s * delta_logits[0].detach(), -1)
        expected = float((pi * (MixtureStubAdapter.COSTS + s * shift)).sum())
        assert float(r_hat[b]) == pytest.approx(expected, abs=1e-5)
        # the joint KL: categorical part + weighted Gaussian part (same variances)
        p0 = torch.tensor([0.5, 0.3, 0.2])
        gauss = 0.5 * (s * shift) ** 2 / math.exp(LOGVAR_TINY)
        expected_kl = float((pi * (pi / p0).log()).sum() + (pi * gauss).sum())
        assert float(kl[b]) == pytest.approx(expected_kl, rel=1e-4)
    # the step's gradient reaches the weight offsets: the encoder can move weight
    r_hat.sum().backward()
    assert delta_logits.grad is not None and float(delta_logits.grad.abs().sum()) > 0


def test_algorithm1_step_runs_on_a_mixture_latent() -> None:
    adapter = MixtureStubAdapter(torch.zeros(1, 3), torch.zeros(3))
    cache = torch.tensor([[0.0, 0.0, 1.0, 5.0], [0.0, 1.0, 1.0, 5.0]])
    step = algorithm1_step(adapter, torch.tensor([0, 1]), cache, _config(k2=3), 1,
                           torch.Generator().manual_seed(0))
    assert torch.isfinite(step.loss)
    # zero offsets: the biased mixture is the prior, KL 0, r_hat the prior's mean cost 1.3
    assert float(step.metrics["kl"]) == pytest.approx(0.0, abs=1e-6)
    sorted_costs = unbiased_sorted_costs(adapter, [torch.tensor([0, 1])], 2, 2000,
                                         torch.Generator().manual_seed(1), progress=False)
    assert float(sorted_costs.mean()) == pytest.approx(1.3, abs=0.1)
