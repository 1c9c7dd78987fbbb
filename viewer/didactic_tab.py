"""Didactic tab: the road-crossing scene, unbiased vs risk-biased forecasts, and the CEM plan.

One callback, `DidacticViewer.render(request)`, returns everything the tab shows:
- the scene (road, the pedestrian's observed past, the robot and its reference), twice: with
  the unbiased CVAE's forecasts and with the risk-biased encoder's at sigma, each forecast
  coloured by its TTC cost against the robot's reference (paper section 5.1, fig. 3); the
  biased panel also draws the plan of the risk-neutral CEM planner fed with those biased
  samples (paper section 5.2: RAP turns a risk-neutral planner risk-aware), and the other
  panel the same planner fed with the unbiased samples;
- the travel-distance histogram of the simulator, the unbiased and the biased forecasts, bars
  coloured by the mean TTC cost of their bin (the paper's figure; `rap plot travel-histogram`
  draws it for the named scenes);
- the numbers: mean cost of the shown samples, the CVaR reference of many unbiased samples,
  the mean cost of as many biased ones, and each plan's expected cost under the simulator.

Without checkpoints the tab shows the simulator's own futures, so the scene can still be
explored. Models are loaded once (`DidacticViewer.__init__`); every call is seeded, so the same
request draws the same samples.
"""

from __future__ import annotations

import math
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
from viewer.sources import CheckpointPair

MAX_SAMPLES: Final[int] = 256
HISTOGRAM_SAMPLES: Final[int] = 512  # per histogram panel: the bars need many samples
TRAVEL_EDGES_M: Final[tuple[float, float, int]] = (3.0, 11.0, 33)  # as `rap plot travel-histogram`
PRESET_HEADING_DEG: Final[float] = 225.0  # 5 pi / 4, the evaluation scenes' heading (sim.scenes)


def preset_starts() -> dict[str, tuple[float, float]]:
    """Pedestrian start (x, y) of each named evaluation scene of `sim.scenes`."""
    from sim.config import SimConfig
    from sim.scenes import EvalScene, scene_start_m

    config = SimConfig()
    return {s.value: scene_start_m(s, config) for s in EvalScene}


