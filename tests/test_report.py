"""The HTML report: ``flexlink report DIR``, the default report of ``paper``/``run``, and a real
headless Chromium that opens it (no console error, every plot drawn, a screenshot).

One short paper run (0.1 s simulated) is made once for the module through the CLI; it writes the
report by default. The browser test drives Debian's ``chromium`` through the Chrome DevTools
protocol over ``--remote-debugging-pipe`` (null-terminated JSON on file descriptors 3 and 4), so it
needs nothing beyond the standard library; it is skipped when no Chromium is installed.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import re
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.results.report import REPORT_FILE, build_report, decimate

runner = CliRunner()

PLOT_IDS = [
    "plot-path",
    "plot-joints",
    "plot-elastic",
    "plot-torques",
    "plot-sensitivity",
    "plot-ee-error",
    "plot-estimation",
    "plot-ekf",
    "plot-qp",
]
"""One interactive plot per recorded signal group, in display order."""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short paper run written by ``flexlink paper`` (which builds the report by default)."""
    out = tmp_path_factory.mktemp("paper-run")
    result = runner.invoke(app, ["paper", "--out", str(out), "--duration", "0.1", "--force"])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def report_text(run_dir: Path) -> str:
    return (run_dir / REPORT_FILE).read_text(encoding="utf-8")


def _data_chars(page: str) -> int:
    """Characters of a report besides its inlined plotly.js, which must appear exactly once."""
    import plotly.offline

    bundle = plotly.offline.get_plotlyjs()
    assert page.count(bundle) == 1
    return len(page) - len(bundle)


def test_report_shows_the_stiffness_mass_grid_and_the_margins(report_text: str) -> None:
    section = report_text[report_text.index('<section id="robustness">') :]
    section = section[: section.index("</section>")]
    cells = re.findall(r'<td class="(ok|bad)">([0-9.]+)</td>', section)
    assert len(cells) == 25
    nominal = cells[12]  # E × 1, mass × 1: the loop the controller was designed for is stable
    assert nominal[0] == "ok" and float(nominal[1]) < 1.0
    assert all((cls == "bad") == (float(r) >= 1.0) for cls, r in cells)
    assert "Disk margin at the motors" in section and "dB" in section


# --------------------------------------------------------------------------- the file
def test_paper_writes_the_report_by_default(run_dir: Path, report_text: str) -> None:
    assert (run_dir / REPORT_FILE).is_file()
    # plotly.js (≈ 4.8 MB) is inlined once; the settings, metrics and nine plots of 100 samples
    # take a few hundred kB beside it
    assert 10_000 < _data_chars(report_text) < 1_000_000
    assert not [p.name for p in run_dir.iterdir() if p.name.startswith(".")], "temporary files"


def test_report_is_self_contained_and_has_every_signal_group(report_text: str) -> None:
    assert report_text.startswith("<!DOCTYPE html>")
    # Nothing is loaded from elsewhere: no external scripts, styles, frames or images.
    assert not re.search(r"<script[^>]+\bsrc\s*=", report_text, re.IGNORECASE)
    assert not re.search(r"<link\b", report_text, re.IGNORECASE)
    assert not re.search(r"<(img|iframe)\b[^>]+\bsrc\s*=\s*[\"']?https?:", report_text, re.I)
    assert "plotly.js" in report_text.lower() or "Plotly" in report_text
    ids = re.findall(r'<div id="(plot-[a-z-]+)" class="plotly-graph-div"', report_text)
    assert ids == PLOT_IDS
    assert report_text.count("Plotly.newPlot(") == len(PLOT_IDS)
    # settings and metrics tables
    for text in ("Settings", "Metrics", "cartesian_error_max_mm", "penalised_outputs", "paper-5r"):
        assert text in report_text


def test_report_command_writes_default_and_given_file(run_dir: Path, tmp_path: Path) -> None:
    target = tmp_path / "elsewhere.html"
    result = runner.invoke(app, ["report", str(run_dir), "--out", str(target)])
    assert result.exit_code == 0, result.output
    assert str(target) in result.stdout
    assert target.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    # an existing report is kept without --force and replaced with it
    run_copy = tmp_path / "run"
    run_copy.mkdir()
    for name in ("run.nc", "metrics.json"):
        (run_copy / name).write_bytes((run_dir / name).read_bytes())
    (run_copy / REPORT_FILE).write_text("an older report")
    line = assert_one_line_error(runner.invoke(app, ["report", str(run_copy)]))
    assert "--force" in line
    assert (run_copy / REPORT_FILE).read_text() == "an older report"
    result = runner.invoke(app, ["report", str(run_copy), "--force"])
    assert result.exit_code == 0, result.output
    page = (run_copy / REPORT_FILE).read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and page.count("Plotly.newPlot(") == len(PLOT_IDS)
    assert sorted(p.name for p in run_copy.iterdir()) == ["metrics.json", REPORT_FILE, "run.nc"]


