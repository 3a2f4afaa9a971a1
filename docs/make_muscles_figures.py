"""Regenerate the figures of docs/muscles.md: the static force of the three shipped rigs' muscles
(muscles_force.png) and the DMSP-20 preset's step response, no brake against the energy law
(dmsp20_step.png)."""

import math
from pathlib import Path

import numpy as np

from pamarm.io.config import load_rig
from pamarm.plotting import _plt, force_map_figure, save_figure
from pamarm.sim.engine import muscle_table, simulate

DEG = 180 / math.pi
HERE = Path(__file__).parent

curves = []
for name, label in (("tomori2013", "straight fibre (tomori2013)"), ("mckibben_lab", "lab McKibben (mckibben_lab)"),
                    ("festo_dmsp20", "Festo DMSP-20 (festo_dmsp20)")):
    rig = load_rig(name)
    t = muscle_table(rig.muscle)
    lo, hi = t.operating_range
    eps = t.eps[(t.eps >= lo) & (t.eps <= hi)]
    pmax = rig.pneumatics.max_pressure
    curves.append((label, eps, {p: t.force(p, eps) for p in np.linspace(pmax / 5, pmax, 5)}))
save_figure(force_map_figure(curves, title="Static force F(P, contraction) over each model's trusted range "
                                           "(pamarm muscle)"), HERE / "muscles_force.png", dpi=110)

plt = _plt()
rig = load_rig("festo_dmsp20")
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.5, 5.0), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
alpha = rig.controller.dissipation_section * DEG
for law, label in (("none", "no brake (brake fitted, off)"), ("energy", f"energy law, theta_alpha = {alpha:.0f} deg")):
    r = simulate(rig, law=law)
    ax1.plot(r.time, r["theta"] * DEG, label=label)
    ax2.plot(r.time, r["tau_brake"], label=label)
ax1.axhline(rig.task.target * DEG, color="k", ls="--", lw=1, label="desired angle")
ax1.axhspan(rig.task.target * DEG - alpha, rig.task.target * DEG, color="C1", alpha=0.1, label="dissipation section")
ax1.set_ylabel("joint angle [deg]")
ax1.grid(alpha=0.3)
ax1.legend(fontsize=8, loc="lower right")
ax1.set_title("festo_dmsp20: step to 60 deg, 0.2 N m/deg, 10 N load (pamarm simulate --rig festo_dmsp20)", fontsize=9)
ax2.set_xlabel("time [s]")
ax2.set_ylabel("brake torque [N m]")
ax2.grid(alpha=0.3)
ax2.set_xlim(0, 3)
save_figure(fig, HERE / "dmsp20_step.png", dpi=110)
