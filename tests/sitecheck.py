"""Load a static site in headless Chromium over the DevTools protocol and report what is broken.

Chromium is started with its own command line (``--headless --remote-debugging-port=0``)
and driven through one WebSocket (``websockets``); every host name resolves to nothing,
so a page that needs the network fails here. For each page: JavaScript exceptions and
console errors, failed loads (a missing image, style sheet or script), images that did
not decode, and internal links whose file or ``#anchor`` does not exist; a full-page
screenshot is saved.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")

_PAGE_STATE = """(() => {
  const imgs = [...document.images];
  return {
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src')),
    links: [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href')),
    external: [...document.querySelectorAll('script[src], link[href], img[src], iframe[src]')]
      .map(e => e.getAttribute('src') || e.getAttribute('href'))
      .filter(u => /^(https?:)?\\/\\//.test(u)),
    height: Math.ceil(Math.max(document.documentElement.scrollHeight, document.body.scrollHeight)),
    title: document.title,
  };
})()"""


def find_chromium() -> str | None:
    """``$CHROMIUM``, else the first Chromium/Chrome on ``PATH``."""
    if os.environ.get("CHROMIUM"):
        return shutil.which(os.environ["CHROMIUM"]) or None
    for name in CANDIDATES:
        if path := shutil.which(name):
            return path
    return None


class _Ids(HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("id", "name") and value:
                self.ids.add(value)


def html_ids(path: Path) -> set[str]:
    parser = _Ids()
    parser.feed(path.read_text(encoding="utf-8", errors="replace"))
    return parser.ids


def broken_links(page: Path, links: list[str], site: Path) -> list[str]:
    """The internal links of ``page`` (relative or ``file:``) whose file is missing, lies
    outside ``site``, or lacks the ``#anchor``."""
    bad = []
    for link in links:
        parts = urlsplit(link)
        if parts.scheme in ("http", "https", "mailto", "data", "javascript"):
            continue
        if parts.scheme == "file":
            target = Path(unquote(parts.path))
        elif parts.path:
            target = (page.parent / unquote(parts.path)).resolve()
        else:
            target = page
        if target.is_dir():
            target = target / "index.html"
        if not target.is_file() or not target.resolve().is_relative_to(site.resolve()):
            bad.append(f"{link}: no such file")
        elif (parts.fragment and target.suffix == ".html"  # an id may itself be percent-encoded (nbconvert's)
              and not {parts.fragment, unquote(parts.fragment)} & html_ids(target)):
            bad.append(f"{link}: no #{parts.fragment} in {target.name}")
    return bad


class Chromium:
    """One headless Chromium and one tab; use as a context manager."""

    def __init__(self, binary: str, width: int = 1280, timeout_s: float = 60.0):
        self.binary, self.width, self.timeout_s = binary, width, timeout_s
        self._id = 0
        self.events: list[dict] = []

    def __enter__(self):
        from contextlib import ExitStack

        from websockets.sync.client import connect

        self.stack = ExitStack()
        self.profile = tempfile.mkdtemp(prefix="thesislib-chromium-")
        self.proc = subprocess.Popen(
            [self.binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--hide-scrollbars",
             "--force-device-scale-factor=1", "--host-resolver-rules=MAP * ~NOTFOUND",
             f"--user-data-dir={self.profile}", "--remote-debugging-port=0", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self.profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout_s
        while not (port_file.exists() and len(port_file.read_text().split()) >= 2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise RuntimeError(f"{self.binary} did not start its DevTools endpoint")
            time.sleep(0.1)
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
            targets = json.load(resp)
        page = next(t for t in targets if t.get("type") == "page")
        self.ws = self.stack.enter_context(connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10))
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        return self

    def __exit__(self, *exc):
        self.stack.close()  # the WebSocket
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def send(self, method: str, params: dict | None = None) -> dict:
        self._id += 1
        my_id = self._id
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + self.timeout_s
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def wait_for(self, event: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not any(e["method"] == event for e in self.events):
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if "method" in msg:
                self.events.append(msg)

    def drain(self, seconds: float) -> None:
        """Collect the events that arrive in the next ``seconds`` (late errors)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                msg = json.loads(self.ws.recv(timeout=left))
            except TimeoutError:
                return
            if "method" in msg:
                self.events.append(msg)

    def check(self, page: Path, site: Path, screenshot: Path | None = None) -> dict:
        """Load ``page`` and return ``{"problems": [...], "images": n, "links": n, "title": ...}``."""
        self.events = []
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": self.width, "height": 900, "deviceScaleFactor": 1, "mobile": False})
        self.send("Page.navigate", {"url": page.resolve().as_uri()})
        self.wait_for("Page.loadEventFired")
        self.drain(0.3)
        state = self.send("Runtime.evaluate", {"expression": _PAGE_STATE, "returnByValue": True})["result"]["value"]
        problems = []
        for e in self.events:
            p = e.get("params", {})
            if e["method"] == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                problems.append("JavaScript error: " + (d.get("exception", {}).get("description") or d.get("text", "")))
            elif e["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                problems.append("console error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                             for a in p.get("args", [])))
            elif e["method"] == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                entry = p["entry"]
                problems.append(f"error: {entry.get('text', '')} {entry.get('url', '')}".strip())
            elif e["method"] == "Network.loadingFailed" and not p.get("canceled"):
                problems.append(f"failed to load: {p.get('errorText', '')} (request {p.get('requestId')})")
        problems += [f"missing image: {src}" for src in state["broken"]]
        problems += [f"broken link: {b}" for b in broken_links(page, state["links"], site)]
        problems += [f"external resource: {u}" for u in state["external"]]
        if screenshot is not None:
            height = max(900, min(int(state["height"]), 16000))
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": self.width, "height": height, "deviceScaleFactor": 1, "mobile": False})
            self.drain(0.2)
            shot = self.send("Page.captureScreenshot", {"format": "png"})
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            screenshot.write_bytes(base64.b64decode(shot["data"]))
        return {"problems": problems, "images": state["images"], "links": len(state["links"]),
                "title": state["title"]}