def test_report_command_errors_are_one_line(tmp_path: Path) -> None:
    line = assert_one_line_error(runner.invoke(app, ["report", str(tmp_path / "missing")]))
    assert "does not exist" in line
    line = assert_one_line_error(runner.invoke(app, ["report", str(tmp_path)]))
    assert "run.nc" in line
    (tmp_path / "run.nc").write_bytes(b"this is not NetCDF")
    line = assert_one_line_error(runner.invoke(app, ["report", str(tmp_path)]))
    assert "cannot be read" in line
    assert not (tmp_path / REPORT_FILE).exists()


def test_report_into_missing_directory_creates_it(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "report.html"
    result = runner.invoke(app, ["report", str(run_dir), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


@pytest.mark.parametrize("out", ["/proc/flexlink-report.html", "/sys/flexlink-report.html"])
def test_report_into_an_unwritable_location_fails_before_work(run_dir: Path, out: str) -> None:
    line = assert_one_line_error(runner.invoke(app, ["report", str(run_dir), "--out", out]))
    assert "cannot write" in line and out.rsplit("/", 1)[0] in line


def test_report_refuses_a_wrong_suffix(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "report.pdf"
    line = assert_one_line_error(runner.invoke(app, ["report", str(run_dir), "--out", str(out)]))
    assert ".html" in line and not out.exists()


def test_no_report_flag_skips_the_report(tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["paper", "--out", str(tmp_path), "--duration", "0.01", "--no-report", "--json"]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "run.nc").is_file()
    assert not (tmp_path / REPORT_FILE).exists()


def test_long_series_are_decimated_keeping_peaks(run_dir: Path, tmp_path: Path) -> None:
    t = np.linspace(0.0, 10.0, 100_001)
    y = np.sin(2 * np.pi * 3 * t) * np.exp(-0.1 * t)
    y[54_321] = 7.0  # one spike must survive
    idx = decimate(y, 2000)
    assert idx.size <= 2000 and idx[0] == 0 and idx[-1] == t.size - 1
    assert np.all(np.diff(idx) > 0)
    assert 54_321 in idx
    assert np.isclose(y[idx].min(), y.min()) and y[idx].max() == 7.0
    assert np.array_equal(decimate(y[:50], 2000), np.arange(50))
    small = build_report(run_dir, tmp_path / "small.html", max_points=20)
    # The run has 100 samples, 20 points per trace keep a fifth of them. Besides plotly.js the
    # report is then about 0.64 times as large (the tables and the plot layouts stay); without
    # the reduction it would be as large.
    full_data = _data_chars((run_dir / REPORT_FILE).read_text(encoding="utf-8"))
    assert _data_chars(small.read_text(encoding="utf-8")) < 0.75 * full_data


# --------------------------------------------------------------------------- real browser
def _chromium() -> str | None:
    for candidate in (os.environ.get("FLEXLINK_CHROMIUM"), "/usr/bin/chromium"):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return candidate
    return shutil.which("chromium") or shutil.which("chromium-browser")


def start_browser(tmp_path: Path) -> DevToolsPipe:
    """Headless Chromium with a fresh profile under ``tmp_path`` (the test skips without one)."""
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium installed (/usr/bin/chromium, chromium or chromium-browser)")
    profile = tmp_path / "profile"
    profile.mkdir()
    return DevToolsPipe(exe, profile)


class DevToolsPipe:
    """A minimal Chrome DevTools protocol client over ``--remote-debugging-pipe``.

    Chromium reads commands from its file descriptor 3 and writes replies and events to 4, each a
    JSON object followed by a NUL byte.
    """

    def __init__(self, exe: str, profile: Path, timeout_s: float = 60.0) -> None:
        cmd_r, self._cmd_w = os.pipe()
        self._evt_r, evt_w = os.pipe()
        flags = [
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-extensions", "--hide-scrollbars", "--remote-debugging-pipe",
            f"--user-data-dir={profile}", "about:blank",
        ]  # fmt: skip
        # A tiny Python trampoline puts the pipe ends on 3 and 4, then becomes Chromium.
        trampoline = (
            "import os, sys; r, w = int(sys.argv[1]), int(sys.argv[2]); os.dup2(r, 3); "
            "os.dup2(w, 4); [os.close(fd) for fd in {r, w} - {3, 4}]; "
            "os.execv(sys.argv[3], sys.argv[3:])"
        )
        self.log = profile / "chromium-stderr.log"
        with open(self.log, "wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", trampoline, str(cmd_r), str(evt_w), exe, *flags],
                stdin=subprocess.DEVNULL, stdout=err, stderr=err, pass_fds=(cmd_r, evt_w),
            )  # fmt: skip
        os.close(cmd_r)
        os.close(evt_w)
        self.timeout_s = timeout_s
        self.events: list[dict[str, Any]] = []
        self._buffer = b""
        self._id = 0

    def _next_message(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("no message from Chromium in time")
            ready, _, _ = select.select([self._evt_r], [], [], remaining)
            if ready:
                chunk = os.read(self._evt_r, 1 << 20)
                if not chunk:
                    raise EOFError(f"Chromium closed the pipe; see {self.log}")
                self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send one command and return its result; events received meanwhile are recorded."""
        self._id += 1
        message: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        os.write(self._cmd_w, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = self._next_message(deadline)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def open_page(self, url: str, width: int = 1280, height: int = 900) -> str:
        """Open ``url`` in a new tab of that size, wait until it has loaded; its session id."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Runtime", "Log", "Page", "Network"):
            self.send(f"{domain}.enable", session=session)
        self.set_viewport(session, width, height)
        self.send("Page.navigate", {"url": url}, session=session)
        self.wait_event("Page.loadEventFired", timeout_s=60)
        return session

    def set_viewport(self, session: str, width: int, height: int) -> None:
        """Emulate a ``width`` × ``height`` CSS-pixel window for the tab of ``session``."""
        metrics = {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}
        self.send("Emulation.setDeviceMetricsOverride", metrics, session=session)

    def wait_event(self, method: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(e.get("method") == method for e in self.events):
            self.events.append(self._next_message(deadline))

    def close(self) -> None:
        with contextlib.suppress(OSError, RuntimeError, TimeoutError, EOFError):
            self.send("Browser.close")
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=15)
        for fd in (self._cmd_w, self._evt_r):
            with contextlib.suppress(OSError):
                os.close(fd)


_PLOT_STATE_JS = """JSON.stringify([...document.querySelectorAll('.js-plotly-plot')].map(gd => {
  const box = gd.getBoundingClientRect();
  const lines = [...gd.querySelectorAll('.scatterlayer path.js-line')]
      .filter(p => (p.getAttribute('d') || '').length > 10).length;
  return {id: gd.id, traces: (gd.data || []).length, layout: !!gd._fullLayout,
          svg: gd.querySelectorAll('svg.main-svg').length,
          drawn: gd.querySelectorAll('.scatterlayer .trace').length,
          marks: lines + gd.querySelectorAll('.scatterlayer path.point').length,
          width: box.width, height: box.height};
}))"""


def test_report_opens_in_headless_chromium(run_dir: Path, tmp_path: Path) -> None:
    browser = start_browser(tmp_path)
    try:
        session = browser.open_page((run_dir / REPORT_FILE).resolve().as_uri())

        def plot_state() -> list[dict[str, Any]]:
            value = browser.send(
                "Runtime.evaluate",
                {"expression": _PLOT_STATE_JS, "returnByValue": True},
                session=session,
            )["result"]["value"]
            return json.loads(value)

        deadline = time.monotonic() + 30
        state = plot_state()
        while time.monotonic() < deadline and not all(
            p["layout"] and p["traces"] and p["drawn"] == p["traces"] for p in state
        ):
            time.sleep(0.2)
            state = plot_state()

        # full-page screenshot
        size = browser.send("Page.getLayoutMetrics", session=session)["cssContentSize"]
        browser.set_viewport(session, 1280, int(np.ceil(size["height"])))
        time.sleep(0.5)  # let the responsive plots settle at the new viewport
        shot = browser.send(
            "Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True},
            session=session,
        )["data"]  # fmt: skip
        screenshot = tmp_path / "report.png"
        screenshot.write_bytes(base64.b64decode(shot))
        print(f"screenshot of the report: {screenshot}")
        events = list(browser.events)
    finally:
        browser.close()

    errors = [
        e["params"]
        for e in events
        if e.get("method") == "Runtime.exceptionThrown"
        or (e.get("method") == "Runtime.consoleAPICalled" and e["params"]["type"] in ("error",
                                                                                     "assert"))
        or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")
    ]  # fmt: skip
    assert not errors, f"console errors in the report: {errors}"
    requests = [
        e["params"]["request"]["url"]
        for e in events
        if e.get("method") == "Network.requestWillBeSent"
    ]
    remote = [u for u in requests if not u.startswith(("file:", "data:", "blob:", "about:"))]
    assert not remote, f"the report loaded from the network: {remote}"

    assert [p["id"] for p in state] == PLOT_IDS, state
    for p in state:
        assert p["layout"] and p["svg"] >= 1, f"{p['id']} not rendered: {p}"
        assert p["traces"] >= 1 and p["drawn"] == p["traces"], f"{p['id']} traces missing: {p}"
        assert p["marks"] >= 1, f"{p['id']} drew no line or marker: {p}"
        assert p["width"] > 400 and p["height"] > 200, f"{p['id']} collapsed: {p}"
    png = screenshot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000


def test_a_run_with_the_inertia_adaptation_plots_its_estimate(tmp_path: Path) -> None:
    out = tmp_path / "robust"
    result = runner.invoke(app, ["run", "robust", "--out", str(out), "--duration", "0.1"])
    assert result.exit_code == 0, result.output  # a short run is not judged on what it cannot test
    page = (out / REPORT_FILE).read_text(encoding="utf-8")
    ids = re.findall(r'<div id="(plot-[a-z-]+)" class="plotly-graph-div"', page)
    assert ids == [*PLOT_IDS[:-1], "plot-inertia", "plot-qp"]
