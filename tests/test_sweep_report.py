"""The HTML sweep report: its content, its links to the worst runs' own reports, and a real
headless Chromium that opens it (no console error, no network, every plot drawn, a screenshot).

One sweep of four 20 ms runs is made once for the module on a local cluster of threads.
"""

from __future__ import annotations

import base64
import json
import re
import time
from pathlib import Path
from typing import Any

import pytest

from flexlink.interrupts import InterruptGuard
from flexlink.studies import load_sweep, run_sweep
from flexlink.studies.engine import dask_client
from flexlink.studies.report import HEADLINE_METRICS, SWEEP_REPORT_FILE, WORST_REPORTS
from test_report import start_browser

_PLOT_STATE_JS = """JSON.stringify([...document.querySelectorAll('.js-plotly-plot')].map(gd => {
  const box = gd.getBoundingClientRect();
  return {id: gd.id, traces: (gd.data || []).length, layout: !!gd._fullLayout,
          svg: gd.querySelectorAll('svg.main-svg').length,
          drawn: gd.querySelectorAll('.scatterlayer .trace, .barlayer .trace').length,
          marks: gd.querySelectorAll('.scatterlayer path.point, .barlayer path').length,
          width: box.width, height: box.height};
}))"""
"""Per plot: traces in the data and drawn (scatter or bar layers), marks, size."""

SWEEP = """
base = "paper"
[sweep]
seed = 5
duration_s = 0.02
[[sweep.grid]]
key = "plant.stiffness_factor"
values = [0.95, 1.05]
[[sweep.random]]
key = "controller.weight_elastic"
distribution = "uniform"
low = 1e3
high = 3e3
samples = 2
"""


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("sweep-report")
    path = folder / "sweep.toml"
    path.write_text(SWEEP, encoding="utf-8")
    with dask_client(2, processes=False) as client, InterruptGuard() as guard:
        outcome = run_sweep(load_sweep(path), folder / "out", guard, client=client)
    assert outcome.n_done == 4
    return folder / "out"


def _plot_ids(page: str) -> list[str]:
    return re.findall(r'<div id="((?:hist|vs)-[^"]+)" class="plotly-graph-div"', page)


def test_the_report_has_histograms_plots_against_keys_and_linked_worst_runs(
    sweep_dir: Path,
) -> None:
    page = (sweep_dir / SWEEP_REPORT_FILE).read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert not re.search(r"<script[^>]+\bsrc\s*=", page, re.IGNORECASE)
    ids = _plot_ids(page)
    hist = [i for i in ids if i.startswith("hist-")]
    against = [i for i in ids if i.startswith("vs-")]
    # 20 ms runs end before the motion does: no residual vibration, so no histogram of it
    assert hist == [f"hist-{m}" for m in HEADLINE_METRICS if m != "residual_vibration_mm"]
    assert len(against) == 2 * len(hist)  # each metric against each of the two keys
    links = re.findall(r'<a href="(runs/[0-9a-f]{12}/report\.html)">', page)
    assert len(links) == min(WORST_REPORTS, 4)
    for link in links:
        assert (sweep_dir / link).is_file()
    summary = json.loads((sweep_dir / "summary.json").read_text())
    assert f">{summary['counts']['completed']}<" in page


def test_the_sweep_report_opens_in_headless_chromium(sweep_dir: Path, tmp_path: Path) -> None:
    browser = start_browser(tmp_path)
    try:
        session = browser.open_page((sweep_dir / SWEEP_REPORT_FILE).resolve().as_uri())

        def evaluate(expression: str) -> Any:
            reply = browser.send("Runtime.evaluate",
                                 {"expression": expression, "returnByValue": True},
                                 session=session)  # fmt: skip
            return reply["result"]["value"]

        deadline = time.monotonic() + 30
        state = json.loads(evaluate(_PLOT_STATE_JS))
        while time.monotonic() < deadline and not all(
            p["layout"] and p["traces"] and p["drawn"] == p["traces"] for p in state
        ):
            time.sleep(0.2)
            state = json.loads(evaluate(_PLOT_STATE_JS))
        links = json.loads(evaluate(
            "JSON.stringify([...document.querySelectorAll('#worst a')].map(a => a.href))"
        ))  # fmt: skip
        size = browser.send("Page.getLayoutMetrics", session=session)["cssContentSize"]
        browser.set_viewport(session, 1280, int(size["height"]) + 1)
        time.sleep(0.5)
        shot = browser.send("Page.captureScreenshot",
                            {"format": "png", "captureBeyondViewport": True},
                            session=session)["data"]  # fmt: skip
        screenshot = tmp_path / "sweep-report.png"
        screenshot.write_bytes(base64.b64decode(shot))
        print(f"screenshot of the sweep report: {screenshot}")
        # follow the first worst-run link: the run's own report opens too
        browser.events.clear()
        browser.send("Page.navigate", {"url": links[0]}, session=session)
        browser.wait_event("Page.loadEventFired", timeout_s=60)
        title = evaluate("document.title")
        events = list(browser.events)
    finally:
        browser.close()

    errors = [
        e["params"]
        for e in events
        if e.get("method") == "Runtime.exceptionThrown"
        or (e.get("method") == "Log.entryAdded" and e["params"]["entry"]["level"] == "error")
    ]
    assert not errors, f"console errors: {errors}"
    requests = [e["params"]["request"]["url"] for e in events
                if e.get("method") == "Network.requestWillBeSent"]  # fmt: skip
    assert not [u for u in requests if not u.startswith(("file:", "data:", "blob:", "about:"))]
    ids = _plot_ids((sweep_dir / SWEEP_REPORT_FILE).read_text(encoding="utf-8"))
    assert [p["id"] for p in state] == ids and ids
    for p in state:
        assert p["layout"] and p["svg"] >= 1, f"{p['id']} not rendered: {p}"
        assert p["traces"] >= 1 and p["drawn"] == p["traces"], f"{p['id']} traces missing: {p}"
        assert p["marks"] >= 1, f"{p['id']} drew no marker or bar: {p}"
        assert p["width"] > 300 and p["height"] > 200, f"{p['id']} collapsed: {p}"
    assert links and all(link.startswith("file:") for link in links)
    assert title, "the linked run report did not load"
    assert screenshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_tradeoff_figure_is_a_png_with_a_point_per_tuning(tmp_path: Path) -> None:
    from matplotlib.image import imread

    from flexlink.plotting.studies import plot_robustness_tradeoff

    target = plot_robustness_tradeoff(["paper", "robust"], [0.056, 0.058], [60.0, 85.0],
                                      "nominal joint error max (°)", "runs within bounds (%)",
                                      tmp_path / "tradeoff.png", limit=0.12)  # fmt: skip
    image = imread(target)
    assert image.shape[0] > 300 and image.shape[1] > 500
    assert image[..., :3].std() > 0.05  # something is drawn