@dataclass(frozen=True)
class DidacticRequest:
    """What the tab's widgets say.

    Attributes:
        start_x_m: pedestrian start x (along the road).
        start_y_m: pedestrian start y (across; robot lane centred on 0).
        heading_deg: walking direction, degrees from +x.
        sigma: risk level of the biased encoder, in [0, 1].
        num_samples: forecasts drawn and shown per panel (and fed to the planner).
        seed: seed of every draw of this request.
    """

    start_x_m: float
    start_y_m: float
    heading_deg: float = PRESET_HEADING_DEG
    sigma: float = 0.95
    num_samples: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.sigma) <= 1.0:
            raise ValueError(f"sigma must lie in [0, 1], got {self.sigma}")
        if not (isinstance(self.num_samples, int) and 1 <= self.num_samples <= MAX_SAMPLES):
            raise ValueError(f"samples must be an int in [1, {MAX_SAMPLES}], "
                             f"got {self.num_samples!r}")
        for name in ("start_x_m", "start_y_m", "heading_deg"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")


@dataclass
class DidacticView:
    """What the tab shows for one request.

    Attributes:
        scene_rgb: (H, W, 3) uint8 scene with forecasts and plans.
        histogram_rgb: (H, W, 3) uint8 travel-distance histograms.
        numbers: named numbers shown beside the figures (see `numbers_markdown`).
        forecasts_m: {"unbiased": (S, 45, 2), "biased": (S, 45, 2)} the drawn forecasts.
        costs: {"unbiased": (S,), "biased": (S,)} their TTC costs.
        plan_m: {"biased": (45, 2), "unbiased": (45, 2)} risk-neutral CEM plans per input.
        message: a note for the page (e.g. what is missing), "" when none.
        timings_s: seconds spent on the sigma-independent part ("per start", cached across
            sigma moves), on the biased samples and plan ("biased"), and drawing ("draw").
    """

    scene_rgb: np.ndarray
    histogram_rgb: np.ndarray
    numbers: dict[str, float]
    forecasts_m: dict[str, np.ndarray] = field(default_factory=dict)
    costs: dict[str, np.ndarray] = field(default_factory=dict)
    plan_m: dict[str, np.ndarray] = field(default_factory=dict)
    message: str = ""
    timings_s: dict[str, float] = field(default_factory=dict)


@dataclass
class _StartState:
    """Everything of a view that does not depend on sigma, computed once per start.

    A sigma move then costs one biased sampling, one CEM solve and a blit (module docs).
    """

    key: tuple[float, float, float, int, int]
    data: Any  # DidacticData of the simulated episodes, the first one observed
    hist: dict[str, Any] = field(default_factory=dict)  # label -> (1, H, T, 2) futures
    hist_costs: dict[str, Any] = field(default_factory=dict)  # label -> (H,) costs
    forecasts: dict[str, Any] = field(default_factory=dict)  # label -> (1, S, T, 2)
    costs: dict[str, Any] = field(default_factory=dict)  # label -> (S,)
    plans: dict[str, Any] = field(default_factory=dict)  # label -> (1, T, 2)
    vmax: float = 1.0
    scene: BlitFigure | None = None
    histogram: BlitFigure | None = None
    handles: dict[str, Any] = field(default_factory=dict)  # dynamic artists of "biased"


class DidacticViewer:
    """Holds the loaded didactic models and answers the tab's callback.

    Args:
        pair: the didactic checkpoints, or None (the simulator's futures are shown instead).
        truth_samples: simulator episodes drawn from the start (ground-truth histogram and
            the plans' expected cost).
        predictor: an already loaded `CVAEPredictor`, used instead of loading `pair`.
    """

    def __init__(self, pair: CheckpointPair | None, truth_samples: int = 512,
                 predictor: Any = None) -> None:
        from models.cost import TTCCostConfig
        from planning.cem import CEMConfig, CEMPlanner
        from sim.config import SimConfig

        self.sim_config = SimConfig()
        self.cem_config = CEMConfig()
        # Forecasts are coloured with the planner's TTC cost, so the colours and the plan agree.
        self.cost_config: TTCCostConfig = self.cem_config.ttc
        self.planner = CEMPlanner(self.cem_config)
        self.truth_samples = truth_samples
        self.predictor: Any = predictor
        if predictor is None and pair is not None:
            from models.didactic.predictor import CVAEPredictor

            self.predictor = CVAEPredictor.from_checkpoints(pair.cvae_dir, pair.biaser_dir)
        self.has_biaser = self.predictor is not None and self.predictor.biaser is not None
        self._state: _StartState | None = None

    def episodes(self, request: DidacticRequest) -> Any:
        """Simulate episodes from the request's start (the first is the observed one).

        `sim.scenes.episodes_from` (what `scene_episodes` uses), from any start and heading.

        Returns:
            `DidacticData` of `truth_samples` episodes, robot on its reference.
        """
        from sim.scenes import episodes_from

        return episodes_from(
            request.start_x_m,
            request.start_y_m,
            math.radians(request.heading_deg),
            self.truth_samples,
            request.seed,
            self.sim_config,
        )

    def render(self, request: DidacticRequest) -> DidacticView:
        """Forecasts, plans, histogram and numbers for one request (see the module docs)."""
        t0 = time.perf_counter()
        state = self._start_state(request)
        t1 = time.perf_counter()
        forecasts, costs = dict(state.forecasts), dict(state.costs)
        plans, hist_costs = dict(state.plans), dict(state.hist_costs)
        if self.has_biaser:
            biased = self._biased(state, request)
            forecasts["biased"], costs["biased"] = biased["forecasts"], biased["costs"]
            plans["biased"], hist_costs["biased"] = biased["plan"], biased["hist_costs"]
            self._update_biased_artists(state, request, biased)
        t2 = time.perf_counter()
        assert state.scene is not None and state.histogram is not None
        scene, hist = state.scene.frame(), state.histogram.frame()
        numbers = self._numbers(request, costs, hist_costs, plans, state.data)
        t3 = time.perf_counter()
        message = ""
        if self.predictor is None:
            message = ("No didactic checkpoints given (rap view --cvae DIR --biaser DIR): "
                       "showing the simulator's own futures from this start.")
        elif not self.has_biaser:
            message = "No --biaser folder given: unbiased forecasts only; sigma has no effect."
        return DidacticView(
            scene_rgb=scene, histogram_rgb=hist, numbers=numbers,
            forecasts_m={k: v[0].numpy() for k, v in forecasts.items()},
            costs={k: v.numpy() for k, v in costs.items()},
            plan_m={k: v[0].numpy() for k, v in plans.items()},
            message=message,
            timings_s={"per start": t1 - t0, "biased": t2 - t1, "draw": t3 - t2},
        )

    # ---- computation ----------------------------------------------------------------------

    def _start_state(self, request: DidacticRequest) -> _StartState:
        """Return the cached sigma-independent part of the view (rebuilt on other changes)."""
        key = (float(request.start_x_m), float(request.start_y_m), float(request.heading_deg),
               int(request.seed), int(request.num_samples))
        if self._state is not None and self._state.key == key:
            return self._state
        data = self.episodes(request)
        state = _StartState(key, data)
        state.hist["simulator"] = data.agent_future.unsqueeze(0)
        state.hist_costs["simulator"] = self._costs(data, state.hist["simulator"],
                                                    all_episodes=True)
        if self.predictor is None:
            state.forecasts["simulator"] = data.agent_future[: request.num_samples].unsqueeze(0)
            state.costs["simulator"] = state.hist_costs["simulator"][: request.num_samples]
        else:
            past, robot_past, reference = self._observed(data)
            self.predictor.generator.manual_seed(request.seed)
            state.hist["unbiased"] = self.predictor.sample(past, robot_past, reference,
                                                           HISTOGRAM_SAMPLES, None)
            state.hist_costs["unbiased"] = self._costs(data, state.hist["unbiased"])
            plan = self._plan(request, data, None)
            state.forecasts["unbiased"] = plan.predictions_m
            state.costs["unbiased"] = self._costs(data, plan.predictions_m)
            state.plans["unbiased"] = plan.positions_m
        # One colour scale per start, so that a sigma move changes the forecasts, not the key.
        state.vmax = max(float(c.max()) for c in state.hist_costs.values())
        self._draw_static(request, state)
        self._state = state
        return state

    def _observed(self, data: Any) -> tuple[Any, Any, Any]:
        one = slice(0, 1)
        return data.agent_past[one], data.robot_past[one], data.robot_future[one]

    def _plan(self, request: DidacticRequest, data: Any, sigma: float | None) -> Any:
        """Solve the risk-neutral CEM plan fed with unbiased (sigma None) or biased samples."""
        import torch

        past, robot_past, reference = self._observed(data)
        self.predictor.generator.manual_seed(request.seed + 1)
        g = torch.Generator().manual_seed(request.seed)
        return self.planner.solve(self.predictor, past, robot_past, reference,
                                  request.num_samples, predictor_sigma=sigma, generator=g)

    def _biased(self, state: _StartState, request: DidacticRequest) -> dict[str, Any]:
        past, robot_past, reference = self._observed(state.data)
        sigma = float(request.sigma)
        self.predictor.generator.manual_seed(request.seed + 2)
        hist = self.predictor.sample(past, robot_past, reference, HISTOGRAM_SAMPLES, sigma)
        plan = self._plan(request, state.data, sigma)
        return {"hist": hist, "hist_costs": self._costs(state.data, hist),
                "forecasts": plan.predictions_m,
                "costs": self._costs(state.data, plan.predictions_m),
                "plan": plan.positions_m}

    def _costs(self, data: Any, futures: Any, all_episodes: bool = False) -> Any:
        """(S,) TTC costs of (1, S, T, 2) futures (or of each episode's own future)."""
        from models.didactic.scene_cost import forecast_costs

        if all_episodes:  # the simulator's futures: each against its own past
            return forecast_costs(data.agent_past, futures[0].unsqueeze(1), data.robot_past,
                                  data.robot_future, self.cost_config)[:, 0]
        one = slice(0, 1)
        return forecast_costs(data.agent_past[one], futures, data.robot_past[one],
                              data.robot_future[one], self.cost_config)[0]

    def _numbers(self, request: DidacticRequest, costs: dict[str, Any],
                 hist_costs: dict[str, Any], plans: dict[str, Any], data: Any) -> dict[str, float]:
        from models.risk import cvar

        sigma = float(request.sigma)
        out: dict[str, float] = {}
        for label, c in costs.items():
            out[f"mean cost, {label} ({request.num_samples} shown)"] = float(c.mean())
        if "unbiased" in hist_costs:
            out[f"CVaR reference at sigma {sigma:g} ({HISTOGRAM_SAMPLES} unbiased)"] = float(
                cvar(hist_costs["unbiased"], sigma))
        if "biased" in hist_costs:
            out[f"mean cost, {HISTOGRAM_SAMPLES} biased"] = float(hist_costs["biased"].mean())
        out[f"true CVaR at sigma {sigma:g} (simulator, {self.truth_samples})"] = float(
            cvar(hist_costs["simulator"], sigma))
        for label, plan in plans.items():
            out[f"plan fed {label}: expected TTC cost (simulator)"] = float(
                self._plan_cost(plan, data).mean())
        return out

    def _plan_cost(self, plan_m: Any, data: Any) -> Any:
        """(N,) TTC cost of a (1, T, 2) robot plan against every simulated pedestrian."""
        from sim.kinematics import scene_ttc_cost

        n = data.agent_past.shape[0]
        return scene_ttc_cost(data.robot_past.unsqueeze(1), plan_m.expand(n, -1, -1).unsqueeze(1),
                              data.agent_past.unsqueeze(1), data.agent_future.unsqueeze(1),
                              self.sim_config.dt_s, self.cost_config)[:, 0]

    # ---- drawing --------------------------------------------------------------------------

    def _draw_static(self, request: DidacticRequest, state: _StartState) -> None:
        """Build both figures; the biased panel's forecasts, plan, bars and titles stay dynamic."""
        labels = list(state.forecasts) + (["biased"] if self.has_biaser else [])
        fig, canvas = new_figure(11.0, 1.45 * len(labels) + 0.8)
        fig.subplots_adjust(left=0.06, right=0.98, top=0.93, bottom=0.12, hspace=0.45)
        axes = dict(zip(labels, fig.subplots(len(labels), 1, sharex=True, squeeze=False)[:, 0],
                        strict=True))
        dynamic: list[Any] = []
        for label, ax in axes.items():
            self._draw_road(ax, state.data)
            lines = trajectory_collection(ax)
            plan_line = ax.plot([], [], "s", color="#117a65", ms=3.5, zorder=6,
                                label="risk-neutral CEM plan (every 0.5 s)")[0]
            ax.set_title(self._scene_title(label, request, state.costs.get(label)), fontsize=9)
            if label in state.forecasts:
                set_trajectories(lines, state.forecasts[label][0].numpy(),
                                 cost_colours(state.costs[label].numpy(), state.vmax))
                if label in state.plans:
                    plan = state.plans[label][0].numpy()
                    plan_line.set_data(plan[::5, 0], plan[::5, 1])
            else:  # titles stay static: drawing text is a good part of a frame's cost
                state.handles.update(lines=lines, plan=plan_line)
                dynamic += [lines, plan_line]
            if self.predictor is not None:
                ax.legend(loc="upper left", fontsize=7, framealpha=0.85, ncol=2)
        list(axes.values())[-1].set_xlabel("x (m) along the road")
        add_cost_colourbar(fig, list(axes.values()), state.vmax)
        state.scene = BlitFigure(fig, canvas, dynamic)
        state.histogram = self._draw_histogram_static(state)

    def _draw_road(self, ax: Any, data: Any) -> None:
        from matplotlib.patches import Rectangle

        cfg = self.sim_config
        half = cfg.lane_width_m / 2
        for y0, height, colour in ((cfg.y_bottom_m, cfg.sidewalk_width_m, "#d9d9d9"),
                                   (cfg.y_top_m - cfg.sidewalk_width_m, cfg.sidewalk_width_m,
                                    "#d9d9d9"),
                                   (-half, 2 * cfg.lane_width_m, "#f2f2f2")):
            ax.add_patch(Rectangle((0, y0), cfg.road_length_m, height, color=colour, zorder=0))
        ax.axhline(half, color="#c9a227", lw=1.0, ls="--", zorder=1)
        past = data.agent_past[0].numpy()
        ax.plot(past[:, 0], past[:, 1], color="k", lw=2.2, zorder=4)
        ax.plot(past[-1, 0], past[-1, 1], "o", color="k", ms=4, zorder=4)
        robot_now = data.robot_past[0, -1].numpy()
        ax.add_patch(Rectangle((robot_now[0] - cfg.robot_length_m / 2,
                                robot_now[1] - cfg.robot_width_m / 2), cfg.robot_length_m,
                               cfg.robot_width_m, facecolor="#2471a3", edgecolor="k", zorder=5))
        ref = data.robot_future[0].numpy()
        ax.plot(ref[:, 0], ref[:, 1], color="#2471a3", lw=1, ls=":", zorder=2,
                label="robot reference")
        ax.set_xlim(0, cfg.road_length_m)
        ax.set_ylim(cfg.y_bottom_m - 0.5, cfg.y_top_m + 0.5)
        ax.set_aspect("equal")
        ax.set_ylabel("y (m)")

    @staticmethod
    def _scene_title(label: str, request: DidacticRequest, costs: Any) -> str:
        name = {"unbiased": "unbiased CVAE forecasts, fed to the planner",
                "biased": "risk-biased forecasts (RAP) at the slider's sigma, fed to the planner",
                "simulator": "simulator futures (no checkpoints given)"}[label]
        return name if costs is None else f"{name}: mean TTC cost {float(costs.mean()):.3f}"

    def _histogram_bins(self, state: _StartState, label: str, futures: Any,
                        costs: Any) -> tuple[np.ndarray, np.ndarray]:
        """(bins,) fraction of samples and mean cost per travel-distance bin."""
        import torch

        lo, hi, n_edges = TRAVEL_EDGES_M
        edges = torch.linspace(lo, hi, n_edges)
        start = state.data.agent_past[:, 0]
        first = start if label == "simulator" else start[0]
        travel = torch.linalg.vector_norm(futures[0, :, -1] - first, dim=-1)
        idx = torch.bucketize(travel, edges).clamp(1, n_edges - 1) - 1
        counts = torch.bincount(idx, minlength=n_edges - 1).double()
        sums = torch.bincount(idx, weights=costs.double(), minlength=n_edges - 1)
        mean_cost = torch.where(counts > 0, sums / counts.clamp(min=1), 0.0)
        return (counts / counts.sum()).numpy(), mean_cost.numpy()

    def _draw_histogram_static(self, state: _StartState) -> BlitFigure:
        lo, hi, n_edges = TRAVEL_EDGES_M
        edges = np.linspace(lo, hi, n_edges)
        labels = list(state.hist) + (["biased"] if self.has_biaser else [])
        fig, canvas = new_figure(11.0, 2.6)
        axes = fig.subplots(1, len(labels), sharey=True, squeeze=False)[0]
        names = {"simulator": "simulator", "unbiased": "unbiased CVAE",
                 "biased": "risk-biased (RAP)"}
        top = 0.0
        dynamic: list[Any] = []
        for ax, label in zip(axes, labels, strict=True):
            if label in state.hist:
                density, mean_cost = self._histogram_bins(state, label, state.hist[label],
                                                          state.hist_costs[label])
                top = max(top, float(density.max()))
                title = (f"{names[label]}: mean cost "
                         f"{float(state.hist_costs[label].mean()):.3f}")
            else:
                density, mean_cost = np.zeros(n_edges - 1), np.zeros(n_edges - 1)
                title = f"{names[label]} at the slider's sigma"
            bars = ax.bar(edges[:-1], density, width=float(edges[1] - edges[0]), align="edge",
                          color=cost_colours(mean_cost, state.vmax), edgecolor="k",
                          linewidth=0.3)
            ax.set_title(title, fontsize=8)
            ax.set_xlabel("travel distance in 5 s (m)")
            if label not in state.hist:
                state.handles.update(bars=list(bars))
                dynamic += list(bars)
        # Fixed height (bars of the biased panel above it are clipped) so the axes stay static.
        axes[0].set_ylim(0.0, 1.6 * max(top, 1e-3))
        axes[0].set_ylabel("fraction")
        add_cost_colourbar(fig, list(axes), state.vmax, label="mean TTC cost")
        return BlitFigure(fig, canvas, dynamic)

    def _update_biased_artists(self, state: _StartState, request: DidacticRequest,
                               biased: dict[str, Any]) -> None:
        h = state.handles
        set_trajectories(h["lines"], biased["forecasts"][0].numpy(),
                         cost_colours(biased["costs"].numpy(), state.vmax))
        plan = biased["plan"][0].numpy()
        h["plan"].set_data(plan[::5, 0], plan[::5, 1])
        density, mean_cost = self._histogram_bins(state, "biased", biased["hist"],
                                                  biased["hist_costs"])
        for bar, height, colour in zip(h["bars"], density,
                                       cost_colours(mean_cost, state.vmax), strict=True):
            bar.set_height(float(height))
            bar.set_facecolor(colour)


def numbers_markdown(view: DidacticView) -> str:
    """Format the numbers of a view as a Markdown table (with the note, if any)."""
    lines = ["| quantity | value |", "| --- | --- |"]
    lines += [f"| {k} | {v:.3f} |" for k, v in view.numbers.items()]
    if view.message:
        lines = [f"**{view.message}**", "", *lines]
    return "\n".join(lines)
