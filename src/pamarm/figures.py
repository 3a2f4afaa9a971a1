"""The paper's figures (Figs 8-11) and the standard panels of a run.

Every function returns a matplotlib figure (save it with :func:`pamarm.plotting.save_figure`).
Runs are passed as :class:`~pamarm.sim.result.SimulationResult` or
:class:`~pamarm.io.measured.MeasuredRun`: anything with ``.time`` and signals by name in SI.
Angles are drawn in degrees and pressures in kPa, as everywhere at the boundary.
"""

from __future__ import annotations

import math

import numpy as np

from pamarm.plotting import _plt, figure_png  # noqa: F401 (figure_png: re-exported)
from pamarm.units import DEG_PER_RAD

NO_BRAKE_COLOR = "0.35"
MEASURED_COLOR = "C3"


def _signal(run, name):
    """The SI signal ``name`` of a run, or None if the run does not have it."""
    cols = getattr(run, "columns", None)
    if cols is not None:
        return cols.get(name)
    try:
        return run[name]
    except KeyError:
        return None


def case_color(theta_alpha_deg: float, vmax: float = 50.0):
    """Colour of a theta_alpha case: grey for no brake, else along a perceptual colour map."""
    if theta_alpha_deg == 0:
        return NO_BRAKE_COLOR
    cmap = _plt().get_cmap("viridis")
    return cmap(0.1 + 0.8 * min(theta_alpha_deg / vmax, 1.0))


def case_label(theta_alpha_deg: float) -> str:
    return "no brake" if theta_alpha_deg == 0 else f"theta_alpha = {theta_alpha_deg:g} deg"


