"""Fixed-step engine against the reference solver on the paper's cases (the README's table).

    python benchmarks/reference_agreement.py [--duration 6] [--dt 5e-5] [--scheme euler] [--json FILE]

Runs the no-brake case and the energy law with theta_alpha = 10, 20, 30, 40 deg on the built-in
rig, each with the fixed-step engine (the rig's sim.dt and sim.scheme) and with the reference solver (Radau,
rtol 1e-8), and prints one Markdown row per case.
"""

from __future__ import annotations

import argparse
import json
import math
import time

from pamarm.io.config import load_rig
from pamarm.sim.engine import simulate
from pamarm.sim.reference import agreement, simulate_reference

CASES = (("no brake", ["controller.law=none"]),) + tuple(
    (f"energy, theta_alpha = {a} deg", ["controller.law=energy", f"controller.dissipation_section={math.radians(a)!r}"])
    for a in (10, 20, 30, 40)
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--method", default="Radau")
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--dt", type=float, help="fixed-step engine step [s] (default: the rig's sim.dt)")
    ap.add_argument("--scheme", choices=("midpoint", "euler"), help="fixed-step scheme (default: the rig's sim.scheme)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    rows = []
    print("| case | RMS angle diff [deg] | max angle diff [deg] | worst metric (relative diff) | "
          "overshoot fixed / ref [deg] | J_e fixed / ref [rad s] | reference time [s] |")
    print("|---|---|---|---|---|---|---|")
    for name, sets in CASES:
        rig = load_rig(None, sets + [f"sim.duration={args.duration}"])
        sim = {k: v for k, v in (("dt", args.dt), ("scheme", args.scheme)) if v is not None}
        fixed = simulate(rig.replace(sim=sim) if sim else rig)
        t0 = time.perf_counter()
        ref = simulate_reference(rig, method=args.method, rtol=args.rtol)
        seconds = time.perf_counter() - t0
        a = agreement(fixed, ref)
        worst = max(a["metrics"], key=lambda k: a["metrics"][k][2])
        m = a["metrics"]
        print(f"| {name} | {a['rms_deg']:.4f} | {a['max_deg']:.4f} | {worst} ({100 * m[worst][2]:.3f} %) | "
              f"{m['overshoot_deg'][0]:.3f} / {m['overshoot_deg'][1]:.3f} | "
              f"{m['difference_area_rad_s'][0]:.4f} / {m['difference_area_rad_s'][1]:.4f} | {seconds:.1f} |",
              flush=True)
        rows.append({"case": name, "seconds": seconds, **a})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2, default=str)


if __name__ == "__main__":
    main()
