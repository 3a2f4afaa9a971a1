"""Driving the explorer in a real browser: ``pamarm explore`` as its own process, Debian's Chromium
headless through Playwright. The end-to-end tests, the latency benchmark and the README's
screenshot all use it, so that what is measured and shown is what was tested.

Playwright's own browser download is not used (it cannot be fetched everywhere): Playwright drives
the system's Chromium (``/usr/bin/chromium``, Debian's ``chromium`` package) through
``executable_path``. Tested with Playwright 1.66.1 and Chromium 156.0.8078.149.
"""

from __future__ import annotations

import math
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

#: The system Chromium: Debian's ``chromium`` package, or the browser ``PAMARM_CHROMIUM`` names.
CHROMIUM = os.environ.get("PAMARM_CHROMIUM", "/usr/bin/chromium")
#: Flags for a headless Chromium on a machine without a display, a sandbox or outside network:
#: without the background-networking ones it keeps opening connections that a closed network
#: refuses. Playwright adds ``--headless`` and a new empty ``--user-data-dir`` itself.
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")


def browser_unavailable() -> str | None:
    """Why the browser harness cannot run here, or ``None`` if it can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install -e '.[test]')"
    if not os.access(CHROMIUM, os.X_OK):
        return (f"no Chromium at {CHROMIUM} (Debian: apt-get install chromium, which `make test` does when it "
                f"runs as root with apt-get; or set PAMARM_CHROMIUM to a Chromium binary)")
    return None


class ExploreServer:
    """``pamarm explore --port 0 --no-browser`` as a child process; ``url`` once it serves.

    The first start after an install compiles the simulation kernel, hence the long default timeout.
    """

    def __init__(self, *args: str, cwd: str | Path | None = None, timeout: float = 600.0):
        self.args = args
        self.cwd = cwd
        self.timeout = timeout
        self.process: subprocess.Popen | None = None
        self.url: str | None = None
        self._stderr = tempfile.TemporaryFile()

    def start(self) -> "ExploreServer":
        cmd = [sys.executable, "-m", "pamarm.cli", "explore", "--port", "0", "--no-browser", *self.args]
        self.process = subprocess.Popen(cmd, cwd=self.cwd, stdout=subprocess.PIPE, stderr=self._stderr, text=True,
                                        start_new_session=True)
        lines: queue.Queue = queue.Queue()

        def read():
            for line in self.process.stdout:
                lines.put(line)
            lines.put(None)

        threading.Thread(target=read, daemon=True).start()
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                break
            if "serving http" in line:
                self.url = line.split("serving ", 1)[1].split()[0]
                return self
        self.stop()
        raise RuntimeError(f"pamarm explore did not start within {self.timeout:g} s: {self.stderr()}")

    def stderr(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace")[-4000:]

    def stop(self) -> None:
        """Interrupt the server as Ctrl-C would, and wait for it."""
        p = self.process
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

    def __enter__(self) -> "ExploreServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def launch(playwright):
    """The system Chromium, headless, with the flags above."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS), headless=True)


def chromium_version() -> str:
    """``Chromium 156.0...`` as the binary reports it."""
    if not shutil.which(CHROMIUM):
        return "not installed"
    out = subprocess.run([CHROMIUM, "--version"], capture_output=True, text=True, timeout=60)
    return out.stdout.strip()


