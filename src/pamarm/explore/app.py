"""The explorer's page: Panel widgets and Bokeh figures whose callbacks run the engine on the server.

One :class:`Explorer` per browser session. Every control change re-simulates at once on the server
(a 6 s run takes milliseconds) and replaces the figures' data in one message. Nothing here knows
the physics: the settings go through :class:`pamarm.explore.settings.ExplorerModel` (the CLI's
own option handling), the run through :func:`pamarm.sim.engine.simulate`, the metrics through the
same summary as ``pamarm simulate --json``, the sweep through :func:`pamarm.study.section.run_sweep`.
"""

from __future__ import annotations

import html
import io
import math
import re
import threading
import time
import typing as t
from functools import partial

import numpy as np
import panel as pn
from bokeh.layouts import gridplot
from bokeh.models import ColumnDataSource, CustomJS, Div, HoverTool, LinearAxis, Range1d, Span

from pamarm.errors import error_line, failure_line
from pamarm.explore.settings import Control, ExplorerModel, Settings
from pamarm.io.config import rig_to_toml
from pamarm.io.output import summary, timeseries_csv
from pamarm.params import PamarmError
from pamarm.sim.engine import SimulationError, simulate
from pamarm.study.section import PAPER_SWEEP_DEG, run_sweep

from pamarm.units import DEG_PER_RAD

#: The metrics table: (key of ``pamarm simulate --json``, label, unit, decimals shown).
METRIC_ROWS = (
    ("speed_integral_rad", "J_v (∫|θ̇| dt)", "rad", 4),
    ("difference_area_rad_s", "J_e (∫|θd−θ| dt)", "rad s", 4),
    ("overshoot_deg", "overshoot", "deg", 2),
    ("settling_time_s", "settling (±2°)", "s", 3),
    ("rise_time_s", "rise 10–90 %", "s", 3),
    ("final_angle_deg", "final angle", "deg", 2),
    ("peak_brake_torque_nm", "peak brake torque", "N m", 3),
    ("brake_energy_j", "brake energy", "J", 3),
)

CURRENT_COLOUR, PINNED_COLOUR, SECTION_COLOUR, TARGET_COLOUR = "#1f77b4", "#9467bd", "#ff7f0e", "#d62728"
SECOND_COLOUR, COMMAND_COLOUR = "#2ca02c", "#8c564b"

DISCONNECTED = ("Lost the connection to the pamarm explore server: this page no longer updates. "
                "Start pamarm explore again and reload the page.")

# A banner over the page when the server goes away (besides Panel's own notification), so that a
# page whose server has stopped never looks alive.
_DISCONNECT_JS = """
if (!document.getElementById('pamarm-disconnected')) {
  const d = document.createElement('div');
  d.id = 'pamarm-disconnected';
  d.setAttribute('role', 'alert');
  d.textContent = msg;
  d.style.cssText = 'position:fixed;top:0;left:0;right:0;z-index:10000;padding:12px 16px;' +
    'background:#b00020;color:white;font:600 15px sans-serif;text-align:center';
  document.body.appendChild(d);
}
"""

# the metrics table's style, inside the Div's text (a Div renders its text in its own shadow root)
_TABLE_CSS = """<style>
table {border-collapse: collapse; font-size: 13px; width: 100%;}
th, td {padding: 3px 8px; border-bottom: 1px solid #ddd; text-align: right;}
th:first-child, td:first-child {text-align: left;}
.pinned {color: #555;}
code {font-size: 12px; white-space: pre-wrap; word-break: break-all;}
.command {margin-top: 8px;}
</style>"""
_MESSAGE_STYLE = {"background": "#f8d7da", "color": "#58151c", "border": "1px solid #f1aeb5", "border-radius": "4px",
                  "padding": "8px 12px", "font-size": "14px"}


def _div(name: str, visible: bool = True, width: int | None = None, height: int | None = None,
         styles: dict | None = None) -> Div:
    size = {"width": width, "height": height, "sizing_mode": "fixed"} if width else {"sizing_mode": "stretch_width"}
    return Div(text="", name=name, css_classes=[name], visible=visible, styles=styles or {}, **size)


def _set(model, **props) -> None:
    """Set only the properties that change (each change is a message to the page)."""
    changed = {k: v for k, v in props.items() if getattr(model, k) != v}
    if changed:
        (model.param.update if hasattr(model, "param") else model.update)(**changed)


