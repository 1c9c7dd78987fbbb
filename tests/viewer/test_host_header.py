"""The viewer answers only requests addressed to this machine (DNS rebinding refused).

A page of another site can re-point its own name at 127.0.0.1; the browser then sends that
name as Host. The server answers such requests with a bare 400 (nothing of the page). A
--host that is no address of this machine is one line naming --host (not about the port).
"""

from __future__ import annotations

import http.client
import socket
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from rapcli.main import app
from viewer import app as viewer_app
from viewer.app import ServeConfig, allowed_hosts, check_host, host_check_middleware


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _get(port: int, host: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.request("GET", "/config", headers={"Host": host, "Origin": f"http://{host}"})
    response = conn.getresponse()
    body = response.read()
    conn.close()
    return response.status, body


def test_allowed_hosts() -> None:
    assert allowed_hosts("127.0.0.1") == ["127.0.0.1", "::1", "localhost"]
    assert "10.1.2.3" in allowed_hosts("10.1.2.3")
    wildcard = allowed_hosts("0.0.0.0")
    assert socket.gethostname() in wildcard and "evil.example" not in wildcard


def test_a_foreign_host_header_gets_400_and_no_cors(shards_dir: Path) -> None:
    gr = pytest.importorskip("gradio")
    with gr.Blocks() as page:
        gr.Markdown("hello")
    port = _free_port()
    page.launch(server_name="127.0.0.1", server_port=port, prevent_thread_lock=True,
                app_kwargs={"middleware": host_check_middleware("127.0.0.1")}, ssr_mode=False)
    try:
        status, body = _get(port, f"127.0.0.1:{port}")
        assert status == 200 and b"hello" in body  # the page's config
        status, _ = _get(port, f"localhost:{port}")
        assert status == 200
        status, body = _get(port, f"evil.example:{port}")
        assert status == 400 and body == b"Invalid host header"  # nothing of the page
    finally:
        page.close()


def test_serve_installs_the_host_check(monkeypatch: pytest.MonkeyPatch,
                                       shards_dir: Path) -> None:
    pytest.importorskip("gradio")
    seen: dict[str, Any] = {}

    class Page:
        def queue(self, **kwargs: Any) -> None:
            pass

        def launch(self, **kwargs: Any) -> None:
            seen.update(kwargs)

    monkeypatch.setattr(viewer_app, "load_viewers", lambda sources: None)
    monkeypatch.setattr(viewer_app, "build_app", lambda sources, callbacks: Page())
    viewer_app.serve(viewer_app.ViewerSources.from_options(shards_dir), ServeConfig())
    middleware = seen["app_kwargs"]["middleware"]
    assert middleware[0].kwargs["allowed_hosts"] == allowed_hosts("127.0.0.1")


@pytest.mark.parametrize("host", ["999.1.1.1", "8.8.8.8"])
def test_a_host_not_of_this_machine_is_named(host: str, shards_dir: Path) -> None:
    with pytest.raises(ValueError, match=f"--host {host}: not an address"):
        check_host(host)
    pytest.importorskip("gradio")
    result = CliRunner().invoke(app, ["view", "--shards", str(shards_dir), "--host", host])
    assert result.exit_code == 2, result.output
    assert f"--host {host}: not an address" in result.output
    assert "empty port" not in result.output  # not blamed on --port
    assert "Traceback" not in result.output
