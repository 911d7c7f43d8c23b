"""Headless Chromium for the report test, driven through its DevTools protocol (a websocket):
open a page, collect console errors and uncaught exceptions, wait for every `<video>` to load
its metadata, and take a screenshot.

The flags keep a networkless machine quiet (no first-run, sync, component updates or
background requests) and the profile is a fresh folder.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

from websockets.sync.client import connect

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--mute-audio",
    "--hide-scrollbars",
)

# Resolves when every <video> has loaded its metadata or failed (10 s at most); returns what
# each one reports.
VIDEOS_JS = """
(async () => {
  const vids = [...document.querySelectorAll('video')];
  await Promise.all(vids.map(v => new Promise(res => {
    if (v.readyState >= 1 || v.error) return res();
    v.addEventListener('loadedmetadata', res, {once: true});
    v.addEventListener('error', res, {once: true});
    v.querySelectorAll('source').forEach(s => s.addEventListener('error', res, {once: true}));
    v.load();
    setTimeout(res, 10000);
  })));
  return vids.map(v => ({src: v.currentSrc, readyState: v.readyState, networkState: v.networkState,
    duration: v.duration,
    error: v.error ? v.error.code : null, videoWidth: v.videoWidth, videoHeight: v.videoHeight,
    canPlay: v.canPlayType('video/mp4; codecs="avc1.64001E"')}));
})()
"""


def find() -> str | None:
    """The Chromium executable on PATH (Debian's `chromium`), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return name
    return None


class _Page:
    def __init__(self, ws):
        self.ws = ws
        self.n = 0
        self.events: list[dict] = []

    def call(self, method: str, timeout: float = 30.0, **params) -> dict:
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        end = time.time() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.time())))
            if msg.get("id") == self.n:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]
            self.events.append(msg)

    def wait_for(self, method: str, timeout: float = 30.0) -> dict:
        for ev in self.events:
            if ev.get("method") == method:
                return ev
        end = time.time() + timeout
        while time.time() < end:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.time())))
            self.events.append(msg)
            if msg.get("method") == method:
                return msg
        raise TimeoutError(f"no {method} in {timeout} s")


def _errors(events: list[dict]) -> list[str]:
    out = []
    for ev in events:
        m, p = ev.get("method"), ev.get("params", {})
        if m == "Runtime.exceptionThrown":
            out.append(
                "exception: "
                + p["exceptionDetails"].get("text", "")
                + " "
                + str(p["exceptionDetails"].get("exception", {}).get("description", ""))
            )
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(
                "console: " + " ".join(str(a.get("value", a.get("description"))) for a in p["args"])
            )
        elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
            out.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
    return out


def check_page(
    exe: str, page: Path, tmp: Path, screenshot: Path | None = None, width: int = 1360
) -> dict:
    """Loads `page` (a local file) in headless Chromium; returns `{"errors": [...], "videos":
    [...]}` and writes a full-page PNG to `screenshot` if given."""
    profile = Path(tmp) / "chromium-profile"
    profile.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [
            exe,
            *FLAGS,
            f"--user-data-dir={profile}",
            "--remote-debugging-port=0",
            f"--window-size={width},900",
            "about:blank",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        port_file = profile / "DevToolsActivePort"
        end = time.time() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            if proc.poll() is not None or time.time() > end:
                raise RuntimeError(f"{exe} did not start its DevTools endpoint (rc {proc.poll()})")
            time.sleep(0.2)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            targets = [t for t in json.loads(r.read()) if t["type"] == "page"]
        with connect(
            targets[0]["webSocketDebuggerUrl"], max_size=64 * 2**20, open_timeout=20
        ) as ws:
            return _drive(_Page(ws), page, screenshot, width)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _drive(pg: _Page, page: Path, screenshot: Path | None, width: int) -> dict:
    """Navigates, waits for the load event and the videos, screenshots; collects errors."""
    for domain in ("Page", "Runtime", "Log"):
        pg.call(f"{domain}.enable")
    pg.call("Page.navigate", url=Path(page).resolve().as_uri())
    pg.wait_for("Page.loadEventFired", timeout=60)
    res = pg.call(
        "Runtime.evaluate",
        timeout=60,
        expression=VIDEOS_JS,
        awaitPromise=True,
        returnByValue=True,
    )
    videos = res["result"]["value"]
    time.sleep(0.5)  # late console messages
    pg.call("Runtime.evaluate", expression="1")
    if screenshot is not None:
        h = pg.call(
            "Runtime.evaluate",
            expression="document.documentElement.scrollHeight",
            returnByValue=True,
        )
        height = int(h["result"]["value"])
        pg.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        shot = pg.call(
            "Page.captureScreenshot", timeout=60, format="png", captureBeyondViewport=True
        )
        tmp_png = Path(screenshot).with_suffix(".tmp.png")
        tmp_png.write_bytes(base64.b64decode(shot["data"]))
        os.replace(tmp_png, screenshot)
    return {"errors": _errors(pg.events), "videos": videos}