def _set_range(r: Range1d, start: float, end: float) -> None:
    """Show ``start`` to ``end``, and make it what the reset tool returns to."""
    _set(r, start=start, end=end, reset_start=start, reset_end=end)


def _set_data(source: ColumnDataSource, data: dict) -> None:
    if {k: list(v) for k, v in source.data.items()} != {k: list(v) for k, v in data.items()}:
        source.data = data


def _span(*arrays, pad: float = 0.05) -> tuple[float, float]:
    """A plot range over the finite values of ``arrays``, padded by ``pad`` of its width."""
    values = [np.asarray(a, dtype=float) for a in arrays if len(a)]
    values = np.concatenate(values) if values else np.zeros(0)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0, 1.0
    lo, hi = float(values.min()), float(values.max())
    margin = pad * (hi - lo) if hi > lo else max(abs(hi), 1.0) * pad
    return lo - margin, hi + margin


def _fmt(value, decimals: int) -> str:
    return "—" if value is None else f"{value:.{decimals}f}"


def _figure(name: str, title: str, y_label: str, height: int, x_range=None):
    from bokeh.plotting import figure

    # fixed ranges that the server sets from the data: a DataRange1d would be computed in the page and
    # sent back to the server after every change, a second round trip for nothing
    kwargs = {"x_range": x_range if x_range is not None else Range1d(0, 1), "y_range": Range1d(0, 1)}
    fig = figure(title=title, height=height, sizing_mode="stretch_width", tools="pan,xwheel_zoom,box_zoom,reset,save",
                 active_scroll=None, x_axis_label="time [s]", y_axis_label=y_label,
                 css_classes=[f"pamarm-figure-{name}"], **kwargs)
    fig.toolbar.logo = None
    fig.title.text_font_size = "13px"
    return fig


def _key(items) -> Div:
    """A static key above a figure: (kind, colour, dash, label) per entry, kind ``line`` or ``box``."""
    parts = []
    for kind, colour, dash, label in items:
        if kind == "box":
            mark = f"<rect x='0' y='1' width='22' height='8' fill='{colour}' fill-opacity='0.3'/>"
        else:
            dashes = f' stroke-dasharray="{dash}"' if dash else ""
            mark = f"<line x1='0' y1='5' x2='22' y2='5' stroke='{colour}' stroke-width='2'{dashes}/>"
        parts.append(f"<span style='white-space:nowrap;margin-right:14px'><svg width='22' height='10'>{mark}</svg> "
                     f"{html.escape(label)}</span>")
    return Div(text=f"<div style='font-size:12px;color:#333'>{''.join(parts)}</div>", sizing_mode="stretch_width",
               margin=(0, 5, 0, 50))


def _run_columns(result) -> dict[str, np.ndarray]:
    """The signals the figures draw, in display units (deg for angles), as float32: half the bytes
    to send, and far below what a plot can show (the metrics table carries the full values)."""
    cols = {
        "time": result["time"],
        "theta_deg": result["theta"] * DEG_PER_RAD,
        "brake_cmd_v": result["brake_cmd"],
        "brake_torque_cmd_nm": result["brake_torque_cmd"],
        "brake_torque_nm": result["tau_brake"],
        "vibration_energy_j": result["vibration_energy"],
        "brake_dissipated_j": -result["work_brake"],
    }
    return {k: np.asarray(v, dtype=np.float32) for k, v in cols.items()}


_EMPTY = {k: np.zeros(0) for k in ("time", "theta_deg", "brake_cmd_v", "brake_torque_cmd_nm", "brake_torque_nm",
                                   "vibration_energy_j", "brake_dissipated_j")}


class _PromptSlider(pn.widgets.FloatSlider):
    """A slider whose moves reach the server at once: Panel waits 50 ms for more changes by default,
    half the explorer's budget; the explorer folds changes that queue up itself (request_update)."""

    _priority_changes: t.ClassVar[list[str]] = ["value", "value_throttled"]


class _EditableSlider(pn.widgets.EditableFloatSlider):
    _slider_widget: t.ClassVar[type] = _PromptSlider


