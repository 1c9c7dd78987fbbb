"""The page's callbacks as plain functions: widget values in, images and Markdown out.

Each callback turns the widgets' values into a request, asks the tab's viewer, and returns
what the widgets show. Bad input (a refused shard, an index out of range, a value out of
bounds) comes back as an error message for the page instead of an exception, so the page
says what is wrong and the server keeps running. `viewer.app` binds these to Gradio events;
the tests call them directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from viewer.didactic_tab import DidacticRequest, DidacticViewer, preset_starts
from viewer.didactic_tab import numbers_markdown as didactic_numbers
from viewer.sources import PathRefused
from viewer.womd_tab import WomdRequest, WomdViewer
from viewer.womd_tab import numbers_markdown as womd_numbers

CUSTOM_START = "custom"
_USER_ERRORS = (ValueError, IndexError, KeyError, PathRefused)


def error_markdown(exc: BaseException) -> str:
    """Format the page's error line for a refused request."""
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    return f"**Error:** {text}"


@dataclass
class Callbacks:
    """The viewers of both tabs, and the callbacks bound to their widgets."""

    didactic: DidacticViewer
    womd: WomdViewer

    # ---- didactic tab -------------------------------------------------------------------

    def didactic_preset(self, preset: str) -> tuple[Any, Any]:
        """Start (x, y) sliders for a named scene; a custom start keeps the sliders."""
        import gradio as gr

        starts = preset_starts()
        if preset in starts:
            x, y = starts[preset]
            return round(x, 2), round(y, 2)
        return gr.update(), gr.update()

    def didactic_view(self, start_x_m: float, start_y_m: float, heading_deg: float,
                      sigma: float, num_samples: float, seed: float) -> tuple[
                          np.ndarray | None, np.ndarray | None, str, str]:
        """Scene image, histogram image, numbers and error line of the didactic tab."""
        try:
            request = DidacticRequest(float(start_x_m), float(start_y_m), float(heading_deg),
                                      float(sigma), _as_int("samples", num_samples),
                                      _as_int("seed", seed))
            view = self.didactic.render(request)
        except _USER_ERRORS as exc:
            return None, None, "", error_markdown(exc)
        return view.scene_rgb, view.histogram_rgb, didactic_numbers(view), ""

    # ---- WOMD tab -----------------------------------------------------------------------

    def womd_samples(self, shard: str, types: list[str] | None,
                     scenario_query: str) -> tuple[Any, str]:
        """Choices of the sample list of a shard (filtered) and an error line."""
        import gradio as gr

        try:
            rows = self.womd.filter_samples(shard, types, scenario_query or "")
        except _USER_ERRORS as exc:
            return gr.update(choices=[], value=None), error_markdown(exc)
        choices = [sample_label(r) for r in rows]
        note = "" if choices else "No sample of this shard matches the filters."
        return gr.update(choices=choices, value=choices[0] if choices else None), note

    def womd_view(self, shard: str, sample: str | None, swapped: bool, sigma: float,
                  num_samples: float, extent_m: float, pan_x_m: float,
                  pan_y_m: float) -> tuple[np.ndarray | None, str, str]:
        """Scene image (with forecasts), numbers and error line of the WOMD tab."""
        if not sample:
            return None, "", "Pick a shard and a sample."
        try:
            request = WomdRequest(shard, parse_sample_label(sample), bool(swapped), float(sigma),
                                  _as_int("samples", num_samples), float(extent_m),
                                  float(pan_x_m), float(pan_y_m))
            view = self.womd.render(request)
        except _USER_ERRORS as exc:
            return None, "", error_markdown(exc)
        return view.image_rgb, womd_numbers(view), ""


def sample_label(row: dict[str, Any]) -> str:
    """Format a sample list entry: "index: scenario id (predicted type / ego type)"."""
    return (f"{row['index']}: {row['scenario_id']} "
            f"({row['predicted type'].lower()} / {row['ego type'].lower()})")


def parse_sample_label(label: str) -> int:
    """Read the sample index of a `sample_label` entry (or of a plain index)."""
    head = str(label).split(":", 1)[0].strip()
    try:
        return int(head)
    except ValueError:
        raise ValueError(f"sample: {label!r} is not an entry of the sample list") from None


def _as_int(name: str, value: float) -> int:
    if value is None or float(value) != int(float(value)):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    return int(float(value))
