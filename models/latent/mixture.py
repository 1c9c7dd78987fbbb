"""A latent that can represent discrete decisions: a categorical c with a Gaussian z | c.

The latent of the mixture models is the pair (c, z): c in {0..K-1} with weights pi (from
logits), z | c ~ N(mu_c, diag exp(logvar_c)). Its z-marginal is a K-component Gaussian
mixture; the decoder sees [z, one-hot(c)] (a tensor of size D + K, the "latent input"), so a
component can stand for one discrete outcome (yield or go) and z for the variation within it.
The inferred prior, the posterior and the biased encoder are all of this form
(docs/design.md, "The latent").

KL: between two such distributions the KL of the joint (c, z) is exact,

    KL(q(c, z) || p(c, z)) = KL(q_c || p_c) + sum_c q_c KL(q(z | c) || p(z | c)),

and by the chain rule it is an upper bound of the KL between the z-marginals (which has no
closed form). :func:`kl_joint` returns it split into the categorical part and the
continuous part per latent dimension (for free bits).

Expectations over components: :func:`draw_per_component` draws ``n`` latents from every
component and weights each by pi_c / n, so a weighted mean of any function of the latents is
exact in c (a sum over components) and Monte-Carlo in z only, with gradients to the weights
exact too. Ancestral samples (:func:`draw_mixture`, c ~ pi then z | c) are what a forecast
returns: equally weighted, so a plain sample mean estimates the same expectation.

Random numbers: a single ``torch.Generator`` (CPU by default) or one generator per row
(:data:`Generators`), so that a row's draws do not depend on which rows share its batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from models.latent.gaussian import LatentSampling, kl_diag_gaussians

Generators = torch.Generator | Sequence[torch.Generator] | None
"""One generator for the whole batch, one per batch row, or None (torch's default)."""


class LatentKind:
    """Names of the latent forms (``model.latent`` of the presets)."""

    GAUSSIAN = "gaussian"
    MIXTURE = "mixture"


LATENT_KINDS: tuple[str, ...] = (LatentKind.GAUSSIAN, LatentKind.MIXTURE)


def check_components(kind: str, components: object, field: str) -> None:
    """Validate a (latent kind, number of components) pair of a config.

    Raises:
        ValueError: naming ``field``: an unknown kind, K not an integer >= 1, or K != 1 for
            the Gaussian.
    """
    prefix = field.rsplit(".", 1)[0]
    if kind not in LATENT_KINDS:
        raise ValueError(f"{prefix}.latent must be one of {list(LATENT_KINDS)}, got {kind!r}")
    if isinstance(components, bool) or not isinstance(components, int) or components < 1:
        raise ValueError(f"{field} must be an integer >= 1, got {components!r}")
    if kind == LatentKind.GAUSSIAN and components != 1:
        raise ValueError(f"{field} must be 1 with {prefix}.latent 'gaussian' (the paper's "
                         f"single Gaussian), got {components!r}; use 'mixture'")


def _at_least_float(t: Tensor) -> Tensor:
    return t if t.dtype == torch.float64 else t.float()


@dataclass
class GaussianMixture:
    """B categorical-Gaussian latents.

    Attributes:
        logits: (B, K) unnormalised log-weights of the components.
        mu: (B, K, D) component means.
        logvar: (B, K, D) component log-variances.
    """

    logits: Tensor
    mu: Tensor
    logvar: Tensor

    @property
    def components(self) -> int:
        """K."""
        return int(self.logits.shape[-1])

    @property
    def dim(self) -> int:
        """D, the continuous part's size."""
        return int(self.mu.shape[-1])

    def log_weights(self) -> Tensor:
        """(B, K) log pi (float32, or float64 for float64 logits)."""
        return torch.log_softmax(_at_least_float(self.logits), dim=-1)

    def weights(self) -> Tensor:
        """(B, K) pi."""
        return torch.softmax(_at_least_float(self.logits), dim=-1)

    def float(self) -> GaussianMixture:
        """Return the same in float32 (for losses computed outside an autocast region)."""
        return GaussianMixture(self.logits.float(), self.mu.float(), self.logvar.float())


def split_head(out: Tensor, components: int, dim: int, min_logvar: float, max_logvar: float
               ) -> GaussianMixture:
    """Read a network output (B, K + 2 K D) as a mixture: logits, then K means, K log-vars."""
    logits = out[..., :components]
    rest = out[..., components:].reshape(*out.shape[:-1], components, 2, dim)
    return GaussianMixture(logits, rest[..., 0, :],
                           torch.clamp(rest[..., 1, :], min_logvar, max_logvar))


def head_size(components: int, dim: int) -> int:
    """Output size of a network that :func:`split_head` reads."""
    return components + 2 * components * dim


def kl_joint(q: GaussianMixture, p: GaussianMixture) -> tuple[Tensor, Tensor]:
    """Exact KL of the joint (c, z), split into its two parts.

    Returns:
        kl_cat (B,): KL(q_c || p_c); kl_cont (B, D): sum_c q_c KL(q(z_d | c) || p(z_d | c))
        per dimension d. Their total, ``kl_cat + kl_cont.sum(-1)``, is KL(q(c, z) || p(c, z)),
        an upper bound of the KL between the z-marginals.
    """
    log_q, log_p = q.log_weights(), p.log_weights()
    w = log_q.exp()
    kl_cat = (w * (log_q - log_p)).sum(-1)
    per = kl_diag_gaussians(_at_least_float(q.mu), _at_least_float(q.logvar),
                            _at_least_float(p.mu), _at_least_float(p.logvar))
    return kl_cat, (w.unsqueeze(-1) * per).sum(-2)


def kl_joint_total(q: GaussianMixture, p: GaussianMixture) -> Tensor:
    """(B,) KL(q(c, z) || p(c, z)) (see :func:`kl_joint`)."""
    kl_cat, kl_cont = kl_joint(q, p)
    return kl_cat + kl_cont.sum(-1)


def log_density(mix: GaussianMixture, z: Tensor) -> Tensor:
    """Log of the z-marginal density, log sum_c pi_c N(z; mu_c, var_c).

    Args:
        mix: B mixtures.
        z: (B, S, D) points (the continuous part only).

    Returns:
        (B, S).
    """
    zf = _at_least_float(z).unsqueeze(-2)  # (B, S, 1, D)
    mu = _at_least_float(mix.mu).unsqueeze(1)  # (B, 1, K, D)
    logvar = _at_least_float(mix.logvar).unsqueeze(1)
    comp = -0.5 * (((zf - mu) ** 2) * torch.exp(-logvar) + logvar
                   + math.log(2 * math.pi)).sum(-1)  # (B, S, K)
    return torch.logsumexp(mix.log_weights().unsqueeze(1) + comp, dim=-1)


def latent_input(z: Tensor, component: Tensor, components: int) -> Tensor:
    """Build the decoder's latent input [z, one-hot(c)]: z (B, S, D), c (B, S) -> (B, S, D + K)."""
    onehot = torch.nn.functional.one_hot(component.long(), components).to(z.dtype)
    return torch.cat([z, onehot], dim=-1)


def _rows(generator: Generators, batch: int) -> list[torch.Generator | None] | None:
    if generator is None or isinstance(generator, torch.Generator):
        return None
    gens = list(generator)
    if len(gens) != batch:
        raise ValueError(f"generators: one per batch row expected ({batch}), got {len(gens)}")
    return gens  # type: ignore[return-value]


def _device(generator: Generators, fallback: torch.device) -> torch.device:
    if isinstance(generator, torch.Generator):
        return generator.device
    if generator is not None:
        gens = list(generator)
        if gens:
            return gens[0].device
    return fallback


def randn(shape: tuple[int, ...], generator: Generators, dtype: torch.dtype,
          device: torch.device) -> Tensor:
    """Draw standard normals of ``shape`` (B, ...): one generator, or row b from generator b."""
    rows = _rows(generator, shape[0])
    gen_device = _device(generator, device)
    if rows is None:
        single = generator if isinstance(generator, torch.Generator) else None
        out = torch.randn(shape, generator=single, dtype=dtype, device=gen_device)
    else:
        out = torch.stack([torch.randn(shape[1:], generator=g, dtype=dtype, device=gen_device)
                           for g in rows]) if rows else torch.zeros(shape, dtype=dtype)
    return out.to(device)


def rand(shape: tuple[int, ...], generator: Generators, dtype: torch.dtype,
         device: torch.device) -> Tensor:
    """Uniforms in [0, 1) of ``shape`` (B, ...), drawn like :func:`randn`."""
    rows = _rows(generator, shape[0])
    gen_device = _device(generator, device)
    if rows is None:
        single = generator if isinstance(generator, torch.Generator) else None
        out = torch.rand(shape, generator=single, dtype=dtype, device=gen_device)
    else:
        out = torch.stack([torch.rand(shape[1:], generator=g, dtype=dtype, device=gen_device)
                           for g in rows]) if rows else torch.zeros(shape, dtype=dtype)
    return out.to(device)


def _sobol_uniforms(batch: int, n: int, dim: int, generator: Generators,
                    device: torch.device) -> Tensor:
    """(batch, n, dim) randomised Sobol points (one scrambled set, a random shift per row)."""
    seed_gen = generator if isinstance(generator, torch.Generator) else None
    rows = _rows(generator, batch)
    first = rows[0] if rows else seed_gen
    seed = int(torch.randint(0, 2**31 - 1, (1,), generator=first,
                             device=_device(generator, device)))
    points = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed).draw(n)
    shift = rand((batch, 1, dim), generator, torch.float32, points.device)
    return torch.remainder(points.unsqueeze(0) + shift, 1.0).clamp(1e-6, 1 - 1e-6)


