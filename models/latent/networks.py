"""MLP building blocks (paper supplement, "Model architecture"), shared by the model families."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor, nn

if TYPE_CHECKING:
    from models.latent.mixture import GaussianMixture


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


class MixtureEncoder(nn.Module):
    """An MLP mapping features to a categorical-Gaussian latent (`models.latent.mixture`).

    Output: K logits, then K means and K log-variances of size D. The logits' layer starts
    at zero bias, i.e. equal weights.
    """

    def __init__(self, in_dim: int, components: int, latent_dim: int, hidden_dim: int,
                 hidden_layers: int, min_logvar: float, max_logvar: float) -> None:
        super().__init__()
        from models.latent.mixture import head_size

        self.mlp = MLP(in_dim, head_size(components, latent_dim), hidden_dim, hidden_layers)
        self.components = components
        self.latent_dim = latent_dim
        self.min_logvar = min_logvar
        self.max_logvar = max_logvar

    def forward(self, features: Tensor) -> GaussianMixture:
        """Features (B, F) -> the mixture (logits (B, K), mu and logvar (B, K, D))."""
        from models.latent.mixture import split_head

        return split_head(self.mlp(features), self.components, self.latent_dim,
                          self.min_logvar, self.max_logvar)


def count_parameters(module: nn.Module) -> int:
    """Count the scalar parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())
