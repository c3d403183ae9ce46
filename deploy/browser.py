"""Headless Chromium for the studio's browser tests and the demo's screenshots, driven over
the DevTools protocol (CDP).

``find_chromium`` finds the Debian package's binary, installing ``chromium`` and
``chromium-driver`` with apt when running as root and they are missing (CI's fresh machine);
tests skip when neither works. ``Browser`` starts Chromium headless with an empty profile,
opens one page, records every network request the page makes, evaluates JavaScript and takes
screenshots. Everything it waits for is bounded; ``close`` ends the process it started.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import time
import urllib.request
from contextlib import ExitStack
from pathlib import Path
from typing import Any, Final
from urllib.parse import urlparse

from websockets.sync.client import ClientConnection, connect

CHROMIUM_CANDIDATES: Final[tuple[str, ...]] = ("/usr/bin/chromium", "chromium", "chromium-browser")
APT_PACKAGES: Final[tuple[str, ...]] = ("chromium", "chromium-driver")
APT_TIMEOUT_S: Final[float] = 900.0
"""An apt install of Chromium is about 480 MB (115 Debian packages)."""

START_TIMEOUT_S: Final[float] = 30.0
CALL_TIMEOUT_S: Final[float] = 30.0
CDP_MAX_MESSAGE_BYTES: Final[int] = 64 * 2**20
"""A screenshot comes back base64 in one CDP message; websockets' default limit is 1 MiB."""

CHROMIUM_FLAGS: Final[tuple[str, ...]] = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--enable-unsafe-swiftshader",  # WebGL on the CPU (SwiftShader), no GPU here
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)

LOCAL_SCHEMES: Final[frozenset[str]] = frozenset({"data", "blob", "about", "chrome"})


def _which() -> str | None:
    for candidate in CHROMIUM_CANDIDATES:
        found = shutil.which(candidate)
        if found is not None:
            return found
    return None


def find_chromium(install: bool = True) -> str | None:
    """The Chromium binary; apt-installs it first when missing, running as root with apt."""
    found = _which()
    if found is not None or not install:
        return found
    apt = shutil.which("apt-get")
    if apt is None or os.geteuid() != 0:
        return None
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    try:
        subprocess.run([apt, "update"], env=env, check=True, timeout=APT_TIMEOUT_S)
        subprocess.run(
            [apt, "install", "-y", "--no-install-recommends", *APT_PACKAGES],
            env=env,
            check=True,
            timeout=APT_TIMEOUT_S,
        )
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError):
        return None
    return _which()


def non_local_requests(urls: list[str]) -> list[str]:
    """The URLs among ``urls`` that go anywhere but 127.0.0.1 (data:, blob: stay local)."""
    out = []
    for url in urls:
        parsed = urlparse(url)
        if parsed.scheme in LOCAL_SCHEMES:
            continue
        if parsed.hostname != "127.0.0.1":
            out.append(url)
    return out


