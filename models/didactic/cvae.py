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

from models.didactic.config import ModelConfig, PastEncoding
from models.latent.energy import pairwise_distance
from models.latent.gaussian import kl_diag_gaussians, sample_diag_gaussian
from models.latent.mixture import (
    GaussianMixture,
    Generators,
    LatentDist,
    LatentKind,
    draw,
    draw_per_component,
    kl_joint,
    moments,
)
from models.latent.networks import MLP, GaussianEncoder, MixtureEncoder


@dataclass
class Context:
    """The encoded observation of a batch of scenes.

    Attributes:
        origin_m: (B, 2) pedestrian's current position (world frame).
        past_features: (B, past_steps * 2) normalised, flattened pedestrian past.
        prior_mu: (B, D) mean of the inferred prior q_phi1(z | x) (a mixture's mean).
        prior_logvar: (B, D) log-variance of the inferred prior (a mixture's total).
        prior_mixture: the inferred prior of a mixture-latent CVAE, else None.
    """

    origin_m: Tensor
    past_features: Tensor
    prior_mu: Tensor
    prior_logvar: Tensor
    prior_mixture: GaussianMixture | None = None

    @property
    def prior(self) -> LatentDist:
        """The inferred prior in its own form: (mu, logvar) or the mixture."""
        if self.prior_mixture is not None:
            return self.prior_mixture
        return self.prior_mu, self.prior_logvar


