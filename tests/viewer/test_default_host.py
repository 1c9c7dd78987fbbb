"""`rap view` serves on the loopback interface unless --host says otherwise."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from rapcli.main import app

pytest.importorskip("gradio")


class _Page:
    """Stands in for the Gradio page: records how it is launched."""

    def __init__(self, launched: dict[str, Any]) -> None:
        self.launched = launched

    def queue(self, **kwargs: Any) -> _Page:
        return self

    def launch(self, **kwargs: Any) -> None:
        self.launched.update(kwargs)


@pytest.mark.parametrize(("args", "host", "warned"),
                         [([], "127.0.0.1", False), (["--host", "0.0.0.0"], "0.0.0.0", True)],
                         ids=["default-loopback", "explicit-all-interfaces"])
def test_rap_view_binds_the_loopback_interface_by_default(
    shards_dir: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], host: str,
    warned: bool,
) -> None:
    import viewer.app

    launched: dict[str, Any] = {}
    monkeypatch.setattr(viewer.app, "load_viewers", lambda sources: None)
    monkeypatch.setattr(viewer.app, "build_app", lambda sources, callbacks: _Page(launched))
    result = CliRunner().invoke(app, ["view", "--shards", str(shards_dir), *args])
    assert result.exit_code == 0, result.output
    assert launched["server_name"] == host and launched["share"] is False
    assert ("WARNING" in result.output) is warned
