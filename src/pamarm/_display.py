"""Views of one run (:class:`pamarm.sim.result.SimulationResult`): a DataFrame in the units of
``timeseries.csv``, the standard panels, a one-line ``repr`` and a notebook's HTML summary."""

from __future__ import annotations

import math

import html
from typing import Any

from pamarm.sim import signals as S
from pamarm.units import DEG_PER_RAD

#: The metrics a summary shows first (the rest follow in :data:`pamarm.metrics.METRIC_KEYS` order).
HEADLINE = ("overshoot_deg", "speed_integral_rad", "difference_area_rad_s", "settling_time_s", "final_angle_deg",
            "brake_energy_j")


def result_frame(result):
    import numpy as np
    import pandas as pd

    index = [S.INDEX[n] for n in result.names if n in S.INDEX]
    scales = np.array([S.SIGNALS[i][3] for i in index])
    frame = pd.DataFrame(result.data[:, index] * scales, columns=[S.SIGNALS[i][2] for i in index])
    frame.attrs.update(status=result.status, message=result.message, law=result.law, metrics=dict(result.metrics))
    return frame


def result_figure(result, title: str | None = None):
    from pamarm.figures import panels_figure

    rig = result.rig
    section = rig.controller.dissipation_section if result.law != "none" else None
    m = result.metrics
    title = title or (f"{result.law} law, {result.status}: overshoot {m['overshoot_deg']:.2f} deg, "
                      f"J_v {m['speed_integral_rad']:.3f} rad, J_e {m['difference_area_rad_s']:.3f} rad s")
    return detached(panels_figure(result, title=title, target_rad=rig.task.target, section_rad=section))


def _v(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def result_repr(result) -> str:
    m = result.metrics
    rig = result.rig
    head = ", ".join(f"{k} {_v(m.get(k))}" for k in HEADLINE[:4])
    return (f"SimulationResult({result.law} law, {result.status}: {len(result)} samples over "
            f"{result.time[-1] if len(result) else 0.0:g} s, target {rig.task.target * DEG_PER_RAD:g} deg; {head})")


def result_html(result) -> str:
    m = result.metrics
    keys = [*HEADLINE, *(k for k in m if k not in HEADLINE)]
    rig = result.rig
    rows = [("status", result.status if result.ok else f"{result.status}: {result.message}"), ("law", result.law),
            ("task", f"target {rig.task.target * DEG_PER_RAD:g} deg, stiffness {rig.task.stiffness / DEG_PER_RAD:g} N m/deg, "
                     f"load {rig.task.load:g} N"),
            ("samples", f"{len(result)} over {result.time[-1] if len(result) else 0.0:g} s"),
            *((k, m[k]) for k in keys if k in m)]
    return html_table(rows, "pamarm simulation")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def html_table(rows: list[tuple[str, Any]], title: str) -> str:
    """A small two-column HTML table (a notebook's view of a result)."""
    body = "".join(f"<tr><th style='text-align:left'>{html.escape(str(k))}</th>"
                   f"<td style='text-align:left'>{html.escape(_fmt(v))}</td></tr>" for k, v in rows)
    return f"<div><strong>{html.escape(title)}</strong><table>{body}</table></div>"


def detached(fig):
    """The figure, no longer managed by pyplot (it shows once in a notebook; savefig still works)."""
    from pamarm.plotting import _plt

    _plt().close(fig)
    return fig
