"""The didactic CVAE: inferred-prior encoder, posterior encoder and decoder (paper supp. B).

Normalisation: every pedestrian position is taken relative to the pedestrian's *current*
position (the last observed step) and divided by ``agent_scale_m``; the decoder predicts the
future in that frame and :meth:`DidacticCVAE.decode` maps it back to world coordinates. No
rotation is applied: the scene (road, robot) is not rotation invariant, and the pedestrian's
heading is read off its past by the networks. Trajectories are flattened (paper supp. B).

Sampling cost: :meth:`encode_context` runs once per scene; :meth:`decode` then decodes any
number of latent samples in one batched decoder pass ((B, S) rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from models.didactic.config import ModelConfig
from models.latent.gaussian import kl_diag_gaussians, sample_diag_gaussian
from models.latent.networks import MLP, GaussianEncoder


@dataclass
class Context:
    """The encoded observation of a batch of scenes.

    Attributes:
        origin_m: (B, 2) pedestrian's current position (world frame).
        past_features: (B, past_steps * 2) normalised, flattened pedestrian past.
        prior_mu: (B, D) mean of the inferred prior q_phi1(z | x).
        prior_logvar: (B, D) log-variance of the inferred prior.
    """

    origin_m: Tensor
    past_features: Tensor
    prior_mu: Tensor
    prior_logvar: Tensor


class DidacticCVAE(nn.Module):
    """CVAE over the pedestrian's future given its past, KL to the inferred prior."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        past_dim = 2 * config.past_steps
        future_dim = 2 * config.future_steps
        args = (config.latent_dim, config.hidden_dim, config.hidden_layers,
                config.min_logvar, config.max_logvar)
        self.prior_encoder = GaussianEncoder(past_dim, *args)
        self.posterior_encoder = GaussianEncoder(past_dim + future_dim, *args)
        self.decoder = MLP(past_dim + config.latent_dim, future_dim, config.hidden_dim,
                           config.hidden_layers)

    # -- frames ---------------------------------------------------------------------------
    def agent_features(self, traj_m: Tensor, origin_m: Tensor) -> Tensor:
        """(B, T, 2) pedestrian positions -> (B, 2T) normalised features in the agent frame."""
        return ((traj_m - origin_m.unsqueeze(1)) / self.config.agent_scale_m).flatten(1)

    def past_encoding(self, agent_past_m: Tensor) -> Tensor:
        """(B, P, 2) observed past -> (B, 2P) network input (``ModelConfig.past_encoding``).

        "positions": positions relative to the current one, / agent_scale_m. "displacements":
        the P - 1 step displacements, then their mean, / step_scale_m. Both are invariant to
        translating the past.
        """
        mode = self.config.past_encoding
        if mode == "positions":
            return self.agent_features(agent_past_m, agent_past_m[:, -1])
        elif mode == "displacements":
            steps = agent_past_m[:, 1:] - agent_past_m[:, :-1]  # (B, P-1, 2)
            mean = steps.mean(dim=1, keepdim=True)  # (B, 1, 2)
            return (torch.cat([steps, mean], dim=1) / self.config.step_scale_m).flatten(1)
        else:
            raise ValueError(f"unknown past_encoding {mode!r}")

    # -- encoders -------------------------------------------------------------------------
    def encode_context(self, agent_past_m: Tensor) -> Context:
        """Encode the observed past once per scene.

        Args:
            agent_past_m: (B, past_steps, 2) pedestrian past, world frame, metres.
        """
        origin = agent_past_m[:, -1]
        features = self.past_encoding(agent_past_m)
        mu, logvar = self.prior_encoder(features)
        return Context(origin, features, mu, logvar)

    def encode_posterior(self, context: Context, agent_future_m: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior q_phi2(z | x, y): (B, future_steps, 2) future -> mu, logvar (B, D)."""
        future = self.agent_features(agent_future_m, context.origin_m)
        return self.posterior_encoder(torch.cat([context.past_features, future], dim=-1))

    # -- decoder --------------------------------------------------------------------------
    def decode(self, context: Context, z: Tensor) -> Tensor:
        """Decode latent samples.

        Args:
            context: encoded scenes (batch B).
            z: (B, S, D) latent samples.

        Returns:
            (B, S, future_steps, 2) predicted pedestrian future, world frame, metres.
        """
        batch, n_samples, _ = z.shape
        past = context.past_features.unsqueeze(1).expand(batch, n_samples, -1)
        out = self.decoder(torch.cat([past, z], dim=-1))
        traj = out.view(batch, n_samples, self.config.future_steps, 2)
        return context.origin_m[:, None, None, :] + traj * self.config.agent_scale_m

    def sample_prior(
        self, context: Context, n_samples: int, generator: torch.Generator | None = None
    ) -> Tensor:
        """(B, n_samples, future_steps, 2) unbiased forecasts from the inferred prior."""
        z = sample_diag_gaussian(context.prior_mu, context.prior_logvar, n_samples, generator)
        return self.decode(context, z)

    # -- training objective ---------------------------------------------------------------
    def elbo_loss(
        self,
        agent_past_m: Tensor,
        agent_future_m: Tensor,
        kl_weight: float,
        free_bits: float,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Negative ELBO with the KL to the inferred prior (paper eq. 2) and free bits.

        The reconstruction term is the squared error per step summed over x, y and
        averaged over steps (metres^2), i.e. a fixed-variance Gaussian likelihood. The KL of
        each latent dimension is averaged over the batch and clamped below at ``free_bits``.

        Args:
            agent_past_m: (B, past_steps, 2).
            agent_future_m: (B, future_steps, 2).
            kl_weight: weight of the KL term.
            free_bits: nats per latent dimension left unpenalised.
            generator: seeds the posterior sample.

        Returns:
            The scalar loss and a dict of detached scalars (``recon_m2``, ``kl``).
        """
        context = self.encode_context(agent_past_m)
        mu_q, logvar_q = self.encode_posterior(context, agent_future_m)
        z = sample_diag_gaussian(mu_q, logvar_q, 1, generator)
        pred = self.decode(context, z)[:, 0]
        recon = ((pred - agent_future_m) ** 2).sum(-1).mean(-1)
        kl_dim = kl_diag_gaussians(mu_q, logvar_q, context.prior_mu, context.prior_logvar)
        kl_free = torch.clamp(kl_dim.mean(0), min=free_bits).sum()
        loss = recon.mean() + kl_weight * kl_free
        return loss, {"recon_m2": recon.mean().detach(), "kl": kl_dim.sum(-1).mean().detach()}
