"""Headless Chromium driven through the DevTools protocol over a pipe (``--remote-debugging-pipe``: JSON
messages separated by NUL on file descriptors 3 and 4), with the standard library only: no WebDriver, no
websocket client, nothing fetched at test time.

    with Chromium() as browser:
        page = browser.open(Path("report.html"))
        page.errors       # console errors, uncaught exceptions, failed loads (as text)
        page.requests     # every URL the page asked for
        page.evaluate("document.title")
        page.screenshot(Path("shot.png"), selector="#table1")
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

BINARIES = ("chromium", "chromium-browser", "google-chrome")
TIMEOUT_S = 60.0


class BrowserError(RuntimeError):
    """Chromium is missing, died, or did not answer in time."""


def find_chromium() -> str | None:
    """The path of a Chromium executable on PATH, or None."""
    return next((p for p in map(shutil.which, BINARIES) if p), None)


class Chromium:
    """One headless Chromium process; `open` loads a page in a new tab and collects what it reports."""

    def __init__(self, binary: str | None = None, width: int = 1440, height: int = 900):
        self.binary = binary or find_chromium()
        if self.binary is None:
            raise BrowserError(f"no Chromium found on PATH (looked for {', '.join(BINARIES)})")
        self.width, self.height = width, height
        self._id = 0
        self._buffer = b""
        self._events: list[dict] = []

    def __enter__(self) -> Chromium:
        self._profile = tempfile.TemporaryDirectory(prefix="avp-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds() -> None:  # the protocol's descriptors: 3 the browser reads, 4 it writes (inheritable)
            read, write = os.dup(to_child_r), os.dup(from_child_w)  # above 4: dup2 onto 3 and 4 never aliases
            os.dup2(read, 3)
            os.dup2(write, 4)

        args = [
            self.binary,
            "--headless",
            "--remote-debugging-pipe",
            "--no-sandbox",  # root in a container has no user namespace for the sandbox
            "--disable-gpu",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--mute-audio",
            f"--user-data-dir={self._profile.name}",
            f"--window-size={self.width},{self.height}",
            "about:blank",
        ]
        self._proc = subprocess.Popen(
            args,
            preexec_fn=fds,
            close_fds=False,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self.call("Target.setDiscoverTargets", discover=True)
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except BrowserError:
            pass
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        for fd in (self._to_child, self._from_child):
            os.close(fd)
        if self._proc.stderr is not None:
            self._proc.stderr.close()
        self._profile.cleanup()

    # ------------------------------------------------------------------------------------------ protocol

    def send(self, method: str, session: str | None = None, **params) -> int:
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if session is not None:
            message["sessionId"] = session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        return self._id

    def _read(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError("Chromium did not answer in time")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if ready:
                chunk = os.read(self._from_child, 1 << 20)
                if not chunk:
                    raise BrowserError(f"Chromium exited (code {self._proc.poll()})")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, session: str | None = None, timeout: float = TIMEOUT_S, **params) -> dict:
        """Send a command and return its result; events that arrive meanwhile are kept for `wait_for`."""
        wanted = self.send(method, session, **params)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._read(deadline)
            if msg.get("id") == wanted:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message')}")
                return msg.get("result", {})
            if "method" in msg:
                self._events.append(msg)

    def wait_for(self, method: str, session: str, timeout: float = TIMEOUT_S) -> dict:
        deadline = time.monotonic() + timeout
        seen = 0
        while True:
            for msg in self._events[seen:]:
                if msg.get("method") == method and msg.get("sessionId") == session:
                    return msg
            seen = len(self._events)
            self._events.append(self._read(deadline))

    def events(self, session: str) -> list[dict]:
        return [m for m in self._events if m.get("sessionId") == session]

    # ------------------------------------------------------------------------------------------ pages

    def open(self, path: Path, timeout: float = TIMEOUT_S) -> Page:
        """Load `path` (a local file) in a new tab and wait for its load event."""
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            session,
            width=self.width,
            height=self.height,
            deviceScaleFactor=1,
            mobile=False,
        )
        self.call("Page.navigate", session, url=Path(path).resolve().as_uri())
        self.wait_for("Page.loadEventFired", session, timeout)
        return Page(self, session)


class Page:
    """A loaded tab: what it reported, and evaluation and screenshots in it."""

    def __init__(self, browser: Chromium, session: str):
        self.browser, self.session = browser, session

    def evaluate(self, expression: str, timeout: float = TIMEOUT_S):
        """The value of a JavaScript expression (a promise is awaited); an exception in it is a `BrowserError`."""
        result = self.browser.call(
            "Runtime.evaluate",
            self.session,
            timeout=timeout,
            expression=expression,
            awaitPromise=True,
            returnByValue=True,
        )
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            raise BrowserError(f"{expression}: {details.get('exception', {}).get('description') or details}")
        return result["result"].get("value")

    @property
    def errors(self) -> list[str]:
        """Console errors and assertions, uncaught exceptions and errors the browser logged (a failed load)."""
        out = []
        for m in self.browser.events(self.session):
            p = m.get("params", {})
            if m["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(
                    "console."
                    + p["type"]
                    + ": "
                    + " ".join(str(a.get("value", a.get("description"))) for a in p.get("args", []))
                )
            elif m["method"] == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append("exception: " + str(d.get("exception", {}).get("description") or d.get("text")))
            elif m["method"] == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                e = p["entry"]
                out.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".strip())
            elif m["method"] == "Network.loadingFailed":
                out.append(f"failed load: {p.get('errorText')} ({p.get('type')})")
        return out

    @property
    def requests(self) -> list[str]:
        """Every URL the page requested (the page itself first)."""
        return [
            m["params"]["request"]["url"]
            for m in self.browser.events(self.session)
            if m["method"] == "Network.requestWillBeSent"
        ]

    def centre_of(self, selector: str) -> tuple[float, float]:
        """Scroll the first element matching `selector` to the middle of the viewport; its centre there."""
        box = self.evaluate(
            f"(() => {{ const el = document.querySelector({json.dumps(selector)});"
            " el.scrollIntoView({block: 'center'}); const r = el.getBoundingClientRect();"
            " return [r.left + r.width / 2, r.top + r.height / 2]; })()"
        )
        return float(box[0]), float(box[1])

    def mouse(self, kind: str, x: float, y: float) -> None:
        """A mouse event at viewport position (x, y): ``mouseMoved``, or ``click`` (press and release)."""
        if kind == "click":
            for event in ("mousePressed", "mouseReleased"):
                self.browser.call(
                    "Input.dispatchMouseEvent", self.session, type=event, x=x, y=y, button="left", clickCount=1
                )
        else:
            self.browser.call("Input.dispatchMouseEvent", self.session, type=kind, x=x, y=y)

    def screenshot(
        self, path: Path, selector: str | None = None, max_height: int = 12000, in_view: bool = False
    ) -> Path:
        """A PNG of the whole page, or of the element `selector`, at most `max_height` CSS pixels tall;
        `in_view`: of what the viewport shows, as it is (a hover label stays: no re-layout for the capture)."""
        if selector is None:
            box = self.evaluate(
                "({x: 0, y: 0, width: document.documentElement.scrollWidth,"
                " height: document.documentElement.scrollHeight})"
            )
        else:
            box = self.evaluate(
                f"(() => {{ const r = document.querySelector({json.dumps(selector)}).getBoundingClientRect();"
                " return {x: r.left + window.scrollX, y: r.top + window.scrollY,"
                " width: r.width, height: r.height}; })()"
            )
        clip = {**box, "height": min(box["height"], max_height), "scale": 1}
        shot = self.browser.call(
            "Page.captureScreenshot", self.session, format="png", clip=clip, captureBeyondViewport=not in_view
        )
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(shot["data"]))
        return path
