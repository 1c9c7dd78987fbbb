"""Cached, sorted unbiased costs: the reference risk of Algorithm 1 for any sigma, cheaply.

During biaser training the CVAE (theta, phi) is frozen and each training sample's robot
trajectory is fixed, so the K1 unbiased forecasts of a sample, and their TTC costs, do not
depend on psi or on sigma. We draw them once per sample, sort the costs, and keep them;
the reference CVaR at any sigma is then a gather and a suffix sum instead of K1 decoder
passes, K1 cost evaluations and a sort per step. What that changes against the reference:
each sample's K1 draw is fixed for the whole training instead of redrawn every epoch, so
the estimator noise of r does not average out across epochs (its finite-K1 bias, a slight
under-estimate of CVaR, is the same either way).
"""

from __future__ import annotations

import sys

import torch
from torch import Tensor
from tqdm import tqdm

from models.cost import TTCCostConfig
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TrajectoryData
from models.didactic.gaussian import sample_diag_gaussian, sample_diag_gaussian_rqmc
from models.didactic.scene_cost import forecast_costs
from models.risk import CVAR_MAX_EPS

_CUMSUM_TOL = 1e-6  # same tolerance as models.risk.cvar, so both pick the same VaR sample


def cvar_from_sorted(sorted_costs: Tensor, sigma: Tensor) -> Tensor:
    """Hong et al. CVaR of equally weighted samples already sorted ascending.

    Equal to ``models.risk.cvar(sorted_costs, sigma)`` (tested), without sorting:
    VaR = c_k with k = #{i : (i + 1) / N < sigma}, CVaR = VaR + sum_{i >= k}(c_i - VaR) /
    (N (1 - sigma)); sigma > 1 - eps gives the maximum.

    Args:
        sorted_costs: (B, N) costs sorted ascending along the last axis.
        sigma: (B,) risk levels in [0, 1].

    Returns:
        (B,) CVaR.
    """
    n = sorted_costs.shape[-1]
    cum_w = torch.arange(1, n + 1, dtype=sorted_costs.dtype) / n
    var_idx = (cum_w.unsqueeze(0) < (sigma.unsqueeze(-1) - _CUMSUM_TOL)).sum(-1)
    var_idx = var_idx.clamp(max=n - 1).unsqueeze(-1)
    suffix = torch.flip(torch.cumsum(torch.flip(sorted_costs, [-1]), -1), [-1])
    value_at_risk = torch.gather(sorted_costs, -1, var_idx).squeeze(-1)
    tail_sum = torch.gather(suffix, -1, var_idx).squeeze(-1)
    count = (n - var_idx.squeeze(-1)).to(sorted_costs.dtype)
    near_one = sigma > 1.0 - CVAR_MAX_EPS
    denom = torch.where(near_one, torch.ones_like(sigma), 1.0 - sigma)
    estimate = value_at_risk + (tail_sum - count * value_at_risk) / (n * denom)
    return torch.where(near_one, sorted_costs[:, -1], estimate)


@torch.no_grad()
def unbiased_sorted_costs(
    cvae: DidacticCVAE,
    data: TrajectoryData,
    n_samples: int,
    cost_config: TTCCostConfig,
    generator: torch.Generator,
    batch_size: int | None = None,
    progress: bool = True,
    desc: str = "unbiased costs",
    rqmc: bool = False,
) -> Tensor:
    """Draw ``n_samples`` unbiased forecasts per scene and return their sorted TTC costs.

    Args:
        cvae: the frozen CVAE.
        data: scenes (N of them).
        n_samples: K1.
        cost_config: TTC cost parameters.
        generator: seeds the latent draws.
        batch_size: scenes per chunk; None = about 8192 forecasts per chunk, which keeps
            the cost's intermediates in cache (measured 2x faster than 256 scenes x 512).
        progress: show a progress bar.
        desc: progress bar label.
        rqmc: draw the latents as randomised Sobol points (lower-variance CVaR estimate)
            instead of i.i.d. Gaussian samples.

    Returns:
        (N, n_samples) float32 costs, sorted ascending per scene.
    """
    cvae.eval()
    out = torch.empty((len(data), n_samples), dtype=torch.float32)
    if batch_size is None:
        batch_size = max(1, 8192 // n_samples)
    starts = range(0, len(data), batch_size)
    for start in tqdm(starts, desc=desc, disable=not progress, mininterval=2.0,
                      file=sys.stderr, leave=False):
        sl = slice(start, start + batch_size)
        context = cvae.encode_context(data.agent_past[sl])
        draw = sample_diag_gaussian_rqmc if rqmc else sample_diag_gaussian
        futures = cvae.decode(context, draw(context.prior_mu, context.prior_logvar,
                                            n_samples, generator))
        costs = forecast_costs(data.agent_past[sl], futures, data.robot_past[sl],
                               data.robot_future[sl], cost_config)
        out[sl] = torch.sort(costs, dim=-1).values
    return out
