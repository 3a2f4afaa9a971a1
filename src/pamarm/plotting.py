"""Figures from results. matplotlib is imported lazily with the non-interactive Agg backend."""

from __future__ import annotations

import io
from pathlib import Path
from pamarm.units import DEG_PER_RAD



def _plt():
    """pyplot, on the non-interactive Agg backend unless one was chosen (a notebook's inline
    backend, ``MPLBACKEND``, or pyplot already in use), so that figures show where a user
    expects them and a command never opens a window."""
    import os
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_png(fig, dpi: int = 120) -> bytes:
    """A figure as PNG bytes (then closed), for writing atomically or embedding in a report."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    _plt().close(fig)
    return buf.getvalue()


def save_figure(fig, path: str | Path, dpi: int = 120) -> None:
    """Save a figure atomically (PNG) and close it."""
    from pamarm.io.output import atomic_write_bytes

    atomic_write_bytes(Path(path), figure_png(fig, dpi))


def response_png(result) -> bytes:
    """The PNG of :func:`response_figure` (``response.png`` of ``pamarm simulate --out``)."""
    return figure_png(response_figure(result))


def response_figure(result, title: str | None = None):
    """Angle (with target and dissipation section), brake command and torque of one run."""
    plt = _plt()
    rig = result.rig
    t = result.time
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax1.plot(t, result["theta"] * DEG_PER_RAD, color="C0", label="angle")
    ax1.axhline(rig.task.target * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
    if result.law != "none":
        lo = (rig.task.target - rig.controller.dissipation_section) * DEG_PER_RAD
        ax1.axhspan(lo, rig.task.target * DEG_PER_RAD, color="C1", alpha=0.12, label="dissipation section")
    ax1.set_ylabel("angle [deg]")
    ax1.legend(loc="lower right", fontsize=8)
    m = result.metrics
    ax1.set_title(title or (f"{result.law} brake law: overshoot {m['overshoot_deg']:.2f} deg, "
                            f"J_v {m['speed_integral_rad']:.3f} rad, J_e {m['difference_area_rad_s']:.3f} rad s"),
                  fontsize=9)
    ax1.grid(alpha=0.3)
    ax2.plot(t, result["tau_brake"], color="C3", label="brake torque on the arm [N m]")
    ax2.plot(t, result["brake_torque_cmd"], color="C2", ls=":", label="commanded torque [N m]")
    ax2.plot(t, result["brake_cmd"], color="C4", lw=0.8, label="command [V]")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("brake")
    ax2.legend(loc="upper right", fontsize=8)
    ax2.grid(alpha=0.3)
    return fig


def force_map_figure(curves, title: str | None = None, points=None):
    """Static force against contraction at several pressures, one panel per muscle.

    ``curves``: list of (label, contraction array, {pressure [Pa]: force array [N]}); ``points``:
    optional list (one per panel, or None) of (pressure, contraction, force) columns of a force map
    to overlay as markers."""
    plt = _plt()
    n = len(curves)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
    for i, (label, eps, forces) in enumerate(curves):
        ax = axes[0][i]
        for j, (p, f) in enumerate(sorted(forces.items())):
            ax.plot(eps * 100, f, color=f"C{j % 10}", label=f"{p / 1e3:g} kPa")
            if points is not None and points[i] is not None:
                mp, me, mf = (list(c) for c in points[i])
                sel = [k for k, q in enumerate(mp) if q == p]
                ax.plot([me[k] * 100 for k in sel], [mf[k] for k in sel], "o", ms=3, color=f"C{j % 10}")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("contraction [%]")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_ylabel("force [N]")
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
