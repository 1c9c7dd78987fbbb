"""The WOMD CVAE: scene encoder, inferred prior, posterior and decoder (paper section 5.4).

Sampling cost: :meth:`WomdCVAE.encode` runs once per scene; :meth:`WomdCVAE.decode` decodes
any number of latent samples per scene in one batched pass ((B, S) rows) of the decoder MLP,
so S samples cost one scene-encoder pass plus one decoder pass over B x S rows.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from models.latent.energy import masked_energy_score, mixture_energy_weights
from models.latent.gaussian import kl_diag_gaussians, sample_diag_gaussian
from models.latent.mixture import (
    GaussianMixture,
    LatentDist,
    LatentKind,
    draw_per_component,
    kl_joint,
)
from models.latent.networks import MLP, GaussianEncoder, MixtureEncoder
from models.womd.config import DT_S, FUTURE_STEPS, DecoderOutput, WomdModelConfig
from models.womd.encoders import SceneEncoder, SceneEncoding
from models.womd.features import FUTURE_FEATURES, future_features, row_future, scene_inputs
from preprocess.data.loader import PREDICTED_ROW, TorchSampleBatch


def format_part_sizes(sizes: dict[str, int]) -> str:
    """One line: parameters per part and the total, e.g. for the training log."""
    parts = ", ".join(f"{name} {count:,}" for name, count in sizes.items())
    return f"parameters: {parts}; total {sum(sizes.values()):,}"


class WomdCVAE(nn.Module):
    """CVAE over the predicted agent's 80-step future given the scene, KL to the inferred prior."""

    def __init__(self, config: WomdModelConfig) -> None:
        super().__init__()
        self.config = config
        d, h, n = config.width, config.mlp_hidden, config.mlp_layers
        bounds = (config.min_logvar, config.max_logvar)
        self.scene_encoder = SceneEncoder(config)
        self.is_mixture = config.latent == LatentKind.MIXTURE
        self.prior_encoder: nn.Module
        self.posterior_encoder: nn.Module
        if self.is_mixture:
            k = config.components
            self.prior_encoder = MixtureEncoder(3 * d, k, config.latent_dim, h, n, *bounds)
            self.posterior_encoder = MixtureEncoder(4 * d, k, config.latent_dim, h, n, *bounds)
        else:
            self.prior_encoder = GaussianEncoder(3 * d, config.latent_dim, h, n, *bounds)
            self.posterior_encoder = GaussianEncoder(4 * d, config.latent_dim, h, n, *bounds)
        self.future_encoder = MLP(FUTURE_STEPS * FUTURE_FEATURES, d, h, n)
        self.decoder = MLP(3 * d + self.latent_size, FUTURE_STEPS * 2,
                           config.decoder_hidden or h, config.decoder_layers or n)

    @property
    def latent_size(self) -> int:
        """Size of the decoder's latent input: D, or D + K ([z, one-hot(c)]) for the mixture."""
        extra = self.config.components if self.is_mixture else 0
        return self.config.latent_dim + extra

    def part_sizes(self) -> dict[str, int]:
        """Parameters per part (the scene encoder split into its four pieces)."""
        enc = self.scene_encoder
        parts: dict[str, nn.Module] = {
            "agent_encoder": enc.agent_encoder, "map_encoder": enc.map_encoder,
            "social_mcg": enc.social, "map_mcg": enc.map_interaction,
            "prior_encoder": self.prior_encoder,
            "posterior_encoder": nn.ModuleList([self.future_encoder, self.posterior_encoder]),
            "decoder": self.decoder,
        }
        return {name: sum(p.numel() for p in m.parameters()) for name, m in parts.items()}

    # -- encoders -------------------------------------------------------------------------
    def encode(self, batch: TorchSampleBatch) -> SceneEncoding:
        """Encode the scenes of a batch once (everything the samples share)."""
        return self.scene_encoder(scene_inputs(batch, self.config))

    def prior(self, encoding: SceneEncoding) -> LatentDist:
        """Inferred prior q_phi1(z | x): mu, logvar (B, D), or a GaussianMixture."""
        out: LatentDist = self.prior_encoder(encoding.features)
        return out

    def posterior(self, encoding: SceneEncoding, batch: TorchSampleBatch) -> LatentDist:
        """Posterior q_phi2(z | x, y) from the predicted agent's future (the prior's form)."""
        future, valid = row_future(batch, PREDICTED_ROW)
        encoded = self.future_encoder(future_features(future, valid, self.config))
        return self.posterior_encoder(torch.cat([encoding.features, encoded], dim=-1))

    # -- decoder --------------------------------------------------------------------------
    def decode(self, encoding: SceneEncoding, z: Tensor) -> Tensor:
        """Decode latent samples.

        Args:
            encoding: the scenes (batch B).
            z: (B, S, D) latent samples.

        Returns:
            (B, S, 80, 2) future positions of the predicted agent, frame metres.
        """
        batch, n_samples, size = z.shape
        if size != self.latent_size:
            raise ValueError(f"decode: latents of size {size}, this CVAE takes "
                             f"{self.latent_size}")
        features = encoding.features.unsqueeze(1).expand(batch, n_samples, -1)
        out = self.decoder(torch.cat([features, z.to(features.dtype)], dim=-1))
        out = out.view(batch, n_samples, FUTURE_STEPS, 2)
        mode = DecoderOutput(self.config.decoder_output)
        if mode is DecoderOutput.POSITION:
            return out * self.config.position_scale_m
        elif mode is DecoderOutput.ACCELERATION:
            # Twice-integrated accelerations from the current state (semi-implicit Euler):
            # v_t = v_0 + dt sum_{j<=t} a_j, p_t = p_0 + dt sum_{j<=t} v_j.
            accel = out * self.config.accel_scale_mps2
            vel = encoding.current_vel_mps[:, None, None, :] + DT_S * torch.cumsum(accel, 2)
            return encoding.current_pos_m[:, None, None, :] + DT_S * torch.cumsum(vel, 2)
        else:  # pragma: no cover - exhaustive
            raise ValueError(f"model.decoder_output: unknown mode {mode!r}")

    # -- training objective ---------------------------------------------------------------
    def elbo_loss(
        self,
        batch: TorchSampleBatch,
        kl_weight: float,
        free_bits: float,
        generator: torch.Generator | None = None,
        log_noise_m: Tensor | None = None,
        energy_weight: float = 0.0,
        energy_samples: int = 8,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Negative ELBO with the KL to the inferred prior (paper eq. 2) and free bits.

        KL per latent dimension averaged over the batch and clamped below at ``free_bits``.
        Reconstruction, two forms (docs/womd.md, "The CVAE's reconstruction term"):

        - ``log_noise_m`` None (the reference's form): squared error (m^2, x and y summed) of
          the predicted agent's valid future steps, averaged over its valid steps, then over
          the batch; loss = recon + kl_weight * KL. As a likelihood this is a Gaussian of
          about 6.3 m standard deviation per coordinate, so the KL dominates and the latent
          carries little of the future.
        - ``log_noise_m`` a learned scalar log sigma (metres): the Gaussian negative
          log-likelihood sum_t [|err_t|^2 / (2 sigma^2) + 2 log sigma] over the valid steps
          (a calibrated decoder: sigma settles at the residual's own scale), plus
          kl_weight * KL, the whole divided by the 80 future steps to keep the loss's scale.

        Scenes with no valid future step contribute no reconstruction term.

        Prior-sample term (``energy_weight`` > 0): ``energy_weight`` times the energy score
        (``models.latent.energy.masked_energy_score``, metres, over the valid steps) of
        ``energy_samples`` reparameterised draws from the inferred prior, decoded, against
        the recorded future, averaged over the batch. The energy score is a strictly proper
        scoring rule, so this term is minimised by the true conditional distribution: it
        trains the prior and the decoder on what a forecast actually samples, which the
        ELBO does not (its reconstruction sees posterior samples only). A mixture draws
        ``energy_samples`` per component, weighted so that the score is exact in the
        component (``mixture_energy_weights``). With weight 0 nothing is drawn and the loss
        is the ELBO's, bit for bit.

        Args:
            batch: loader batch on the model's device.
            kl_weight: weight of the KL term.
            free_bits: nats per latent dimension left unpenalised.
            generator: seeds the posterior sample.
            log_noise_m: learned log noise scale, or None for the reference's form.
            energy_weight: weight of the prior-sample energy score (0: the paper's loss).
            energy_samples: prior draws per scene (per component for a mixture), >= 2.

        Returns:
            The scalar loss and detached scalars ``recon_m2``, ``kl``, ``ade_m`` (and
            ``noise_m`` with a learned noise, ``energy_m`` with the prior-sample term).
        """
        encoding = self.encode(batch)
        prior = self.prior(encoding)
        post = self.posterior(encoding, batch)
        future, valid = row_future(batch, PREDICTED_ROW)
        w = valid.float()
        count = w.sum(-1).clamp(min=1.0)
        if isinstance(post, GaussianMixture) and isinstance(prior, GaussianMixture):
            # Exact in the component: one posterior sample per component, weighted by
            # q(c | x, y); the KL of the joint (c, z) is exact (models.latent.mixture).
            z, weights = draw_per_component(post, 1, generator)
            pred = self.decode(encoding, z).float()  # (B, K, 80, 2)
            sq_k = ((pred - future.unsqueeze(1)) ** 2).sum(-1)  # (B, K, 80)
            wk = weights.float()
            sq = (wk.unsqueeze(-1) * sq_k).sum(1)
            ade = (wk * (((sq_k + 1e-12).sqrt() * w.unsqueeze(1)).sum(-1) / count[:, None])
                   ).sum(-1)
            kl_cat, kl_dim = kl_joint(post, prior)
            kl_free = (torch.clamp(kl_dim.mean(0), min=free_bits).sum()
                       + torch.clamp(kl_cat.mean(), min=free_bits))
            kl_total = kl_cat + kl_dim.sum(-1)
        else:
            assert not isinstance(post, GaussianMixture) and not isinstance(
                prior, GaussianMixture)
            mu_q, logvar_q = post
            prior_mu, prior_logvar = prior
            z = sample_diag_gaussian(mu_q, logvar_q, 1, generator)
            pred = self.decode(encoding, z)[:, 0].float()
            sq = ((pred - future) ** 2).sum(-1)
            ade = ((sq + 1e-12).sqrt() * w).sum(-1) / count
            kl_dim = kl_diag_gaussians(mu_q.float(), logvar_q.float(), prior_mu.float(),
                                       prior_logvar.float())
            kl_free = torch.clamp(kl_dim.mean(0), min=free_bits).sum()
            kl_total = kl_dim.sum(-1)
        recon = (sq * w).sum(-1) / count
        parts = {"recon_m2": recon.mean().detach(), "kl": kl_total.mean().detach(),
                 "ade_m": ade.mean().detach()}
        if log_noise_m is None:
            loss = recon.mean() + kl_weight * kl_free
        else:
            log_sigma = log_noise_m.float()
            nll = ((sq * w).sum(-1) * (0.5 * torch.exp(-2.0 * log_sigma))
                   + 2.0 * log_sigma * w.sum(-1))
            loss = (nll.mean() + kl_weight * kl_free) / FUTURE_STEPS
            parts["noise_m"] = log_sigma.detach().exp()
        if energy_weight > 0.0:
            score = self.prior_energy_score(encoding, prior, future, valid, energy_samples,
                                            generator)
            loss = loss + energy_weight * score.mean()
            parts["energy_m"] = score.mean().detach()
        return loss, parts

    def prior_energy_score(self, encoding: SceneEncoding, prior: LatentDist, future: Tensor,
                           valid: Tensor, n_samples: int,
                           generator: torch.Generator | None = None) -> Tensor:
        """(B,) energy score of decoded prior draws against the future, differentiable.

        ``n_samples`` reparameterised draws (per component, weighted exactly in the
        component, for a mixture); see :meth:`elbo_loss`.
        """
        if isinstance(prior, GaussianMixture):
            z, _ = draw_per_component(prior, n_samples, generator)
            obs_w, pair_w = mixture_energy_weights(prior.weights(), n_samples)
            pred = self.decode(encoding, z).float()
            return masked_energy_score(pred, future.float(), valid, pair_w, obs_w)
        z = sample_diag_gaussian(prior[0], prior[1], n_samples, generator)
        pred = self.decode(encoding, z).float()
        return masked_energy_score(pred, future.float(), valid)