def _normal_icdf(u: Tensor) -> Tensor:
    return math.sqrt(2.0) * torch.erfinv(2.0 * u - 1.0)


def _noise_dtype(t: Tensor) -> torch.dtype:
    return t.dtype if t.dtype in (torch.float32, torch.float64) else torch.float32


def draw_mixture(mix: GaussianMixture, n_samples: int, generator: Generators = None,
                 sampling: LatentSampling = LatentSampling.IID) -> Tensor:
    """Ancestral samples: c ~ pi, z ~ N(mu_c, var_c); returns the latent input (B, S, D + K).

    The component is chosen by inverse CDF from a uniform (the first coordinate of a
    randomised Sobol point with RQMC), z by reparameterisation (differentiable in mu and
    logvar, not in the weights). Every sample is marginally a draw of the mixture.
    """
    b, k, d = mix.mu.shape
    dtype, device = _noise_dtype(mix.mu), mix.mu.device
    if LatentSampling(sampling) is LatentSampling.RQMC:
        u = _sobol_uniforms(b, n_samples, d + 1, generator, device).to(device=device,
                                                                        dtype=dtype)
        u_c, eps = u[..., 0], _normal_icdf(u[..., 1:])
    else:
        u_c = rand((b, n_samples), generator, dtype, device)
        eps = randn((b, n_samples, d), generator, dtype, device)
    cdf = torch.cumsum(mix.weights().to(dtype), dim=-1)
    cdf = cdf / cdf[..., -1:]
    comp = torch.searchsorted(cdf.detach().contiguous(), u_c.contiguous(),
                              right=True).clamp(max=k - 1)
    idx = comp.unsqueeze(-1).expand(b, n_samples, d)
    mu = torch.gather(mix.mu, 1, idx)
    std = torch.gather(torch.exp(0.5 * mix.logvar), 1, idx)
    return latent_input(mu + std * eps.to(mu.dtype), comp, k)


