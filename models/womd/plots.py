"""Figures of the WOMD evaluation: the forecast scene (paper fig. 4) and risk error vs samples.

Both draw with matplotlib's Agg backend, write the PNG atomically and return the plotted
numbers (the CLI saves them as JSON beside the PNG, so the docs can quote them).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
import torch

from models.risk import cvar
from models.womd.forecast_api import Forecaster, check_sigma, make_generator
from models.womd.futures_truth import FuturesIndex, join_truth
from preprocess.data.loader import EGO_ROW, PREDICTED_ROW, SampleBatch
from preprocess.womd.scenario import WOMD_NUM_PAST_STEPS, MapType

LANE_TYPES: Final[frozenset[int]] = frozenset(
    {MapType.LANE_FREEWAY, MapType.LANE_SURFACE_STREET, MapType.LANE_BIKE}
)
"""Lane centres are drawn light grey, the other map features darker."""


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: Path, tight: bool = True) -> None:
    """Write a figure as PNG through the project's atomic-write helper.

    Args:
        fig: the matplotlib figure.
        path: the PNG.
        tight: crop to the drawn content (costs a second layout pass).
    """
    from rapio.atomic import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight" if tight else None)


def plot_risk_vs_samples(curves: dict[str, Any], out_png: Path) -> None:
    """Risk-estimation error vs number of samples, one panel per sigma.

    Args:
        curves: ``Table2Result.curves``: counts, sigmas -> label -> mean/q05/q95 lists.
        out_png: the PNG to write.
    """
    plt = _pyplot()
    sigmas = list(curves["sigmas"])
    cols = min(3, len(sigmas))
    rows = (len(sigmas) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.3 * cols, 3.5 * rows), sharey=True,
                             squeeze=False)
    counts = curves["counts"]
    for ax, key in zip(axes.flat, sigmas, strict=False):
        for label, curve in curves["sigmas"][key].items():
            ax.plot(counts, curve["mean"], marker="o", ms=3, label=label)
            ax.fill_between(counts, curve["q05"], curve["q95"], alpha=0.2)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log", base=2)
        # Plain tick labels: the default 2^k labels go through mathtext, which took most of
        # the figure's time.
        ax.set_xticks(counts, [str(n) for n in counts])
        ax.minorticks_off()
        ax.set_xlabel("number of samples")
        ax.set_title(f"sigma = {key}")
    for ax in list(axes.flat)[len(sigmas):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("risk estimation error")
    axes[0, 0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Risk estimation error ({curves['n_scenes']} agents; reference: CVaR of "
                 f"{curves['reference_samples']} unbiased samples; bands 5%-95%)", fontsize=10)
    # Margins in inches: 0.8 for the y label, 0.6 for the title, 0.5 for the x label.
    width_in, height_in = 4.3 * cols, 3.5 * rows
    fig.subplots_adjust(left=0.8 / width_in, right=1 - 0.1 / width_in,
                        bottom=0.5 / height_in, top=1 - 0.6 / height_in, wspace=0.08,
                        hspace=0.45)
    save_png(fig, out_png, tight=False)
    plt.close(fig)


def _draw_scene(ax: Any, scene: SampleBatch) -> None:
    """Map chunks (grey), predicted agent's past (black) and future (green), ego (blue)."""
    for m in range(scene.map_types.shape[1]):
        kind = int(scene.map_types[0, m])
        valid = scene.map_valid[0, m]
        if kind < 0 or not valid.any():
            continue
        pts = scene.map_points[0, m][valid]
        lane = kind in LANE_TYPES
        ax.plot(pts[:, 0], pts[:, 1], color="0.8" if lane else "0.55", lw=0.8 if lane else 0.6,
                zorder=1)
    states, valid = scene.agent_states[0], scene.agent_valid[0]
    p = WOMD_NUM_PAST_STEPS
    for row in range(2, states.shape[0]):
        if valid[row, p - 1]:
            ax.plot(*states[row, p - 1, :2], "s", color="0.45", ms=3, zorder=2)
    ego = states[EGO_ROW]
    ax.plot(*ego[:p][valid[EGO_ROW, :p], :2].T, color="tab:blue", lw=2.0, zorder=4,
            label="ego")
    ax.plot(*ego[p:][valid[EGO_ROW, p:], :2].T, color="tab:blue", lw=1.2, ls="--", zorder=4)
    agent = states[PREDICTED_ROW]
    ax.plot(*agent[:p][valid[PREDICTED_ROW, :p], :2].T, color="k", lw=2.0, zorder=5,
            label="past")
    ax.plot(*agent[p:][valid[PREDICTED_ROW, p:], :2].T, color="tab:green", lw=2.0, zorder=5,
            label="ground truth")


