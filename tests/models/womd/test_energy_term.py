"""The prior-sample energy-score term of the WOMD CVAE's loss: known answers."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from models.latent.energy import masked_energy_score
from models.latent.gaussian import sample_diag_gaussian
from models.womd.config import WomdCVAETrainConfig, WomdModelConfig
from models.womd.cvae import WomdCVAE
from models.womd.features import row_future
from models.womd.presets import load_preset, preset_names
from preprocess.data.loader import PREDICTED_ROW, load_samples


@pytest.fixture(scope="module")
def batch(womd_shards: Path):  # type: ignore[no-untyped-def]
    return load_samples(womd_shards).to_torch()


def _cvae(latent: str = "gaussian", components: int = 1) -> WomdCVAE:
    torch.manual_seed(0)
    return WomdCVAE(WomdModelConfig(width=8, mlp_hidden=8, mlp_layers=1, cg_blocks=1,
                                    latent_dim=2, max_agents=4, max_map_chunks=4,
                                    latent=latent, components=components))


def test_zero_weight_is_the_elbo_bit_for_bit_and_draws_nothing(batch) -> None:  # type: ignore[no-untyped-def]
    cvae = _cvae()
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    plain, parts = cvae.elbo_loss(batch, 1.0, 0.01, g1)
    zero, parts0 = cvae.elbo_loss(batch, 1.0, 0.01, g2, None, 0.0, 8)
    assert torch.equal(plain, zero) and set(parts0) == set(parts)
    assert torch.equal(g1.get_state(), g2.get_state())


def test_the_term_adds_weight_times_the_score_of_decoded_prior_draws(batch) -> None:  # type: ignore[no-untyped-def]
    # Known answer: the same generator draws the posterior sample first, then the M prior
    # draws; rebuilding both by hand gives loss = ELBO + w * mean energy score.
    cvae = _cvae()
    cvae.eval()
    elbo, _ = cvae.elbo_loss(batch, 1.0, 0.01, torch.Generator().manual_seed(7))
    loss, parts = cvae.elbo_loss(batch, 1.0, 0.01, torch.Generator().manual_seed(7), None,
                                 2.5, 4)
    gen = torch.Generator().manual_seed(7)
    enc = cvae.encode(batch)
    mu_q, logvar_q = cvae.posterior(enc, batch)
    sample_diag_gaussian(mu_q, logvar_q, 1, gen)  # the posterior draw
    mu_p, logvar_p = cvae.prior(enc)
    xy = cvae.decode(enc, sample_diag_gaussian(mu_p, logvar_p, 4, gen)).float()
    future, valid = row_future(batch, PREDICTED_ROW)
    score = masked_energy_score(xy, future.float(), valid).mean()
    torch.testing.assert_close(loss, elbo + 2.5 * score)
    torch.testing.assert_close(parts["energy_m"], score.detach())


@pytest.mark.parametrize("latent,components", [("gaussian", 1), ("mixture", 3)])
def test_gradient_reaches_the_prior_through_the_term(batch, latent: str,  # type: ignore[no-untyped-def]
                                                     components: int) -> None:
    cvae = _cvae(latent, components)
    enc = cvae.encode(batch)
    future, valid = row_future(batch, PREDICTED_ROW)
    score = cvae.prior_energy_score(enc, cvae.prior(enc), future, valid, 3,
                                    torch.Generator().manual_seed(0))
    assert score.shape == (batch.agent_states.shape[0],) and bool(torch.isfinite(score).all())
    score.mean().backward()
    last = cvae.prior_encoder.mlp[-1]
    assert isinstance(last, torch.nn.Linear) and last.weight.grad is not None
    assert float(last.weight.grad.abs().sum()) > 0
    if latent == "mixture":  # the component weights' rows too (exact in the component)
        assert float(last.weight.grad[:components].abs().sum()) > 0
    assert all(p.grad is None for p in cvae.posterior_encoder.parameters())


@pytest.mark.parametrize("field,value", [("energy_weight", -1.0),
                                         ("energy_weight", float("nan")),
                                         ("energy_samples", 1), ("energy_samples", 0)])
def test_bad_energy_options_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"cvae.{field}"):
        WomdCVAETrainConfig(**{field: value})


def test_paper_presets_keep_the_paper_loss() -> None:
    for name in ("womd", "womd-small", "womd-tiny"):
        assert load_preset(name).cvae.energy_weight == 0.0
    assert set(preset_names()) >= {"womd", "womd-small", "womd-tiny"}
