"""WOMD model pieces on known answers: masked pools, the gating stack, the decoder, presets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from models.latent.gaussian import sample_diag_gaussian
from models.womd.biased_encoder import WomdBiasedEncoder
from models.womd.config import DT_S, ReconForm, WomdModelConfig
from models.womd.context_gating import MultiContextGating, masked_max_pool
from models.womd.cvae import WomdCVAE
from models.womd.features import row_future
from models.womd.presets import load_preset, preset_names
from models.womd.train_cvae import NoiseScale
from preprocess.data.loader import PREDICTED_ROW, load_samples


@pytest.mark.parametrize("name", ["womd", "womd-small", "womd-tiny"])
def test_every_shipped_preset_loads_and_builds(name: str) -> None:
    assert name in preset_names()
    preset = load_preset(name)
    sizes = WomdCVAE(preset.model).part_sizes()
    assert all(v > 0 for v in sizes.values())


def test_preset_errors_name_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x", "model": {"width": 0}}')
    with pytest.raises(ValueError, match=r"bad.json.*model.width must be an integer >= 1, got 0"):
        load_preset(str(bad))
    bad.write_text('{"name": "x", "family": "didactic"}')
    with pytest.raises(ValueError, match="a 'didactic' preset, not a 'womd' one"):
        load_preset(str(bad))


def test_masked_max_pool_ignores_padding_and_gives_zero_for_an_empty_set() -> None:
    values = torch.tensor([[[1.0, -5.0], [7.0, 2.0], [100.0, 100.0]],
                           [[3.0, 3.0], [4.0, 4.0], [5.0, 5.0]]])
    mask = torch.tensor([[True, True, False], [False, False, False]])
    out = masked_max_pool(values, mask, dim=-2)
    torch.testing.assert_close(out, torch.tensor([[7.0, 2.0], [0.0, 0.0]]))


def test_gating_stack_is_blind_to_padding_rows() -> None:
    torch.manual_seed(0)
    mcg = MultiContextGating(width=8, hidden=16, layers=1, blocks=3)
    agents = torch.randn(2, 5, 8)
    cross = torch.randn(2, 6, 8)
    agent_mask = torch.tensor([[True, True, True, False, False], [True, True, False, False, False]])
    cross_mask = torch.tensor([[True] * 4 + [False] * 2, [True] * 2 + [False] * 4])
    out_a, out_c = mcg(agents, agent_mask, cross, cross_mask)
    agents2, cross2 = agents.clone(), cross.clone()
    agents2[~agent_mask] = 1e3  # garbage in the padding rows
    cross2[~cross_mask] = -1e3
    out_a2, out_c2 = mcg(agents2, agent_mask, cross2, cross_mask)
    torch.testing.assert_close(out_a2[agent_mask], out_a[agent_mask])
    torch.testing.assert_close(out_c2, out_c)
    assert bool((out_a2[~agent_mask] == 0).all())
    social_a, _ = mcg(agents, agent_mask, None, None)
    social_a2, _ = mcg(agents2, agent_mask, None, None)
    torch.testing.assert_close(social_a2[agent_mask], social_a[agent_mask])


def test_running_average_includes_the_input() -> None:
    """With every block's output map zeroed, s_k = (s_0 + 0 + ... + 0) / (k + 1)."""
    mcg = MultiContextGating(width=4, hidden=8, layers=1, blocks=3)
    for block in mcg.blocks:
        for lin in (block.agent_out, block.context_out):
            torch.nn.init.zeros_(lin.weight)
            torch.nn.init.zeros_(lin.bias)
    agents = torch.randn(1, 3, 4)
    mask = torch.ones(1, 3, dtype=torch.bool)
    out_a, out_c = mcg(agents, mask, None, None)
    torch.testing.assert_close(out_a, agents / 4)
    torch.testing.assert_close(out_c, torch.ones(1, 4) / 4)  # learned context starts at ones


