"""Scene encoder: per-agent and per-polyline MLPs, social and map multi-context gating.

Per-agent and per-polyline MLPs with masked max pools, then social and map interaction
through two multi-context-gating stacks (paper supplement; docs/womd.md "Model").

The scene encoding (:class:`SceneEncoding`) depends on the observation only, so it is computed
once per scene and reused by the prior, the decoder of every latent sample and the biased
encoder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from models.latent.networks import MLP
from models.womd.config import NUM_AGENT_TYPES, WomdModelConfig
from models.womd.context_gating import MultiContextGating, masked_max_pool
from models.womd.features import (
    AGENT_STEP_FEATURES,
    CHUNK_FEATURES,
    POINT_FEATURES,
    SceneInputs,
)
from models.womd.lane_paths import LanePaths


@dataclass
class SceneEncoding:
    """The encoded observation of B scenes.

    Attributes:
        features: (B, 3d) predicted agent's vector after both interactions, the social and the
            map global contexts: what the prior, the posterior and the decoder condition on.
        ego: (B, d) the ego's vector after both interactions (the biased encoder's input).
        current_pos_m: (B, 2) predicted agent's current position in the frame.
        current_vel_mps: (B, 2) its current velocity.
        lanes: the candidate lane paths (the lane decoder only; None otherwise).
    """

    features: Tensor
    ego: Tensor
    current_pos_m: Tensor
    current_vel_mps: Tensor
    lanes: LanePaths | None = field(default=None)

    def detach(self) -> SceneEncoding:
        """Return a copy with every tensor detached (the frozen CVAE's cache in biaser training)."""
        return SceneEncoding(self.features.detach(), self.ego.detach(),
                             self.current_pos_m.detach(), self.current_vel_mps.detach(),
                             None if self.lanes is None else self.lanes.detach())

    def index(self, rows: Tensor | slice) -> SceneEncoding:
        """Rows of the batch."""
        return SceneEncoding(self.features[rows], self.ego[rows], self.current_pos_m[rows],
                             self.current_vel_mps[rows],
                             None if self.lanes is None else self.lanes.index(rows))


class SetElementEncoder(nn.Module):
    """Per-element MLP, masked max pool over the elements, then an MLP with set-level features.

    Used for agents (elements = past steps) and map chunks (elements = points).
    """

    def __init__(self, element_dim: int, set_dim: int, config: WomdModelConfig) -> None:
        super().__init__()
        hidden = config.element_hidden or config.mlp_hidden
        layers = config.element_layers or config.mlp_layers
        self.element_mlp = MLP(element_dim, hidden, hidden, layers)
        self.out_mlp = MLP(hidden + set_dim, config.width, config.mlp_hidden,
                           config.mlp_layers)

    def forward(self, elements: Tensor, element_mask: Tensor, set_features: Tensor) -> Tensor:
        """(B, N, E, F) elements, (B, N, E) mask, (B, N, G) set features -> (B, N, d)."""
        pooled = masked_max_pool(self.element_mlp(elements), element_mask, dim=-2)
        return self.out_mlp(torch.cat([pooled, set_features], dim=-1))


class SceneEncoder(nn.Module):
    """Agents and map chunks -> :class:`SceneEncoding` (one pass per scene)."""

    def __init__(self, config: WomdModelConfig) -> None:
        super().__init__()
        self.config = config
        self.agent_encoder = SetElementEncoder(AGENT_STEP_FEATURES, NUM_AGENT_TYPES, config)
        self.map_encoder = SetElementEncoder(POINT_FEATURES, CHUNK_FEATURES, config)
        args = (config.width, config.mlp_hidden, config.mlp_layers, config.cg_blocks)
        self.social = MultiContextGating(*args)
        self.map_interaction = MultiContextGating(*args)

    def forward(self, inputs: SceneInputs) -> SceneEncoding:
        """Encode the scenes of a batch."""
        mask = inputs.agent_mask
        agents = self.agent_encoder(inputs.agent_steps, inputs.agent_step_valid,
                                    inputs.agent_types)
        agents = agents * mask.unsqueeze(-1).to(agents.dtype)
        chunks = self.map_encoder(inputs.map_points, inputs.map_point_valid, inputs.map_chunks)
        agents, social_context = self.social(agents, mask, None, None)
        agents, map_context = self.map_interaction(agents, mask, chunks, inputs.map_mask)
        features = torch.cat([agents[:, 0], social_context, map_context], dim=-1)
        return SceneEncoding(features, agents[:, 1], inputs.current_pos_m,
                             inputs.current_vel_mps)
