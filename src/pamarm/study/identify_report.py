"""What ``pamarm identify`` writes: the fitted rig file with its comments, ``identify.json``, the
overlay and residual figures and ``report.md``/``report.html`` (docs/identify.md)."""

from __future__ import annotations

import datetime as _dt
import json
import math
import re

import numpy as np

from pamarm.study.document import Document, Literal
from pamarm.study.identify import CHANNELS, FORCES, PRESSURES, Identification

IDENTIFY_FILES = ("rig.toml", "identify.json", "report.md", "report.html", "overlay.png", "residuals.png")
BENCH_FILES = ("brake_map.png", "muscle_fit.png")
#: lags of the residuals' autocorrelation [samples]
MAX_LAG = 200


def _num(v, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.5g}" + (f" {unit}" if unit else "")


def fitted_rig_toml(ident: Identification | None, sources: list[str], when: str | None = None,
                    bench: list | None = None) -> str:
    """The fitted rig as TOML (:func:`pamarm.io.config.rig_to_toml`), each fitted key preceded by
    a comment: fitted, from which logs, when, its 95 % interval (or why it is not identifiable)."""
    from pamarm.io.config import rig_to_toml

    when = when or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    rig = ident.rig if ident is not None else bench[0].rig
    for b in bench or []:
        rig = b.apply(rig)
    notes: dict[str, list[str]] = {}
    if ident is not None:
        logs = ", ".join(sources)
        for key, e in ident.estimates.items():
            unit = f" {e.unit}" if e.unit else ""
            line = (f"# fitted by pamarm identify from {logs} on {when}: 95 % interval [{e.ci95[0]:.6g}, "
                    f"{e.ci95[1]:.6g}]{unit} (start {e.initial:.6g})")
            notes[key] = [line] + ([] if e.identifiable else [f"# NOT identifiable from these logs: {e.reason}"])
    for b in bench or []:
        for key, line in b.notes(when).items():
            notes.setdefault(key, []).append(line)
    text = rig_to_toml(rig)
    out, section = [], ""
    for line in text.splitlines():
        m = re.match(r"^\[(\w+)\]$", line)
        if m:
            section = m.group(1)
        k = re.match(r"^(\w+) = ", line)
        if k and f"{section}.{k.group(1)}" in notes:
            out += notes[f"{section}.{k.group(1)}"]
        out.append(line)
    head = [f"# Fitted by pamarm identify on {when}" + (f" from {', '.join(sources)}" if sources else "") + "."]
    return "\n".join(head + out) + "\n"


def result_json(ident: Identification | None, names: dict, bench: list | None = None) -> dict:
    """The ``identify.json`` object (and ``--json``'s)."""
    out = ident.to_json() if ident is not None else {"status": "ok", "message": "bench data only",
                                                     "estimates": {}, "correlation": {"keys": [], "matrix": []},
                                                     "fit": {}, "validation": {}}
    out["logs"] = names
    for b in bench or []:
        out.setdefault("bench", {})[b.kind] = b.to_json()
    return out


# ------------------------------------------------------------------------------------------------
# figures


def _channels(ident: Identification):
    groups = [("angle [deg]", ("theta",))]
    present = {c for case in ident.cases + ident.validation_cases for c in case.channels}
    if present & set(PRESSURES):
        groups.append(("pressure [kPa]", PRESSURES))
    if present & set(FORCES):
        groups.append(("force [N]", FORCES))
    return groups


