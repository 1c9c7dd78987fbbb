"""Figures of the planning experiment (PNG via matplotlib's Agg backend).

- planner cost vs number of prediction samples: ground-truth TTC cost and tracking cost with
  95% CI ribbons, one line per (predictor, planner, sigma) (paper figures "stats_mpc" and
  "stats_mpc_tracking");
- planner time vs number of samples (paper figure "planner_computation_time");
- TTC cost map of a single road scene (paper supplement figure of the TTC cost).
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import torch

from rapio.atomic import atomic_path
from riskcore.cost import TTCCostConfig, ttc_cost_per_step


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:  # the temporary's suffix is .tmp: name the format
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    return out


def plot_planner_cost(summaries: list[dict[str, Any]], out: Path) -> Path:
    """TTC and tracking cost of the optimised plan vs number of prediction samples.

    Args:
        summaries: row summaries of `rap plan` (rows with several n_samples per line).
        out: PNG path.

    Returns:
        The written file.
    """
    plt = _pyplot()
    lines: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for s in summaries:
        sigma = "" if s["sigma"] is None else f" sigma={s['sigma']:g}"
        key = f"{s['predictor']} + {s['planner']}{sigma} (speed x{s['speed_scale']:g})"
        lines[key].append(s)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for key, rows in lines.items():
        rows.sort(key=lambda r: r["n_samples"])
        n = [r["n_samples"] for r in rows]
        for ax, metric in zip(axes, ("ttc_cost", "tracking_cost"), strict=True):
            mean = [r[metric] for r in rows]
            ci = [r[f"{metric}_ci95"] for r in rows]
            (line,) = ax.plot(n, mean, marker="o", label=key)
            ax.fill_between(
                n,
                [m - c for m, c in zip(mean, ci, strict=True)],
                [m + c for m, c in zip(mean, ci, strict=True)],
                color=line.get_color(),
                alpha=0.25,
            )
    for ax, title in zip(axes, ("ground-truth TTC cost", "tracking cost"), strict=True):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("number of prediction samples")
        ax.set_title(f"{title} of the optimised plan (95% CI)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    return _save(fig, out)


def plot_planner_time(bench: dict[str, Any], out: Path) -> Path:
    """Median solve time vs number of prediction samples (from `rap bench planner`)."""
    plt = _pyplot()
    rows = sorted(bench["rows"], key=lambda r: r["n_samples"])
    n = [r["n_samples"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ax.plot(n, [r["median_ms"] for r in rows], marker="o", label="median")
    ax.plot(n, [r["min_ms"] for r in rows], marker=".", linestyle="--", label="min")
    ax.set_xlabel("number of prediction samples")
    ax.set_ylabel("time of one CEM solve (ms)")
    ax.set_title(f"planner time, {bench['threads']} thread(s)")
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, out)


def ttc_cost_map(
    agent_speed_mps: float,
    agent_heading_rad: float | None,
    config: TTCCostConfig,
    robot_speed_mps: float = 14.0,
    extent_m: tuple[float, float, float, float] = (-10.0, 30.0, -6.0, 6.0),
    resolution_m: float = 0.1,
) -> torch.Tensor:
    """Instantaneous TTC cost of a second agent at every grid position (robot at the origin).

    Args:
        agent_speed_mps: speed of the second agent.
        agent_heading_rad: its heading, or None for a static agent.
        config: TTC cost parameters.
        robot_speed_mps: robot speed along +x.
        extent_m: (x_min, x_max, y_min, y_max) of the grid.
        resolution_m: grid step.

    Returns:
        (H, W) cost, rows along y (bottom first), columns along x.
    """
    x_min, x_max, y_min, y_max = extent_m
    xs = torch.arange(x_min, x_max + 1e-9, resolution_m, dtype=torch.float64)
    ys = torch.arange(y_min, y_max + 1e-9, resolution_m, dtype=torch.float64)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    agent_pos = torch.stack((gx, gy), dim=-1).unsqueeze(-2)  # (H, W, 1, 2)
    if agent_heading_rad is None:
        vel = torch.zeros(2, dtype=torch.float64)
    else:
        vel = agent_speed_mps * torch.tensor(
            [math.cos(agent_heading_rad), math.sin(agent_heading_rad)], dtype=torch.float64
        )
    agent_vel = vel.expand_as(agent_pos)
    robot_pos = torch.zeros_like(agent_pos)
    robot_vel = torch.tensor([robot_speed_mps, 0.0], dtype=torch.float64).expand_as(agent_pos)
    return ttc_cost_per_step(robot_pos, robot_vel, agent_pos, agent_vel, config)[..., 0]


def plot_ttc_map(out: Path, config: TTCCostConfig, agent_speed_mps: float = 2.0) -> Path:
    """3 x 3 panels: eight headings of the second agent around a static one in the centre.

    The paper's figure uses a robot at 14 m/s, an agent at 2 m/s, lambda_t = 0.2, lambda_d = 2.
    """
    plt = _pyplot()
    extent = (-10.0, 30.0, -6.0, 6.0)
    fig, axes = plt.subplots(3, 3, figsize=(15, 6.5), sharex=True, sharey=True)
    # Panel (row, col) -> heading pointing away from the centre panel; centre: static agent.
    image = None
    for r in range(3):
        for c in range(3):
            ax = axes[r, c]
            if (r, c) == (1, 1):
                heading = None
                title = "static agent"
            else:
                heading = math.atan2(1 - r, c - 1)
                title = f"agent heading {math.degrees(heading):.0f} deg"
            cost = ttc_cost_map(agent_speed_mps, heading, config, extent_m=extent)
            image = ax.imshow(
                cost.numpy(),
                origin="lower",
                extent=extent,
                cmap="coolwarm",
                vmin=0.0,
                vmax=config.scale,
                aspect="auto",
            )
            ax.plot([0], [0], marker=">", color="k")
            if heading is not None:
                ax.arrow(
                    20, 3.5, 3 * math.cos(heading), 1.5 * math.sin(heading), width=0.15, color="k"
                )
            ax.set_title(title, fontsize=9)
    fig.colorbar(image, ax=axes, shrink=0.8, label="instantaneous TTC cost")
    fig.suptitle(
        f"TTC cost map: robot at the origin, 14 m/s along +x; agent at {agent_speed_mps:g} m/s; "
        f"lambda_t={config.lambda_t:g}, lambda_d={config.lambda_d:g}"
    )
    return _save(fig, out)


def load_json(path: Path) -> Any:
    """Read a results / benchmark JSON file, naming it in the error when unreadable."""
    import json

    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read JSON ({exc})") from exc
