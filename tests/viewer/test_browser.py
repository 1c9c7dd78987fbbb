"""Real-browser test: `rap view` on the fixtures, driven by headless Chromium.

Starts the real command (a subprocess) on the preprocessed fixtures and a tiny trained
didactic pair, opens the page in headless Chromium (DevTools protocol, `tests/viewer/cdp.py`),
moves the sigma slider with a mouse click, and checks that the forecast image changes, that
the numbers follow the new sigma, and that no error shows. It also checks that the server
refuses to hand out files outside its own image cache.

The browser: $RAP_CHROMIUM, or `chromium` on the PATH; where none is found and this runs as
root with apt-get, the test installs Debian's `chromium` package (set RAP_NO_BROWSER_INSTALL=1
to forbid that). It is skipped, saying why, only where no browser can be had.

Screenshots: `RAP_VIEWER_SCREENSHOTS=DIR pytest tests/viewer/test_browser.py` writes
viewer-didactic.png (at sigma 0.95, before the move), viewer-womd.png and viewer-shards.png to
DIR; with `bash scripts/demo.sh` run first, the page shows the demo's didactic-tiny pair
(runs/demo/didactic) instead of the test's smaller one.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import REPO_ROOT
from tests.viewer.cdp import Browser, find_chromium

pytestmark = pytest.mark.slow

IMAGE = ("(() => {{ const i = document.querySelector('#{id} img'); "
         "return i && i.complete && i.naturalWidth > 0 ? i.src : null; }})()")
TOASTS = ("Array.from(document.querySelectorAll('[data-testid=toast-body], .toast-body'))"
          ".map(e => e.innerText)")


def _chromium() -> str:
    found = find_chromium()
    if found:
        return found
    why = "no Chromium found (set RAP_CHROMIUM, or apt-get install -y chromium)"
    if os.environ.get("RAP_NO_BROWSER_INSTALL") or not shutil.which("apt-get") or \
            os.geteuid() != 0:
        pytest.skip(why)
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
        done = subprocess.run(command, capture_output=True, text=True, timeout=900)
        if done.returncode != 0:
            pytest.skip(f"{why}; installing it failed: {done.stderr.strip()[-300:]}")
    found = find_chromium()
    if not found:
        pytest.skip(why)
    return found


def _didactic_pair(tmp: Path) -> tuple[Path, Path]:
    """The demo's tiny pair when present, else a smaller one trained here (seconds)."""
    demo = REPO_ROOT / "runs" / "demo" / "didactic"
    if (demo / "cvae" / "best.pt").is_file() and (demo / "biaser" / "best.pt").is_file():
        return demo / "cvae", demo / "biaser"
    from models.didactic.presets import PRESETS_DIR
    from rapcli.main import app

    raw = json.loads((PRESETS_DIR / "didactic-tiny.json").read_text())
    raw["data"] = {"train_size": 400, "val_size": 100, "cache_dir": str(tmp / "data")}
    raw["cvae"]["epochs"] = 2
    raw["biaser"].update({"epochs": 2, "k1": 32, "k2": 4})
    preset = tmp / "tiny.json"
    preset.write_text(json.dumps(raw))
    runner = CliRunner()
    for args in (["train", "cvae", "--preset", str(preset), "--out", str(tmp / "cvae")],
                 ["train", "biaser", "--preset", str(preset), "--cvae", str(tmp / "cvae"),
                  "--out", str(tmp / "biaser")]):
        result = runner.invoke(app, [*args, "--no-progress"])
        assert result.exit_code == 0, result.output
    return tmp / "cvae", tmp / "biaser"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _status(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return int(response.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


@pytest.fixture(scope="module")
def server(shards_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """`rap view` running on a free port; its URL."""
    chromium = _chromium()  # before the slow part: skip early
    assert chromium
    cvae, biaser = _didactic_pair(tmp_path_factory.mktemp("didactic"))
    port = _free_port()
    log = tmp_path_factory.mktemp("server") / "rap-view.log"
    env = os.environ | {"OMP_NUM_THREADS": "1", "GRADIO_ANALYTICS_ENABLED": "False"}
    with log.open("w") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "rapcli.main", "view", "--shards", str(shards_dir),
             "--cvae", str(cvae), "--biaser", str(biaser), "--port", str(port)],
            stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO_ROOT)
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + 240
        while True:
            if process.poll() is not None:
                pytest.fail(f"rap view exited ({process.returncode}):\n{log.read_text()}")
            try:
                if _status(url) == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"rap view did not answer in 240 s:\n{log.read_text()}")
            time.sleep(0.5)
        yield url
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Browser]:
    b = Browser(_chromium(), tmp_path / "profile")
    try:
        yield b
    finally:
        b.close()


def test_sigma_slider_redraws_the_forecasts(server: str, browser: Browser) -> None:
    shots = os.environ.get("RAP_VIEWER_SCREENSHOTS")
    browser.send("Page.navigate", url=server)
    first = browser.wait_for(IMAGE.format(id="didactic-scene"), 120, "the didactic image")
    numbers = browser.evaluate("document.querySelector('#didactic-numbers').innerText")
    assert "sigma 0.95" in numbers
    if shots:
        browser.screenshot(Path(shots) / "viewer-didactic.png")
    box = browser.evaluate(
        "(() => { const r = document.querySelector('#didactic-sigma input[type=range]')"
        ".getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()")
    browser.click(box[0] + 0.1 * box[2], box[1] + box[3] / 2)  # a user's click at 10%
    sigma = float(browser.evaluate(
        "document.querySelector('#didactic-sigma input[type=number]').value"))
    assert 0.0 < sigma < 0.3
    changed = IMAGE.format(id="didactic-scene").replace(
        "? i.src : null", f"&& i.src !== {json.dumps(first)} ? i.src : null")
    browser.wait_for(changed, 120, "the forecast image to change after the sigma move")
    browser.wait_for(
        f"document.querySelector('#didactic-numbers').innerText.includes('sigma {sigma:g}')",
        60, f"the numbers at sigma {sigma:g}")
    assert browser.evaluate("document.querySelector('#didactic-error').innerText").strip() == ""
    assert browser.evaluate(TOASTS) == []
    assert browser.errors == []
    # The WOMD tab lists the fixture's samples and draws one (no WOMD model given).
    browser.evaluate("Array.from(document.querySelectorAll('button[role=tab]'))"
                     ".find(b => b.innerText.trim() === 'WOMD').click()")
    sample = browser.wait_for("document.querySelector('#womd-sample input')?.value", 60,
                              "the sample list")
    assert sample.startswith("0: synthetic-")
    browser.wait_for(IMAGE.format(id="womd-scene"), 120, "the WOMD scene image")
    assert "No WOMD checkpoints given" in browser.evaluate(
        "document.querySelector('#womd-numbers').innerText")
    assert browser.evaluate(TOASTS) == []
    if shots:
        browser.screenshot(Path(shots) / "viewer-womd.png")
        browser.evaluate("Array.from(document.querySelectorAll('button[role=tab]'))"
                         ".find(b => b.innerText.trim() === 'Shards').click()")
        browser.wait_for("document.querySelector('#shard-overview')?.innerText"
                         ".includes('Skip reasons')", 30, "the overview")
        browser.screenshot(Path(shots) / "viewer-shards.png")


def test_server_hands_out_no_other_file(server: str, shards_dir: Path) -> None:
    shard = next(shards_dir.glob("*.parquet"))
    for path in (shard, shards_dir / "manifest.json", Path("/etc/passwd"),
                 REPO_ROOT / "pyproject.toml"):
        assert _status(f"{server}gradio_api/file={path}") in (403, 404), path
