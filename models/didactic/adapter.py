"""The didactic family behind :class:`models.algorithm1.Algorithm1Adapter`.

A batch is a :class:`SceneBatch`: rows of the in-memory didactic data and their indices
(the rows of the K1 cost cache). The context is the CVAE's :class:`Context` (normalised
past and inferred prior), encoded once per scene.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch import Tensor

from models.algorithm1 import unbiased_sorted_costs
from models.cost import TTCCostConfig
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.cvae import Context, DidacticCVAE
from models.didactic.data import TrajectoryData
from models.didactic.scene_cost import forecast_costs
from models.latent.gaussian import LatentSampling
from models.latent.mixture import LatentDist


@dataclass
class SceneBatch:
    """Rows of didactic scenes.

    Attributes:
        ids: (B,) int64 row of each scene in its data set (and in the K1 cache).
        agent_past: (B, 5, 2) pedestrian past, metres.
        agent_future: (B, 45, 2) pedestrian future.
        robot_past: (B, 5, 2) robot past.
        robot_future: (B, 45, 2) robot future (its plan).
    """

    ids: Tensor
    agent_past: Tensor
    agent_future: Tensor
    robot_past: Tensor
    robot_future: Tensor

    @classmethod
    def take(cls, data: TrajectoryData, index: Tensor | slice) -> SceneBatch:
        """Rows ``index`` (an index tensor or a slice) of ``data``."""
        if isinstance(index, slice):
            start, stop, step = index.indices(len(data))
            ids = torch.arange(start, stop, step)
        else:
            ids = index.long()
        return cls(ids, data.agent_past[index], data.agent_future[index],
                   data.robot_past[index], data.robot_future[index])


def chunks(data: TrajectoryData, size: int) -> Iterator[SceneBatch]:
    """Consecutive batches of ``size`` scenes (the last may be smaller)."""
    for start in range(0, len(data), size):
        yield SceneBatch.take(data, slice(start, start + size))


class DidacticAdapter:
    """Algorithm 1's view of the didactic CVAE and biased encoder."""

    def __init__(self, cvae: DidacticCVAE, biaser: BiasedEncoder | None,
                 cost_config: TTCCostConfig) -> None:
        self.cvae = cvae
        self.biaser = biaser
        self.cost_config = cost_config

    def batch_size(self, batch: SceneBatch) -> int:
        """Scenes in the batch."""
        return int(batch.ids.shape[0])

    def scene_ids(self, batch: SceneBatch) -> Tensor:
        """Cache rows of the batch's scenes."""
        return batch.ids

    def encode_context(self, batch: SceneBatch) -> Context:
        """Encode the pedestrian past once (the CVAE's context, with its inferred prior)."""
        return self.cvae.encode_context(batch.agent_past)

    def prior(self, ctx: Context) -> LatentDist:
        """Inferred prior: (B, D) mean and log-variance, or the mixture."""
        return ctx.prior

    def decode(self, ctx: Context, z: Tensor) -> Tensor:
        """(B, S, 2) latents -> (B, S, 45, 2) pedestrian futures, world frame."""
        return self.cvae.decode(ctx, z)

    def biased(self, ctx: Context, batch: SceneBatch, sigma: Tensor) -> LatentDist:
        """Biased latent (the prior's form) conditioned on sigma and the robot's future."""
        if self.biaser is None:
            raise ValueError("DidacticAdapter: no biased encoder given")
        return self.biaser(ctx, sigma, batch.robot_future)

    def cost(self, batch: SceneBatch, forecasts: Tensor) -> Tensor:
        """(B, S) TTC cost of each forecast against the scene's robot trajectory."""
        return forecast_costs(batch.agent_past, forecasts, batch.robot_past,
                              batch.robot_future, self.cost_config)


def sorted_unbiased_costs(
    cvae: DidacticCVAE,
    data: TrajectoryData,
    n_samples: int,
    cost_config: TTCCostConfig,
    generator: torch.Generator,
    batch_size: int | None = None,
    progress: bool = True,
    desc: str = "unbiased costs",
    sampling: LatentSampling = LatentSampling.IID,
) -> Tensor:
    """Sorted TTC costs (N, n_samples) of unbiased forecasts of every scene of ``data``.

    Args:
        cvae: the frozen CVAE.
        data: N scenes.
        n_samples: samples per scene.
        cost_config: TTC cost parameters.
        generator: seeds the latents.
        batch_size: scenes per chunk; None = about 8192 forecasts per chunk, which keeps
            the cost's intermediates in cache (measured 2x faster than 256 scenes x 512).
        progress: show a progress bar.
        desc: its label.
        sampling: i.i.d. or RQMC latents.
    """
    cvae.eval()
    size = max(1, 8192 // n_samples) if batch_size is None else batch_size
    adapter = DidacticAdapter(cvae, None, cost_config)
    return unbiased_sorted_costs(adapter, chunks(data, size), len(data), n_samples, generator,
                                 sampling, progress=progress, desc=desc,
                                 total=-(-len(data) // size))
