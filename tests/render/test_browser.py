"""The report's dance player in a real browser: headless Chromium driven over
the DevTools protocol (aiohttp's websocket client). The page must raise no console error or
exception, draw different, non-blank frames at two playback times, swap the motion from its
``<select>``, keep its tables inside the page width, and its ``<audio>`` must last as long as
the motion (within one frame). The screenshot of docs/player.png is written by
``CC_PLAYER_SCREENSHOT=docs/player.png`` on a run of this test.

Chromium is ``CC_CHROMIUM``, else ``chromium`` / ``chromium-browser`` / ``google-chrome`` on PATH
(``scripts/setup.sh dev`` installs Debian's package where it can); without one the test skips
and says why.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "report"))

from player_folders import phrase_folder, song_folder

from cc_motiongen.commands.report import render_report

pytestmark = pytest.mark.slow
aiohttp = pytest.importorskip("aiohttp")
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
TIMEOUT_S = 20.0
VIEW = (900, 1100)


def chromium() -> str:
    found = os.environ.get("CC_CHROMIUM") or next(filter(None, map(shutil.which, BROWSERS)), None)
    if not found:
        pytest.skip(f"no headless browser: none of {BROWSERS} on PATH (scripts/setup.sh dev)")
    return found


class Browser:
    """One headless Chromium and one page, spoken to over the DevTools websocket."""

    def __init__(self, binary: str, profile: str) -> None:
        args = [binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--mute-audio",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-dev-shm-usage", "--remote-debugging-port=0",
                f"--user-data-dir={profile}", f"--window-size={VIEW[0]},{VIEW[1]}",
                "about:blank"]  # fmt: skip
        self.proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
        self.url = self._devtools_url()
        self.events: list[dict[str, Any]] = []
        self.next_id = 0

    def _devtools_url(self) -> str:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            found = re.search(r"DevTools listening on (ws://\S+)", line)
            if found:
                return found.group(1)
        raise RuntimeError(f"chromium exited ({self.proc.wait()}) without a DevTools URL")

    async def open(self) -> None:
        self.session = aiohttp.ClientSession()
        self.ws = await self.session.ws_connect(self.url, max_msg_size=0)
        target = await self.send("Target.createTarget", {"url": "about:blank"})
        attached = await self.send(
            "Target.attachToTarget", {"targetId": target["targetId"], "flatten": True}
        )
        self.page = attached["sessionId"]
        for domain in ("Runtime", "Log", "Page"):
            await self.send(f"{domain}.enable", page=True)

    async def send(self, method: str, params: dict[str, Any] | None = None, page: bool = False):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if page:
            message["sessionId"] = self.page
        await self.ws.send_json(message)
        while True:
            reply = await self.ws.receive_json(timeout=TIMEOUT_S)
            if reply.get("id") == self.next_id:
                assert "error" not in reply, (method, reply["error"])
                return reply["result"]
            self.events.append(reply)

    async def navigate(self, url: str) -> None:
        seen = len(self.events)
        await self.send("Page.navigate", {"url": url}, page=True)
        while not any(e.get("method") == "Page.loadEventFired" for e in self.events[seen:]):
            self.events.append(await self.ws.receive_json(timeout=TIMEOUT_S))

    async def js(self, expression: str) -> Any:
        params = {"expression": expression, "awaitPromise": True, "returnByValue": True}
        reply = await self.send("Runtime.evaluate", params, page=True)
        assert "exceptionDetails" not in reply, reply["exceptionDetails"]
        return reply["result"].get("value")

    def errors(self) -> list[dict[str, Any]]:
        """Uncaught exceptions, error log entries and console.error calls seen so far."""
        out = []
        for e in self.events:
            method, params = e.get("method"), e.get("params", {})
            if method == "Runtime.exceptionThrown":
                out.append(params)
            elif method == "Log.entryAdded" and params["entry"]["level"] == "error":
                out.append(params["entry"])
            elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "assert"):
                out.append(params)
        return out

    async def close(self) -> None:
        await self.ws.close()
        await self.session.close()
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    phrase = phrase_folder(tmp_path_factory.mktemp("phrase"))
    song = song_folder(tmp_path_factory.mktemp("song"))
    for out in (phrase, song):
        render_report(out)
    return {"phrase": phrase / "report.html", "song": song / "report.html"}


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    binary = chromium()
    with tempfile.TemporaryDirectory() as profile:
        b = Browser(binary, profile)
        yield b
        if b.proc.poll() is None:
            b.proc.terminate()
            b.proc.wait(timeout=10)


# Pixels of the figure canvas: a sum over all of RGB, and how many pixels are not background.
PIXELS = """(() => {
  const c = document.getElementById("cc-figure");
  const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let sum = 0, ink = 0;
  for (let i = 0; i < d.length; i += 4) {
    sum += d[i] + d[i + 1] + d[i + 2];
    if (d[i] + d[i + 1] + d[i + 2] < 600) ink++;
  }
  return {sum, ink, url: c.toDataURL().length};
})()"""
SECTION_BOX = """(() => {
  const r = document.getElementById("cc-player").getBoundingClientRect();
  const pad = 8;
  return {x: r.left + scrollX - pad, y: r.top + scrollY - pad,
          width: r.width + 2 * pad, height: r.height + 2 * pad};
})()"""
AUDIO_READY = """new Promise((done) => {
  const a = document.getElementById("cc-audio");
  if (a.readyState >= 1) done(a.duration);
  a.addEventListener("loadedmetadata", () => done(a.duration));
  a.addEventListener("error", () => done(-1));
})"""


async def _player_checks(b: Browser, page: Path) -> dict[str, Any]:
    await b.navigate(page.as_uri())
    found: dict[str, Any] = {"audio_s": await b.js(AUDIO_READY)}
    found["motion_s"] = await b.js("ccPlayer.duration")
    found["fps"] = await b.js("ccPlayer.fps")
    await b.js("ccPlayer.seek(0.5)")
    found["a"] = await b.js(PIXELS)
    found["audio_at"] = await b.js("document.getElementById('cc-audio').currentTime")
    await b.js("ccPlayer.seek(2.9)")
    found["b"] = await b.js(PIXELS)
    await b.js("ccPlayer.select(2)")
    found["other"] = await b.js(PIXELS)
    found["options"] = await b.js("document.querySelectorAll('#cc-choice option').length")
    found["overflow"] = await b.js(
        "document.documentElement.scrollWidth - document.documentElement.clientWidth"
    )
    await b.js("ccPlayer.select(0); ccPlayer.seek(1.0)")
    return found


def test_player_in_headless_chromium(pages: dict[str, Path], browser: Browser) -> None:
    async def run() -> tuple[dict[str, Any], dict[str, Any]]:
        await browser.open()
        try:
            phrase = await _player_checks(browser, pages["phrase"])
            box = await browser.js(SECTION_BOX)
            shot = await browser.send(
                "Page.captureScreenshot", {"format": "png", "clip": {**box, "scale": 1}}, page=True
            )
            phrase["png"] = base64.b64decode(shot["data"])
            await browser.navigate(pages["song"].as_uri())
            song = {
                "audio_s": await browser.js(AUDIO_READY),
                "motion_s": await browser.js("ccPlayer.duration"),
                "overflow": await browser.js(
                    "document.documentElement.scrollWidth - document.documentElement.clientWidth"
                ),
                "phrase_rows": await browser.js(
                    "document.querySelectorAll('.table-wrap.phrases tr').length"
                ),
            }
            return phrase, song
        finally:
            await browser.close()

    phrase, song = asyncio.run(run())
    assert browser.errors() == []
    for found in (phrase, song):
        assert abs(found["audio_s"] - found["motion_s"]) <= 1.0 / 30.0, found
    assert phrase["audio_at"] == pytest.approx(0.5, abs=1e-3)
    a, b, other = phrase["a"], phrase["b"], phrase["other"]
    assert a["ink"] > 500 and b["ink"] > 500  # the skeleton, grid and trail are drawn
    assert a["sum"] != b["sum"]  # a different frame at a different time
    assert other["sum"] != b["sum"]  # another candidate, another pose
    assert phrase["options"] == 4
    assert phrase["overflow"] == 0 and song["overflow"] == 0  # tables scroll inside the page
    assert song["phrase_rows"] == 3  # header + two phrases
    assert phrase["png"].startswith(b"\x89PNG")
    target = os.environ.get("CC_PLAYER_SCREENSHOT")
    if target:
        Path(target).write_bytes(phrase["png"])
    print(json.dumps({k: v for k, v in phrase.items() if k != "png"}))
