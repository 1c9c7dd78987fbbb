"""A small headless-Chromium driver over the DevTools protocol (websocket-client, no webdriver).

Uses the system's Chromium (Debian's `chromium` package); nothing is downloaded.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a Chromium binary ($RAP_CHROMIUM first), or None."""
    env = os.environ.get("RAP_CHROMIUM")
    if env and Path(env).is_file():
        return env
    for name in CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


class Browser:
    """One headless Chromium with one page, driven over its DevTools websocket.

    Args:
        binary: the Chromium executable.
        profile_dir: an empty folder for the throw-away profile.
        width: window width, pixels.
        height: window height, pixels.
    """

    def __init__(self, binary: str, profile_dir: Path, width: int = 1400,
                 height: int = 1800) -> None:
        import websocket

        self.process = subprocess.Popen(
            [binary, "--headless=new", "--no-sandbox", "--disable-gpu",
             "--disable-dev-shm-usage", "--no-first-run", "--no-default-browser-check",
             "--disable-extensions", "--disable-background-networking",
             f"--user-data-dir={profile_dir}", "--remote-debugging-port=0",
             "--remote-allow-origins=*", f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = profile_dir / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not port_file.is_file() or not port_file.read_text().strip():
            if time.monotonic() > deadline or self.process.poll() is not None:
                self.close()
                raise RuntimeError(f"{binary} did not open its DevTools port")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=60,
                                              suppress_origin=True)
        self._id = 0
        self.send("Page.enable")
        self.send("Runtime.enable")
        self.errors: list[str] = []

    def send(self, method: str, **params: Any) -> dict[str, Any]:
        """Call a DevTools method and return its result (events met meanwhile are kept)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return dict(message.get("result", {}))
            if message.get("method") == "Runtime.exceptionThrown":
                details = message["params"]["exceptionDetails"]
                self.errors.append(str(details.get("exception", {}).get("description",
                                                                        details.get("text"))))

    def evaluate(self, expression: str) -> Any:
        """Value of a JavaScript expression in the page."""
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout_s: float, what: str) -> Any:
        """Poll a JavaScript expression until it is truthy; its value."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.25)
        raise TimeoutError(f"waited {timeout_s:.0f} s for {what}")

    def click(self, x: float, y: float) -> None:
        """A left click at page coordinates (CSS pixels)."""
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                      clickCount=1)

    def screenshot(self, path: Path) -> Path:
        """Save a PNG of the whole page."""
        import base64

        data = self.send("Page.captureScreenshot", format="png", captureBeyondViewport=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data["data"]))
        return path

    def close(self) -> None:
        """Close the connection and end the browser process (and only it)."""
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()


def screenshot_tab(binary: str, url: str, tab: str, image_id: str, out: Path,
                   profile_dir: Path) -> Path:
    """Open `url`, click the tab named `tab`, wait for the image `#image_id`, save a PNG."""
    browser = Browser(binary, profile_dir)
    try:
        browser.send("Page.navigate", url=url)
        browser.wait_for("document.querySelector('button[role=tab]') !== null", 120, "the page")
        browser.evaluate("Array.from(document.querySelectorAll('button[role=tab]'))"
                         f".find(b => b.innerText.trim() === {json.dumps(tab)}).click()")
        browser.wait_for(f"(() => {{ const e = document.querySelector('#{image_id}'); "
                         "const i = e && e.querySelector('img'); if (e && !i) "
                         "return e.innerText.trim().length > 0; "
                         "return i && i.complete && i.naturalWidth > 0; })()", 180, image_id)
        time.sleep(1.0)  # let the numbers beside the image settle
        return browser.screenshot(out)
    finally:
        browser.close()


if __name__ == "__main__":
    # python -m tests.viewer.cdp URL TAB IMAGE_ID OUT.png: a screenshot of a running `rap view`
    import sys
    import tempfile

    url, tab, image_id, out = sys.argv[1:5]
    chromium = find_chromium()
    if chromium is None:
        raise SystemExit("no Chromium found (apt-get install -y chromium, or set RAP_CHROMIUM)")
    with tempfile.TemporaryDirectory() as profile:
        print(screenshot_tab(chromium, url, tab, image_id, Path(out), Path(profile)))