class Browser:
    """One headless Chromium with one page, over CDP. Use as a context manager."""

    def __init__(self, binary: str, profile_dir: Path, window_px: tuple[int, int] = (1280, 800)):
        profile_dir.mkdir(parents=True, exist_ok=True)
        if any(profile_dir.iterdir()):
            raise ValueError(f"{profile_dir} is not an empty profile folder")
        self.requests: list[str] = []
        """Every URL the page asked for (Network.requestWillBeSent, webSocketCreated)."""
        self._next_id = 0
        self._events: list[dict[str, Any]] = []
        self._stack = ExitStack()
        self._process = subprocess.Popen(
            [
                binary,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile_dir}",
                f"--window-size={window_px[0]},{window_px[1]}",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            port = self._devtools_port(profile_dir / "DevToolsActivePort")
            self._ws = self._page_socket(port)
            self.send("Network.enable")
            self.send("Page.enable")
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _devtools_port(self, path: Path) -> int:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                raise RuntimeError(f"chromium exited with code {self._process.returncode}")
            if path.is_file():
                first = path.read_text().split("\n", 1)[0].strip()
                if first.isdigit():
                    return int(first)
            time.sleep(0.1)
        raise TimeoutError(f"chromium wrote no {path.name} within {START_TIMEOUT_S:g} s")

    def _page_socket(self, port: int) -> ClientConnection:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                targets = json.loads(r.read())
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                url = pages[0]["webSocketDebuggerUrl"]
                conn = connect(url, max_size=CDP_MAX_MESSAGE_BYTES, open_timeout=10)
                self._stack.callback(conn.close)
                return conn
            time.sleep(0.1)
        raise TimeoutError("chromium opened no page target")

    def _record(self, message: dict[str, Any]) -> None:
        method = message.get("method")
        params = message.get("params", {})
        if method == "Network.requestWillBeSent":
            self.requests.append(params["request"]["url"])
        elif method == "Network.webSocketCreated":
            self.requests.append(params["url"])
        self._events.append(message)

    def send(self, method: str, timeout_s: float = CALL_TIMEOUT_S, **params: Any) -> Any:
        """One CDP command; its result. Events that arrive meanwhile are recorded."""
        self._next_id += 1
        call_id = self._next_id
        self._ws.send(json.dumps({"id": call_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{method}: no answer within {timeout_s:g} s")
            message = json.loads(self._ws.recv(timeout=left))
            if message.get("id") == call_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self._record(message)

    def pump(self, seconds: float) -> None:
        """Record events for ``seconds`` without sending anything."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._record(json.loads(self._ws.recv(timeout=left)))
            except TimeoutError:
                return

    def navigate(self, url: str, timeout_s: float = START_TIMEOUT_S) -> None:
        """Open ``url`` and wait for its load event."""
        self._events.clear()
        self.send("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        while not any(e.get("method") == "Page.loadEventFired" for e in self._events):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not load within {timeout_s:g} s")
            self.pump(0.2)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.send(
            "Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:60]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float) -> Any:
        """Poll a JavaScript expression until it is truthy; its value."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"{expression[:60]} stayed false for {timeout_s:g} s")
            self.pump(0.2)

    def click_button(self, label: str) -> None:
        """Click the page's <button> whose text is ``label``."""
        found = self.evaluate(
            "(() => { const b = [...document.querySelectorAll('button')]"
            f".find(e => e.textContent.trim() === {json.dumps(label)});"
            " if (!b || b.disabled) return false; b.click(); return true; })()"
        )
        if not found:
            raise LookupError(f"no enabled button {label!r} on the page")

    def set_file(self, selector: str, path: Path) -> None:
        """Choose ``path`` in the page's file input ``selector`` (what a file dialog does)."""
        root = self.send("DOM.getDocument", depth=-1, pierce=True)["root"]["nodeId"]
        node = self.send("DOM.querySelector", nodeId=root, selector=selector)["nodeId"]
        if not node:
            raise LookupError(f"no {selector} on the page")
        self.send("DOM.setFileInputFiles", files=[str(path.resolve())], nodeId=node)

    def screenshot(self, path: Path) -> Path:
        """A PNG of the page as it is now."""
        data = self.send("Page.captureScreenshot", format="png")["data"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        """Close the socket and end Chromium (SIGTERM, then SIGKILL after 10 s)."""
        self._stack.close()
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()


RENDER_SETTLE_S: Final[float] = 3.0
"""Time a page gets to draw a change before a screenshot (WebGL on SwiftShader, 2 cores)."""


def page_screenshot(page: Browser, path: Path, settle_s: float = RENDER_SETTLE_S) -> Path:
    """Let the studio's page draw, close viser's "software WebGL" notice, take a PNG."""
    page.pump(settle_s)
    page.evaluate(
        "[...document.querySelectorAll('button')].filter(b => b.textContent.trim() === ''"
        " && b.parentElement && b.parentElement.textContent.includes('Software WebGL'))"
        ".forEach(b => b.click())"
    )
    page.pump(0.5)
    return page.screenshot(path)


def scroll_to_button(page: Browser, label: str) -> None:
    """Scroll the page's control panel to the button labelled ``label``."""
    page.evaluate(
        "[...document.querySelectorAll('button')]"
        f".filter(b => b.textContent.trim() === {label!r})"
        ".forEach(b => b.scrollIntoView({block: 'center'}))"
    )
