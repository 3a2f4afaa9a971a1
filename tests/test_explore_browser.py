"""End to end: ``pamarm explore`` served as its own process, driven in headless Chromium.

Each test moves a control as a person would (keyboard on a slider, typing into a box, clicking),
waits for the page's update, and checks what the page shows against ``pamarm simulate`` run as a
separate command with the same settings. Without Playwright or Debian's Chromium these tests are
skipped with the reason (``make test`` installs Chromium when it runs as root with apt-get); in CI
(``CI`` set) a missing browser is a failure, so that CI never passes without running them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pamarm.explore import harness as H

REASON = H.browser_unavailable()
if REASON is not None and not os.environ.get("CI"):
    pytest.skip(REASON, allow_module_level=True)

pytest.importorskip("panel", reason="the explorer needs Panel: pip install -e '.[test]'")
from pamarm.explore.app import CURRENT_COLOUR, DISCONNECTED, METRIC_ROWS, PINNED_COLOUR  # noqa: E402


def cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pamarm.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def simulate_json(*args: str, cwd=None) -> dict:
    out = cli("simulate", *args, "--json", cwd=cwd)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def assert_metrics_equal(shown: dict, expected: dict) -> None:
    """Every metric the page shows equals ``pamarm simulate --json`` exactly (the same floats)."""
    keys = [k for k, *_ in METRIC_ROWS]
    assert set(shown) == set(keys)
    for k in keys:
        assert H.same_float(shown[k], expected[k]), (k, shown[k], expected[k])


@pytest.fixture(scope="module")
def server(browser, tmp_path_factory):
    with H.ExploreServer(cwd=tmp_path_factory.mktemp("explore")) as s:
        yield s


@pytest.fixture(scope="module")
def browser():
    if REASON is not None:  # in CI: each test fails with the reason, and the rest of the suite runs
        pytest.fail(f"the browser tests cannot run in CI: {REASON}", pytrace=False)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = H.launch(p)
        yield b
        b.close()


@pytest.fixture
def page(server, browser):
    p = H.ExplorerPage(browser, server.url)
    yield p
    p.close()


def test_theta_alpha_slider_updates_plot_and_metrics_equal_cli(page):
    """Move theta_alpha from 30 to 31 deg with the keyboard: the plot and the metrics follow, and
    the metrics equal `pamarm simulate --theta-alpha 31 --json`."""
    assert page.command() == "pamarm simulate"
    assert_metrics_equal(page.metrics(), simulate_json())  # the rig's own case first
    before = page.column("pamarm-current", "theta_deg")
    page.press("theta_alpha", "ArrowRight", times=2)  # a step is 0.5 deg
    page.wait_for_command("pamarm simulate --theta-alpha 31")
    expected = simulate_json("--theta-alpha", "31")
    assert_metrics_equal(page.metrics(), expected)
    after = page.column("pamarm-current", "theta_deg")
    assert len(after) == len(before) == 6001 and after != before  # the plot's data was replaced
    # the plotted curve is this run's (float32 for drawing): its last point is the final angle
    assert after[-1] == pytest.approx(expected["final_angle_deg"], abs=1e-4)


def test_pin_draws_both_runs(page, tmp_path):
    """Pin the run without brake control, switch the paper's law back on: both curves are drawn
    (pixels of both colours in the angle plot), and the table shows both runs' metrics, each equal
    to the CLI's."""
    angle = ".pamarm-figure-angle"
    purple, blue = H.hex_rgb(PINNED_COLOUR), H.hex_rgb(CURRENT_COLOUR)
    law = page.page.locator(".pamarm-law select")
    law.select_option("none")
    page.wait_for_command("pamarm simulate --controller none")
    page.page.wait_for_timeout(300)
    png = page.screenshot(None, angle)
    assert H.count_colour(png, purple) < 20 < 300 < H.count_colour(png, blue)  # before: the current run only
    page.click("pin")
    page.page.wait_for_selector("td[data-pinned]")
    law.select_option("energy")
    page.wait_for_command("pamarm simulate")
    page.page.wait_for_timeout(300)  # the frame after the data arrived
    png = page.screenshot(tmp_path / "pinned.png", angle)
    assert H.count_colour(png, purple) > 150 and H.count_colour(png, blue) > 300
    assert_metrics_equal(page.metrics("pinned"), simulate_json("--controller", "none"))
    assert_metrics_equal(page.metrics(), simulate_json())
    pinned, current = page.column("pamarm-pinned", "theta_deg"), page.column("pamarm-current", "theta_deg")
    assert len(pinned) == len(current) == 6001 and pinned != current
    page.click("unpin")
    page.wait_for_run(page.run())
    page.page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('pamarm-pinned').data.theta_deg.length == 0")
    page.page.wait_for_timeout(300)
    assert H.count_colour(page.screenshot(None, angle), purple) < 20


