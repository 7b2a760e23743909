"""hanzi-writer 3.x loads, animates and draws a character that ``calli export`` wrote.

A real browser: Debian's headless Chromium (driven through Debian's chromedriver), hanzi-writer
from the npm registry (pinned, fetched once into calli's cache with ``npm pack``), the page
served by a localhost HTTP server started here. Skipped where Chromium, chromedriver or npm is
missing, or the registry cannot be reached. ``CALLI_KEEP_SCREENSHOTS=DIR`` keeps the screenshots.
"""

from __future__ import annotations

import functools
import http.server
import json
import os
import shutil
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
HW_JS_VERSION = "3.7.3"  # the newest hanzi-writer 3.x
SIZE = 300

pytestmark = pytest.mark.skipif(
    None in (CHROMIUM, CHROMEDRIVER, shutil.which("npm")),
    reason="needs chromium, chromedriver and npm",
)

PAGE = """<!doctype html><html><head><meta charset="utf-8">
<style>html,body{margin:0;padding:0;background:#fff;overflow:hidden}</style>
<script src="hanzi-writer.min.js"></script></head><body><div id="t"></div><script>
const writer = HanziWriter.create('t', 'CHAR', {
  width: SIZE, height: SIZE, padding: 0, showOutline: false, showCharacter: false,
  strokeColor: '#000', strokeAnimationSpeed: 1, delayBetweenStrokes: 200,
  charDataLoader: (c, onLoad, onError) =>
    fetch('char.json').then(r => r.json()).then(onLoad).catch(onError),
});
writer.animateStroke(0, {onComplete: () => {
  window.firstDone = true;
  setTimeout(() => writer.animateCharacter({
    onComplete: () => { document.body.dataset.done = 'yes'; }
  }), 400);
}});
</script></body></html>
"""


@pytest.fixture(scope="module")
def hanzi_writer_js() -> Path:
    from calli.errors import CalliError
    from calli.sources import ensure_npm

    try:
        return ensure_npm("hanzi-writer", HW_JS_VERSION) / "dist" / "hanzi-writer.min.js"
    except CalliError as e:
        pytest.skip(f"hanzi-writer from npm: {e}")


@pytest.fixture(scope="module")
def served(tmp_path_factory, hanzi_writer_js):
    """(base URL, folder, char, exported data) of a page animating an exported glyph."""
    from calli.bench.groundtruth import load_set
    from calli.decompose.methods import make
    from calli.export import hanzi_writer

    glyph = next(g for g in load_set("kaiti200") if g.n_strokes == 5)
    strokes = make("reference+fit")(glyph.image, char=glyph.char)
    data = hanzi_writer(strokes)
    root = tmp_path_factory.mktemp("hw-page")
    shutil.copy(hanzi_writer_js, root / "hanzi-writer.min.js")
    (root / "char.json").write_text(json.dumps(data), encoding="utf-8")
    page = PAGE.replace("CHAR", glyph.char).replace("SIZE", str(SIZE))
    (root / "index.html").write_text(page, encoding="utf-8")
    handler = functools.partial(QuietHandler, directory=str(root))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/index.html", root, glyph.char, data
    finally:
        server.shutdown()


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    f"--window-size={2 * SIZE},{2 * SIZE}",  # the viewport is smaller than the window
]


class Browser:
    """Chromium through chromedriver's W3C WebDriver HTTP API (plain JSON, no client library).

    Real time, not ``--virtual-time-budget``: hanzi-writer animates on requestAnimationFrame,
    which a virtual-time screenshot does not wait for.
    """

    def __init__(self, tmp: Path):
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.proc = subprocess.Popen(
            [CHROMEDRIVER, f"--port={port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        self.base = f"http://127.0.0.1:{port}"
        for _ in range(100):
            try:
                self._call("GET", "/status")
                break
            except OSError:
                time.sleep(0.1)
        profile = tmp / "profile"
        profile.mkdir()
        opts = {"binary": CHROMIUM, "args": [*FLAGS, f"--user-data-dir={profile}"]}
        caps = {"capabilities": {"alwaysMatch": {"goog:chromeOptions": opts}}}
        self.session = self._call("POST", "/session", caps)["sessionId"]

    def _call(self, method: str, path: str, body: dict | None = None):
        import urllib.request

        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(self.base + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.loads(r.read())["value"]

    def go(self, url: str) -> None:
        self._call("POST", f"/session/{self.session}/url", {"url": url})

    def js(self, script: str):
        return self._call(
            "POST", f"/session/{self.session}/execute/sync", {"script": script, "args": []}
        )

    def shot(self, name: str) -> np.ndarray:
        import base64

        from calli.io import read_image_bytes

        png = base64.b64decode(self._call("GET", f"/session/{self.session}/screenshot"))
        keep = os.environ.get("CALLI_KEEP_SCREENSHOTS")
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            (Path(keep) / f"{name}.png").write_bytes(png)
        return read_image_bytes(png)[:SIZE, :SIZE] < 0.5

    def close(self) -> None:
        try:
            self._call("DELETE", f"/session/{self.session}")
        finally:
            self.proc.terminate()
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def run(served, tmp_path_factory):
    """The page loaded, a screenshot early in the animation, and one when it has finished."""
    url, _, _, _ = served
    browser = Browser(tmp_path_factory.mktemp("browser"))
    try:
        browser.go(url)
        t0 = time.monotonic()
        while not browser.js("return window.firstDone === true") and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        early = browser.shot("early")
        while not browser.js("return document.body.dataset.done === 'yes'"):
            assert time.monotonic() - t0 < 60, "the animation did not finish in 60 s"
            time.sleep(0.1)
        time.sleep(0.3)
        final = browser.shot("final")
        yield early, final
    finally:
        browser.close()


def test_final_drawing_matches_the_exported_strokes(served, run):
    from calli.bench.build import outline_mask

    _, _, _, data = served
    _, final = run
    expected = outline_mask(data["strokes"], SIZE)
    iou = (final & expected).sum() / (final | expected).sum()
    assert iou >= 0.85, iou


def test_strokes_appear_one_after_another(served, run):
    from calli.bench.build import outline_mask

    _, _, _, data = served
    early, final = run
    first = outline_mask(data["strokes"][:1], SIZE)
    rest = outline_mask(data["strokes"][1:], SIZE) & ~first
    assert 0 < early.sum() < 0.6 * final.sum()
    assert (early & first).sum() > 0.8 * first.sum()  # the first stroke is drawn
    assert (early & rest).sum() < 0.3 * rest.sum()  # most of the others are not yet
