"""`rap plot scene`: one sample drawn in its frame, as a PNG.

Map chunks coloured by type (lanes under a signal coloured by its state at the current step),
the pair's past (solid) and future (dashed), neighbours as boxes at the current step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from preprocess.build.polylines import LANE_TYPES
from preprocess.data.loader import (
    RoleAssignment,
    SampleBatch,
    assign_roles,
    batch_from_table,
    shard_paths,
)
from preprocess.womd.scenario import WOMD_CURRENT_INDEX, WOMD_NUM_PAST_STEPS, MapType, SignalState

# (label, colour, line width) per map type group.
_MAP_STYLE: dict[str, tuple[str, float]] = {
    "lane": ("#9bb7d4", 1.0),
    "road line": ("#c9a227", 0.8),
    "road edge": ("#333333", 1.4),
    "crosswalk": ("#e07b39", 1.2),
    "speed bump": ("#8e44ad", 1.2),
    "driveway": ("#7f8c8d", 0.8),
    "stop sign": ("#c0392b", 0.0),
    "other": ("#bbbbbb", 0.6),
}
_SIGNAL_COLOURS = {
    "stop": "#e74c3c",
    "caution": "#f1c40f",
    "go": "#2ecc71",
}


def _group(code: int) -> str:
    if code in LANE_TYPES:
        return "lane"
    if 6 <= code <= 13:
        return "road line"
    if code in (MapType.ROAD_EDGE_BOUNDARY, MapType.ROAD_EDGE_MEDIAN):
        return "road edge"
    if code == MapType.CROSSWALK:
        return "crosswalk"
    if code == MapType.SPEED_BUMP:
        return "speed bump"
    if code == MapType.DRIVEWAY:
        return "driveway"
    if code == MapType.STOP_SIGN:
        return "stop sign"
    return "other"


def _signal(code: int) -> str | None:
    if code in (SignalState.ARROW_STOP, SignalState.STOP, SignalState.FLASHING_STOP):
        return "stop"
    if code in (SignalState.ARROW_CAUTION, SignalState.CAUTION, SignalState.FLASHING_CAUTION):
        return "caution"
    if code in (SignalState.ARROW_GO, SignalState.GO):
        return "go"
    return None


def read_sample(
    shard: str | Path, index: int, roles: RoleAssignment = RoleAssignment.STORED
) -> SampleBatch:
    """Read sample `index` (over the shards of `shard`, in order) as a batch of one.

    Raises:
        IndexError: naming the number of samples when `index` is out of range.
        CorruptShardError: naming a shard whose pages do not read back (page CRCs checked).
    """
    from preprocess.shards.reader import iter_shard_batches, open_shard

    seen = 0
    for path in shard_paths(shard):
        rows = open_shard(path).metadata.num_rows
        if index < seen + rows:
            for batch in iter_shard_batches(path, batch_size=256):
                if index < seen + batch.num_rows:
                    return assign_roles(batch_from_table(batch.slice(index - seen, 1)), roles)
                seen += batch.num_rows
        seen += rows
    raise IndexError(f"{shard}: sample index {index} out of range ({seen} samples)")


def plot_scene(
    shard: str | Path,
    index: int,
    out: str | Path,
    roles: RoleAssignment = RoleAssignment.STORED,
    extent_m: float = 60.0,
) -> Path:
    """Draw one sample in its predicted-agent frame and save it as a PNG.

    Args:
        shard: shard file or directory.
        index: sample index.
        out: PNG path.
        roles: which agent of the pair is drawn as predicted (frame centre).
        extent_m: half-width of the view around the pair, metres.

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    b = read_sample(shard, index, roles)
    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    _draw_map(ax, b)
    states, valid = b.agent_states[0], b.agent_valid[0]
    past = slice(0, WOMD_NUM_PAST_STEPS)
    fut = slice(WOMD_NUM_PAST_STEPS, None)
    for row in range(2, states.shape[0]):
        if valid[row, WOMD_CURRENT_INDEX]:
            _box(ax, states[row, WOMD_CURRENT_INDEX], "#95a5a6", Polygon, alpha=0.8)
            _track(ax, states[row, past], valid[row, past], "#7f8c8d", "-", 1.0)
    for row, colour, name in ((1, "#c0392b", "ego"), (0, "#2471a3", "predicted")):
        _track(ax, states[row, past], valid[row, past], colour, "-", 2.5)
        _track(ax, states[row, fut], valid[row, fut], colour, "--", 1.8)
        _box(ax, states[row, WOMD_CURRENT_INDEX], colour, Polygon, alpha=0.95, zorder=7)
        x, y = states[row, WOMD_CURRENT_INDEX, :2]
        ax.annotate(name, (x, y), xytext=(6, 6), textcoords="offset points", color=colour,
                    fontsize=9, fontweight="bold", zorder=8,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                          "alpha": 0.8})  # fmt: skip
    # View: the pair's whole valid trajectories plus a margin, square, at most +-extent_m.
    pair_xy = states[:2, :, :2][valid[:2]]
    lo, hi = pair_xy.min(axis=0) - 15.0, pair_xy.max(axis=0) + 15.0
    centre = (lo + hi) / 2
    half = float(np.clip((hi - lo).max() / 2, 25.0, extent_m))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m), predicted-agent frame")
    ax.set_ylabel("y (m)")
    ids = b.agent_track_ids[0]
    role = "swapped" if b.swapped[0] else "stored"
    ax.set_title(
        f"{b.scenario_id[0]}  sample {index} ({role} roles)\n"
        f"predicted track {ids[0]} (blue), ego track {ids[1]} (red), "
        f"{int(valid[2:, WOMD_CURRENT_INDEX].sum())} neighbours; solid past, dashed future",
        fontsize=10,
    )
    handles = [
        Line2D([], [], color=c, lw=max(w, 1.5), label=k)
        for k, (c, w) in _MAP_STYLE.items()
        if k not in ("stop sign", "other")
    ]
    handles += [Line2D([], [], color="#c0392b", marker="8", ls="", label="stop sign")]
    handles += [
        Line2D([], [], color=c, lw=3, label=f"signal {k} (now)") for k, c in _SIGNAL_COLOURS.items()
    ]
    handles += [
        Line2D([], [], color="#2471a3", lw=2.5, label="predicted past"),
        Line2D([], [], color="#2471a3", lw=1.8, ls="--", label="predicted future"),
        Line2D([], [], color="#c0392b", lw=2.5, label="ego past / future"),
        Line2D([], [], color="#7f8c8d", lw=1.0, label="neighbours (box now, past)"),
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.9, ncol=2)
    ax.grid(alpha=0.2)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def _draw_map(ax: Any, b: SampleBatch) -> None:
    pts, valid, types = b.map_points[0], b.map_valid[0], b.map_types[0]
    tl_now = b.map_tl_state[0, :, WOMD_CURRENT_INDEX]
    order = np.argsort([_group(int(t)) == "lane" for t in types])[::-1]  # lanes first, below
    for c in order:
        if types[c] < 0:
            continue
        xy = pts[c][valid[c]]
        group = _group(int(types[c]))
        colour, width = _MAP_STYLE[group]
        if group == "stop sign":
            ax.plot(xy[:, 0], xy[:, 1], marker="8", color=colour, ms=8, ls="", zorder=3)
            continue
        signal = _signal(int(tl_now[c]))
        if signal is not None:
            ax.plot(xy[:, 0], xy[:, 1], color=_SIGNAL_COLOURS[signal], lw=2.5, zorder=2)
        else:
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=width, zorder=1)


def _track(
    ax: Any, states: np.ndarray, valid: np.ndarray, colour: str, style: str, width: float
) -> None:
    xy = np.where(valid[:, None], states[:, :2], np.nan)  # gaps where invalid
    ax.plot(xy[:, 0], xy[:, 1], color=colour, ls=style, lw=width, zorder=4)


def _box(
    ax: Any, state: np.ndarray, colour: str, polygon: Any, alpha: float, zorder: int = 5
) -> None:
    x, y, h, _, _, length, width = (float(v) for v in state)
    c, s = np.cos(h), np.sin(h)
    corners = np.array([[length, width], [length, -width], [-length, -width], [-length, width]]) / 2
    rot = corners @ np.array([[c, s], [-s, c]]) + [x, y]
    ax.add_patch(
        polygon(
            rot, closed=True, facecolor=colour, edgecolor="black", lw=0.6, alpha=alpha, zorder=5
        )
    )
