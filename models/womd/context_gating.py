"""The modified multi-context-gating block (paper supplement, "Model architecture"; DESIGN.md 3).

One context-gating (CG) block takes an agent set s (B, A, d), a cross set c (B, C, d) with its
mask, and a global context g (B, d):

    s' = MLP_s(s)                      (B, A, h)
    c' = MLP_c(c)                      (B, C, h)
    g' = maxpool_masked(c') * MLP_g(g) (B, h)   new global context
    s_out = W_s (s' * g')              (B, A, d) agents gated element-wise, back to width d
    g_out = W_g g'                     (B, d)

The max pool is *masked*: padding rows of the cross set never take part (the reference pooled
padding too). A stack of k blocks keeps a running average that includes the input,
s_k = (s_0 + sum_{j<=k} out_j) / (k + 1), and the same for g (MultiPath++'s running average,
the paper's "exactly as in" it); the initial global context is a learned vector
initialised to ones, so the first gate starts neutral.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from models.latent.networks import MLP

NEG_FILL = -1e4
"""Fill for masked entries before a max pool (finite, so an all-padding set gives 0 below)."""


def masked_max_pool(values: Tensor, mask: Tensor, dim: int) -> Tensor:
    """Max over ``dim`` of the entries where ``mask`` is True; 0 where none is.

    Args:
        values: (..., N, F) values (``dim`` indexes N).
        mask: (..., N) bool.
        dim: the pooled axis of ``values`` (negative, counted from the end, e.g. -2).

    Returns:
        (..., F) pooled values.
    """
    filled = values.masked_fill(~mask.unsqueeze(-1), NEG_FILL)
    pooled = filled.max(dim=dim).values
    any_valid = mask.any(dim=dim + 1 if dim < 0 else dim).unsqueeze(-1)
    return torch.where(any_valid, pooled, torch.zeros_like(pooled))


class ContextGatingBlock(nn.Module):
    """One modified CG block (module docstring): three MLP modules and two output maps."""

    def __init__(self, width: int, hidden: int, layers: int) -> None:
        super().__init__()
        self.agent_mlp = MLP(width, hidden, hidden, layers)
        self.cross_mlp = MLP(width, hidden, hidden, layers)
        self.context_mlp = MLP(width, hidden, hidden, layers)
        self.agent_out = nn.Linear(hidden, width)
        self.context_out = nn.Linear(hidden, width)

    def forward(
        self, agents: Tensor, cross: Tensor, cross_mask: Tensor, context: Tensor
    ) -> tuple[Tensor, Tensor]:
        """One gating step.

        Args:
            agents: (B, A, d) agent set.
            cross: (B, C, d) cross set (map chunks, or the agents themselves).
            cross_mask: (B, C) bool, True for real (non-padding) cross rows.
            context: (B, d) global context.

        Returns:
            New agents (B, A, d) and new global context (B, d).
        """
        pooled = masked_max_pool(self.cross_mlp(cross), cross_mask, dim=-2)  # (B, h)
        gate = pooled * self.context_mlp(context)  # (B, h)
        gated = self.agent_mlp(agents) * gate.unsqueeze(1)  # (B, A, h)
        return self.agent_out(gated), self.context_out(gate)


class MultiContextGating(nn.Module):
    """A stack of CG blocks with the running average that includes the input."""

    def __init__(self, width: int, hidden: int, layers: int, blocks: int) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            ContextGatingBlock(width, hidden, layers) for _ in range(blocks)
        )
        self.initial_context = nn.Parameter(torch.ones(width))

    def forward(
        self, agents: Tensor, agent_mask: Tensor, cross: Tensor | None, cross_mask: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        """Gate the agents by the cross set (``cross`` None: the agents themselves, social).

        Args:
            agents: (B, A, d).
            agent_mask: (B, A) bool, True for real agents.
            cross: (B, C, d) or None.
            cross_mask: (B, C) bool or None.

        Returns:
            Agents (B, A, d) (padding rows zeroed) and global context (B, d).
        """
        context = self.initial_context.expand(agents.shape[0], -1)
        sum_agents, sum_context = agents, context
        current_agents, current_context = agents, context
        for k, block in enumerate(self.blocks, start=1):
            if cross is None:
                # Social interaction: the cross set is the current agent set itself.
                out_a, out_c = block(current_agents, current_agents, agent_mask, current_context)
            else:
                assert cross_mask is not None
                out_a, out_c = block(current_agents, cross, cross_mask, current_context)
            sum_agents = sum_agents + out_a
            sum_context = sum_context + out_c
            current_agents = sum_agents / (k + 1)
            current_context = sum_context / (k + 1)
        current_agents = current_agents * agent_mask.unsqueeze(-1).to(current_agents.dtype)
        return current_agents, current_context
