"""Convergence of the fixed-step schemes against the reference solver (docs/performance.md).

    python benchmarks/convergence.py [--duration 6] [--law energy] [--theta-alpha 30] [--scheme midpoint]

Runs the reference once (Radau, rtol 1e-8), then the fixed-step engine with the scheme at steps
that divide the 1 ms control period, and prints the RMS angle error, the worst relative metric
difference and the fitted slope of log(error) against log(dt).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from pamarm.io.config import load_rig
from pamarm.sim.engine import simulate
from pamarm.sim.reference import agreement, simulate_reference

STEPS = (1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5, 2.5e-5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--law", default="energy")
    ap.add_argument("--theta-alpha", type=float, default=30.0)
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--scheme", default="midpoint", choices=("midpoint", "euler"))
    args = ap.parse_args()
    rig = load_rig(None, [f"sim.duration={args.duration}", f"controller.law={args.law}",
                          f"controller.dissipation_section={math.radians(args.theta_alpha)!r}"])
    ref = simulate_reference(rig, rtol=args.rtol)
    print("| dt [s] | RMS angle error [deg] | max angle error [deg] | worst metric (relative diff) |")
    print("|---|---|---|---|")
    errors = []
    for dt in STEPS:
        a = agreement(simulate(rig.replace(sim={"dt": dt, "scheme": args.scheme})), ref)
        worst = max(a["metrics"], key=lambda k: a["metrics"][k][2])
        errors.append(a["rms_deg"])
        print(f"| {dt:g} | {a['rms_deg']:.3g} | {a['max_deg']:.3g} | {worst} ({100 * a['metrics'][worst][2]:.3g} %) |",
              flush=True)
    slope = np.polyfit(np.log(STEPS), np.log(errors), 1)[0]
    print(f"\n{args.scheme}: slope of log(RMS error) against log(dt): {slope:.3f}")


if __name__ == "__main__":
    main()
