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
from models.womd.cvae import WomdCVAE
from models.womd.encoders import SceneEncoding
from models.womd.scene_cost import forecast_costs
from models.womd.train_cvae import autocast_context
from preprocess.data.stream import IndexedBatch

BiasedCall = Callable[[SceneEncoding, Tensor, Tensor, Tensor, object], tuple[Tensor, Tensor]]
"""``biaser(encoding, prior_mu, prior_logvar, sigma, batch)``: the module, or its DDP wrapper."""


@dataclass
class WomdContext:
    """The encoded observation of B scenes.

    Attributes:
        encoding: the CVAE's scene encoding.
        prior_mu: (B, D) inferred prior mean.
        prior_logvar: (B, D) its log-variance.
    """

    encoding: SceneEncoding
    prior_mu: Tensor
    prior_logvar: Tensor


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
            mu, logvar = self.cvae.prior(encoding)
        return WomdContext(encoding, mu.float(), logvar.float())

    def prior(self, ctx: WomdContext) -> tuple[Tensor, Tensor]:
        """Inferred prior mu, logvar (B, D)."""
        return ctx.prior_mu, ctx.prior_logvar

    def decode(self, ctx: WomdContext, z: Tensor) -> Tensor:
        """(B, S, D) latents -> (B, S, 80, 2) forecasts (batch frame, metres)."""
        with autocast_context(self.device):
            return self.cvae.decode(ctx.encoding, z).float()

    def biased(self, ctx: WomdContext, batch: IndexedBatch, sigma: Tensor
               ) -> tuple[Tensor, Tensor]:
        """Biased encoder mu, logvar (B, D) at risk levels sigma (B,)."""
        if self.biased_call is None:
            raise ValueError("no biased encoder loaded (give a biaser folder)")
        with autocast_context(self.device):
            mu, logvar = self.biased_call(ctx.encoding, ctx.prior_mu, ctx.prior_logvar,
                                          sigma, batch.batch)
        return mu.float(), logvar.float()

    def cost(self, batch: IndexedBatch, forecasts: Tensor) -> Tensor:
        """(B, S) TTC cost of forecasts against the ego's ground-truth future."""
        return forecast_costs(batch.batch, forecasts, self.cost_config)