class ExplorerPage:
    """One browser page on the explorer, with the few actions and readings the tests need."""

    def __init__(self, browser, url: str, *, width: int = 1500, height: int = 1150, timeout: float = 120.0):
        self.context = browser.new_context(viewport={"width": width, "height": height}, accept_downloads=True)
        self.page = self.context.new_page()
        self.page.set_default_timeout(timeout * 1e3)
        self.page.goto(url)
        self.wait_for_run(1)

    def close(self) -> None:
        self.context.close()

    # readings ----------------------------------------------------------------------------------
    def run(self) -> int:
        return int(self.page.locator("table[data-run]").get_attribute("data-run"))

    def wait_for_run(self, run: int) -> None:
        """Until the page shows run ``run`` or a later one."""
        self.page.wait_for_function(
            "(n) => { const d = window.Bokeh && Bokeh.documents.length"
            " && Bokeh.documents[0].get_model_by_name('pamarm-metrics');"
            " const m = d && /data-run='(\\d+)'/.exec(d.text); return m && +m[1] >= n; }", arg=run)

    def command(self) -> str:
        return self.page.locator("code[data-run]").inner_text()

    def wait_for_command(self, text: str) -> None:
        """Until the page's 'the same as' command line reads ``text`` (its run is then drawn)."""
        self.page.wait_for_function(
            "(want) => { const d = Bokeh.documents[0].get_model_by_name('pamarm-metrics');"
            " const m = /<code data-run='\\d+'>([^<]*)<\\/code>/.exec(d.text);"
            " const txt = document.createElement('textarea');"
            " if (!m) return false; txt.innerHTML = m[1]; return txt.value == want; }", arg=text)

    def metrics(self, column: str = "value") -> dict[str, float | None]:
        """The metrics table: ``{key: value}`` at full precision (``column``: value or pinned)."""
        attr = "data-value" if column == "value" else "data-pinned"
        cells = self.page.locator(f"td[{attr}]")
        out = {}
        for i in range(cells.count()):
            cell = cells.nth(i)
            text = cell.get_attribute(attr)
            out[cell.get_attribute("data-key")] = float(text) if text else None
        return out

    def message(self) -> str | None:
        """The one-line message the page shows, or ``None``."""
        return self.page.evaluate(
            "() => { const d = Bokeh.documents[0].get_model_by_name('pamarm-message');"
            " if (!d.visible) return null; const t = document.createElement('textarea'); t.innerHTML = d.text;"
            " return t.value; }")

    def column(self, source: str, name: str) -> list[float]:
        """A column of a data source as the page holds it (``pamarm-current``, ``pamarm-pinned``, ...)."""
        return self.page.evaluate("([s, c]) => Array.from(Bokeh.documents[0].get_model_by_name(s).data[c] || [])",
                                  [source, name])

    # actions -----------------------------------------------------------------------------------
    def press(self, control: str, key: str, times: int = 1) -> None:
        """Move a slider with the keyboard, one step a press (the slider's handle has the focus)."""
        handle = self.page.locator(f".pamarm-control-{control} .noUi-handle")
        for _ in range(times):
            handle.press(key)

    def type_value(self, control: str, value: float | str) -> None:
        """Type a value into a control's number box and press Enter."""
        box = self.page.locator(f".pamarm-control-{control} input")
        box.fill(str(value))
        box.press("Enter")

    def click(self, name: str) -> None:
        self.page.locator(f".pamarm-{name} button").click()

    def download(self, name: str, folder: str | Path) -> Path:
        """Click a download button (``config`` or ``csv``) and save the file into ``folder``."""
        with self.page.expect_download() as info:
            self.click(f"download-{name}")
        d = info.value
        path = Path(folder) / d.suggested_filename
        d.save_as(path)
        return path

    def screenshot(self, path: str | Path, selector: str | None = None) -> bytes:
        target = self.page.locator(selector) if selector else self.page
        kwargs = {} if selector else {"full_page": True}
        return target.screenshot(path=str(path) if path else None, **kwargs)


def count_colour(png: bytes, rgb: tuple[int, int, int], tolerance: int = 40) -> int:
    """Pixels of a PNG within ``tolerance`` (sum of channel differences) of colour ``rgb``."""
    import io

    import matplotlib.image as mpimg
    import numpy as np

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    target = np.array(rgb, dtype=float) / 255.0
    return int(np.count_nonzero(np.abs(img - target).sum(axis=2) * 255.0 <= tolerance))


def hex_rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))


def same_float(a: float | None, b: float | None) -> bool:
    """Equal as the JSON/float text round trip gives them (both undefined counts as equal)."""
    if a is None or b is None:
        return a is None and b is None
    return a == b or (math.isnan(a) and math.isnan(b))
