"""Regenerate docs/step_response.png (the README's figure) from two `pamarm simulate` runs."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pamarm.io.config import load_rig  # noqa: E402
from pamarm.sim.engine import simulate  # noqa: E402
from pamarm.units import DEG_PER_RAD  # noqa: E402

rig = load_rig()
fig, ax = plt.subplots(figsize=(7.5, 3.6))
for law, label in (("none", "no brake (brake fitted, off)"), ("energy", "energy law, theta_alpha = 30 deg")):
    r = simulate(rig, law=law)
    ax.plot(r.time, r["theta"] * DEG_PER_RAD, label=label)
ax.axhline(rig.task.target * DEG_PER_RAD, color="k", ls="--", lw=1, label="desired angle")
ax.axhspan((rig.task.target - rig.controller.dissipation_section) * DEG_PER_RAD, rig.task.target * DEG_PER_RAD, color="C1",
           alpha=0.1, label="dissipation section")
ax.set_xlabel("time [s]")
ax.set_ylabel("joint angle [deg]")
ax.set_xlim(0, 3)
ax.grid(alpha=0.3)
ax.legend(fontsize=8, loc="lower right")
ax.set_title("Step to 60 deg, 0.1 N m/deg, 9.6 N load (pamarm simulate)", fontsize=9)
fig.savefig(Path(__file__).with_name("step_response.png"), dpi=110, bbox_inches="tight")