def _style(ax, xlabel=None, ylabel=None):
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def fig8_angle_cases(runs: dict[float, object], target_rad: float, duration: float, conditions: str = ""):
    """Fig 8: joint angle against time for no brake and each theta_alpha, with the desired angle.

    ``runs`` maps theta_alpha [deg] (0 = no brake) to a run. An inset enlarges the first second
    around the target, where the braked cases differ.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    for a in sorted(runs):
        r = runs[a]
        ax.plot(r.time, _signal(r, "theta") * DEG_PER_RAD, color=case_color(a), lw=1.8 if a == 0 else 1.4,
                label=case_label(a))
    ax.axhline(target_rad * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
    ax.set_xlim(0, duration)
    top = max(float(np.max(_signal(r, "theta"))) for r in runs.values()) * DEG_PER_RAD
    ax.set_ylim(0, max(70.0, math.ceil((top + 3) / 5) * 5))
    _style(ax, "time [s]", "joint angle [deg]")
    ax.legend(loc="lower right", fontsize=8, ncol=2)
    ax.set_title("Fig 8: step response for each dissipation section" + (f"\n{conditions}" if conditions else ""),
                 fontsize=10)
    inset = ax.inset_axes([0.42, 0.42, 0.55, 0.3])
    for a in sorted(runs):
        r = runs[a]
        inset.plot(r.time, _signal(r, "theta") * DEG_PER_RAD, color=case_color(a), lw=1.2)
    inset.axhline(target_rad * DEG_PER_RAD, color="k", ls="--", lw=0.8)
    t_d = target_rad * DEG_PER_RAD
    inset.set_xlim(0.1, 1.2)
    inset.set_ylim(t_d - 12, max(t_d + 12, top + 1))
    inset.tick_params(labelsize=7)
    inset.set_xlabel("time [s]", fontsize=7)
    inset.set_ylabel("angle [deg]", fontsize=7)
    inset.grid(alpha=0.3)
    return fig


def fig9_sweep(angles_deg, speed_integral, difference_area, *, paper_cases_deg=(10, 20, 30, 40),
               selected_deg: float | None = None, weights_text: str = "", paper_choice_deg: float = 30):
    """Fig 9: J_v [rad] (left axis) and J_e [rad s] (right axis) against theta_alpha, the paper's
    four cases marked, and the theta_alpha chosen by the selection rule."""
    plt = _plt()
    a = np.asarray(angles_deg, dtype=float)
    jv = np.asarray(speed_integral, dtype=float)
    je = np.asarray(difference_area, dtype=float)
    fig, ax1 = plt.subplots(figsize=(8.0, 5.6))
    ax2 = ax1.twinx()
    cv, ce = "C0", "C1"
    on = a > 0  # the braked cases form the curves; no brake is a point of its own
    l1, = ax1.plot(a[on], jv[on], "-", color=cv, lw=1.6, marker=".", ms=4, label="J_v, integration value of speed [rad]")
    l2, = ax2.plot(a[on], je[on], "-", color=ce, lw=1.6, marker=".", ms=4, label="J_e, difference area [rad s]")
    marks = np.isin(a, np.asarray(paper_cases_deg, dtype=float))
    l3, = ax1.plot(a[marks], jv[marks], "o", ms=9, mfc="none", mec="k", mew=1.5, label="the paper's four cases")
    ax2.plot(a[marks], je[marks], "o", ms=9, mfc="none", mec="k", mew=1.5)
    base = a == 0
    l4, = ax1.plot(a[base], jv[base], "s", color=cv, ms=8, label="no brake (theta_alpha = 0)")
    ax2.plot(a[base], je[base], "s", color=ce, ms=8)
    handles = [l1, l2, l3, l4]
    if selected_deg is not None:
        l5 = ax1.axvline(selected_deg, color="C2", lw=2, alpha=0.8,
                         label=f"selected: {selected_deg:g} deg" + (f" (weights {weights_text})" if weights_text else ""))
        handles.append(l5)
    l6 = ax1.axvline(paper_choice_deg, color="k", ls=":", lw=1.2, label=f"paper's choice: {paper_choice_deg:g} deg")
    handles.append(l6)
    ax1.set_xlim(-1, max(50.0, float(np.max(a))) + 1)
    ax1.set_ylim(0, 1.1 * np.nanmax(jv))
    ax2.set_ylim(0, 1.1 * np.nanmax(je))
    ax1.set_xlabel("dissipation section theta_alpha [deg]")
    ax1.set_ylabel("J_v = integral of |d theta/dt| dt [rad]", color=cv)
    ax2.set_ylabel("J_e = integral of |theta_d - theta| dt [rad s]", color=ce)
    ax1.tick_params(axis="y", colors=cv)
    ax2.tick_params(axis="y", colors=ce)
    ax1.grid(alpha=0.3)
    ax1.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False)
    ax1.set_title("Fig 9: vibration (J_v) and tracking (J_e) against the dissipation section", fontsize=10)
    return fig


def fig10_comparison(no_brake, braked, *, target_rad: float, theta_alpha_deg: float, duration: float,
                     measured=None, measured_label: str = "measured run"):
    """Fig 10: no brake against theta_alpha (simulation), and a measured run when given."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    ax.plot(no_brake.time, _signal(no_brake, "theta") * DEG_PER_RAD, color=NO_BRAKE_COLOR, lw=1.6, label="no brake (simulation)")
    ax.plot(braked.time, _signal(braked, "theta") * DEG_PER_RAD, color=case_color(theta_alpha_deg), lw=1.8,
            label=f"theta_alpha = {theta_alpha_deg:g} deg (simulation)")
    if measured is not None:
        ax.plot(measured.time, _signal(measured, "theta") * DEG_PER_RAD, color=MEASURED_COLOR, lw=1.2, ls="-", alpha=0.85,
                label=measured_label)
    ax.axhline(target_rad * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
    ax.axhspan((target_rad - theta_alpha_deg / DEG_PER_RAD) * DEG_PER_RAD, target_rad * DEG_PER_RAD, color=case_color(theta_alpha_deg),
               alpha=0.08, label="dissipation section")
    lo = 0.0 if measured is None else min(0.0, float(measured.time[0]))
    ax.set_xlim(lo, duration)
    ax.set_ylim(0, 75)
    _style(ax, "time from the step command [s]", "joint angle [deg]")
    ax.legend(loc="lower right", fontsize=8)
    title = "Fig 10: no brake against the energy law"
    title += ", with the measured run" if measured is not None else " (no measured run given)"
    ax.set_title(title, fontsize=10)
    return fig


def fig11_energy(no_brake, braked, *, theta_alpha_deg: float, duration: float):
    """Fig 11: W_k + W_e (eqs 1-10, from sensors) and the energy the brake has dissipated, against
    time, no brake against theta_alpha."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    cb = case_color(theta_alpha_deg)
    ax.plot(no_brake.time, _signal(no_brake, "vibration_energy"), color=NO_BRAKE_COLOR, lw=1.6,
            label="W_k + W_e, no brake")
    ax.plot(braked.time, _signal(braked, "vibration_energy"), color=cb, lw=1.8,
            label=f"W_k + W_e, theta_alpha = {theta_alpha_deg:g} deg")
    ax.plot(no_brake.time, -_signal(no_brake, "work_brake"), color=NO_BRAKE_COLOR, lw=1.4, ls="--",
            label="dissipated by the brake, no brake (off-state torque)")
    ax.plot(braked.time, -_signal(braked, "work_brake"), color=cb, lw=1.6, ls="--",
            label=f"dissipated by the brake, theta_alpha = {theta_alpha_deg:g} deg")
    ax.set_xlim(0, duration)
    ax.set_ylim(bottom=0)
    _style(ax, "time [s]", "energy [J]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Fig 11: energy that drives the vibration, and the brake's dissipated energy", fontsize=10)
    inset = ax.inset_axes([0.45, 0.22, 0.5, 0.35])
    inset.semilogy(no_brake.time, np.maximum(_signal(no_brake, "vibration_energy"), 1e-6), color=NO_BRAKE_COLOR, lw=1.2)
    inset.semilogy(braked.time, np.maximum(_signal(braked, "vibration_energy"), 1e-6), color=cb, lw=1.2)
    inset.set_xlim(0, min(duration, 3.0))
    inset.set_ylim(1e-4, None)
    inset.tick_params(labelsize=7)
    inset.set_xlabel("time [s]", fontsize=7)
    inset.set_ylabel("W_k + W_e [J], log", fontsize=7)
    inset.grid(alpha=0.3)
    return fig


# standard panels of one run ------------------------------------------------------------------
#: (panel title, y label, [(signal, label, scale, style[, colour])]) in drawing order.
PANELS = (
    ("angle", "angle [deg]", [("theta", "joint angle", DEG_PER_RAD, "-"), ("angle_measured", "encoder", DEG_PER_RAD, ":")]),
    ("pressures", "gauge pressure [kPa]", [
        ("p_flexor", "flexor", 1e-3, "-", "C0"), ("p_extensor", "extensor", 1e-3, "-", "C1"),
        ("p_cmd_flexor", "flexor command", 1e-3, ":", "C0"), ("p_cmd_extensor", "extensor command", 1e-3, ":", "C1")]),
    ("muscle forces", "force [N]", [("f_flexor", "flexor F1", 1.0, "-"), ("f_extensor", "extensor F2", 1.0, "-")]),
    ("brake", "torque [N m] / command [V]", [
        ("brake_torque_cmd", "commanded torque tau_m [N m]", 1.0, ":"),
        ("brake_capacity", "capacity [N m]", 1.0, "--"),
        ("tau_brake", "torque on the arm [N m]", 1.0, "-"),
        ("brake_cmd", "command [V]", 1.0, "-")]),
    ("energies", "energy [J]", [
        ("kinetic_energy", "kinetic W_k", 1.0, "-"), ("elastic_energy", "elastic W_e", 1.0, "-"),
        ("vibration_energy", "W_k + W_e", 1.0, "-"), ("work_brake", "dissipated by the brake", -1.0, "--"),
        ("work_damping", "dissipated by damping", -1.0, "--")]),
)


def panels_figure(run, *, title: str = "", target_rad: float | None = None, section_rad: float | None = None):
    """The standard panels of one run (angle, pressures, muscle forces, brake, energies), sharing
    the time axis. Panels whose signals the run lacks are left out; the angle is always there."""
    plt = _plt()
    chosen = [(name, ylabel, [s for s in series if _signal(run, s[0]) is not None])
              for name, ylabel, series in PANELS]
    chosen = [c for c in chosen if c[2]]
    fig, axes = plt.subplots(len(chosen), 1, figsize=(8.0, 2.1 * len(chosen) + 0.6), sharex=True, squeeze=False)
    t = run.time
    for ax, (name, ylabel, series) in zip(axes[:, 0], chosen):
        for i, (sig, label, scale, style, *color) in enumerate(series):
            ax.plot(t, _signal(run, sig) * scale, ls=style, lw=1.3, color=color[0] if color else f"C{i}", label=label)
        if name == "angle" and target_rad is not None:
            ax.axhline(target_rad * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
            if section_rad:
                ax.axhspan((target_rad - section_rad) * DEG_PER_RAD, target_rad * DEG_PER_RAD, color="C1", alpha=0.1,
                           label="dissipation section")
        ax.set_ylabel(ylabel, fontsize=9)
        ax.set_title(name, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 0].set_xlim(float(t[0]), float(t[-1]))
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


#: Line styles that tell a panel's signals apart when several runs share the colours.
_STYLES = ("-", "--", ":", "-.")


def overlay_figure(runs, *, title: str = "", target_rad: float | None = None):
    """The standard panels of several runs, overlaid: ``runs`` is a list of (label, run); each run
    has its colour, each signal of a panel its line style. Panels no run has are left out."""
    plt = _plt()
    chosen = []
    for name, ylabel, series in PANELS:
        present = [s for s in series if any(_signal(r, s[0]) is not None for _, r in runs)]
        if present:
            chosen.append((name, ylabel, present))
    fig, axes = plt.subplots(len(chosen), 1, figsize=(8.0, 2.1 * len(chosen) + 0.8), sharex=True, squeeze=False)
    t0 = min(float(r.time[0]) for _, r in runs)
    t1 = max(float(r.time[-1]) for _, r in runs)
    for ax, (name, ylabel, series) in zip(axes[:, 0], chosen):
        for i, (label, run) in enumerate(runs):
            for j, (sig, sig_label, scale, *_rest) in enumerate(series):
                y = _signal(run, sig)
                if y is None:
                    continue
                ax.plot(run.time, y * scale, ls=_STYLES[j % len(_STYLES)], lw=1.2, color=f"C{i % 10}",
                        label=f"{label}: {sig_label}" if len(series) > 1 else label)
        if name == "angle" and target_rad is not None:
            ax.axhline(target_rad * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
        ax.set_ylabel(ylabel, fontsize=9)
        ax.set_title(name, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=6, ncol=2)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 0].set_xlim(t0, t1)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