def overlay_figure(ident: Identification):
    """Measured against simulated, one row per log (fit, then validation), a column per channel
    group (angle, pressures, forces)."""
    from pamarm.io.logs import sampled
    from pamarm.plotting import _plt

    rows = [(c, "fit") for c in ident.cases] + [(c, "validation") for c in ident.validation_cases]
    groups = _channels(ident)
    fig, axes = _plt().subplots(len(rows), len(groups), figsize=(4.2 * len(groups), 2.4 * len(rows) + 0.4),
                                squeeze=False, sharex="row")
    for i, (case, role) in enumerate(rows):
        t = case.log.run.time
        sim = ident.replays[case.name]
        for j, (label, names) in enumerate(groups):
            ax = axes[i, j]
            for n, name in enumerate(names):
                if name not in case.log.measured:
                    continue
                unit, factor = CHANNELS[name]
                ax.plot(t, case.log.measured[name] * factor, color=f"C{2 * n}", lw=0.8, alpha=0.55,
                        label=f"{name} measured" if len(names) > 1 else "measured")
                ax.plot(t, sampled(sim, case.log, name) * factor, color=f"C{2 * n + 1}", lw=1.1, ls="--",
                        label=f"{name} model" if len(names) > 1 else "model")
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if i == 0 or j == 0:
                ax.legend(fontsize=6, loc="best")
            if j == 0:
                ax.set_title(f"{case.name} ({role})", fontsize=8, loc="left")
        axes[i, 0].set_xlabel("time [s]", fontsize=8) if i == len(rows) - 1 else None
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle("measured (solid) and the fitted model's replay (dashed)", fontsize=9)
    fig.tight_layout()
    return fig


def autocorrelation(x: np.ndarray, max_lag: int = MAX_LAG) -> np.ndarray:
    """The sample autocorrelation of ``x`` at lags 0..max_lag."""
    x = np.asarray(x, float) - np.mean(x)
    n = len(x)
    lags = min(max_lag, n - 1)
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: lags + 1]
    return acf / acf[0] if acf[0] > 0 else np.zeros(lags + 1)


def residuals_figure(ident: Identification):
    """The noise-scaled residuals against time, and their autocorrelation (white residuals stay
    inside ±1.96/√N), one row per log."""
    from pamarm.io.logs import sampled
    from pamarm.plotting import _plt

    rows = [(c, "fit") for c in ident.cases] + [(c, "validation") for c in ident.validation_cases]
    fig, axes = _plt().subplots(len(rows), 2, figsize=(10, 2.3 * len(rows) + 0.4), squeeze=False)
    for i, (case, role) in enumerate(rows):
        t = case.log.run.time
        sim = ident.replays[case.name]
        for n, name in enumerate(case.channels):
            r = (sampled(sim, case.log, name) - case.log.measured[name]) / case.sigma[name]
            r = np.where(np.isfinite(r), r, 0.0)
            axes[i, 0].plot(t, r, lw=0.5, alpha=0.7, color=f"C{n}", label=name)
            axes[i, 1].plot(autocorrelation(r), lw=0.9, color=f"C{n}", label=name)
        band = 1.96 / math.sqrt(max(case.log.samples, 1))
        axes[i, 1].axhspan(-band, band, color="0.85", zorder=0)
        axes[i, 0].set_ylabel("residual / sigma", fontsize=8)
        axes[i, 0].set_title(f"{case.name} ({role})", fontsize=8, loc="left")
        axes[i, 1].set_ylabel("autocorrelation", fontsize=8)
        for ax in axes[i]:
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
        axes[i, 0].legend(fontsize=6, ncol=len(case.channels))
    axes[-1, 0].set_xlabel("time [s]", fontsize=8)
    axes[-1, 1].set_xlabel("lag [samples]", fontsize=8)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------------
# the report