@pytest.fixture(scope="module")
def fixture_batch(womd_shards: Path):  # type: ignore[no-untyped-def]
    return load_samples(womd_shards).to_torch()


def test_acceleration_decoder_with_zero_output_extrapolates_the_current_velocity(
    fixture_batch,  # type: ignore[no-untyped-def]
) -> None:
    cvae = WomdCVAE(WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1,
                                    latent_dim=2, max_agents=4, max_map_chunks=4))
    last = cvae.decoder[-1]
    assert isinstance(last, torch.nn.Linear)
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    enc = cvae.encode(fixture_batch)
    out = cvae.decode(enc, torch.zeros(len(fixture_batch.scenario_id), 3, 2))
    v0 = fixture_batch.agent_states[:, 0, 10, 3:5]
    p0 = fixture_batch.agent_states[:, 0, 10, 0:2]
    steps = torch.arange(1, 81, dtype=torch.float32)[None, :, None]
    expected = p0[:, None] + v0[:, None] * steps * DT_S
    for s in range(3):
        torch.testing.assert_close(out[:, s], expected, rtol=1e-5, atol=1e-4)


def _tiny_cvae() -> WomdCVAE:
    """A seeded CVAE small enough for loss known-answer tests on the fixture batch."""
    torch.manual_seed(0)
    return WomdCVAE(WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1,
                                    latent_dim=2, max_agents=4, max_map_chunks=4))


def test_elbo_is_finite_and_invariant_to_agent_padding_beyond_max_agents(
    fixture_batch,  # type: ignore[no-untyped-def]
) -> None:
    cvae = _tiny_cvae()
    loss, parts = cvae.elbo_loss(fixture_batch, 1.0, 0.01, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss) and set(parts) == {"recon_m2", "kl", "ade_m"}
    states = fixture_batch.agent_states.clone()
    states[:, 4:] = 123.0  # rows past max_agents are never read
    padded = dataclasses.replace(fixture_batch, agent_states=states)
    loss2, _ = cvae.elbo_loss(padded, 1.0, 0.01, torch.Generator().manual_seed(0))
    torch.testing.assert_close(loss2, loss)


def test_learned_noise_elbo_is_the_gaussian_nll_of_the_mean_squared_parts(
    fixture_batch,  # type: ignore[no-untyped-def]
) -> None:
    # Known answer: with the same posterior draw, the learned-noise loss is
    # (sum_t |err_t|^2 / (2 s^2) + 2 log s * n_valid + kl_weight * KL_free) / 80, and the
    # reference loss is mean_t |err_t|^2 + kl_weight * KL_free; both share recon_m2 and KL.
    cvae = _tiny_cvae()
    log_s = torch.tensor(0.3)
    ref, parts = cvae.elbo_loss(fixture_batch, 0.5, 0.0, torch.Generator().manual_seed(0))
    got, parts_n = cvae.elbo_loss(fixture_batch, 0.5, 0.0, torch.Generator().manual_seed(0),
                                  log_noise_m=log_s)
    _, valid = row_future(fixture_batch, PREDICTED_ROW)
    n_valid = valid.float().sum(-1)
    # Per scene: recon_b = sum_t sq / n_b, so sum_t sq = recon_b * n_b; rebuild both losses
    # from the per-scene mean-squared errors of the reference form.
    kl_free = ref - parts["recon_m2"]  # kl_weight * KL with free bits 0
    encoding = cvae.encode(fixture_batch)
    mu_q, logvar_q = cvae.posterior(encoding, fixture_batch)
    z = sample_diag_gaussian(mu_q, logvar_q, 1, torch.Generator().manual_seed(0))
    future, _ = row_future(fixture_batch, PREDICTED_ROW)
    sq = ((cvae.decode(encoding, z)[:, 0] - future) ** 2).sum(-1) * valid.float()
    nll = sq.sum(-1) / (2 * torch.exp(2 * log_s)) + 2 * log_s * n_valid
    expected = (nll.mean() + kl_free) / 80
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(parts_n["recon_m2"], parts["recon_m2"])
    torch.testing.assert_close(parts_n["noise_m"], torch.exp(log_s))
    # The learned scale's gradient vanishes where s^2 equals the mean squared error per
    # coordinate over the valid steps (the calibrated decoder's fixed point).
    s_star = 0.5 * torch.log(sq.sum() / (2 * n_valid.sum()))
    log_star = s_star.clone().requires_grad_(True)
    loss_star, _ = cvae.elbo_loss(fixture_batch, 0.5, 0.0, torch.Generator().manual_seed(0),
                                  log_noise_m=log_star)
    (grad,) = torch.autograd.grad(loss_star, log_star)
    assert abs(float(grad)) < 1e-4


