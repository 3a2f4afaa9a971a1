"""How long ``pamarm explore`` takes from a change of a control to the page drawn again.

    python benchmarks/explore_latency.py [--changes 40] [--json]

Serves the explorer as its own process (``pamarm explore --port 0 --no-browser``), opens it in
headless Chromium (Debian's, through Playwright, as the browser tests do) and moves the theta_alpha
slider one step with the keyboard, ``--changes`` times, at a person's pace (0.2 s apart). For each
change the page itself timestamps (``performance.now()``):

- ``data``: from the key event to the new run's data arriving in the page (the browser sends the
  value, the server simulates and sends the new curves and metrics);
- ``drawn``: to the frame after that, when the figures have been painted again (two animation
  frames after the data arrived);
- ``compute``: the server's own part, as the page reports it (building the rig from the
  settings, ``simulate``, the metrics).

Baseline, measured in this process in the same run: one ``simulate()`` of the same case (the
engine alone). A drag is measured too: 30 mouse moves over the slider in about half a second,
then the time from releasing the mouse to the page showing the run of the final position (the
page folds changes that arrive during a run into one, so it never falls behind the hand).
Prints the figures and the load average, writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

from pamarm.explore import harness as H

# a change as the page sees it, timestamped in the page: key event, data arrived, painted
CHANGE_JS = """
async ([handle, key]) => {
  const doc = Bokeh.documents[0];
  const src = doc.get_model_by_name('pamarm-current');
  const metrics = doc.get_model_by_name('pamarm-metrics');
  let tData = null;
  const arrived = new Promise(res => {
    const cb = () => { if (tData === null) { tData = performance.now(); res(); } };
    src.properties.data.change.connect(cb);
  });
  const t0 = performance.now();
  handle.dispatchEvent(new KeyboardEvent('keydown', {key: key, keyCode: key == 'ArrowRight' ? 39 : 37,
                                                     bubbles: true}));
  await arrived;
  await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  const tDrawn = performance.now();
  await new Promise(r => setTimeout(r, 0));
  const m = /data-compute-ms='([0-9.]+)'/.exec(metrics.text);
  return {data: tData - t0, drawn: tDrawn - t0, compute: m ? +m[1] : null};
}
"""


def _stats(values: list[float]) -> dict:
    v = sorted(values)
    pick = lambda q: v[min(len(v) - 1, int(round(q * (len(v) - 1))))]  # noqa: E731
    return {"p50": statistics.median(v), "p90": pick(0.9), "max": v[-1], "min": v[0]}


def engine_baseline(repeats: int = 20) -> float:
    """Median ms of one ``simulate()`` of the paper's case at theta_alpha near 30 deg (warm)."""
    from pamarm.io.config import load_rig
    from pamarm.sim.engine import simulate

    rig = load_rig()
    simulate(rig)
    times = []
    for i in range(repeats):
        r = rig.replace(controller={"dissipation_section": (30 + 0.5 * (i % 2)) * 3.141592653589793 / 180})
        t = time.perf_counter()
        simulate(r)
        times.append(1e3 * (time.perf_counter() - t))
    return statistics.median(times)