def report_document(ident: Identification | None, *, command: list[str] | None, sources: dict,
                    figures: dict[str, bytes], bench: list | None = None) -> Document:
    doc = Document("pamarm identify: the rig fitted to its logs")
    if command:
        doc.para(["Command: `", Literal(" ".join(command)), "`."])
    if ident is not None:
        doc.para([f"**Status: {ident.status}** ({ident.message}). {ident.simulations} simulations in "
                  f"{ident.seconds:.1f} s; cost {ident.cost:.6g} over {ident.residual_dof} degrees of freedom, "
                  f"reduced chi-square {ident.reduced_chi2:.3g} (near 1 when the model explains the logs to their "
                  f"noise)."])
        doc.heading("Logs")
        rows = []
        for case, role in [(c, "fit") for c in ident.cases] + [(c, "validation") for c in ident.validation_cases]:
            m = (ident.fit if role == "fit" else ident.validation)[case.name]
            noise = ", ".join(f"{ch} {case.sigma[ch] * CHANNELS[ch][1]:.3g} {CHANNELS[ch][0]}" for ch in case.channels)
            rows.append([Literal(case.name), role, str(m["samples"]), _num(m["rms_angle_deg"]),
                         _num(m["rms_pressure_kpa"]), _num(m["rms_force_n"]), noise])
        doc.table(["log", "role", "samples", "RMS angle [deg]", "RMS pressure [kPa]", "RMS force [N]",
                   "noise level (one standard deviation)"], rows,
                  "The fitted model's replay of each log against the log (validation logs were not fitted)")
        doc.heading("Parameters")
        rows = []
        for key, e in ident.estimates.items():
            rows.append([f"`{key}`", _num(e.initial, e.unit), _num(e.value, e.unit), _num(e.stderr),
                         f"[{_num(e.ci95[0])}, {_num(e.ci95[1])}]", "yes" if e.identifiable else "**no**"])
        doc.table(["key", "start", "fitted", "standard error", "95 % interval", "identifiable"], rows,
                  "Estimates (SI units); the valve dead time acts in whole control samples: its interval is the "
                  "profile's (the dead times whose cost is within the chi-square threshold of the best)")
        doc.heading("What the data could not determine")
        bad = [e for e in ident.estimates.values() if not e.identifiable]
        if bad:
            doc.bullets([f"`{e.key}`: {e.reason}; its value in rig.toml is the best fit but should not be trusted "
                         f"(95 % interval [{_num(e.ci95[0])}, {_num(e.ci95[1])}] {e.unit})" for e in bad])
            doc.para("A log that excites what is missing determines it: a brake command for the coil's lag, "
                     "several steps of different size for the valve's lag against its dead time, pressure "
                     "channels for the valve.")
        else:
            doc.para("Every fitted parameter is identifiable: its 95 % interval is within ±25 % of its value and "
                     "no two are more than 0.95 correlated.")
        doc.heading("Correlation")
        keys = ident.keys
        doc.table(["", *[f"`{k.split('.', 1)[1]}`" for k in keys]],
                  [[f"`{k}`", *[_num(ident.correlation[i, j]) for j in range(len(keys))]] for i, k in enumerate(keys)],
                  "Correlation of the estimates, from the Jacobian at the optimum")
        doc.para("Singular values of the noise-scaled Jacobian: "
                 + ", ".join(f"{v:.4g}" for v in ident.singular_values)
                 + (f" (condition number {ident.singular_values[0] / ident.singular_values[-1]:.3g})"
                    if len(ident.singular_values) and ident.singular_values[-1] > 0 else "") + ".")
        if "overlay.png" in figures:
            doc.heading("Measured and simulated")
            doc.figure("overlay.png", figures["overlay.png"], "Overlays: every log against the fitted model's replay "
                       "of its recorded commands")
        if "residuals.png" in figures:
            doc.heading("Residuals")
            doc.figure("residuals.png", figures["residuals.png"], "Residuals over their noise level, and their "
                       "autocorrelation: white residuals stay in the grey band; a slow structure is what the model "
                       "misses")
        doc.heading("Sources")
        doc.bullets([[Literal(name), ": ", Literal(path)] for name, path in sources.items()])
    for b in bench or []:
        b.report(doc, figures)
    return doc


def write_identify(folder, ident: Identification | None, *, command: list[str] | None, sources: dict,
                   plot: bool = True, bench: list | None = None, fitted: list[str] | None = None) -> dict:
    """Write the files of ``pamarm identify`` into an open :class:`~pamarm._files.OutputFolder`;
    returns the JSON object."""
    from pamarm.plotting import figure_png

    figures: dict[str, bytes] = {}
    if plot and ident is not None:
        figures["overlay.png"] = figure_png(overlay_figure(ident))
        figures["residuals.png"] = figure_png(residuals_figure(ident))
    for b in bench or []:
        if plot:
            figures[b.figure_name] = figure_png(b.figure())
    obj = result_json(ident, sources, bench)
    folder.file("rig.toml").write_text(fitted_rig_toml(ident, list(fitted if fitted is not None else sources), bench=bench), encoding="utf-8")
    folder.file("identify.json").write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
    doc = report_document(ident, command=command, sources=sources, figures=figures, bench=bench)
    folder.file("report.md").write_text(doc.markdown(), encoding="utf-8")
    folder.file("report.html").write_text(doc.html(), encoding="utf-8")
    for name, png in figures.items():
        folder.file(name).write_bytes(png)
    return obj
