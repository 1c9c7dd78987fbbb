"""Diagonal Gaussian helpers shared by every CVAE and biased encoder (paper section 4).

Samplers draw their noise with the given ``torch.Generator`` (on the generator's device,
CPU by default) and move it to the device of ``mu``, so one seeded CPU generator gives the
same latents whatever device the model runs on. Noise is drawn in float32 (or float64 for
float64 means), also when ``mu`` comes out of a bf16 autocast region.
"""

from __future__ import annotations

import math
from enum import Enum

import torch
from torch import Tensor


class LatentSampling(str, Enum):
    """How latent samples are drawn: i.i.d. Gaussian (the paper) or randomised Sobol points."""

    IID = "iid"
    RQMC = "rqmc"


def _noise_dtype(mu: Tensor) -> torch.dtype:
    return mu.dtype if mu.dtype in (torch.float32, torch.float64) else torch.float32


def _noise_device(generator: torch.Generator | None, mu: Tensor) -> torch.device:
    return generator.device if generator is not None else mu.device


def kl_diag_gaussians(mu_q: Tensor, logvar_q: Tensor, mu_p: Tensor, logvar_p: Tensor) -> Tensor:
    """KL(N(mu_q, diag exp(logvar_q)) || N(mu_p, diag exp(logvar_p))) per dimension.

    Args:
        mu_q: (..., D) mean of the first distribution.
        logvar_q: (..., D) its log-variance.
        mu_p: (..., D) mean of the second distribution (broadcastable).
        logvar_p: (..., D) its log-variance.

    Returns:
        (..., D) closed-form KL per latent dimension (sum over the last axis for the total).
    """
    var_ratio = torch.exp(logvar_q - logvar_p)
    mean_term = (mu_q - mu_p) ** 2 * torch.exp(-logvar_p)
    return 0.5 * (var_ratio + mean_term - 1.0 - (logvar_q - logvar_p))


def sample_diag_gaussian(
    mu: Tensor, logvar: Tensor, n_samples: int, generator: torch.Generator | None = None
) -> Tensor:
    """Reparameterised samples z = mu + exp(logvar / 2) * eps.

    Args:
        mu: (B, D) means.
        logvar: (B, D) log-variances.
        n_samples: samples per row.
        generator: seeds eps.

    Returns:
        (B, n_samples, D), differentiable in mu and logvar.
    """
    eps = torch.randn((mu.shape[0], n_samples, mu.shape[-1]), generator=generator,
                      dtype=_noise_dtype(mu), device=_noise_device(generator, mu))
    eps = eps.to(mu.device)
    return mu.unsqueeze(1) + torch.exp(0.5 * logvar).unsqueeze(1) * eps


def sample_diag_gaussian_rqmc(
    mu: Tensor, logvar: Tensor, n_samples: int, generator: torch.Generator | None = None
) -> Tensor:
    """Randomised quasi-Monte-Carlo samples: a Sobol point set, shifted at random per row.

    Each row gets the first ``n_samples`` points of a scrambled Sobol sequence plus its own
    uniform random shift modulo 1 (Cranley-Patterson rotation), mapped through the Gaussian
    inverse CDF. Every sample is marginally N(mu, diag exp(logvar)), so the mean of a
    function over the samples stays unbiased, with a much lower variance than i.i.d. draws
    when the function is smooth in z (here: the TTC cost of the decoded forecast).

    Args:
        mu: (B, D) means.
        logvar: (B, D) log-variances.
        n_samples: samples per row.
        generator: seeds the scrambling and the shifts.

    Returns:
        (B, n_samples, D), differentiable in mu and logvar.
    """
    batch, dim = mu.shape
    device = _noise_device(generator, mu)
    seed = int(torch.randint(0, 2**31 - 1, (1,), generator=generator, device=device))
    points = torch.quasirandom.SobolEngine(dim, scramble=True, seed=seed).draw(n_samples)
    shift = torch.rand((batch, 1, dim), generator=generator, device=device)
    u = torch.remainder(points.to(device=device, dtype=_noise_dtype(mu)).unsqueeze(0) + shift,
                        1.0).clamp(1e-6, 1 - 1e-6)
    eps = (math.sqrt(2.0) * torch.erfinv(2.0 * u - 1.0)).to(mu.device)
    return mu.unsqueeze(1) + torch.exp(0.5 * logvar).unsqueeze(1) * eps


def draw_latents(mu: Tensor, logvar: Tensor, n_samples: int,
                 generator: torch.Generator | None, sampling: LatentSampling) -> Tensor:
    """Draw (B, n_samples, D) latents from N(mu, diag exp(logvar)) with the chosen sampler.

    Args:
        mu: (B, D) means.
        logvar: (B, D) log-variances.
        n_samples: samples per row.
        generator: seeds the noise.
        sampling: i.i.d. or randomised quasi-Monte-Carlo.
    """
    sampling = LatentSampling(sampling)
    if sampling is LatentSampling.IID:
        return sample_diag_gaussian(mu, logvar, n_samples, generator)
    elif sampling is LatentSampling.RQMC:
        return sample_diag_gaussian_rqmc(mu, logvar, n_samples, generator)
    else:
        raise ValueError(f"sampling: unknown latent sampling {sampling!r}")