def _browser_busy(cdp) -> dict[str, float]:
    """Seconds the page's main thread has spent on tasks, scripts, style and layout so far: CPU
    work, which a loaded machine delays but does not inflate the way it inflates wall time."""
    m = {x["name"]: x["value"] for x in cdp.send("Performance.getMetrics")["metrics"]}
    return {k: m.get(k, 0.0) for k in ("TaskDuration", "ScriptDuration", "RecalcStyleDuration", "LayoutDuration")}


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def drag(page: H.ExplorerPage) -> dict:
    pg = page.page
    handle = pg.locator(".pamarm-control-theta_alpha .noUi-handle")
    box = handle.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    runs_before = page.run()
    pg.mouse.move(x, y)
    pg.mouse.down()
    for i in range(1, 31):
        pg.mouse.move(x - 4 * i, y)
        pg.wait_for_timeout(15)
    pg.mouse.up()
    released = time.perf_counter()
    value = float(handle.get_attribute("aria-valuenow"))  # the slider's own position, in the page
    want = "pamarm simulate" if value == 30 else f"pamarm simulate --theta-alpha {float(f'{value:.12g}'):g}"
    page.wait_for_command(want)
    done = time.perf_counter()
    return {"final_theta_alpha_deg": value, "release_to_drawn_ms": 1e3 * (done - released),
            "runs": page.run() - runs_before}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=40)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    reason = H.browser_unavailable()
    if reason:
        raise SystemExit(f"explore_latency: {reason}")
    from playwright.sync_api import sync_playwright

    load_before = os.getloadavg()
    baseline = engine_baseline()
    results = []
    with H.ExploreServer() as server, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=H.CHROMIUM, args=list(H.CHROMIUM_ARGS), headless=True)
        t = time.perf_counter()
        page = H.ExplorerPage(browser, server.url)
        page.page.locator(".pamarm-control-theta_alpha .noUi-handle").wait_for()
        page.page.wait_for_timeout(1000)
        first_page_s = time.perf_counter() - t
        handle = page.page.locator(".pamarm-control-theta_alpha .noUi-handle").element_handle()
        for i in range(3):  # warm-up
            page.page.evaluate(CHANGE_JS, [handle, "ArrowRight" if i % 2 == 0 else "ArrowLeft"])
        cdp = page.context.new_cdp_session(page.page)
        cdp.send("Performance.enable")
        browser_before, server_before = _browser_busy(cdp), _cpu_seconds(server.process.pid)
        for i in range(a.changes):
            key = "ArrowRight" if i % 2 == 0 else "ArrowLeft"
            results.append(page.page.evaluate(CHANGE_JS, [handle, key]))
            page.page.wait_for_timeout(200)
        browser_after, server_after = _browser_busy(cdp), _cpu_seconds(server.process.pid)
        dragged = drag(page)
        version = browser.version
        browser.close()
    load_after = os.getloadavg()
    drawn = [r["drawn"] for r in results]
    out = {
        "changes": len(results),
        "drawn_ms": _stats(drawn),
        "data_ms": _stats([r["data"] for r in results]),
        "compute_ms": _stats([r["compute"] for r in results if r["compute"] is not None]),
        "within_100ms": sum(d <= 100.0 for d in drawn) / len(drawn),
        "browser_cpu_ms_per_change": {k: 1e3 * (browser_after[k] - browser_before[k]) / len(results)
                                      for k in browser_before},
        "server_cpu_ms_per_change": 1e3 * (server_after - server_before) / len(results),
        "engine_simulate_ms": baseline,
        "drawn_p50_over_engine": statistics.median(drawn) / baseline,
        "drag": dragged,
        "first_page_s": first_page_s,
        "load_average_before": load_before,
        "load_average_after": load_after,
        "chromium": version,
        "cores": len(os.sched_getaffinity(0)),
    }
    if a.json:
        sys.stdout.write(json.dumps(out) + "\n")
        return
    print(f"pamarm explore, {len(results)} changes of theta_alpha (one keyboard step each), Chromium {version}")
    print(f"{'ms':>24} {'p50':>8} {'p90':>8} {'max':>8} {'min':>8}")
    for key, label in (("drawn_ms", "change to drawn"), ("data_ms", "change to data in page"),
                       ("compute_ms", "server compute")):
        s = out[key]
        print(f"{label:>24} {s['p50']:8.1f} {s['p90']:8.1f} {s['max']:8.1f} {s['min']:8.1f}")
    print(f"drawn within 100 ms: {100 * out['within_100ms']:.0f} % of changes")
    b = out["browser_cpu_ms_per_change"]
    print(f"CPU per change: browser main thread {b['TaskDuration']:.1f} ms (script {b['ScriptDuration']:.1f}, "
          f"style {b['RecalcStyleDuration']:.1f}, layout {b['LayoutDuration']:.1f}); server process "
          f"{out['server_cpu_ms_per_change']:.1f} ms")
    print(f"baseline, one simulate() of the same case in this process: {baseline:.2f} ms "
          f"(change to drawn, p50, is {out['drawn_p50_over_engine']:.1f} x that)")
    print(f"drag of 30 moves: the final position's run drawn {dragged['release_to_drawn_ms']:.0f} ms after the "
          f"release ({dragged['runs']} runs for the drag)")
    print(f"first page: {first_page_s:.1f} s to a live page; load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after, on {out['cores']} cores")


if __name__ == "__main__":
    main()
