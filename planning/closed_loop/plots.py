"""Figure of a closed-loop episode: four replanning steps side by side (layout frame).

Each panel: the map's lanes (grey), every agent's box at that step (ego blue, predicted
agent red, others grey), the predicted agent's forecasts coloured by their TTC cost against
the chosen plan, and the chosen plan (blue line), with the actual paths so far dotted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning.closed_loop.episode import EpisodeResult, LoopRow
from planning.closed_loop.metrics import _corners
from preprocess.womd.scenario import MapType
from synth.scene import CURRENT, Rollout, poses


def plot_episode(result: EpisodeResult, row: LoopRow, out: Path, panels: int = 4) -> Path:
    """Write the figure of `result` (kept with its replanning steps) to `out` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm
    from matplotlib.colors import Normalize

    from rapio.atomic import atomic_path

    plan = result.scene.plan
    steps = result.steps
    if not steps or result.history_s_m is None:
        raise ValueError("plot_episode: the episode was run without keep_steps")
    s_hist = result.history_s_m  # (A, E + 1), steps CURRENT ..
    pick = np.unique(np.linspace(0, len(steps) - 1, min(panels, len(steps))).round().astype(int))
    d_hist = result.history_d_m if result.history_d_m is not None else np.zeros_like(s_hist)
    roll = Rollout(s_hist[None], d_hist[None], np.zeros_like(s_hist)[None], np.zeros(1, np.int8))
    xy, heading = poses(plan, roll)
    xy, heading = xy[0], heading[0]
    costs = [c for st in steps if st.forecast_cost is not None for c in st.forecast_cost]
    norm = Normalize(0.0, max(float(np.max(costs)) if costs else 1.0, 1e-3))
    fig, axes = plt.subplots(1, len(pick), figsize=(4.2 * len(pick), 4.4), squeeze=False)
    for ax, j in zip(axes[0], pick, strict=True):
        st = steps[j]
        k = st.t - CURRENT
        for code, pts in plan.layout.features:
            if code in (MapType.LANE_SURFACE_STREET, MapType.LANE_FREEWAY):
                ax.plot(pts[:, 0], pts[:, 1], color="0.85", lw=0.8, zorder=0)
        for i, a in enumerate(plan.agents):
            colour = "tab:blue" if i == plan.ego else "tab:red" if i == plan.predicted else "0.6"
            box = _corners(xy[i, k : k + 1], heading[i, k : k + 1], *a.size_m[:2])[0]
            ax.fill(box[:, 0], box[:, 1], color=colour, alpha=0.8, zorder=3)
        for i in (plan.ego, plan.predicted):
            ax.plot(xy[i, : k + 1, 0], xy[i, : k + 1, 1], ":", color="k", lw=0.8, zorder=2)
        if st.forecasts_m is not None and st.forecast_cost is not None:
            for f, c in zip(st.forecasts_m, st.forecast_cost, strict=True):
                ax.plot(f[:, 0], f[:, 1], color=cm.viridis(norm(c)), lw=0.8, alpha=0.8, zorder=1)
        ax.plot(st.plan_xy_m[:, 0], st.plan_xy_m[:, 1], color="tab:blue", lw=1.6, zorder=4)
        ax.set_title(f"t = {k / 10:.1f} s", fontsize=9)
        centre = 0.5 * (xy[plan.ego, k] + xy[plan.predicted, k])
        ax.set_xlim(centre[0] - 40, centre[0] + 40)
        ax.set_ylim(centre[1] - 40, centre[1] + 40)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    sm = cm.ScalarMappable(norm=norm, cmap="viridis")
    fig.colorbar(sm, ax=axes[0].tolist(), shrink=0.8, label="forecast TTC cost vs plan")
    m = result.metrics
    fig.suptitle(
        f"{result.scene.scenario_id} ({result.scene.family}), {row.label()}: "
        f"collision {int(m.collision)}, TTC cost {m.ttc_cost:.2f}, progress {m.progress:.2f}",
        fontsize=10,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out

