"""Regenerate docs/explore.png (the README's picture of `pamarm explore`) with the browser harness
the end-to-end tests use: the explorer served as its own process, Debian's Chromium headless.

The page shows the paper's case (theta_alpha = 30 deg) pinned, theta_alpha moved to 10 deg, and
the Fig 9 sweep.

    python docs/make_explore_screenshot.py
"""

from pathlib import Path

from playwright.sync_api import sync_playwright

from pamarm.explore import harness as H

OUT = Path(__file__).with_name("explore.png")

reason = H.browser_unavailable()
if reason:
    raise SystemExit(f"make_explore_screenshot: {reason}")
with H.ExploreServer() as server, sync_playwright() as p:
    browser = H.launch(p)
    page = H.ExplorerPage(browser, server.url, width=1500, height=1000)
    page.click("pin")
    page.page.wait_for_selector("td[data-pinned]")
    page.press("theta_alpha", "ArrowLeft", times=40)  # 0.5 deg a step: 30 -> 10 deg
    page.wait_for_command("pamarm simulate --theta-alpha 10")
    page.click("sweep")
    page.page.wait_for_selector("[data-cases]")
    page.page.mouse.move(0, 0)
    page.page.wait_for_timeout(800)  # the frames after the last data
    page.screenshot(OUT)
    browser.close()
print(f"wrote {OUT}")
