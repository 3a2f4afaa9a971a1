"""``pamarm explore``: the interactive explorer, a local page on a Panel (Bokeh) server.

:mod:`pamarm.explore.settings` turns the page's controls into ``pamarm simulate``'s options (no
Panel needed); :mod:`pamarm.explore.app` is the page; :mod:`pamarm.explore.server` serves it;
:mod:`pamarm.explore.harness` drives it in headless Chromium (tests, benchmark, screenshot).
"""
