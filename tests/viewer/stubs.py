"""A stand-in WOMD forecaster with the `WomdForecaster` interface and known answers.

Forecasts: the predicted agent's constant-velocity future plus seeded Gaussian spread; a biased
draw moves every sample a fraction `sigma / 2` of the way towards the ego's ground-truth
future, so the biased forecasts, and their cost, grow with sigma. Cost: mean over the valid
ego steps of exp(-d^2 / 8), d the distance to the ego at that step (a stand-in for TTC).
`encode_calls` counts context encodings (the viewer must encode once per scene).
"""

from __future__ import annotations

from typing import Any

import torch

NUM_FUTURE = 80
DT_S = 0.1


class StubForecaster:
    """See the module docs."""

    def __init__(self, has_biaser: bool = True) -> None:
        self.device = torch.device("cpu")
        self.has_biaser = has_biaser
        self.config: Any = None
        self.encode_calls = 0

    def encode(self, batch: Any) -> dict[str, torch.Tensor]:
        self.encode_calls += 1
        now = batch.agent_states[:, 0, 10]
        return {"xy": now[:, :2].float(), "v": now[:, 3:5].float()}

    def sample(self, ctx: Any, batch: Any, num_samples: int,
               sigma: float | torch.Tensor | None = None,
               generator: torch.Generator | None = None) -> torch.Tensor:
        if sigma is not None and not self.has_biaser:
            raise ValueError("sigma given but the stub has no biaser")
        t = torch.arange(1, NUM_FUTURE + 1, dtype=torch.float32) * DT_S  # (80,)
        base = ctx["xy"][:, None, None, :] + ctx["v"][:, None, None, :] * t[None, None, :, None]
        b = base.shape[0]
        spread = torch.randn(b, num_samples, 1, 2, generator=generator) * t[None, None, :, None]
        out = base + spread  # (B, S, 80, 2)
        if sigma is not None:
            ego = batch.agent_states[:, 1, 11:, :2].float()[:, None]
            out = out + 0.5 * float(sigma) * (ego - out)
        return out

    def cost(self, batch: Any, forecasts: torch.Tensor) -> torch.Tensor:
        ego = batch.agent_states[:, 1, 11:, :2].float()[:, None]  # (B, 1, 80, 2)
        valid = batch.agent_valid[:, 1, 11:].float()[:, None]  # (B, 1, 80)
        d2 = ((forecasts - ego) ** 2).sum(-1)
        per_step = torch.exp(-d2 / 8.0) * valid
        return per_step.sum(-1) / valid.sum(-1).clamp(min=1.0)
