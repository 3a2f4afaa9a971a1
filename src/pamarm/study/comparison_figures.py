"""Figures of a brake-law comparison: the Pareto plot of the laws' sweeps and the responses per
scenario. matplotlib is imported lazily."""

from __future__ import annotations

import math

from pamarm.params import Rig
from pamarm.sim.signals import column
from pamarm.study.compare import PAPER_LAW, Comparison, free_parameters, run_case
from pamarm.study.scenarios import scenario_rig, with_setting
from pamarm.units import DEG_PER_RAD


def pareto_figure(c: Comparison):
    """Mean J_v ratio against mean J_e ratio, one curve per law over its sweep; the front marked."""
    from pamarm.plotting import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 6))
    markers = "os^vD<>Ph*"
    for i, law in enumerate(c.laws):
        pts = [s for s in c.summary if s["law"] == law and not s["failed"]]
        free = free_parameters(law)
        fp = free[0] if free else None
        pts.sort(key=lambda s: s["setting"].get(fp.key, 0.0) if fp else 0.0)
        ax.plot([s["jv_ratio"] for s in pts], [s["je_ratio"] for s in pts], marker=markers[i % len(markers)], ms=5,
                lw=1, color=f"C{i % 10}", label=law)
    front = sorted((s for s in c.summary if s["pareto"]), key=lambda s: s["jv_ratio"])
    if front:
        ax.step([s["jv_ratio"] for s in front], [s["je_ratio"] for s in front], where="post", color="k", lw=0.8,
                ls="--", label="Pareto front")
    ref = c.reference
    ax.plot([ref["jv_ratio"]], [ref["je_ratio"]], marker="*", ms=16, color="gold", mec="k", ls="none",
            label=f"paper: {ref['setting_label']}")
    ax.axvline(1.0, color="0.6", lw=0.6)
    ax.axhline(1.0, color="0.6", lw=0.6)
    ax.set_yscale("log")
    ax.set_xlabel("mean J_v / J_v(brake off)  [speed integral]")
    ax.set_ylabel("mean J_e / J_e(brake off)  [difference area]")
    ax.set_title(f"Brake laws over {len(c.scenarios)} scenarios (each curve: the law's parameter sweep)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return fig


def response_panels(rig: Rig, c: Comparison, n_best: int = 3):
    """One panel per scenario: the angle under brake off, the paper's law and the best laws."""
    from pamarm.plotting import _plt

    plt = _plt()
    ranked = [s for s in sorted(c.best.values(), key=lambda s: s["score"]) if s["law"] != PAPER_LAW][:n_best]
    cases = [("none", {}, "brake off"), (PAPER_LAW, c.reference["setting"], f"paper ({c.reference['setting_label']})")]
    cases += [(s["law"], s["setting"], f"{s['law']} ({s['setting_label']})") for s in ranked]
    n = len(c.scenarios)
    cols = min(6, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.3 * rows), squeeze=False, sharex=True)
    base = {sc.name: scenario_rig(rig, sc) for sc in c.scenarios}
    for idx, sc in enumerate(c.scenarios):
        ax = axes[idx // cols][idx % cols]
        for j, (law, setting, label) in enumerate(cases):
            r = with_setting(base[sc.name], law, setting) if law != "none" else base[sc.name]
            out = run_case(r, law, keep=True)
            d = out["data"]
            ax.plot(column(d, "time"), column(d, "theta") * DEG_PER_RAD, lw=0.9, color=f"C{j}", label=label)
        ax.axhline(sc.target * DEG_PER_RAD, color="k", lw=0.6, ls="--")
        ax.set_title(f"{sc.name}", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for idx in range(n, rows * cols):
        axes[idx // cols][idx % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=7)
    for row in axes:
        row[0].set_ylabel("angle [deg]", fontsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(cases), fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / (2.3 * rows)))
    return fig
