"""WOMD model pieces on known answers: masked pools, the gating stack, the decoder, presets."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch

from models.womd.config import DT_S, WomdModelConfig
from models.womd.context_gating import MultiContextGating, masked_max_pool
from models.womd.cvae import WomdCVAE
from models.womd.presets import load_preset, preset_names
from preprocess.data.loader import load_samples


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


def test_elbo_is_finite_and_invariant_to_agent_padding_beyond_max_agents(
    fixture_batch,  # type: ignore[no-untyped-def]
) -> None:
    torch.manual_seed(0)
    cvae = WomdCVAE(WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1,
                                    latent_dim=2, max_agents=4, max_map_chunks=4))
    loss, parts = cvae.elbo_loss(fixture_batch, 1.0, 0.01, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss) and set(parts) == {"recon_m2", "kl", "ade_m"}
    states = fixture_batch.agent_states.clone()
    states[:, 4:] = 123.0  # rows past max_agents are never read
    padded = dataclasses.replace(fixture_batch, agent_states=states)
    loss2, _ = cvae.elbo_loss(padded, 1.0, 0.01, torch.Generator().manual_seed(0))
    torch.testing.assert_close(loss2, loss)
