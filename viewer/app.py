"""The Gradio page of `rap view`: three tabs wired to the plain callbacks of `viewer.callbacks`.

Why Gradio: it is what the paper's own online demo is built with, it is actively kept, and a
page of sliders bound to Python functions is exactly its job (no JavaScript of ours). The
page sends only widget values; shards are picked from a list made at start-up and checkpoint
folders are fixed on the command line (`viewer.sources`). Gradio's own file route serves only
its cache of the images we return (no `allowed_paths` are given). Analytics and external
fonts are switched off: the page makes no request beyond the local server.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from viewer.sources import DIDACTIC, WOMD, ViewerSources

LOOPBACK = "127.0.0.1"
EXPOSED_WARNING = (
    "WARNING: --host {host} exposes the viewer beyond this machine. Anyone who can reach "
    "port {port} can look at the shards and models named on the command line (nothing else is "
    "served), and use this machine's CPU. Use 127.0.0.1 (the default) with an SSH tunnel instead "
    "where you can."
)


@dataclass(frozen=True)
class ServeConfig:
    """Where the viewer listens.

    Attributes:
        host: interface to bind; 127.0.0.1 by default (this machine only).
        port: TCP port, 1-65535.
    """

    host: str = LOOPBACK
    port: int = 7860

    def __post_init__(self) -> None:
        if not (isinstance(self.port, int) and 1 <= self.port <= 65535):
            raise ValueError(f"--port must be an int in 1..65535, got {self.port!r}")
        if not self.host.strip():
            raise ValueError("--host must not be empty")

    @property
    def exposed(self) -> bool:
        """Whether the bound interface is reachable from other machines."""
        return self.host not in (LOOPBACK, "localhost", "::1")


LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
WILDCARDS = ("0.0.0.0", "::", "")


def check_host(host: str) -> None:
    """Check that ``host`` names an interface of this machine that can be bound.

    Raises:
        ValueError: naming --host when the name does not resolve or is not an address here
            (rather than the web server's later "cannot find empty port").
    """
    import socket

    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"--host {host}: not an address or a known host name ({exc})") from exc
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((address[0], 0))
        except OSError as exc:
            raise ValueError(f"--host {host}: not an address of this machine ({exc.strerror})"
                             ) from exc


def allowed_hosts(host: str) -> list[str]:
    """Host-header values the server answers (any other gets 400): DNS rebinding refused.

    A page of another site whose name an attacker re-points at this machine sends its own
    name as Host; only the bound address, this machine's names and loopback are accepted.
    """
    import socket

    names = set(LOOPBACK_NAMES)
    if host in WILDCARDS:
        names |= {socket.gethostname(), socket.getfqdn()}
        try:
            names |= {str(info[4][0]) for info in socket.getaddrinfo(socket.gethostname(), None)}
        except socket.gaierror:
            pass
    else:
        names.add(host)
    return sorted(n for n in names if n)


def host_check_middleware(host: str) -> list[Any]:
    """Return the Starlette middleware that enforces :func:`allowed_hosts` (for FastAPI)."""
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware

    return [Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts(host))]


def load_viewers(sources: ViewerSources) -> Any:
    """Load the models once and build the callbacks of both tabs.

    Raises:
        CheckpointError: a checkpoint folder that cannot be loaded (message names it).
    """
    from viewer.callbacks import Callbacks
    from viewer.didactic_tab import DidacticViewer
    from viewer.womd_tab import WomdViewer

    didactic = DidacticViewer(sources.pair(DIDACTIC))
    forecaster, note = load_womd_forecaster(sources)
    return Callbacks(didactic, WomdViewer(sources, forecaster, note, load_futures(sources)))


def load_futures(sources: ViewerSources) -> dict[tuple[str, int], Any] | None:
    """Read the `--futures` file (re-simulated futures per scene), or None when not given.

    Raises:
        ValueError: naming --futures when the file is unreadable.
    """
    if sources.futures_file is None:
        return None
    from preprocess.shards.futures import read_futures

    try:
        return dict(read_futures(sources.futures_file))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"--futures {sources.futures_file}: unreadable ({exc})") from exc


def load_womd_forecaster(sources: ViewerSources) -> tuple[Any, str]:
    """Load the WOMD forecaster of the WOMD `--cvae/--biaser` folders, or say why there is none."""
    pair = sources.pair(WOMD)
    if pair is None:
        return None, ("No WOMD checkpoints given (rap view --cvae DIR [--biaser DIR] with "
                      "`rap train` WOMD folders): showing the scenes without forecasts.")
    try:
        from models.womd.predictor import WomdForecaster
    except ImportError as exc:
        raise ValueError(f"--cvae {pair.cvae_dir}: a WOMD run, but this build has no WOMD "
                         f"forecaster (models.womd.predictor: {exc})") from exc
    return WomdForecaster.load(pair.cvae_dir, pair.biaser_dir), ""


def build_app(sources: ViewerSources, callbacks: Any) -> Any:
    """Build the Gradio Blocks of the page (not launched).

    Args:
        sources: what may be read (the shard list).
        callbacks: a `viewer.callbacks.Callbacks`.
    """
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
    import gradio as gr

    from viewer.didactic_tab import MAX_SAMPLES as DIDACTIC_MAX
    from viewer.didactic_tab import PRESET_HEADING_DEG, preset_starts
    from viewer.overview import overview_markdown, shard_overview
    from viewer.render import IMAGE_FORMAT
    from viewer.womd_tab import MAX_SAMPLES as WOMD_MAX
    from viewer.womd_tab import TYPE_NAMES

    starts = preset_starts()
    first_preset = "safer-fast"
    x0, y0 = starts[first_preset]
    overview = shard_overview(sources)
    with gr.Blocks(title="rap view", analytics_enabled=False) as page:
        gr.Markdown("## rap view: risk-aware prediction (RAP, CoRL 2022)\n"
                    "Move **sigma** to see the forecasts lean towards the costly outcome.")
        with gr.Tab("Didactic", id="didactic"):
            with gr.Row():
                preset = gr.Radio([*starts, "custom"], value=first_preset,
                                  label="pedestrian start", elem_id="didactic-preset")
                sigma = gr.Slider(0.0, 1.0, 0.95, step=0.01, label="sigma (risk level)",
                                  elem_id="didactic-sigma")
                samples = gr.Slider(1, DIDACTIC_MAX, 16, step=1, label="samples",
                                    elem_id="didactic-samples")
            with gr.Row():
                start_x = gr.Slider(2.0, 80.0, round(x0, 2), step=0.1,
                                    label="start x (m, along the road)")
                start_y = gr.Slider(-3.0, 7.5, round(y0, 2), step=0.1,
                                    label="start y (m, robot lane at 0)")
                heading = gr.Slider(0.0, 360.0, PRESET_HEADING_DEG, step=1.0,
                                    label="heading (deg)")
                seed = gr.Number(0, precision=0, label="seed")
            didactic_error = gr.Markdown(elem_id="didactic-error")
            scene = gr.Image(label="forecasts coloured by TTC cost, and the CEM plan",
                             format=IMAGE_FORMAT, interactive=False, elem_id="didactic-scene")
            histogram = gr.Image(label="travel distance (bars coloured by mean TTC cost)",
                                 format=IMAGE_FORMAT, interactive=False,
                                 elem_id="didactic-histogram")
            didactic_numbers = gr.Markdown(elem_id="didactic-numbers")
        with gr.Tab("WOMD", id="womd"):
            with gr.Row():
                skip_free = gr.Checkbox(False, label="only shards without skips")
                shard = gr.Dropdown(sources.shard_names, value=sources.shard_names[0],
                                    label="shard", elem_id="womd-shard")
                types = gr.CheckboxGroup(list(TYPE_NAMES), label="pair includes type")
                query = gr.Textbox("", label="scenario id contains")
            with gr.Row():
                sample = gr.Dropdown([], label="sample", elem_id="womd-sample")
                swapped = gr.Checkbox(False, label="swap roles (predict the ego)")
                w_sigma = gr.Slider(0.0, 1.0, 0.95, step=0.01, label="sigma",
                                    elem_id="womd-sigma")
                w_samples = gr.Slider(1, WOMD_MAX, 16, step=1, label="samples")
            with gr.Row():
                extent = gr.Slider(5.0, 200.0, 40.0, step=1.0, label="zoom: half-width (m)")
                pan_x = gr.Slider(-150.0, 150.0, 0.0, step=1.0, label="pan x (m)")
                pan_y = gr.Slider(-150.0, 150.0, 0.0, step=1.0, label="pan y (m)")
            womd_error = gr.Markdown(elem_id="womd-error")
            womd_image = gr.Image(label="scene", format=IMAGE_FORMAT, interactive=False,
                                  elem_id="womd-scene")
            womd_numbers = gr.Markdown(elem_id="womd-numbers")
        with gr.Tab("Shards", id="shards"):
            gr.Markdown(overview_markdown(overview), elem_id="shard-overview")

        didactic_inputs: list[Any] = [start_x, start_y, heading, sigma, samples, seed]
        didactic_outputs = [scene, histogram, didactic_numbers, didactic_error]
        # One concurrency group per tab: its viewer's caches and figures are shared state.
        preset.change(callbacks.didactic_preset, preset, [start_x, start_y])
        for widget in didactic_inputs:
            widget.change(callbacks.didactic_view, didactic_inputs, didactic_outputs,
                          trigger_mode="always_last", concurrency_id="didactic")
        page.load(callbacks.didactic_view, didactic_inputs, didactic_outputs,
                  concurrency_id="didactic")

        def shard_choices(only_skip_free: bool) -> Any:
            names = overview["skip_free_shards"] if only_skip_free else sources.shard_names
            return gr.update(choices=names, value=names[0] if names else None)

        skip_free.change(shard_choices, skip_free, shard)
        for widget in (shard, types, query):
            widget.change(callbacks.womd_samples, [shard, types, query], [sample, womd_error],
                          concurrency_id="womd")
        page.load(callbacks.womd_samples, [shard, types, query], [sample, womd_error],
                  concurrency_id="womd")
        womd_inputs = [shard, sample, swapped, w_sigma, w_samples, extent, pan_x, pan_y]
        for widget in (sample, swapped, w_sigma, w_samples, extent, pan_x, pan_y):
            widget.change(callbacks.womd_view, womd_inputs, [womd_image, womd_numbers,
                                                             womd_error],
                          trigger_mode="always_last", concurrency_id="womd")
    return page


def serve(sources: ViewerSources, config: ServeConfig) -> None:
    """Load the models, build the page and serve it until interrupted.

    Prints a warning first when `config.host` is reachable from other machines. Requests
    whose Host header is not this machine's (see :func:`allowed_hosts`) get 400.

    Raises:
        ValueError: naming --host when it is not an address of this machine.
    """
    check_host(config.host)
    if config.exposed:
        print(EXPOSED_WARNING.format(host=config.host, port=config.port), flush=True)
    callbacks = load_viewers(sources)
    page = build_app(sources, callbacks)
    import gradio as gr

    # One callback at a time per tab (concurrency groups in build_app): the models, caches and
    # figures are shared, and the machine is small.
    page.queue(default_concurrency_limit=1)
    page.launch(server_name=config.host, server_port=config.port, share=False,
                inbrowser=False, ssr_mode=False, show_error=True, footer_links=[],
                app_kwargs={"middleware": host_check_middleware(config.host)},
                theme=gr.themes.Default(font=["system-ui", "sans-serif"],
                                        font_mono=["ui-monospace", "monospace"]))