def draw_per_component(mix: GaussianMixture, n_per_component: int,
                       generator: Generators = None,
                       sampling: LatentSampling = LatentSampling.IID) -> tuple[Tensor, Tensor]:
    """``n`` latents from every component, each weighted pi_c / n (the exact sum over c).

    Returns:
        latent inputs (B, K n, D + K), component-major, and weights (B, K n) summing to 1 per
        row, differentiable in the logits; the latents are differentiable in mu and logvar.
    """
    b, k, d = mix.mu.shape
    n = n_per_component
    dtype, device = _noise_dtype(mix.mu), mix.mu.device
    if LatentSampling(sampling) is LatentSampling.RQMC:
        u = _sobol_uniforms(b * k, n, d, None if generator is None else (
            generator if isinstance(generator, torch.Generator)
            else [g for g in generator for _ in range(k)]), device)
        eps = _normal_icdf(u).to(device=device, dtype=dtype).view(b, k, n, d)
    else:
        eps = randn((b, k, n, d), generator, dtype, device)
    z = mix.mu.unsqueeze(2) + torch.exp(0.5 * mix.logvar).unsqueeze(2) * eps.to(mix.mu.dtype)
    comp = torch.arange(k, device=device).view(1, k, 1).expand(b, k, n)
    latents = latent_input(z.reshape(b, k * n, d), comp.reshape(b, k * n), k)
    weights = (mix.weights() / n).unsqueeze(-1).expand(b, k, n).reshape(b, k * n)
    return latents, weights


