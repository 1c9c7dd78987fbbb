"""The risk-biased encoder f_psi(x, sigma, y_robot) -> N(mu_b, diag Sigma_b) (paper sec. 4).

By default (``BiaserTrainConfig.residual``) it predicts an offset to the inferred prior and
starts at zero offset, i.e. from the unbiased distribution. It sees the same normalised
pedestrian past as the CVAE, the risk level sigma, and the
robot's future trajectory relative to the pedestrian's current position, divided by
``robot_scale_m`` (the planning variant of the didactic experiment conditions on the plan).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from models.didactic.config import ModelConfig
from models.didactic.cvae import Context
from models.latent.mixture import GaussianMixture, LatentDist, LatentKind, shift_mixture
from models.latent.networks import GaussianEncoder, MixtureEncoder


class BiasedEncoder(nn.Module):
    """MLP over [pedestrian past, sigma, robot future] -> biased latent Gaussian."""

    def __init__(self, config: ModelConfig, residual: bool = True,
                 sigma_gate: bool = True) -> None:
        super().__init__()
        self.config = config
        self.residual = residual
        self.sigma_gate = sigma_gate
        in_dim = 2 * config.past_steps + 1 + 2 * config.future_steps
        self.encoder: nn.Module
        if config.latent == LatentKind.MIXTURE:
            # Residual: offsets of every component's logit, mean and log-variance (unclamped;
            # the sum is clamped), so the biased mixture can move weight between components.
            bounds = (-1e9, 1e9) if residual else (config.min_logvar, config.max_logvar)
            self.encoder = MixtureEncoder(in_dim, config.components, config.latent_dim,
                                          config.hidden_dim, config.hidden_layers, *bounds)
        else:
            self.encoder = GaussianEncoder(in_dim, config.latent_dim, config.hidden_dim,
                                           config.hidden_layers, config.min_logvar,
                                           config.max_logvar)
        if residual:
            mlp = self.encoder.mlp
            assert isinstance(mlp, nn.Sequential)
            last = mlp[-1]
            assert isinstance(last, nn.Linear)
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)

    def forward(
        self, context: Context, sigma: Tensor, robot_future_m: Tensor
    ) -> LatentDist:
        """Biased latent distribution (a mixture for a mixture-latent CVAE).

        Args:
            context: the CVAE's encoded scenes (batch B).
            sigma: (B,) risk levels in [0, 1].
            robot_future_m: (B, future_steps, 2) robot plan, world frame.

        Returns:
            mu_b (B, D) and logvar_b (B, D).
        """
        robot = (robot_future_m - context.origin_m.unsqueeze(1)) / self.config.robot_scale_m
        features = torch.cat(
            [context.past_features, sigma.to(robot.dtype).unsqueeze(-1), robot.flatten(1)],
            dim=-1,
        )
        out = self.encoder(features)
        if isinstance(out, GaussianMixture):
            if not self.residual:
                return out
            assert context.prior_mixture is not None
            gate = (sigma.to(out.mu.dtype) if self.sigma_gate
                    else torch.ones_like(sigma, dtype=out.mu.dtype))
            return shift_mixture(context.prior_mixture, out, gate, self.config.min_logvar,
                                 self.config.max_logvar)
        mu, logvar = out
        if not self.residual:
            return mu, logvar
        # Residual form: an offset to the inferred prior (see BiaserTrainConfig.residual),
        # optionally scaled by sigma (BiaserTrainConfig.sigma_gate): CVaR_0 is the mean, so
        # at sigma = 0 the prior itself is the KL-minimal solution of the paper's eq. 4.
        if self.sigma_gate:
            gate = sigma.to(mu.dtype).unsqueeze(-1)
            mu, logvar = gate * mu, gate * logvar
        return (context.prior_mu + mu,
                torch.clamp(context.prior_logvar + logvar, self.config.min_logvar,
                            self.config.max_logvar))
