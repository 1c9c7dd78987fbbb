"""WOMD tab: browse the samples of a shard, and (with checkpoints) unbiased vs biased forecasts.

The scene is drawn with the helpers of `rap plot scene` (`preprocess.plot_scene`: map chunks
by type, lanes under a signal in its current colour, agents as boxes, the pair's past solid and
ground-truth future dashed), in the predicted agent's frame, with a zoom (half-width) and a
pan (offset of the view centre). With a WOMD forecaster (`models.womd.predictor`, interface in
docs/viewer.md) the unbiased and the risk-biased forecasts are drawn side by side, each
coloured by its TTC cost against the ego's ground-truth future, with their mean cost and the
CVaR reference: the CVaR at sigma of many unbiased samples' costs (the paper's risk target,
section 4), and with `--futures` the true CVaR: that of the costs of the scene's re-simulated
futures (`rap synth generate --resample K`). The role toggle swaps which agent of the pair is
predicted (`preprocess.data.loader.RoleAssignment`).

Speed (docs/viewer.md): the model is loaded once; a scene's batch, its encoded context and the
reference costs are cached per (shard, sample, roles), so a sigma or samples slider move costs
one biased sampling call plus the drawing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from viewer.render import (
    BlitFigure,
    add_cost_colourbar,
    cost_colours,
    new_figure,
    set_trajectories,
    trajectory_collection,
)
from viewer.sources import ViewerSources

MAX_SAMPLES: Final[int] = 64
REFERENCE_SAMPLES: Final[int] = 256  # unbiased samples of the CVaR reference
TYPE_NAMES: Final[tuple[str, ...]] = ("VEHICLE", "PEDESTRIAN", "CYCLIST", "OTHER")


@dataclass(frozen=True)
class WomdRequest:
    """What the WOMD tab's widgets say.

    Attributes:
        shard: shard file name (one of `ViewerSources.shard_names`).
        index: sample index in that shard.
        swapped: True to predict the shard's ego (role swap).
        sigma: risk level of the biased forecasts, in [0, 1].
        num_samples: forecasts per panel.
        extent_m: half-width of the view (zoom), metres.
        pan_x_m: view centre offset along x of the predicted-agent frame, metres.
        pan_y_m: view centre offset along y, metres.
        seed: seed of the draws.
    """

    shard: str
    index: int = 0
    swapped: bool = False
    sigma: float = 0.95
    num_samples: int = 16
    extent_m: float = 40.0
    pan_x_m: float = 0.0
    pan_y_m: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.index, int) and self.index >= 0):
            raise ValueError(f"sample index must be an int >= 0, got {self.index!r}")
        if not 0.0 <= float(self.sigma) <= 1.0:
            raise ValueError(f"sigma must lie in [0, 1], got {self.sigma}")
        if not (isinstance(self.num_samples, int) and 1 <= self.num_samples <= MAX_SAMPLES):
            raise ValueError(f"samples must be an int in [1, {MAX_SAMPLES}], "
                             f"got {self.num_samples!r}")
        if not 5.0 <= float(self.extent_m) <= 500.0:
            raise ValueError(f"zoom (half-width) must lie in [5, 500] m, got {self.extent_m}")


@dataclass
class WomdView:
    """What the tab shows for one request.

    Attributes:
        image_rgb: (H, W, 3) uint8 scene(s).
        numbers: named numbers shown beside the image.
        forecasts_m: {"unbiased", "biased"}: (S, 80, 2) forecasts in the batch frame.
        costs: their (S,) TTC costs.
        message: a note for the page ("" when none).
        timings_s: seconds in "forecast" (sampling + cost) and "draw".
    """

    image_rgb: np.ndarray
    numbers: dict[str, float]
    forecasts_m: dict[str, np.ndarray] = field(default_factory=dict)
    costs: dict[str, np.ndarray] = field(default_factory=dict)
    message: str = ""
    timings_s: dict[str, float] = field(default_factory=dict)


@dataclass
class _Scene:
    batch: Any  # SampleBatch of one
    torch_batch: Any = None
    context: Any = None
    reference_costs: Any = None  # (REFERENCE_SAMPLES,) unbiased costs
    unbiased: Any = None  # (forecasts (S, 80, 2), costs (S,)) of the last (samples, seed)
    unbiased_key: tuple[int, int] | None = None
    figure: BlitFigure | None = None
    figure_key: Any = None
    vmax: float = 1.0
    handles: dict[str, Any] = field(default_factory=dict)


class WomdViewer:
    """Answers the WOMD tab's callbacks for the shards it was given.

    Args:
        sources: what may be read.
        forecaster: a loaded `WomdForecaster` (or any object with its interface), or None.
        note: why there is no forecaster, shown on the page when `forecaster` is None.
    """

    def __init__(self, sources: ViewerSources, forecaster: Any = None, note: str = "",
                 futures: dict[tuple[str, int], Any] | None = None) -> None:
        self.sources = sources
        self.forecaster = forecaster
        self.note = note
        self.futures = futures
        self._index: dict[str, list[dict[str, Any]]] = {}
        self._scene_key: tuple[str, int, bool] | None = None
        self._scene: _Scene | None = None

    # ---- sample lists -------------------------------------------------------------------

    def samples(self, shard: str) -> list[dict[str, Any]]:
        """One row per sample of a shard: index, scenario id, pair types, neighbours.

        Raises:
            PathRefused: `shard` is not one of the given shards.
        """
        path = self.sources.shard(shard)
        if shard not in self._index:
            import pyarrow as pa

            from preprocess.shards.reader import open_shard, read_row_group
            from preprocess.shards.schema import column_to_numpy

            columns = ["scenario_id", "agent_types", "agent_valid"]
            file = open_shard(path)  # page CRCs checked, a corrupt shard named
            groups = [read_row_group(file, path, g, columns) for g in range(file.num_row_groups)]
            table = pa.concat_tables(groups) if groups else \
                file.schema_arrow.empty_table().select(columns)
            types = column_to_numpy(table.column("agent_types"))
            valid = column_to_numpy(table.column("agent_valid")).astype(bool)
            ids = table.column("scenario_id").to_pylist()
            rows = []
            for i, sid in enumerate(ids):
                rows.append({
                    "index": i, "scenario_id": sid,
                    "predicted type": _type_name(int(types[i, 0])),
                    "ego type": _type_name(int(types[i, 1])),
                    "neighbours": int(valid[i, 2:].any(axis=1).sum()),
                })  # fmt: skip
            self._index[shard] = rows
        return self._index[shard]

    def filter_samples(self, shard: str, types: list[str] | None = None,
                       scenario_query: str = "") -> list[dict[str, Any]]:
        """List the samples of a shard whose pair has one of `types` and whose id holds a query.

        Args:
            shard: shard file name.
            types: agent type names (e.g. ["PEDESTRIAN"]); None or empty keeps every type.
            scenario_query: substring of the scenario id ("" keeps all).
        """
        wanted = {t.upper() for t in types or []}
        out = []
        for row in self.samples(shard):
            if wanted and not wanted & {row["predicted type"], row["ego type"]}:
                continue
            if scenario_query and scenario_query.strip() not in row["scenario_id"]:
                continue
            out.append(row)
        return out

    def index_of(self, shard: str, scenario_id: str) -> int:
        """Index of the first sample of `scenario_id` in a shard.

        Raises:
            KeyError: naming the shard when no sample has that id.
        """
        for row in self.samples(shard):
            if row["scenario_id"] == scenario_id.strip():
                return int(row["index"])
        raise KeyError(f"{shard}: no sample with scenario id {scenario_id!r}")

    # ---- rendering ----------------------------------------------------------------------

    def scene(self, request: WomdRequest) -> _Scene:
        """Return the request's sample, read once and cached with its encoded context."""
        from preprocess.data.loader import RoleAssignment
        from preprocess.plot_scene import read_sample

        key = (request.shard, request.index, request.swapped)
        if key != self._scene_key or self._scene is None:
            roles = RoleAssignment.SWAPPED if request.swapped else RoleAssignment.STORED
            path = self.sources.shard(request.shard)
            self._scene = _Scene(batch=read_sample(path, request.index, roles))
            self._scene_key = key
        return self._scene

    def render(self, request: WomdRequest) -> WomdView:
        """Scene, forecasts and numbers for one request (see the module docs).

        Raises:
            PathRefused: the shard is not one of the given shards.
            IndexError: the sample index is out of range (the message names the count).
        """
        t0 = time.perf_counter()
        scene = self.scene(request)
        forecasts: dict[str, np.ndarray] = {}
        costs: dict[str, np.ndarray] = {}
        numbers: dict[str, float] = {}
        message = self.note if self.forecaster is None else ""
        if self.forecaster is not None:
            forecasts, costs, numbers, message = self._forecast(scene, request)
        t1 = time.perf_counter()
        image = self._frame(scene, request, forecasts, costs)
        t2 = time.perf_counter()
        return WomdView(image, numbers, forecasts, costs, message,
                        {"forecast": t1 - t0, "draw": t2 - t1})

    def _forecast(self, scene: _Scene, request: WomdRequest) -> tuple[
            dict[str, np.ndarray], dict[str, np.ndarray], dict[str, float], str]:
        import torch

        from models.risk import cvar

        f = self.forecaster
        if scene.context is None:  # once per scene: encode, and the CVaR reference
            scene.torch_batch = scene.batch.to(f.device)
            scene.context = f.encode(scene.torch_batch)
            g = torch.Generator().manual_seed(12345)
            ref = f.sample(scene.context, scene.torch_batch, REFERENCE_SAMPLES, None, g)
            scene.reference_costs = f.cost(scene.torch_batch, ref)[0].float().cpu()
        sigma = float(request.sigma)
        key = (request.num_samples, request.seed)
        if scene.unbiased_key != key:  # sigma does not change the unbiased draws
            g = torch.Generator().manual_seed(request.seed)
            out = f.sample(scene.context, scene.torch_batch, request.num_samples, None, g)
            scene.unbiased = (out[0].float().cpu().numpy(),
                              f.cost(scene.torch_batch, out)[0].float().cpu().numpy())
            scene.unbiased_key = key
        forecasts = {"unbiased": scene.unbiased[0]}
        costs = {"unbiased": scene.unbiased[1]}
        message = ""
        if f.has_biaser:
            g = torch.Generator().manual_seed(request.seed + 1)
            out = f.sample(scene.context, scene.torch_batch, request.num_samples, sigma, g)
            forecasts["biased"] = out[0].float().cpu().numpy()
            costs["biased"] = f.cost(scene.torch_batch, out)[0].float().cpu().numpy()
        else:
            message = "No --biaser folder given: unbiased forecasts only."
        numbers = {f"mean cost, {k} ({request.num_samples})": float(v.mean())
                   for k, v in costs.items()}
        numbers[f"CVaR reference at sigma {sigma:g} ({REFERENCE_SAMPLES} unbiased)"] = float(
            cvar(scene.reference_costs, sigma))
        if self.futures is not None:
            truth = self._true_costs(scene)
            if truth is None:
                message = (message + " " if message else "") + (
                    "No re-simulated futures for this sample's predicted agent in --futures "
                    "(e.g. roles swapped): no true CVaR.")
            else:
                numbers[f"true CVaR at sigma {sigma:g} ({truth.shape[0]} re-simulated "
                        "futures)"] = float(cvar(truth, sigma))
        return forecasts, costs, numbers, message

    def _true_costs(self, scene: _Scene) -> Any:
        """(K,) costs of the re-simulated futures of the sample's predicted agent, or None.

        The futures file (docs/viewer.md, `rap synth generate --resample K`) holds K futures
        per scene in world coordinates, keyed by scenario id and the track id of agent row 0;
        they are mapped into the batch frame (the inverse of `SampleBatch.to_world`) and
        costed like the forecasts, against the ego's ground-truth future.
        """
        import torch

        assert self.futures is not None
        batch = scene.batch
        key = (batch.scenario_id[0], int(batch.agent_track_ids[0, 0]))
        found = self.futures.get(key)
        if found is None:
            return None
        world = np.asarray(found.futures_xy_m, dtype=np.float64)  # (K, 80, 2)
        c, s = np.cos(batch.frame_yaw_rad[0]), np.sin(batch.frame_yaw_rad[0])
        d = world - batch.frame_origin_xy_m[0]
        local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
        futures = torch.from_numpy(local.astype(np.float32))[None].to(self.forecaster.device)
        return self.forecaster.cost(scene.torch_batch, futures)[0].float().cpu()

    def _frame(self, scene: _Scene, request: WomdRequest, forecasts: dict[str, np.ndarray],
               costs: dict[str, np.ndarray]) -> np.ndarray:
        """Draw the image: the static scene drawn once per view, the forecasts blitted on it."""
        labels = tuple(forecasts) or ("scene",)
        key = (labels, request.extent_m, request.pan_x_m, request.pan_y_m)
        if scene.figure is None or scene.figure_key != key:
            vmax = 1.0
            if scene.reference_costs is not None:
                vmax = max(float(scene.reference_costs.max()), 1e-3)
            scene.figure, scene.handles = self._draw_static(scene.batch, request, labels, vmax)
            scene.figure_key, scene.vmax = key, vmax
        for label in forecasts:
            set_trajectories(scene.handles[label], forecasts[label],
                             cost_colours(costs[label], scene.vmax))
        return scene.figure.frame()

    def _draw_static(self, batch: Any, request: WomdRequest, labels: tuple[str, ...],
                     vmax: float) -> tuple[BlitFigure, dict[str, Any]]:
        from matplotlib.patches import Polygon

        from preprocess.plot_scene import _box, _draw_map, _track
        from preprocess.womd.scenario import WOMD_CURRENT_INDEX, WOMD_NUM_PAST_STEPS

        fig, canvas = new_figure(5.6 * len(labels) + 0.8, 5.8)
        axes = fig.subplots(1, len(labels), squeeze=False)[0]
        states, valid = batch.agent_states[0], batch.agent_valid[0]
        past, fut = slice(0, WOMD_NUM_PAST_STEPS), slice(WOMD_NUM_PAST_STEPS, None)
        cx, cy, half = float(request.pan_x_m), float(request.pan_y_m), float(request.extent_m)
        handles: dict[str, Any] = {}
        dynamic: list[Any] = []
        for ax, label in zip(axes, labels, strict=True):
            _draw_map(ax, batch)
            for row in range(2, states.shape[0]):
                if valid[row, WOMD_CURRENT_INDEX]:
                    _box(ax, states[row, WOMD_CURRENT_INDEX], "#95a5a6", Polygon, alpha=0.8)
                    _track(ax, states[row, past], valid[row, past], "#7f8c8d", "-", 1.0)
            for row, colour in ((1, "#c0392b"), (0, "#2471a3")):
                _track(ax, states[row, past], valid[row, past], colour, "-", 2.5)
                _track(ax, states[row, fut], valid[row, fut], colour, "--", 1.5)
                _box(ax, states[row, WOMD_CURRENT_INDEX], colour, Polygon, alpha=0.95, zorder=7)
            if label == "scene":
                role = "swapped" if batch.swapped[0] else "stored"
                ax.set_title(f"{batch.scenario_id[0]} sample {request.index} ({role} roles)\n"
                             "predicted blue, ego red; solid past, dashed ground truth",
                             fontsize=9)
            else:
                # titles stay static (text is a good part of a frame's cost); the mean costs
                # are in the numbers beside the image
                lines = trajectory_collection(ax, width=1.3, zorder=6)
                ax.set_title("unbiased forecasts" if label == "unbiased" else
                             "risk-biased forecasts at the slider's sigma", fontsize=9)
                handles[label] = lines
                dynamic.append(lines)
            ax.set_xlim(cx - half, cx + half)
            ax.set_ylim(cy - half, cy + half)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m), predicted-agent frame")
            ax.grid(alpha=0.2)
        axes[0].set_ylabel("y (m)")
        if handles:
            add_cost_colourbar(fig, list(axes), vmax)
        return BlitFigure(fig, canvas, dynamic), handles


def _type_name(code: int) -> str:
    from preprocess.womd.scenario import ObjectType

    try:
        return str(ObjectType(code).name)
    except ValueError:
        return f"code {code}"


def numbers_markdown(view: WomdView) -> str:
    """Format the numbers of a view as a Markdown table (with the note, if any)."""
    lines: list[str] = []
    if view.numbers:
        lines = ["| quantity | value |", "| --- | --- |"]
        lines += [f"| {k} | {v:.3f} |" for k, v in view.numbers.items()]
    if view.message:
        lines = [f"**{view.message}**", "", *lines]
    return "\n".join(lines)