def shift_mixture(prior: GaussianMixture, delta: GaussianMixture, gate: Tensor,
                  min_logvar: float, max_logvar: float) -> GaussianMixture:
    """Return the biased mixture: prior + gate x delta in logits, means and log-variances.

    A change of the logits moves weight between components, a change of the means shifts
    them. ``gate`` (B,) is sigma in the risk-biased encoders, so sigma = 0 gives the prior.
    """
    g = gate.to(delta.mu.dtype)
    return GaussianMixture(prior.logits + g[:, None] * delta.logits,
                           prior.mu + g[:, None, None] * delta.mu,
                           torch.clamp(prior.logvar + g[:, None, None] * delta.logvar,
                                       min_logvar, max_logvar))


LatentDist = tuple[Tensor, Tensor] | GaussianMixture
"""A diagonal Gaussian (mu, logvar), each (B, D), or a :class:`GaussianMixture`."""


def draw(dist: LatentDist, n_samples: int, generator: Generators = None,
         sampling: LatentSampling = LatentSampling.IID) -> Tensor:
    """Equally weighted samples (B, S, latent input) of either latent form.

    The Gaussian with one generator (or none) takes :func:`models.latent.gaussian.draw_latents`
    unchanged (the paper presets' numbers stay as they were); with one generator per row,
    row b's noise comes from generator b (i.i.d. only).
    """
    if isinstance(dist, GaussianMixture):
        return draw_mixture(dist, n_samples, generator, sampling)
    mu, logvar = dist
    if generator is None or isinstance(generator, torch.Generator):
        from models.latent.gaussian import draw_latents

        return draw_latents(mu, logvar, n_samples, generator, sampling)
    if LatentSampling(sampling) is not LatentSampling.IID:
        raise ValueError("one generator per row is supported for i.i.d. sampling only")
    eps = randn((mu.shape[0], n_samples, mu.shape[-1]), generator, _noise_dtype(mu), mu.device)
    return mu.unsqueeze(1) + torch.exp(0.5 * logvar).unsqueeze(1) * eps


def draw_weighted(dist: LatentDist, n_samples: int, generator: Generators = None,
                  sampling: LatentSampling = LatentSampling.IID
                  ) -> tuple[Tensor, Tensor | None]:
    """Latents and their weights for an expectation: None (equal) for the Gaussian.

    The mixture draws ``ceil(n_samples / K)`` latents per component
    (:func:`draw_per_component`), so that the weighted mean is exact in the component.
    """
    if isinstance(dist, GaussianMixture):
        return draw_per_component(dist, max(1, -(-n_samples // dist.components)), generator,
                                  sampling)
    return draw(dist, n_samples, generator, sampling), None


def kl_latent(q: LatentDist, p: LatentDist) -> Tensor:
    """(B,) KL(q || p): closed form for Gaussians, the exact joint KL for mixtures."""
    if isinstance(q, GaussianMixture) and isinstance(p, GaussianMixture):
        return kl_joint_total(q, p)
    if isinstance(q, GaussianMixture) or isinstance(p, GaussianMixture):
        raise TypeError("kl_latent: both distributions must be of the same latent form")
    return kl_diag_gaussians(q[0].float(), q[1].float(), p[0].float(), p[1].float()).sum(-1)


def weighted_mean(values: Tensor, weights: Tensor | None) -> Tensor:
    """(B, S) values -> (B,) their mean, weighted when weights are given."""
    return values.mean(-1) if weights is None else (values * weights.to(values.dtype)).sum(-1)


def moments(mix: GaussianMixture) -> tuple[Tensor, Tensor]:
    """Mean (B, D) and log of the total variance (B, D) of a mixture's z-marginal."""
    w = mix.weights().unsqueeze(-1)
    mu = _at_least_float(mix.mu)
    mean = (w * mu).sum(1)
    second = (w * (_at_least_float(mix.logvar).exp() + mu ** 2)).sum(1)
    return mean, torch.log((second - mean ** 2).clamp(min=1e-12))


def sample_latent(dist: LatentDist, n_samples: int,
                  generator: torch.Generator | None = None) -> Tensor:
    """i.i.d. latents of either form; the Gaussian exactly as ``sample_diag_gaussian`` draws."""
    if isinstance(dist, GaussianMixture):
        return draw_mixture(dist, n_samples, generator)
    from models.latent.gaussian import sample_diag_gaussian

    return sample_diag_gaussian(dist[0], dist[1], n_samples, generator)
