"""Known answers for the WOMD family's wiring: what flows where between the parts.

Each test pins one connection that a one-token mistake could break without any shape error:
padding map chunks must not reach the scene encoding; every gating block must get the running
average of the context; the acceleration decoder integrates over time, sample by sample; the
KL is KL(posterior || prior); the biased encoder's risk features are sigma and
exp(10 (sigma - 1)); the first forecast velocity is taken against the agent's current
position; a preset's cost settings win over the WOMD defaults.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from torch import Tensor, nn

from models.cost import ttc_cost_per_step
from models.latent.gaussian import kl_diag_gaussians
from models.womd.biased_encoder import WomdBiasedEncoder, risk_features
from models.womd.config import DT_S, FUTURE_STEPS, PAST_STEPS, WomdModelConfig
from models.womd.context_gating import MultiContextGating
from models.womd.cvae import WomdCVAE
from models.womd.encoders import SceneEncoder, SceneEncoding
from models.womd.features import (
    AGENT_STEP_FEATURES,
    CHUNK_FEATURES,
    POINT_FEATURES,
    SceneInputs,
    scene_inputs,
)
from models.womd.scene_cost import WOMD_COST_DEFAULTS, forecast_costs, womd_cost_config
from preprocess.data.loader import TorchSampleBatch, load_samples

MODEL = WomdModelConfig(width=8, mlp_hidden=16, mlp_layers=2, cg_blocks=3, latent_dim=3,
                        max_agents=5, max_map_chunks=12)


@pytest.fixture(scope="module")
def batch(womd_shards: Path) -> TorchSampleBatch:
    return load_samples(womd_shards).to_torch()


def _scene_inputs(gen: torch.Generator, b: int, a: int, m: int, k: int) -> SceneInputs:
    def rand(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=gen)

    return SceneInputs(
        agent_steps=rand(b, a, PAST_STEPS, AGENT_STEP_FEATURES),
        agent_step_valid=torch.ones(b, a, PAST_STEPS, dtype=torch.bool),
        agent_types=rand(b, a, 4), agent_mask=torch.ones(b, a, dtype=torch.bool),
        map_points=rand(b, m, k, POINT_FEATURES),
        map_point_valid=torch.ones(b, m, k, dtype=torch.bool),
        map_chunks=rand(b, m, CHUNK_FEATURES), map_mask=torch.ones(b, m, dtype=torch.bool),
        current_pos_m=rand(b, 2), current_vel_mps=rand(b, 2))


def _with_padding_chunks(inputs: SceneInputs, gen: torch.Generator, extra: int) -> SceneInputs:
    """The same scenes with ``extra`` padding chunks of garbage (points marked valid even)."""
    b, _, k, _ = inputs.map_points.shape
    junk = 50.0 * torch.randn(b, extra, k, POINT_FEATURES, generator=gen)
    return dataclasses.replace(
        inputs,
        map_points=torch.cat([inputs.map_points, junk], 1),
        map_point_valid=torch.cat([inputs.map_point_valid,
                                   torch.ones(b, extra, k, dtype=torch.bool)], 1),
        map_chunks=torch.cat([inputs.map_chunks,
                              50.0 * torch.randn(b, extra, CHUNK_FEATURES, generator=gen)], 1),
        map_mask=torch.cat([inputs.map_mask, torch.zeros(b, extra, dtype=torch.bool)], 1))


def test_padding_map_chunks_leave_the_scene_encoding_unchanged() -> None:
    torch.manual_seed(0)
    encoder = SceneEncoder(MODEL).eval()
    gen = torch.Generator().manual_seed(1)
    inputs = _scene_inputs(gen, b=3, a=4, m=5, k=6)
    inputs.map_mask[1, 3:] = False  # scene 1 has only 3 real chunks among its 5
    inputs.map_point_valid[1, 3:] = False
    base = encoder(inputs)
    padded = encoder(_with_padding_chunks(inputs, gen, extra=4))
    torch.testing.assert_close(padded.features, base.features, rtol=0, atol=1e-6)
    torch.testing.assert_close(padded.ego, base.ego, rtol=0, atol=1e-6)
    # and the real chunks do matter (the test would pass on an encoder blind to the map)
    moved = dataclasses.replace(inputs, map_points=5.0 * torch.randn(
        inputs.map_points.shape, generator=gen), map_chunks=5.0 * torch.randn(
        inputs.map_chunks.shape, generator=gen))
    assert float((encoder(moved).features - base.features).detach().abs().max()) > 1e-4


def _rows(batch: TorchSampleBatch, rows: Tensor) -> TorchSampleBatch:
    return dataclasses.replace(batch, **{
        f.name: (getattr(batch, f.name)[rows] if isinstance(getattr(batch, f.name), Tensor)
                 else [getattr(batch, f.name)[int(i)] for i in rows])
        for f in dataclasses.fields(batch)})


def test_padding_map_chunks_of_a_loader_batch_leave_the_cvae_encoding_unchanged(
    batch: TorchSampleBatch,
) -> None:
    """A scene's real chunks alone, and with the loader's padding slots plus more garbage."""
    torch.manual_seed(0)
    cvae = WomdCVAE(MODEL).eval()
    real = batch.map_valid.any(-1)  # (B, M) the loader puts the real chunks first
    counts = real.sum(-1)
    assert bool((real == (torch.arange(real.shape[1]) < counts[:, None])).all())
    n_real = int(counts.min())
    assert n_real < real.shape[1]  # the fixtures do have padding slots
    scenes = _rows(batch, torch.nonzero(counts == n_real)[:, 0])
    gen = torch.Generator().manual_seed(2)

    def pad(x: Tensor, fill: float | None) -> Tensor:
        shape = (x.shape[0], 3, *x.shape[2:])
        extra = (torch.full(shape, fill, dtype=x.dtype) if fill is not None
                 else (30.0 * torch.randn(shape, generator=gen)).to(x.dtype))
        return torch.cat([x, extra], 1)

    padded = dataclasses.replace(
        scenes, map_points=pad(scenes.map_points, None),
        map_valid=pad(scenes.map_valid, False), map_types=pad(scenes.map_types, -1),
        map_feature_ids=pad(scenes.map_feature_ids, -1),
        map_tl_state=pad(scenes.map_tl_state, -1))
    with torch.no_grad():
        cvae.config = dataclasses.replace(MODEL, max_map_chunks=n_real)
        base = cvae.encode(scenes).features
        cvae.config = dataclasses.replace(MODEL, max_map_chunks=padded.map_points.shape[1])
        torch.testing.assert_close(cvae.encode(padded).features, base, rtol=0, atol=1e-6)
        # and the real chunks matter: keeping only the first few changes the encoding
        cvae.config = dataclasses.replace(MODEL, max_map_chunks=2)
        assert not torch.allclose(cvae.encode(scenes).features, base, atol=1e-6)


def test_scene_inputs_mark_exactly_the_padding_chunks_and_points(
    batch: TorchSampleBatch,
) -> None:
    """The masks the encoder pools with: a chunk is real when one of its points is valid."""
    inputs = scene_inputs(batch, dataclasses.replace(MODEL, max_map_chunks=128))
    point_valid = batch.map_valid.bool()
    assert bool((~point_valid.any(-1)).any())  # the fixtures do hold padding slots
    assert torch.equal(inputs.map_point_valid, point_valid)
    assert torch.equal(inputs.map_mask, point_valid.any(-1))
    # invalid points carry no coordinates (only their zero validity feature)
    assert bool((inputs.map_points[~point_valid] == 0).all())
    agent_valid = batch.agent_valid[:, :MODEL.max_agents, :PAST_STEPS].bool()
    assert torch.equal(inputs.agent_mask, agent_valid.any(-1))


def _block_by_block(stack: MultiContextGating, agents: Tensor, mask: Tensor,
                    cross: Tensor | None, cross_mask: Tensor | None,
                    stale: bool = False) -> tuple[Tensor, Tensor]:
    """The running average written out: block k sees s_{k-1} and g_{k-1}, the averages
    (``stale``: the initial context instead of g_{k-1}, the mistake to catch)."""
    s_avg = agents
    g0 = stack.initial_context.expand(agents.shape[0], -1)
    g_avg = g0
    s_sum, g_sum = s_avg, g_avg
    for k, block in enumerate(stack.blocks, start=1):
        other, other_mask = (s_avg, mask) if cross is None else (cross, cross_mask)
        out_s, out_g = block(s_avg, other, other_mask, g0 if stale else g_avg)
        s_sum, g_sum = s_sum + out_s, g_sum + out_g
        s_avg, g_avg = s_sum / (k + 1), g_sum / (k + 1)
    return s_avg * mask.unsqueeze(-1), g_avg


@pytest.mark.parametrize("social", [True, False], ids=["social", "map"])
def test_every_gating_block_gets_the_running_average_of_the_context(social: bool) -> None:
    torch.manual_seed(3)
    stack = MultiContextGating(8, 16, 2, 3)
    with torch.no_grad():  # a non-neutral start, so a stale context would show
        stack.initial_context.copy_(torch.randn(8))
    gen = torch.Generator().manual_seed(4)
    agents = torch.randn(2, 4, 8, generator=gen)
    mask = torch.tensor([[True, True, True, False], [True, True, False, False]])
    cross = None if social else torch.randn(2, 5, 8, generator=gen)
    cross_mask = None if social else torch.tensor([[True] * 5, [True, True, True, False, False]])
    got = stack(agents, mask, cross, cross_mask)
    want = _block_by_block(stack, agents, mask, cross, cross_mask)
    torch.testing.assert_close(got[0], want[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(got[1], want[1], rtol=0, atol=1e-6)
    # and the context path matters here: a stale context gives other outputs
    stale = _block_by_block(stack, agents, mask, cross, cross_mask, stale=True)
    assert not torch.allclose(stale[0], got[0], atol=1e-4)
    assert not torch.allclose(stale[1], got[1], atol=1e-4)


def _constant_decoder(cvae: WomdCVAE) -> None:
    """Make the decoder output a constant per latent sample: a = z_0 * (1, 0) per step.

    The decoder MLP is replaced by a map reading the first latent coordinate (the last
    ``latent_dim`` inputs), so sample s accelerates at z[s, 0] (scaled) along x, steadily.
    """
    latent = cvae.config.latent_dim

    class FirstLatent(nn.Module):
        def forward(self, x: Tensor) -> Tensor:
            z0 = x[..., -latent]
            out = torch.zeros(*x.shape[:-1], FUTURE_STEPS, 2)
            out[..., 0] = z0.unsqueeze(-1)
            return out.flatten(-2)

    cvae.decoder = FirstLatent()  # type: ignore[assignment]


def test_acceleration_decoder_integrates_each_sample_over_time() -> None:
    cfg = dataclasses.replace(MODEL, decoder_output="acceleration")
    cvae = WomdCVAE(cfg)
    z = torch.zeros(2, 3, cfg.latent_dim)
    z[:, :, 0] = torch.tensor([[0.0, 1.0, -2.0], [0.5, 0.0, 3.0]])  # per scene, per sample
    _constant_decoder(cvae)
    pos0 = torch.tensor([[1.0, 2.0], [-3.0, 0.5]])
    vel0 = torch.tensor([[4.0, 0.0], [0.0, -1.0]])
    encoding = SceneEncoding(torch.zeros(2, 3 * cfg.width), torch.zeros(2, cfg.width),
                             pos0, vel0)
    got = cvae.decode(encoding, z)
    # by hand (semi-implicit Euler): v_t = v0 + dt a (t + 1), p_t = p0 + dt sum_{j<=t} v_j
    #   = p0 + dt (t + 1) v0 + dt^2 a (t + 1)(t + 2) / 2, t = 0..79
    t = torch.arange(FUTURE_STEPS, dtype=torch.float32)
    a = z[..., 0] * cfg.accel_scale_mps2  # (B, S) along x
    accel = torch.stack([a, torch.zeros_like(a)], -1)  # (B, S, 2)
    want = (pos0[:, None, None] + DT_S * (t + 1)[:, None] * vel0[:, None, None]
            + DT_S**2 * ((t + 1) * (t + 2) / 2)[:, None] * accel[:, :, None])
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-4)
    # and each sample alone decodes to the same trajectory as among the others
    for s in range(3):
        torch.testing.assert_close(cvae.decode(encoding, z[:, s:s + 1])[:, 0], got[:, s])


def test_kl_is_of_the_first_gaussian_from_the_second_by_hand() -> None:
    # KL(N(1, 4) || N(0, 1)) = 0.5 (4 + 1 - 1 - ln 4) = 2 - ln 2; reversed: 0.5 (1/4 + 1/4 - 1
    # + ln 4) = ln 2 - 0.25
    got = kl_diag_gaussians(torch.tensor([1.0]), torch.tensor([math.log(4.0)]),
                            torch.tensor([0.0]), torch.tensor([0.0]))
    assert float(got) == pytest.approx(2.0 - math.log(2.0), abs=1e-6)


def test_elbo_kl_is_from_the_posterior_to_the_prior(batch: TorchSampleBatch) -> None:
    torch.manual_seed(5)
    cvae = WomdCVAE(MODEL)
    with torch.no_grad():  # posterior and prior far apart and of different widths
        cvae.posterior_encoder.mlp[-1].bias.add_(torch.linspace(-1.0, 1.0,
                                                                cvae.posterior_encoder.mlp[-1]
                                                                .bias.numel()))
    _, parts = cvae.elbo_loss(batch, 1.0, 0.0, torch.Generator().manual_seed(0))
    encoding = cvae.encode(batch)
    mu_p, lv_p = cvae.prior(encoding)
    mu_q, lv_q = cvae.posterior(encoding, batch)
    mu_p, lv_p, mu_q, lv_q = (t.detach() for t in (mu_p, lv_p, mu_q, lv_q))
    var_q, var_p = lv_q.exp(), lv_p.exp()
    forward = 0.5 * (var_q / var_p + (mu_q - mu_p) ** 2 / var_p - 1 - lv_q + lv_p)
    reverse = 0.5 * (var_p / var_q + (mu_q - mu_p) ** 2 / var_q - 1 - lv_p + lv_q)
    assert float(parts["kl"].detach()) == pytest.approx(float(forward.sum(-1).mean()), rel=1e-4)
    assert float(forward.sum(-1).mean()) != pytest.approx(float(reverse.sum(-1).mean()),
                                                          rel=1e-2)


@pytest.mark.parametrize(("sigma", "second"),
                         [(0.0, math.exp(-10.0)), (0.5, math.exp(-5.0)), (0.9, math.exp(-1.0)),
                          (1.0, 1.0)], ids=["s0", "s0.5", "s0.9", "s1"])
def test_risk_features_are_sigma_and_exp_of_ten_sigma_minus_one(sigma: float,
                                                                 second: float) -> None:
    got = risk_features(torch.tensor([sigma]))
    torch.testing.assert_close(got, torch.tensor([[sigma, second]]), rtol=1e-6, atol=0.0)


def test_biased_encoder_feeds_the_risk_features_of_the_given_sigma(
    batch: TorchSampleBatch,
) -> None:
    torch.manual_seed(6)
    cvae = WomdCVAE(MODEL)
    biaser = WomdBiasedEncoder(MODEL)
    seen: list[Tensor] = []

    class Recorder(nn.Module):
        def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
            seen.append(x[:, -2:].detach().clone())  # the risk features come last
            zeros = torch.zeros(x.shape[0], MODEL.latent_dim)
            return zeros, zeros

    biaser.encoder = Recorder()  # type: ignore[assignment]
    encoding = cvae.encode(batch)
    mu, logvar = cvae.prior(encoding)
    sigma = torch.linspace(0.0, 1.0, mu.shape[0])
    biaser(encoding, mu, logvar, sigma, batch)
    torch.testing.assert_close(seen[0][:, 0], sigma)
    torch.testing.assert_close(seen[0][:, 1], torch.exp(10.0 * (sigma - 1.0)))


def test_first_forecast_velocity_is_taken_from_the_current_position(
    batch: TorchSampleBatch,
) -> None:
    """A forecast that moves 0.5 m in its first step then stands: v_0 = 5 m/s, then 0."""
    cfg = womd_cost_config({})
    current = torch.tensor([3.0, -2.0])  # away from the frame origin on purpose
    states = batch.agent_states.clone()
    states[:, 0, PAST_STEPS - 1, 0:2] = current
    moved = dataclasses.replace(batch, agent_states=states)
    n = states.shape[0]
    stop = current + torch.tensor([0.5, 0.0])
    forecasts = stop.expand(n, 1, FUTURE_STEPS, 2).clone()
    got = forecast_costs(moved, forecasts, cfg)
    vel = torch.zeros(n, FUTURE_STEPS, 2)
    vel[:, 0, 0] = 0.5 / DT_S
    ego = states[:, 1, PAST_STEPS:]
    per_step = ttc_cost_per_step(ego[..., 0:2], ego[..., 3:5], forecasts[:, 0], vel, cfg)
    w = batch.agent_valid[:, 1, PAST_STEPS:].float()
    want = (per_step * w).sum(-1) / w.sum(-1).clamp(min=1)
    torch.testing.assert_close(got[:, 0], want)
    # the first step's velocity does change the cost of some scene here
    still = ttc_cost_per_step(ego[..., 0:2], ego[..., 3:5], forecasts[:, 0],
                              torch.zeros_like(vel), cfg)
    assert not torch.allclose((still * w).sum(-1), (per_step * w).sum(-1))


@pytest.mark.parametrize("field", sorted(WOMD_COST_DEFAULTS))
def test_a_presets_cost_settings_win_over_the_womd_defaults(field: str) -> None:
    value = WOMD_COST_DEFAULTS[field] * 3.0 + 1.0
    assert getattr(womd_cost_config({field: value}), field) == value
    assert getattr(womd_cost_config({}), field) == WOMD_COST_DEFAULTS[field]