class Explorer:
    """The page of one browser session."""

    def __init__(self, model: ExplorerModel):
        self.model = model
        self.settings: Settings = model.initial_settings()
        self.result = None          # the current run (None while the settings are refused)
        self.rig = None             # the rig of the current run
        self.pinned = None          # (label, result, metrics) of the pinned run
        self.runs = 0
        self._sweep_thread: threading.Thread | None = None
        self._update_queued = False
        self._build_widgets()
        self._build_figures()
        self.update()

    # widgets -----------------------------------------------------------------------------------
    def _slider(self, c: Control) -> pn.widgets.EditableFloatSlider:
        value = self.settings.values[c.name]
        w = _EditableSlider(
            label=f"{c.label} [{c.unit}]", start=min(c.soft[0], value), end=max(c.soft[1], value), step=c.step,
            value=value, fixed_start=c.bounds[0], fixed_end=c.bounds[1], sizing_mode="stretch_width",
            css_classes=[f"pamarm-control-{c.name}"],
        )
        w.param.watch(partial(self._on_value, c.name), "value")
        return w

    def _bounds_note(self, c: Control) -> pn.pane.HTML:
        return pn.pane.HTML(f"<small title='{html.escape(c.doc, quote=True)}'>{html.escape(c.key)}, allowed "
                            f"{html.escape(c.allowed)}</small>",
                            margin=(-8, 10, 4, 10), css_classes=[f"pamarm-bounds-{c.name}"])

    def _build_widgets(self) -> None:
        m = self.model
        self.law = pn.widgets.Select(options=list(m.laws), value=self.settings.law,
                                     sizing_mode="stretch_width", css_classes=["pamarm-law"])
        self.law.param.watch(self._on_law, "value")
        self.law_doc = _div("pamarm-law-doc")
        self.sliders: dict[str, pn.widgets.EditableFloatSlider] = {}
        self.slider_boxes: dict[str, pn.Column] = {}
        for c in m.controls.values():
            self.sliders[c.name] = self._slider(c)
            self.slider_boxes[c.name] = pn.Column(self.sliders[c.name], self._bounds_note(c), margin=0,
                                                  sizing_mode="stretch_width")
        free_names = list(dict.fromkeys(c.name for law in m.laws for c in m.free[law]))
        self.free_box = pn.Column(*[self.slider_boxes[n] for n in free_names], margin=0, sizing_mode="stretch_width")
        self.reset = pn.widgets.Button(label="Reset to the rig's values", color="light", sizing_mode="stretch_width")
        self.reset.on_click(self._on_reset)
        self.controls = pn.Column(
            pn.pane.HTML("<b>Brake law</b>"), self.law, pn.pane.Bokeh(self.law_doc, sizing_mode="stretch_width"),
            self.free_box,
            pn.pane.HTML("<b>Task</b>"), *[self.slider_boxes[c.name] for c in m.task],
            pn.pane.HTML("<b>Calibrated assumptions</b>"), *[self.slider_boxes[c.name] for c in m.calibrated],
            self.reset, sizing_mode="stretch_width",
        )
        # Bokeh Divs, not Panel panes: a pane's update re-sends its style sheets, which makes Bokeh walk
        # the whole document (0.1-0.3 s a change here); a Div's text is one plain property
        self.message = _div("pamarm-message", visible=False, styles=_MESSAGE_STYLE)
        # one Div of fixed size for the metrics and the command line: a change of its text then
        # needs no new layout of the page (each one costs tens of ms in the browser)
        self.metrics = _div("pamarm-metrics", width=430, height=360, styles={"overflow-y": "auto"})
        self.pin = pn.widgets.Button(label="Pin this run", color="primary", css_classes=["pamarm-pin"])
        self.pin.on_click(self._on_pin)
        self.unpin = pn.widgets.Button(label="Unpin", color="light", disabled=True, css_classes=["pamarm-unpin"])
        self.unpin.on_click(self._on_unpin)
        self.download_config = pn.widgets.FileDownload(callback=self._config_file, filename="config.toml",
                                                       label="config.toml", color="success",
                                                       css_classes=["pamarm-download-config"])
        self.download_csv = pn.widgets.FileDownload(callback=self._csv_file, filename="timeseries.csv",
                                                    label="timeseries.csv", color="success",
                                                    css_classes=["pamarm-download-csv"])
        self.sweep_button = pn.widgets.Button(label="Run the θα sweep (Fig 9)", color="primary",
                                              css_classes=["pamarm-sweep"])
        self.sweep_button.on_click(self._on_sweep)
        self.sweep_progress = pn.indicators.Progress(value=0, max=100, visible=False, width=160,
                                                     css_classes=["pamarm-sweep-progress"], align="center")
        self.sweep_status = _div("pamarm-sweep-status")
        self.sweep_status.text = ("<small>Sweeps θα from 0 (no brake) to 50° in 1° steps with the energy law at the "
                                  "current task and parameters.</small>")

    # figures -----------------------------------------------------------------------------------
    def _build_figures(self) -> None:
        """Angle, brake and energies share the time axis (drawn on the bottom one only) and one
        toolbar; their keys are static HTML above them, not Bokeh legends, which the page would
        measure and paint again at every change (together with three toolbars that was about half
        of the browser's work per change)."""
        self.current = ColumnDataSource(dict(_EMPTY), name="pamarm-current")
        self.pinned_source = ColumnDataSource(dict(_EMPTY), name="pamarm-pinned")
        self.marks = ColumnDataSource({"left": [], "right": [], "bottom": [], "top": []}, name="pamarm-section")
        self.target_line = ColumnDataSource({"time": [], "theta_deg": []}, name="pamarm-target")
        self.pinned_target_line = ColumnDataSource({"time": [], "theta_deg": []}, name="pamarm-pinned-target")
        pinned = {"color": PINNED_COLOUR, "line_dash": "dashed", "line_width": 1.5}

        fig = self.fig_angle = _figure("angle", "Joint angle", "angle [deg]", 300)
        x = fig.x_range
        fig.quad(left="left", right="right", bottom="bottom", top="top", source=self.marks, fill_color=SECTION_COLOUR,
                 fill_alpha=0.13, line_alpha=0)
        # the references under the runs, the current run on top
        fig.line("time", "theta_deg", source=self.target_line, color=TARGET_COLOUR, line_dash="dashed", line_width=1.5)
        fig.line("time", "theta_deg", source=self.pinned_target_line, color=PINNED_COLOUR, line_dash="dotted")
        fig.line("time", "theta_deg", source=self.pinned_source, name="pamarm-pinned-angle", **pinned)
        current_angle = fig.line("time", "theta_deg", source=self.current, color=CURRENT_COLOUR, line_width=2,
                                 name="pamarm-current-angle")
        fig.add_tools(HoverTool(tooltips=[("t", "@time{0.000} s"), ("θ", "@theta_deg{0.00}°")], mode="vline",
                                renderers=[current_angle]))

        # brake: torques on the left axis, the command voltage on the right
        fig = self.fig_brake = _figure("brake", "Brake torque and command", "torque [N m]", 220, x)
        volts = self.model.rig.brake.max_voltage
        fig.extra_y_ranges = {"volt": Range1d(-0.05 * volts, 1.05 * volts)}
        fig.add_layout(LinearAxis(y_range_name="volt", axis_label="command [V]"), "right")
        fig.line("time", "brake_torque_nm", source=self.pinned_source, **pinned)
        fig.line("time", "brake_cmd_v", source=self.current, color=COMMAND_COLOUR, line_width=1, alpha=0.8,
                 y_range_name="volt")
        fig.line("time", "brake_torque_cmd_nm", source=self.current, color=SECOND_COLOUR, line_dash="dotted",
                 line_width=1.5)
        fig.line("time", "brake_torque_nm", source=self.current, color=CURRENT_COLOUR, line_width=1.5)

        fig = self.fig_energy = _figure("energy", "Energies (Fig 11)", "energy [J]", 240, x)
        fig.line("time", "vibration_energy_j", source=self.pinned_source, **pinned)
        fig.line("time", "brake_dissipated_j", source=self.pinned_source, **dict(pinned, line_dash="dotdash"))
        fig.line("time", "vibration_energy_j", source=self.current, color=CURRENT_COLOUR, line_width=1.5)
        fig.line("time", "brake_dissipated_j", source=self.current, color=SECOND_COLOUR, line_width=1.5)
        for f in (self.fig_angle, self.fig_brake):
            f.xaxis.visible = False
        self.keys = {
            "angle": _key([("line", CURRENT_COLOUR, "", "angle θ"), ("line", TARGET_COLOUR, "4 3", "target θd"),
                           ("box", SECTION_COLOUR, "", "dissipation section θd − θα … θd"),
                           ("line", PINNED_COLOUR, "6 3", "pinned run")]),
            "brake": _key([("line", CURRENT_COLOUR, "", "torque on the arm (signed)"),
                           ("line", SECOND_COLOUR, "2 2", "commanded τm"),
                           ("line", COMMAND_COLOUR, "", "command [V], right axis"),
                           ("line", PINNED_COLOUR, "6 3", "pinned: torque on the arm")]),
            "energy": _key([("line", CURRENT_COLOUR, "", "W_k + W_e (eqs 1–10, from the sensors)"),
                            ("line", SECOND_COLOUR, "", "energy dissipated by the brake"),
                            ("line", PINNED_COLOUR, "6 3", "pinned run")]),
        }

        self.sweep_source = ColumnDataSource({"theta_alpha_deg": [], "jv": [], "je": []}, name="pamarm-sweep")
        fig = self.fig_sweep = _figure("sweep", "θα sweep (Fig 9)", "J_v [rad]", 300)
        fig.sizing_mode, fig.width = "fixed", 430
        fig.x_range, fig.y_range = Range1d(0, 50), Range1d(0, 1)
        fig.xaxis.axis_label = "dissipation section θα [deg]"
        fig.extra_y_ranges = {"je": Range1d(0, 1)}
        fig.add_layout(LinearAxis(y_range_name="je", axis_label="J_e [rad s]"), "right")
        fig.line("theta_alpha_deg", "jv", source=self.sweep_source, color=CURRENT_COLOUR, legend_label="J_v")
        fig.scatter("theta_alpha_deg", "jv", source=self.sweep_source, color=CURRENT_COLOUR, size=4)
        fig.line("theta_alpha_deg", "je", source=self.sweep_source, color=SECTION_COLOUR, y_range_name="je",
                 legend_label="J_e")
        fig.scatter("theta_alpha_deg", "je", source=self.sweep_source, color=SECTION_COLOUR, size=4, marker="square",
                    y_range_name="je")
        self.sweep_marker = Span(location=0, dimension="height", line_color=TARGET_COLOUR, line_dash="dashed",
                                 visible=False)
        fig.add_layout(self.sweep_marker)
        fig.legend.location = "top_right"
        fig.legend.label_text_font_size = "11px"
        fig.legend.background_fill_alpha = 0.7
        self.sweep_rig = None

    # the run -----------------------------------------------------------------------------------
    def request_update(self) -> None:
        """Re-simulate soon: changes that arrive while a run is queued (a dragged slider sends many)
        are folded into one run of the newest settings, so the page never falls behind the hand."""
        doc = pn.state.curdoc
        if doc is None or doc.session_context is None:  # no server (a script or a test): at once
            self.update()
            return
        if not self._update_queued:
            self._update_queued = True
            doc.add_next_tick_callback(self._queued_update)

    def _queued_update(self) -> None:
        self._update_queued = False
        self.update()

    def update(self) -> None:
        """Simulate the current settings and redraw everything that depends on them."""
        s = self.settings
        self.runs += 1
        start = time.perf_counter()
        message, result, rig = None, None, None
        try:
            rig = self.model.rig_for(s)
            try:
                result = simulate(rig)
            except SimulationError as exc:  # drawn up to where it stopped, with the CLI's line
                result, message = exc.result, failure_line(exc)
        except PamarmError as exc:
            message = error_line(exc)
        self.result, self.rig = result, rig
        self.compute_ms = 1e3 * (time.perf_counter() - start)
        with pn.io.hold():
            _set(self.message, text=html.escape(message or ""), visible=message is not None)
            self._draw_run(self.current, result)
            if result is None:
                _set_data(self.marks, {"left": [], "right": [], "bottom": [], "top": []})
                _set_data(self.target_line, {"time": [], "theta_deg": []})
            else:
                self._draw_target(rig, result.law)
            self.metrics.text = self._metrics_html()
            for w in (self.download_config, self.download_csv, self.pin):
                _set(w, disabled=result is None)
            self._fit_ranges()
            self._mark_sweep()

    @staticmethod
    def _draw_run(source: ColumnDataSource, result) -> None:
        """Replace a run's columns; the time column is not sent again when it is unchanged."""
        cols = _run_columns(result) if result is not None else dict(_EMPTY)
        old = source.data.get("time")
        if old is not None and len(old) == len(cols["time"]) and len(old) and np.array_equal(old, cols["time"]):
            del cols["time"]
            source.data.update(cols)
        else:
            source.data = cols

    def _fit_ranges(self) -> None:
        """The figures' ranges from what they draw (current and pinned runs, target, section)."""
        cur, pin = self.current.data, self.pinned_source.data
        end = self._time_window()
        _set_range(self.fig_angle.x_range, 0.0, end)
        duration = max([*cur["time"][-1:], *pin["time"][-1:], 0.0])
        _set(self.fig_angle.title, text="Joint angle" if end >= duration else
             f"Joint angle: the first {end:.2g} s of {duration:g} s (zoom out or pan for the rest)")
        _set_range(self.fig_angle.y_range, *_span(cur["theta_deg"], pin["theta_deg"], self.target_line.data["theta_deg"],
                                                  self.marks.data["bottom"], self.pinned_target_line.data["theta_deg"]))
        _set_range(self.fig_brake.y_range, *_span(cur["brake_torque_cmd_nm"], cur["brake_torque_nm"],
                                                  pin["brake_torque_nm"]))
        _set_range(self.fig_energy.y_range, *_span(cur["vibration_energy_j"], cur["brake_dissipated_j"],
                                                   pin["vibration_energy_j"], pin["brake_dissipated_j"]))

    def _time_window(self) -> float:
        """The time shown: four times the longer settling time of the drawn runs (at least 1 s),
        so the transient fills the figures; the whole run if one never settles."""
        runs = [r for r in (self.result, self.pinned[1] if self.pinned else None) if r is not None]
        if not runs:
            return 1.0
        duration = max(float(r["time"][-1]) for r in runs)
        settling = [r.metrics.get("settling_time_s", math.nan) for r in runs]
        if not all(math.isfinite(v) for v in settling):
            return duration
        return min(duration, max(1.0, 4.0 * max(settling)))

    def _uses_section(self, law: str) -> bool:
        return "theta_alpha" in {c.name for c in self.model.free[law]}

    def _draw_target(self, rig, law: str) -> None:
        target, end = rig.task.target * DEG_PER_RAD, rig.sim.duration
        _set_data(self.target_line, {"time": [0.0, end], "theta_deg": [target, target]})
        if self._uses_section(law):
            bottom = target - rig.controller.dissipation_section * DEG_PER_RAD
            _set_data(self.marks, {"left": [0.0], "right": [end], "bottom": [bottom], "top": [target]})
        else:
            _set_data(self.marks, {"left": [], "right": [], "bottom": [], "top": []})

    def _metrics_html(self) -> str:
        cur = summary(self.result) if self.result is not None else None
        pin = self.pinned[2] if self.pinned is not None else None
        head = "<tr><th>metric</th><th>unit</th><th>current</th>"
        if pin is not None:
            head += "<th class='pinned'>pinned</th><th>change</th>"
        rows = [head + "</tr>"]
        for key, label, unit, dec in METRIC_ROWS:
            value = cur[key] if cur else None
            cell = (f"<td data-key='{key}' data-value='{'' if value is None else repr(value)}'>"
                    f"{_fmt(value, dec)}</td>")
            row = f"<tr><td>{html.escape(label)}</td><td>{unit}</td>{cell}"
            if pin is not None:
                p = pin[key]
                delta = None if value is None or p is None else value - p
                row += (f"<td class='pinned' data-key='{key}' data-pinned='{'' if p is None else repr(p)}'>"
                        f"{_fmt(p, dec)}</td><td>{'' if delta is None else f'{delta:+.{dec}f}'}</td>")
            rows.append(row + "</tr>")
        status = ("" if cur is None else f"<small>law {html.escape(cur['law'])}, status "
                  f"<span data-status='{html.escape(cur['status'])}'>{html.escape(cur['status'])}</span></small>")
        own = " (the rig's own values)" if self.pinned is not None and self.pinned[0] == "pamarm simulate" else ""
        pinned_label = ("" if self.pinned is None else
                        f"<br><small class='pinned'>pinned: <code>{html.escape(self.pinned[0])}</code>{own}</small>")
        command = (f"<div class='command'><small>run {self.runs}, the same as</small><br>"
                   f"<code data-run='{self.runs}'>{html.escape(self.model.command_text(self.settings))}</code></div>")
        return f"{_TABLE_CSS}<table data-run='{self.runs}' data-compute-ms='{self.compute_ms:.2f}'>{''.join(rows)}</table>{status}{command}{pinned_label}"

    # callbacks ---------------------------------------------------------------------------------
    def _on_value(self, name: str, event) -> None:
        if event.new is None:
            return
        # 12 significant digits: a slider stepped by the keyboard arrives as 19.999999999999996
        self.settings.values[name] = float(f"{float(event.new):.12g}")
        self.request_update()

    def _on_law(self, event) -> None:
        self.settings.law = event.new
        self._show_law_controls()
        self.request_update()

    def _show_law_controls(self) -> None:
        law = self.settings.law
        active = {c.name for c in self.model.free[law]}
        for name, box in self.slider_boxes.items():
            if any(name == c.name for lw in self.model.laws for c in self.model.free[lw]):
                box.visible = name in active
        self.law_doc.text = f"<small>{html.escape(self.model.law_descriptions.get(law, ''))}</small>"

    def _on_reset(self, _event) -> None:
        initial = self.model.initial_settings()
        with pn.io.hold():
            self.settings = Settings(initial.law, dict(initial.values))
            for name, w in self.sliders.items():
                w.param.update(value=initial.values[name])
            self.law.value = initial.law
            self._show_law_controls()
        self.request_update()

    def _on_pin(self, _event) -> None:
        if self.result is None:
            return
        label = self.model.command_text(self.settings)
        self.pinned = (label, self.result, summary(self.result))
        with pn.io.hold():
            self.pinned_source.data = _run_columns(self.result)
            target = self.rig.task.target * DEG_PER_RAD
            self.pinned_target_line.data = {"time": [0.0, self.rig.sim.duration], "theta_deg": [target, target]}
            self._fit_ranges()
            self.unpin.disabled = False
            self.metrics.text = self._metrics_html()

    def _on_unpin(self, _event) -> None:
        self.pinned = None
        with pn.io.hold():
            self.pinned_source.data = dict(_EMPTY)
            self.pinned_target_line.data = {"time": [], "theta_deg": []}
            self._fit_ranges()
            self.unpin.disabled = True
            self.metrics.text = self._metrics_html()

    def _config_file(self):
        if self.rig is None:
            return None
        return io.BytesIO(rig_to_toml(self.rig).encode("utf-8"))

    def _csv_file(self):
        if self.result is None:
            return None
        return io.BytesIO(timeseries_csv(self.result.data).encode("utf-8"))

    # the sweep (Fig 9), in a thread so that the page stays live and shows progress ----------------------
    def _sweep_key(self, rig) -> dict:
        """What a sweep depends on: the rig without the swept theta_alpha and the law."""
        d = rig.to_dict()
        d["controller"] = {k: v for k, v in d["controller"].items() if k not in ("dissipation_section", "law")}
        return d

    def _on_sweep(self, _event) -> None:
        if self.rig is None or (self._sweep_thread is not None and self._sweep_thread.is_alive()):
            return
        doc = pn.state.curdoc
        rig = self.rig
        self.sweep_button.disabled = True
        self.sweep_progress.value = 0
        self.sweep_progress.visible = True
        self.sweep_status.text = "<small>sweep: starting</small>"

        def on_page(callback, *args) -> None:
            """Run ``callback`` on the session's event loop (the only thread that may change the
            page); nothing to do if the page has been closed meanwhile."""
            try:
                doc.add_next_tick_callback(partial(callback, *args))
            except Exception:  # noqa: BLE001 (a closed session refuses callbacks)
                pass

        def work() -> None:
            try:
                sweep = run_sweep(rig, PAPER_SWEEP_DEG, progress=partial(on_page, self._sweep_progress))
            except PamarmError as exc:
                on_page(self._sweep_failed, error_line(exc))
                return
            on_page(self._sweep_done, rig, sweep)

        self._sweep_thread = threading.Thread(target=work, name="pamarm-explore-sweep", daemon=True)
        self._sweep_thread.start()

    def _sweep_progress(self, text: str) -> None:
        match = re.search(r"(\d+)/(\d+)", text)
        if match:
            self.sweep_progress.value = int(100 * int(match[1]) / max(int(match[2]), 1))
        self.sweep_status.text = f"<small>{html.escape(text)}</small>"

    def _sweep_failed(self, line: str) -> None:
        self.sweep_button.disabled = False
        self.sweep_progress.visible = False
        self.sweep_status.text = f"<small>{html.escape(line)}</small>"

    def _sweep_done(self, rig, sweep) -> None:
        ok = np.array([c.ok for c in sweep.cases])  # a failed case is a gap in the curves
        jv = np.where(ok, sweep.metric("speed_integral_rad"), np.nan)
        je = np.where(ok, sweep.metric("difference_area_rad_s"), np.nan)
        with pn.io.hold():
            self.sweep_rig = rig
            self.sweep_source.data = {"theta_alpha_deg": sweep.angles_deg, "jv": jv, "je": je}
            finite = je[np.isfinite(je)]
            if finite.size:
                _set_range(self.fig_sweep.extra_y_ranges["je"], 0.0, float(finite.max()) * 1.1)
            lo, hi = _span(jv[np.isfinite(jv)], pad=0.1)
            _set_range(self.fig_sweep.y_range, min(lo, 0.0), hi)
            _set_range(self.fig_sweep.x_range, -1.0, float(sweep.angles_deg.max()) + 1.0)
            self.sweep_button.disabled = False
            self.sweep_progress.value = 100
            self.sweep_progress.visible = False
            failed = sum(1 for c in sweep.cases if not c.ok)
            self.sweep_status.text = (f"<small data-cases='{len(sweep.cases)}'>{len(sweep.cases)} cases in "
                                        f"{sweep.seconds:.2f} s{f', {failed} failed' if failed else ''}; "
                                        f"the dashed line is the current θα</small>")
            self._mark_sweep()

    def _mark_sweep(self) -> None:
        if self.sweep_rig is None:
            return
        stale = self.rig is None or self._sweep_key(self.rig) != self._sweep_key(self.sweep_rig)
        self.fig_sweep.title.text = ("θα sweep (Fig 9)" + (": the task or parameters changed since; run it again"
                                                          if stale else ""))
        uses_section = self.rig is not None and self._uses_section(self.settings.law)
        self.sweep_marker.visible = uses_section
        if uses_section:
            self.sweep_marker.location = self.rig.controller.dissipation_section * DEG_PER_RAD

    # layout ------------------------------------------------------------------------------------
    def view(self):
        self._show_law_controls()
        doc = pn.state.curdoc
        if doc is not None:
            doc.js_on_event("connection_lost", CustomJS(args={"msg": DISCONNECTED}, code=_DISCONNECT_JS))
        side = pn.Column(pn.pane.Bokeh(self.metrics), pn.Row(self.pin, self.unpin), pn.pane.HTML("<b>Download</b>"),
                         pn.Row(self.download_config, self.download_csv),
                         pn.Row(self.sweep_button, self.sweep_progress),
                         pn.pane.Bokeh(self.sweep_status, width=430),
                         pn.pane.Bokeh(self.fig_sweep, width=430), width=440)
        grid = gridplot([[self.keys["angle"]], [self.fig_angle], [self.keys["brake"]], [self.fig_brake],
                         [self.keys["energy"]], [self.fig_energy]], merge_tools=True, toolbar_location="right",
                        sizing_mode="stretch_width")
        main = pn.Column(
            pn.pane.Bokeh(self.message, sizing_mode="stretch_width"),
            pn.Row(pn.pane.Bokeh(grid, sizing_mode="stretch_width"), side, sizing_mode="stretch_width"),
            sizing_mode="stretch_width",
        )
        source = self.model.rig_path or "the built-in rig tomori2013"
        return pn.template.BootstrapTemplate(
            title="pamarm explore", header_background="#2f4f6f", sidebar_width=360,
            busy_indicator=None,  # it would send two more messages for every change
            sidebar=[pn.pane.HTML(f"<small>rig: {html.escape(str(source))}</small>"), self.controls],
            main=[main],
        )