def test_infeasible_stiffness_shows_the_cli_message(page):
    """Type a stiffness the muscles cannot hold: the page shows the CLI's one line, draws no run,
    and offers nothing to download; a feasible one brings the run back."""
    page.type_value("stiffness", "0.03")
    page.wait_for_command("pamarm simulate --stiffness 0.03")
    out = cli("simulate", "--stiffness", "0.03", "--json")
    assert out.returncode == 2 and out.stdout == ""
    line = out.stderr.strip()
    assert "\n" not in line and "infeasible" in line
    assert page.message() == line
    assert page.column("pamarm-current", "theta_deg") == []
    assert all(v is None for v in page.metrics().values())
    assert page.page.locator(".pamarm-download-config button").is_disabled()
    page.type_value("stiffness", "0.1")
    page.wait_for_command("pamarm simulate")
    assert page.message() is None
    assert_metrics_equal(page.metrics(), simulate_json())


def test_downloads_rerun_exactly(page, tmp_path):
    """config.toml reruns the page's case with `pamarm simulate --rig`; the CSV is the one
    `pamarm simulate --out` writes, byte for byte."""
    page.press("theta_alpha", "ArrowLeft", times=4)
    page.type_value("valve_time_constant", "25")
    page.wait_for_command("pamarm simulate --theta-alpha 28 --set pneumatics.valve_time_constant=0.025")
    config = page.download("config", tmp_path)
    assert config.name == "config.toml"
    assert_metrics_equal(page.metrics(), simulate_json("--rig", str(config)))
    csv = page.download("csv", tmp_path)
    out = cli("simulate", "--theta-alpha", "28", "--set", "pneumatics.valve_time_constant=0.025",
              "--out", str(tmp_path / "run"), "--no-plot")
    assert out.returncode == 0, out.stderr
    assert csv.read_bytes() == (tmp_path / "run" / "timeseries.csv").read_bytes()


def test_sweep_on_demand(page):
    """The Fig 9 sweep runs on a click, reports its progress and draws J_v and J_e over
    theta_alpha = 0-50 deg, each point the value `pamarm simulate` gives for that case."""
    page.page.evaluate("() => { const d = Bokeh.documents[0].get_model_by_name('pamarm-sweep-status');"
                       " window.sweepTexts = []; d.properties.text.change.connect(() => sweepTexts.push(d.text)); }")
    page.click("sweep")
    page.page.wait_for_selector("[data-cases='51']")
    shown = page.page.evaluate("() => window.sweepTexts")
    steps = [t for t in shown if "cases (theta_alpha" in t]
    assert len(steps) >= 5 and "51/51" in steps[-1]  # progress reached the page as the sweep ran
    assert not page.page.locator("progress.pamarm-sweep-progress").is_visible()  # shown while it ran
    angles = page.column("pamarm-sweep", "theta_alpha_deg")
    jv, je = page.column("pamarm-sweep", "jv"), page.column("pamarm-sweep", "je")
    assert angles == [float(a) for a in range(51)]
    at30 = simulate_json("--theta-alpha", "30")
    off = simulate_json("--controller", "none")
    assert (jv[30], je[30]) == (at30["speed_integral_rad"], at30["difference_area_rad_s"])
    assert (jv[0], je[0]) == (off["speed_integral_rad"], off["difference_area_rad_s"])


def test_lost_server_is_announced(browser, tmp_path):
    """A page whose server stops says so, in a banner and a notification, instead of freezing."""
    with H.ExploreServer(cwd=tmp_path) as s:
        p = H.ExplorerPage(browser, s.url)
        try:
            s.stop()
            p.page.wait_for_selector("#pamarm-disconnected", timeout=30e3)
            assert p.page.locator("#pamarm-disconnected").inner_text() == DISCONNECTED
            assert p.page.locator(".notyf__message", has_text="Lost the connection").count() >= 1
        finally:
            p.close()
