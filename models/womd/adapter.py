"""The WOMD family behind Algorithm 1's adapter protocol (`models.algorithm1`).

Batches are :class:`preprocess.data.stream.IndexedBatch` already on the model's device (the
sample index is the row of Algorithm 1's K1 cost cache). The context holds the frozen CVAE's
scene encoding and inferred prior, computed once per scene under ``no_grad`` and reused by
the prior, the biased encoder and every latent sample; gradients reach the biased encoder
through the latents only (the CVAE is frozen). Networks run under bf16 autocast on CUDA.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from models.cost import TTCCostConfig
from models.latent.mixture import GaussianMixture, LatentDist, moments
from models.womd.cvae import WomdCVAE
from models.womd.encoders import SceneEncoding
from models.womd.scene_cost import forecast_costs
from models.womd.train_cvae import autocast_context
from preprocess.data.stream import IndexedBatch

BiasedCall = Callable[..., "tuple[Tensor, Tensor] | GaussianMixture"]
"""``biaser(encoding, prior_mu, prior_logvar, sigma, batch)``: the module, or its DDP wrapper
(with a mixture latent: ``biaser(encoding, prior_mixture, None, sigma, batch)``)."""


@dataclass
class WomdContext:
    """The encoded observation of B scenes.

    Attributes:
        encoding: the CVAE's scene encoding.
        prior_mu: (B, D) inferred prior mean (with a mixture: the mixture's mean).
        prior_logvar: (B, D) its log-variance (with a mixture: of its total variance).
        prior_mixture: the inferred prior of a mixture-latent CVAE, else None.
    """

    encoding: SceneEncoding
    prior_mu: Tensor
    prior_logvar: Tensor
    prior_mixture: GaussianMixture | None = None

    @property
    def prior(self) -> LatentDist:
        """The inferred prior in its own form: (mu, logvar) or the mixture."""
        if self.prior_mixture is not None:
            return self.prior_mixture
        return self.prior_mu, self.prior_logvar


class WomdAdapter:
    """Algorithm 1's view of the WOMD CVAE (frozen) and its biased encoder."""

    def __init__(self, cvae: WomdCVAE, biased: BiasedCall | None, cost_config: TTCCostConfig,
                 device: torch.device) -> None:
        self.cvae = cvae
        self.biased_call = biased
        self.cost_config = cost_config
        self.device = device
        self.encode_calls = 0
        """Scene-encoder passes so far (what the encode-once test counts)."""

    def batch_size(self, batch: IndexedBatch) -> int:
        """Scenes B in the batch."""
        return int(batch.sample_index.shape[0])

    def scene_ids(self, batch: IndexedBatch) -> Tensor:
        """(B,) int64 global sample index (the K1 cache row)."""
        return batch.sample_index.long()

    @torch.no_grad()
    def encode_context(self, batch: IndexedBatch) -> WomdContext:
        """Scene encoding and inferred prior, once per scene."""
        self.encode_calls += 1
        with autocast_context(self.device):
            encoding = self.cvae.encode(batch.batch)
            prior = self.cvae.prior(encoding)
        if isinstance(prior, GaussianMixture):
            mix = prior.float()
            mean, logvar = moments(mix)
            return WomdContext(encoding, mean, logvar, mix)
        mu, logvar = prior
        return WomdContext(encoding, mu.float(), logvar.float())

    def prior(self, ctx: WomdContext) -> LatentDist:
        """Inferred prior: mu, logvar (B, D), or the mixture."""
        return ctx.prior

    def decode(self, ctx: WomdContext, z: Tensor) -> Tensor:
        """(B, S, D) latents -> (B, S, 80, 2) forecasts (batch frame, metres)."""
        with autocast_context(self.device):
            return self.cvae.decode(ctx.encoding, z).float()

    def biased(self, ctx: WomdContext, batch: IndexedBatch, sigma: Tensor
               ) -> LatentDist:
        """Biased encoder at risk levels sigma (B,): mu, logvar (B, D), or the mixture."""
        if self.biased_call is None:
            raise ValueError("no biased encoder loaded (give a biaser folder)")
        with autocast_context(self.device):
            if ctx.prior_mixture is not None:
                out = self.biased_call(ctx.encoding, ctx.prior_mixture, None, sigma,
                                       batch.batch)
                assert isinstance(out, GaussianMixture)
                return out.float()
            gauss = self.biased_call(ctx.encoding, ctx.prior_mu, ctx.prior_logvar, sigma,
                                     batch.batch)
        assert not isinstance(gauss, GaussianMixture)
        return gauss[0].float(), gauss[1].float()

    def cost(self, batch: IndexedBatch, forecasts: Tensor) -> Tensor:
        """(B, S) TTC cost of forecasts against the ego's ground-truth future."""
        return forecast_costs(batch.batch, forecasts, self.cost_config)