def _draw_forecasts(ax: Any, xy: np.ndarray, costs: np.ndarray, norm: Any, cmap: Any) -> None:
    """Forecasts (S, 80, 2), each red with its shade and opacity set by its cost."""
    for s in np.argsort(costs):  # high-cost samples drawn last, on top
        shade = float(norm(costs[s]))
        ax.plot(xy[s, :, 0], xy[s, :, 1], color=cmap(0.35 + 0.65 * shade), lw=1.0,
                alpha=0.45 + 0.55 * shade, zorder=3)


@torch.no_grad()
def plot_forecast_scene(
    forecaster: Forecaster,
    scene: SampleBatch,
    out_png: Path,
    sigma: float = 0.95,
    num_samples: int = 16,
    futures: FuturesIndex | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Draw the paper's scene figure: unbiased and biased forecasts (and true futures).

    Args:
        forecaster: trained forecaster with a biased encoder.
        scene: a batch of one sample (`load_scene`), drawn in its predicted-agent frame.
        out_png: the PNG to write.
        sigma: risk level of the biased panel.
        num_samples: forecasts per panel.
        futures: re-simulated futures for a third panel, or None.
        seed: seed of the latent samples.

    Returns:
        The plotted numbers: ids, sigma, the costs of every panel, their mean and CVaR.
    """
    if len(scene) != 1:
        raise ValueError(f"scene: expected one sample, got {len(scene)}")
    check_sigma(sigma, forecaster)
    tb = scene.to(forecaster.device)
    generator = make_generator(forecaster.device, seed)
    ctx = forecaster.encode(tb)
    panels: dict[str, torch.Tensor] = {
        "unbiased": forecaster.sample(ctx, tb, num_samples, None, generator),
        f"biased (sigma = {sigma:g})": forecaster.sample(ctx, tb, num_samples, sigma, generator),
    }
    if futures is not None:
        join = join_truth(scene, futures)
        if not join.has_truth[0]:
            raise ValueError(
                f"--futures: {futures.path} has no futures for scene {scene.scenario_id[0]} "
                f"track {int(scene.agent_track_ids[0, PREDICTED_ROW])}"
            )
        panels["re-simulated futures"] = torch.from_numpy(join.futures_xy_m).to(
            forecaster.device).float()
    costs = {name: forecaster.cost(tb, xy.float())[0].double().cpu() for name, xy in panels.items()}

    plt = _pyplot()
    from matplotlib.colors import Normalize

    cmap = plt.get_cmap("Reds")
    top = max(float(c.max()) for c in costs.values())
    norm = Normalize(vmin=0.0, vmax=top if top > 0 else 1.0)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.0 * len(panels), 5.0), sharex=True,
                             sharey=True, squeeze=False)
    numbers: dict[str, Any] = {"scenario_id": scene.scenario_id[0],
                               "agent_track_id": int(scene.agent_track_ids[0, PREDICTED_ROW]),
                               "ego_track_id": int(scene.agent_track_ids[0, EGO_ROW]),
                               "sigma": sigma, "frame": "predicted agent", "panels": {}}
    every = [scene.agent_states[0, :2, :, :2][scene.agent_valid[0, :2]]]
    for ax, (name, xy) in zip(axes[0], panels.items(), strict=True):
        xy_np = xy[0].float().cpu().numpy()
        every.append(xy_np.reshape(-1, 2))
        _draw_scene(ax, scene)
        _draw_forecasts(ax, xy_np, costs[name].numpy(), norm, cmap)
        c = costs[name]
        ax.set_title(f"{name}\nmean cost {float(c.mean()):.2f}, "
                     f"CVaR{sigma:g} {float(cvar(c, sigma)):.2f}", fontsize=10)
        ax.set_aspect("equal")
        numbers["panels"][name] = {"costs": c.tolist(), "mean_cost": float(c.mean()),
                                   "cvar": float(cvar(c, sigma))}
    # A square view around both agents and every forecast, 10 m margin (shared by the panels).
    pts = np.concatenate(every)
    centre = (pts.min(0) + pts.max(0)) / 2
    half = float((pts.max(0) - pts.min(0)).max()) / 2 + 10.0
    axes[0, 0].set_xlim(centre[0] - half, centre[0] + half)
    axes[0, 0].set_ylim(centre[1] - half, centre[1] + half)
    axes[0, 0].legend(loc="upper left", fontsize=8, framealpha=0.8)
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(mappable, ax=list(axes[0]), shrink=0.8, label="TTC cost")
    fig.suptitle(f"{scene.scenario_id[0]}: forecasts of track {numbers['agent_track_id']} "
                 f"(ego track {numbers['ego_track_id']}, blue)", fontsize=11)
    save_png(fig, out_png)
    plt.close(fig)
    return numbers