def test_learned_noise_is_a_checkpointed_module_with_its_own_optimizer_group() -> None:
    noise = NoiseScale(2.0)
    assert float(noise.log_sigma.detach().exp()) == pytest.approx(2.0)
    assert ReconForm("learned-noise") is ReconForm.LEARNED_NOISE
    assert load_preset("womd-tiny").cvae.recon == ReconForm.LEARNED_NOISE.value  # CI runs it
    assert load_preset("womd").cvae.recon == ReconForm.MEAN_SQUARED.value


def _trained_like_biaser(config: WomdModelConfig, plan: bool) -> WomdBiasedEncoder:
    torch.manual_seed(1)
    biaser = WomdBiasedEncoder(config, condition_on_ego_plan=plan)
    last = biaser.encoder.mlp[-1]
    assert isinstance(last, torch.nn.Linear)
    torch.nn.init.normal_(last.weight, std=0.5)  # as if trained: a non-zero offset
    return biaser


def test_biased_encoder_starts_at_the_prior_and_gives_it_at_sigma_zero(
    fixture_batch,  # type: ignore[no-untyped-def]
) -> None:
    config = WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1, latent_dim=3,
                             max_agents=4, max_map_chunks=4)
    cvae = WomdCVAE(config)
    enc = cvae.encode(fixture_batch)
    mu, logvar = cvae.prior(enc)
    n = mu.shape[0]
    fresh = WomdBiasedEncoder(config)
    got = fresh(enc, mu, logvar, torch.full((n,), 0.9), fixture_batch)
    torch.testing.assert_close(got, (mu, logvar))  # zero-initialised last layer
    biaser = _trained_like_biaser(config, plan=False)
    at_zero = biaser(enc, mu, logvar, torch.zeros(n), fixture_batch)
    torch.testing.assert_close(at_zero, (mu, logvar))
    moved = biaser(enc, mu, logvar, torch.full((n,), 0.9), fixture_batch)
    assert not torch.allclose(moved[0], mu)


@pytest.mark.parametrize("plan", [False, True], ids=["past-only", "with-plan"])
def test_only_the_plan_option_lets_the_ego_future_in(
    fixture_batch, plan: bool,  # type: ignore[no-untyped-def]
) -> None:
    config = WomdModelConfig(width=8, mlp_hidden=32, mlp_layers=1, cg_blocks=1, latent_dim=3,
                             max_agents=4, max_map_chunks=4)
    torch.manual_seed(0)
    cvae = WomdCVAE(config)
    enc = cvae.encode(fixture_batch)
    mu, logvar = cvae.prior(enc)
    sigma = torch.full((mu.shape[0],), 0.8)
    biaser = _trained_like_biaser(config, plan)
    states = fixture_batch.agent_states.clone()
    states[:, 1, 11:, 0:2] += 7.0  # another ego future, same past
    other = dataclasses.replace(fixture_batch, agent_states=states)
    a = biaser(enc, mu, logvar, sigma, fixture_batch)[0]
    b = biaser(enc, mu, logvar, sigma, other)[0]
    if plan:
        assert float((a - b).abs().max()) > 1e-3
    else:
        assert torch.equal(a, b)
