"""The sigma path of Algorithm 1, directly: one drawn sigma per scene reaches both the biased
encoder and the reference risk of that scene's cached costs.

A stub family whose biased mean is sigma itself (with a negligible variance) and whose cost
of a sample is its latent: the biased costs are sigma, so the step's risk error per scene is
sigma - CVaR_sigma(cache row), computed here with the weighted `cvar` from the sigmas drawn
first from the step's generator (the documented order: sigma, then the latents).
"""

from __future__ import annotations

import pytest
import torch
from torch import Tensor

from models.algorithm1 import Algorithm1Config, algorithm1_step
from models.latent.gaussian import LatentSampling
from models.objectives import SigmaSampler, sample_sigma
from models.risk import cvar

LOGVAR_TINY = -30.0
CACHE = torch.tensor([[0.0, 1.0, 2.0, 3.0], [-1.0, 0.0, 0.5, 4.0], [1.0, 1.0, 1.0, 1.0],
                      [0.0, 0.0, 0.0, 10.0], [-2.0, 5.0, 6.0, 7.0]])


class SigmaEchoAdapter:
    """Batches are (B,) scene ids; the biased mean is sigma; forecasts (B, S, 2, 2) = z."""

    def __init__(self) -> None:
        self.sigmas: list[Tensor] = []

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
        return z[..., None, :].expand(*z.shape[:2], 2, 1).expand(*z.shape[:2], 2, 2)

    def biased(self, ctx: Tensor, batch: Tensor, sigma: Tensor) -> tuple[Tensor, Tensor]:
        self.sigmas.append(sigma.detach().clone())
        mu = sigma.unsqueeze(-1).float()
        return mu, torch.full_like(mu, LOGVAR_TINY)

    def cost(self, batch: Tensor, forecasts: Tensor) -> Tensor:
        return forecasts[..., 0, 0]


@pytest.mark.parametrize("sampler", [SigmaSampler.UNIFORM, SigmaSampler.LOG_UNIFORM])
def test_each_scenes_sigma_reaches_its_biased_encoder_and_its_reference_risk(
    sampler: SigmaSampler,
) -> None:
    ids = torch.tensor([4, 0, 3, 1, 2, 3])
    config = Algorithm1Config(k1=4, k2=3, asymmetry=1.0, sigma_sampler=sampler,
                              latent_sampling=LatentSampling.IID)
    adapter = SigmaEchoAdapter()
    gen = torch.Generator().manual_seed(8)
    probe = torch.Generator().set_state(gen.get_state())
    sigma = sample_sigma((len(ids),), sampler, probe)  # the step's first draw
    out = algorithm1_step(adapter, ids, CACHE, config, epoch=1, generator=gen)

    assert len(adapter.sigmas) == 1
    torch.testing.assert_close(adapter.sigmas[0], sigma)
    reference = torch.stack([cvar(CACHE[i].double(), float(s)) for i, s in
                             zip(ids.tolist(), sigma.tolist(), strict=True)])
    error = sigma.double() - reference
    assert float(out.metrics["risk_error"]) == pytest.approx(float(error.mean()), abs=1e-5)
    # the scenes' levels differ, so a sigma given to the wrong scene or inverted would show
    assert len({round(float(s), 4) for s in sigma}) == len(ids)
    flipped = torch.stack([cvar(CACHE[i].double(), 1.0 - float(s)) for i, s in
                           zip(ids.tolist(), sigma.tolist(), strict=True)])
    assert float((sigma.double() - flipped).mean()) != pytest.approx(float(error.mean()),
                                                                     abs=1e-3)


def test_womd_adapter_hands_sigma_to_the_biased_encoder_unchanged() -> None:
    from models.womd.adapter import WomdAdapter, WomdContext
    from models.womd.encoders import SceneEncoding
    from models.womd.scene_cost import womd_cost_config

    seen: list[Tensor] = []

    def biased(encoding: SceneEncoding, mu: Tensor, logvar: Tensor, sigma: Tensor,
               batch: object) -> tuple[Tensor, Tensor]:
        seen.append(sigma)
        return mu + sigma[:, None], logvar

    adapter = WomdAdapter(None, biased, womd_cost_config({}), torch.device("cpu"))  # type: ignore[arg-type]
    encoding = SceneEncoding(torch.zeros(3, 6), torch.zeros(3, 2), torch.zeros(3, 2),
                             torch.zeros(3, 2))
    ctx = WomdContext(encoding, torch.zeros(3, 2), torch.zeros(3, 2))
    sigma = torch.tensor([0.1, 0.5, 0.9])

    class Batch:
        batch = None

    mu, _ = adapter.biased(ctx, Batch(), sigma)  # type: ignore[arg-type]
    torch.testing.assert_close(seen[0], sigma)
    torch.testing.assert_close(mu, sigma[:, None].expand(3, 2))
