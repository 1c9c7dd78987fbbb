"""Matplotlib figures as RGB arrays (what the page's image widgets show), Agg backend only.

Figures are built with `matplotlib.figure.Figure` and their own Agg canvas, not pyplot: the
server answers callbacks from worker threads, and pyplot's global figure manager is not
thread-safe.

A slider move must redraw in well under a second (docs/viewer.md), and most of a matplotlib
draw is the static part (axes, ticks, labels, the map). `BlitFigure` draws the static part
once, keeps its pixels, and on each update pastes them back and draws only the artists that
changed (the classic matplotlib blitting recipe, on the Agg canvas).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

COST_CMAP = "coolwarm"  # the didactic figures' colour map for TTC cost (models/didactic/figures)
# How the page's images are encoded. JPEG: PNG encoding of one ~1000 x 400 figure took 170 ms
# on the shared 2-core machine against 18 ms for JPEG (measured with PIL, load average ~8).
IMAGE_FORMAT = "jpeg"


def new_figure(width_in: float, height_in: float, dpi: int = 90) -> tuple[Any, Any]:
    """Make a figure with its own Agg canvas.

    Returns:
        (figure, canvas).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    return fig, canvas


def to_rgb(canvas: Any) -> np.ndarray:
    """Draw a canvas and return its pixels.

    Returns:
        (H, W, 3) uint8 image.
    """
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class BlitFigure:
    """A figure whose static part is drawn once; `frame()` redraws only the dynamic artists.

    Args:
        fig: the figure, fully laid out (static artists added).
        canvas: its Agg canvas.
        dynamic: the artists that change between frames (drawn on top, in this order).
    """

    def __init__(self, fig: Any, canvas: Any, dynamic: Sequence[Any]) -> None:
        self.fig, self.canvas, self.dynamic = fig, canvas, list(dynamic)
        for artist in self.dynamic:
            artist.set_animated(True)  # left out of canvas.draw(): the background
        canvas.draw()
        self.background = canvas.copy_from_bbox(fig.bbox)

    def frame(self) -> np.ndarray:
        """Paste the background and draw the dynamic artists drawn on it.

        Returns:
            (H, W, 3) uint8 image.
        """
        self.canvas.restore_region(self.background)
        for artist in self.dynamic:
            self.fig.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def cost_colours(costs: np.ndarray, vmax: float) -> np.ndarray:
    """Colours of forecasts by their TTC cost on a shared scale [0, vmax] (clipped above).

    Args:
        costs: (S,) costs.
        vmax: top of the colour scale (the same for the panels compared side by side).

    Returns:
        (S, 4) RGBA colours.
    """
    from matplotlib import colormaps

    scale = max(float(vmax), 1e-6)
    return np.asarray(colormaps[COST_CMAP](np.clip(np.asarray(costs) / scale, 0.0, 1.0)))


def add_cost_colourbar(fig: Any, axes: Any, vmax: float, label: str = "TTC cost") -> None:
    """Add a colour bar of the cost scale used by `cost_colours`."""
    from matplotlib import cm, colors

    norm = colors.Normalize(vmin=0.0, vmax=max(float(vmax), 1e-6))
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=COST_CMAP), ax=axes, label=label,
                 fraction=0.04, pad=0.02)


def trajectory_collection(ax: Any, width: float = 1.2, zorder: int = 3) -> Any:
    """Add an empty LineCollection on `ax` for forecasts (filled by `set_trajectories`)."""
    from matplotlib.collections import LineCollection

    lines = LineCollection([], linewidths=width, alpha=0.9, zorder=zorder)
    ax.add_collection(lines, autolim=False)
    return lines


def set_trajectories(lines: Any, trajectories: np.ndarray, colours: np.ndarray) -> None:
    """Show (S, T, 2) trajectories in a LineCollection with (S, 4) colours."""
    lines.set_segments(list(np.asarray(trajectories, dtype=np.float64)))
    lines.set_colors(colours)