class DidacticCVAE(nn.Module):
    """CVAE over the pedestrian's future given its past, KL to the inferred prior."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        past_dim = 2 * config.past_steps
        future_dim = 2 * config.future_steps
        args = (config.latent_dim, config.hidden_dim, config.hidden_layers,
                config.min_logvar, config.max_logvar)
        self.is_mixture = config.latent == LatentKind.MIXTURE
        self.prior_encoder: nn.Module
        self.posterior_encoder: nn.Module
        if self.is_mixture:
            self.prior_encoder = MixtureEncoder(past_dim, config.components, *args)
            self.posterior_encoder = MixtureEncoder(past_dim + future_dim, config.components,
                                                    *args)
        else:
            self.prior_encoder = GaussianEncoder(past_dim, *args)
            self.posterior_encoder = GaussianEncoder(past_dim + future_dim, *args)
        latent_size = config.latent_dim + (config.components if self.is_mixture else 0)
        self.decoder = MLP(past_dim + latent_size, future_dim, config.hidden_dim,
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
        if mode is PastEncoding.POSITIONS:
            return self.agent_features(agent_past_m, agent_past_m[:, -1])
        elif mode is PastEncoding.DISPLACEMENTS:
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
        prior = self.prior_encoder(features)
        if isinstance(prior, GaussianMixture):
            mean, logvar = moments(prior)
            return Context(origin, features, mean, logvar, prior)
        mu, logvar = prior
        return Context(origin, features, mu, logvar)

    def encode_posterior(self, context: Context, agent_future_m: Tensor) -> LatentDist:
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
        self, context: Context, n_samples: int, generator: Generators = None
    ) -> Tensor:
        """(B, n_samples, future_steps, 2) unbiased forecasts from the inferred prior."""
        if context.prior_mixture is not None or not (
                generator is None or isinstance(generator, torch.Generator)):
            return self.decode(context, draw(context.prior, n_samples, generator))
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
        energy_weight: float = 0.0,
        energy_samples: int = 8,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Negative ELBO with the KL to the inferred prior (paper eq. 2) and free bits.

        With ``energy_weight`` > 0 the loss adds that weight times the fair energy score of
        ``energy_samples`` forecasts drawn from the inferred prior against the observed future
        (:func:`prior_energy_score`): the decoder and the prior encoder are then also trained
        on what they are sampled from at test time, with a proper scoring rule.

        The reconstruction term is the squared error per step summed over x, y and
        averaged over steps (metres^2), i.e. a fixed-variance Gaussian likelihood. The KL of
        each latent dimension is averaged over the batch and clamped below at ``free_bits``.

        Args:
            agent_past_m: (B, past_steps, 2).
            agent_future_m: (B, future_steps, 2).
            kl_weight: weight of the KL term.
            free_bits: nats per latent dimension left unpenalised.
            generator: seeds the posterior sample.
            energy_weight: weight of the prior samples' energy score (0: the paper's loss).
            energy_samples: prior samples per scene (per component for a mixture), >= 2.

        Returns:
            The scalar loss and a dict of detached scalars (``recon_m2``, ``kl``, and
            ``energy_score`` when its weight is > 0).
        """
        context = self.encode_context(agent_past_m)
        post = self.encode_posterior(context, agent_future_m)
        if isinstance(post, GaussianMixture) and context.prior_mixture is not None:
            # Exact in the component (one sample per component, weighted by q(c | x, y));
            # the KL of the joint (c, z) is exact (models.latent.mixture).
            z, weights = draw_per_component(post, 1, generator)
            pred_k = self.decode(context, z)
            recon_k = ((pred_k - agent_future_m.unsqueeze(1)) ** 2).sum(-1).mean(-1)
            recon_mix = (weights * recon_k).sum(-1)
            kl_cat, kl_cont = kl_joint(post, context.prior_mixture)
            kl_free_mix = (torch.clamp(kl_cont.mean(0), min=free_bits).sum()
                           + torch.clamp(kl_cat.mean(), min=free_bits))
            loss_mix = recon_mix.mean() + kl_weight * kl_free_mix
            kl_total = kl_cat + kl_cont.sum(-1)
            parts_mix = {"recon_m2": recon_mix.mean().detach(), "kl": kl_total.mean().detach()}
            if energy_weight > 0:
                es = self.prior_energy_score(context, agent_future_m, energy_samples, generator)
                loss_mix = loss_mix + energy_weight * es.mean()
                parts_mix["energy_score"] = es.mean().detach()
            return loss_mix, parts_mix
        assert not isinstance(post, GaussianMixture)
        mu_q, logvar_q = post
        z = sample_diag_gaussian(mu_q, logvar_q, 1, generator)
        pred = self.decode(context, z)[:, 0]
        recon = ((pred - agent_future_m) ** 2).sum(-1).mean(-1)
        kl_dim = kl_diag_gaussians(mu_q, logvar_q, context.prior_mu, context.prior_logvar)
        kl_free = torch.clamp(kl_dim.mean(0), min=free_bits).sum()
        loss = recon.mean() + kl_weight * kl_free
        parts = {"recon_m2": recon.mean().detach(), "kl": kl_dim.sum(-1).mean().detach()}
        if energy_weight > 0:
            es = self.prior_energy_score(context, agent_future_m, energy_samples, generator)
            loss = loss + energy_weight * es.mean()
            parts["energy_score"] = es.mean().detach()
        return loss, parts

    def prior_energy_score(
        self,
        context: Context,
        agent_future_m: Tensor,
        n_samples: int,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """(B,) fair energy score of prior forecasts against the future, differentiable.

        Distances are RMS over steps (``models.latent.energy``). The Gaussian prior is sampled
        by reparameterisation (n samples); a mixture with n samples of every component, each
        weighted pi_c / n, so the expectation over the component is an exact sum and the
        score is differentiable in the weights too. ES = E d(X, y) - 1/2 E d(X, X'): the first
        mean is the weighted sum, the second the weighted sum over pairs i != j, pairs of one
        component scaled by n / (n - 1) (unbiased within a component).
        """
        if n_samples < 2:
            raise ValueError(f"energy_samples must be >= 2, got {n_samples}")
        if context.prior_mixture is not None:
            z, weights = draw_per_component(context.prior_mixture, n_samples, generator)
            components = context.prior_mixture.components
        else:
            z = sample_diag_gaussian(context.prior_mu, context.prior_logvar, n_samples,
                                     generator)
            weights = torch.full(z.shape[:2], 1.0 / n_samples, dtype=z.dtype,
                                 device=z.device)
            components = 1
        samples = self.decode(context, z)
        w = weights.double()
        to_obs = (pairwise_distance(samples, agent_future_m.unsqueeze(1)).squeeze(-1)
                  * w).sum(-1)
        dist = pairwise_distance(samples, samples)  # (B, Kn, Kn)
        comp = torch.arange(components, device=z.device).repeat_interleave(n_samples)
        same = comp[:, None] == comp[None, :]
        scale = torch.where(same, n_samples / (n_samples - 1), 1.0).to(dist.dtype)
        scale = scale * (1.0 - torch.eye(scale.shape[0], dtype=dist.dtype, device=z.device))
        spread = (w[:, :, None] * w[:, None, :] * scale * dist).sum((-1, -2))
        return to_obs - 0.5 * spread
