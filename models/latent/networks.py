"""MLP building blocks (paper supplement, "Model architecture"), shared by the model families."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class MLP(nn.Sequential):
    """``hidden_layers`` ReLU layers of width ``hidden_dim``, then a linear output layer."""

    def __init__(self, in_dim: int, out_dim: int, hidden_dim: int, hidden_layers: int) -> None:
        layers: list[nn.Module] = []
        width = in_dim
        for _ in range(hidden_layers):
            layers += [nn.Linear(width, hidden_dim), nn.ReLU()]
            width = hidden_dim
        layers.append(nn.Linear(width, out_dim))
        super().__init__(*layers)


class GaussianEncoder(nn.Module):
    """An MLP mapping features to the mean and log-variance of a diagonal Gaussian."""

    def __init__(
        self,
        in_dim: int,
        latent_dim: int,
        hidden_dim: int,
        hidden_layers: int,
        min_logvar: float,
        max_logvar: float,
    ) -> None:
        super().__init__()
        self.mlp = MLP(in_dim, 2 * latent_dim, hidden_dim, hidden_layers)
        self.latent_dim = latent_dim
        self.min_logvar = min_logvar
        self.max_logvar = max_logvar

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """Features (B, F) -> (mu (B, D), logvar (B, D)), logvar clamped to its bounds."""
        out = self.mlp(features)
        mu, logvar = out[..., : self.latent_dim], out[..., self.latent_dim :]
        return mu, torch.clamp(logvar, self.min_logvar, self.max_logvar)


def count_parameters(module: nn.Module) -> int:
    """Count the scalar parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())
