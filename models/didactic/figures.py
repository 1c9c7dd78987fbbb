"""Figures of the didactic experiment (paper fig. 3, supplement risk-vs-samples and latent).

Each function computes its data with the frozen models, draws one PNG with matplotlib's Agg
backend, writes it atomically and returns a dict of the plotted numbers (saved as JSON by
the CLI beside the PNG so the docs can quote them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from models.cost import TTCCostConfig
from models.didactic.adapter import sorted_unbiased_costs
from models.didactic.biased_encoder import BiasedEncoder
from models.didactic.cvae import DidacticCVAE
from models.didactic.data import TrajectoryData
from models.didactic.scene_cost import forecast_costs
from models.latent.mixture import sample_latent
from models.risk import cvar, cvar_from_sorted
from rapio.atomic import atomic_path


def _save(fig: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        # the temporary's name ends in .tmp: name the format
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _scene(scene: str, n: int, seed: int, config: Any = None) -> TrajectoryData:
    from sim.scenes import EvalScene, scene_episodes

    return scene_episodes(EvalScene(scene), n, seed, config)


@torch.no_grad()
def plot_travel_histogram(
    cvae: DidacticCVAE, biaser: BiasedEncoder, out_png: Path, cost_config: TTCCostConfig,
    scene: str = "safer-slow", sigma: float = 0.95, n_samples: int = 4000, seed: int = 0,
) -> dict[str, Any]:
    """Travel-distance histograms coloured by the mean TTC cost of each bin.

    Ground truth: ``n_samples`` simulated episodes of the scene. Predictions: ``n_samples``
    unbiased and biased (``sigma``) forecasts conditioned on the first episode's past and
    the robot's reference trajectory. Travel distance = |final position - first observed
    position| (5 s of walking).
    """
    plt = _pyplot()
    from matplotlib import cm, colors

    episodes = _scene(scene, n_samples, seed)
    g = torch.Generator().manual_seed(seed)
    one = slice(0, 1)
    context = cvae.encode_context(episodes.agent_past[one])
    biased_dist = biaser(context, torch.tensor([sigma]), episodes.robot_future[one])
    predictions = {
        "ground truth": episodes.agent_future.unsqueeze(0),  # (1, N, T, 2), pasts differ
        "unbiased CVAE": cvae.sample_prior(context, n_samples, g),
        f"RAP sigma={sigma:g}": cvae.decode(context, sample_latent(biased_dist, n_samples, g)),
    }
    start = episodes.agent_past[:, 0]
    results: dict[str, Any] = {"scene": scene, "sigma": sigma, "n": n_samples, "panels": {}}
    edges = torch.linspace(3.0, 11.0, 33)
    panels = []
    for label, futures in predictions.items():
        if label == "ground truth":
            travel = torch.linalg.vector_norm(futures[0, :, -1] - start, dim=-1)
            costs = forecast_costs(episodes.agent_past, futures[0].unsqueeze(1),
                                   episodes.robot_past, episodes.robot_future, cost_config)[:, 0]
        else:
            travel = torch.linalg.vector_norm(futures[0, :, -1] - start[0], dim=-1)
            costs = forecast_costs(episodes.agent_past[one], futures, episodes.robot_past[one],
                                   episodes.robot_future[one], cost_config)[0]
        idx = torch.bucketize(travel, edges).clamp(1, len(edges) - 1) - 1
        counts = torch.bincount(idx, minlength=len(edges) - 1).double()
        sums = torch.bincount(idx, weights=costs.double(), minlength=len(edges) - 1)
        mean_cost = torch.where(counts > 0, sums / counts.clamp(min=1), torch.zeros_like(sums))
        panels.append((label, counts / counts.sum(), mean_cost, costs, travel))
        results["panels"][label] = {"mean_cost": float(costs.mean()),
                                    "mean_travel_m": float(travel.mean())}
    vmax = max(float(p[2].max()) for p in panels)
    norm = colors.Normalize(vmin=0.0, vmax=max(vmax, 1e-6))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharey=True)
    for ax, (label, density, mean_cost, costs, _) in zip(axes, panels, strict=True):
        ax.bar(edges[:-1].numpy(), density.numpy(), width=float(edges[1] - edges[0]),
               align="edge", color=cm.coolwarm(norm(mean_cost.numpy())), edgecolor="k",
               linewidth=0.3)
        ax.set_title(f"{label}\nmean TTC cost {float(costs.mean()):.2f}")
        ax.set_xlabel("travel distance in 5 s (m)")
    axes[0].set_ylabel("fraction of samples")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap="coolwarm"), ax=axes, label="mean TTC cost")
    fig.suptitle(f"Pedestrian travel distance, scene '{scene}'", y=1.04)
    _save(fig, out_png)
    plt.close(fig)
    return results


@torch.no_grad()
def plot_risk_vs_samples(
    cvae: DidacticCVAE, biaser: BiasedEncoder, data: TrajectoryData, out_png: Path,
    cost_config: TTCCostConfig, sigmas: tuple[float, ...] = (0.8, 0.95, 1.0),
    max_samples: int = 256, reference_samples: int = 4096, seed: int = 0,
) -> dict[str, Any]:
    """Risk-estimation error vs number of samples, mean with 5%/95% quantile bands.

    Reference: CVaR of ``reference_samples`` unbiased samples per scene. "biased": mean cost
    of the first n of ``max_samples`` RAP samples; "inference": Monte-Carlo CVaR of the
    first n of ``max_samples`` unbiased samples. n = 1, 2, 4, ..., max_samples.
    """
    plt = _pyplot()
    g = torch.Generator().manual_seed(seed)
    reference = sorted_unbiased_costs(cvae, data, reference_samples, cost_config, g,
                                      progress=False)
    unbiased = sorted_unbiased_costs(cvae, data, max_samples, cost_config, g, progress=False,
                                     batch_size=64)
    # The sorted order is irrelevant for the first-n estimators only if it is random: undo it.
    perm = torch.argsort(torch.rand(unbiased.shape, generator=g), dim=-1)
    unbiased = torch.gather(unbiased, -1, perm)
    counts = [2**k for k in range(max_samples.bit_length()) if 2**k <= max_samples]
    results: dict[str, Any] = {"n_scenes": len(data), "counts": counts,
                               "reference_samples": reference_samples, "sigmas": {}}
    fig, axes = plt.subplots(1, len(sigmas), figsize=(4.3 * len(sigmas), 3.6), sharey=True)
    for ax, sigma in zip(axes, sigmas, strict=True):
        n = len(data)
        sigma_t = torch.full((n,), float(sigma))
        ref = cvar_from_sorted(reference, sigma_t)
        biased_costs = []
        for start in range(0, n, 64):
            sl = slice(start, start + 64)
            context = cvae.encode_context(data.agent_past[sl])
            biased_dist = biaser(context, sigma_t[sl], data.robot_future[sl])
            futures = cvae.decode(context, sample_latent(biased_dist, max_samples, g))
            biased_costs.append(forecast_costs(data.agent_past[sl], futures,
                                               data.robot_past[sl], data.robot_future[sl],
                                               cost_config))
        biased = torch.cat(biased_costs)
        curves: dict[str, dict[str, list[float]]] = {}
        estimates = {
            "biased (RAP)": [biased[:, :k].mean(-1) for k in counts],
            "inference (MC CVaR)": [cvar(unbiased[:, :k], sigma_t) for k in counts],
        }
        for label, values in estimates.items():
            errors = torch.stack([v - ref for v in values])  # (len(counts), n)
            q = torch.quantile(errors, torch.tensor([0.05, 0.95]), dim=-1)
            curves[label] = {"mean": errors.mean(-1).tolist(), "q05": q[0].tolist(),
                             "q95": q[1].tolist()}
            ax.plot(counts, curves[label]["mean"], marker="o", ms=3, label=label)
            ax.fill_between(counts, curves[label]["q05"], curves[label]["q95"], alpha=0.2)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("number of samples")
        ax.set_title(f"sigma = {sigma:g}")
        results["sigmas"][f"{sigma:g}"] = curves
    axes[0].set_ylabel("risk estimation error")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Risk estimation error ({len(data)} validation scenes, reference: CVaR of "
                 f"{reference_samples} unbiased samples; bands 5%-95%)", y=1.03, fontsize=10)
    _save(fig, out_png)
    plt.close(fig)
    return results


@torch.no_grad()
def plot_latent(
    cvae: DidacticCVAE, biaser: BiasedEncoder, out_png: Path, cost_config: TTCCostConfig,
    scene: str = "safer-slow", sigmas: tuple[float, ...] = (0.0, 0.3, 0.5, 0.8, 0.95, 1.0),
    grid: int = 120, seed: int = 0,
) -> dict[str, Any]:
    """Cost of the decoded forecast over the 2-D latent plane, with biased distributions.

    The plane is centred on the inferred prior of the scene's first episode (+-4 prior
    std); ellipses are one standard deviation of the prior and of the biased encoder at
    each sigma (radii sqrt(diag Sigma)).
    """
    plt = _pyplot()
    from matplotlib.patches import Ellipse

    if cvae.config.latent_dim != 2:
        raise ValueError(f"latent map needs latent_dim 2, got {cvae.config.latent_dim}")
    if cvae.is_mixture:
        raise ValueError("latent map: drawn for the Gaussian latent only, this CVAE has a "
                         "mixture latent")
    episodes = _scene(scene, 1, seed)
    context = cvae.encode_context(episodes.agent_past)
    mu, std = context.prior_mu[0], torch.exp(0.5 * context.prior_logvar[0])
    biased = [biaser(context, torch.tensor([s]), episodes.robot_future) for s in sigmas]
    lo = torch.minimum(mu - 4 * std, torch.stack([b[0][0] - 2 * torch.exp(0.5 * b[1][0])
                                                  for b in biased]).min(0).values)
    hi = torch.maximum(mu + 4 * std, torch.stack([b[0][0] + 2 * torch.exp(0.5 * b[1][0])
                                                  for b in biased]).max(0).values)
    xs, ys = torch.linspace(float(lo[0]), float(hi[0]), grid), torch.linspace(float(lo[1]),
                                                                             float(hi[1]), grid)
    zz = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).reshape(1, -1, 2)
    futures = cvae.decode(context, zz)
    costs = forecast_costs(episodes.agent_past, futures, episodes.robot_past,
                           episodes.robot_future, cost_config).reshape(grid, grid)
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    image = ax.imshow(costs.numpy(), origin="lower", cmap="coolwarm", aspect="auto",
                      extent=(float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1])))
    fig.colorbar(image, ax=ax, label="TTC cost of the decoded forecast")
    ax.add_patch(Ellipse((float(mu[0]), float(mu[1])), 2 * float(std[0]), 2 * float(std[1]),
                         fill=False, color="k", lw=2.5, ls="--", zorder=5,
                         label="inferred prior" + (" (= biased at sigma 0)"
                                                   if biaser.residual and biaser.sigma_gate
                                                   else "")))
    results: dict[str, Any] = {"scene": scene, "prior_mu": mu.tolist(),
                               "prior_std": std.tolist(), "biased": {}}
    # Green (sigma = 0) to purple (sigma = 1), as in the paper's figure.
    green, purple = torch.tensor([0.1, 0.6, 0.1]), torch.tensor([0.5, 0.0, 0.6])
    palette = [tuple((green + (purple - green) * t).tolist())
               for t in torch.linspace(0.0, 1.0, len(sigmas))]
    for (mu_b, logvar_b), sigma, color in zip(biased, sigmas, palette, strict=True):
        s = torch.exp(0.5 * logvar_b[0])
        ax.add_patch(Ellipse((float(mu_b[0, 0]), float(mu_b[0, 1])), 2 * float(s[0]),
                             2 * float(s[1]), fill=False, color=color, lw=2,
                             label=f"biased sigma={sigma:g}"))
        ax.plot(float(mu_b[0, 0]), float(mu_b[0, 1]), "o", color=color, ms=4)
        results["biased"][f"{sigma:g}"] = {"mu": mu_b[0].tolist(), "std": s.tolist()}
    ax.set_xlabel("z1")
    ax.set_ylabel("z2")
    ax.set_title(f"Latent space, scene '{scene}'")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.25, 1.0))
    _save(fig, out_png)
    plt.close(fig)
    return results


def first_scenes(data: TrajectoryData, n: int) -> TrajectoryData:
    """Return the first ``n`` scenes (figures use a validation subset)."""
    from models.didactic.data import head

    return head(data, n)

