"""Work-precision study of the fixed-step schemes: angle error against the reference solver versus
cost, for each scheme and step, on the paper's case and on a seeded random set of scenarios.

    python benchmarks/work_precision.py [--scenarios 30] [--seed 14] [--duration 3] [--out DIR]

The judge is the reference solver (``simulate_reference``, Radau at rtol 1e-8: adaptive, implicit,
event-located stick-slip), run once per case (10-80 s each); its runs are cached in ``--cache``
(default: ``pamarm-work-precision`` in the system's temporary folder) so that the table can be
redrawn. The paper's case
(energy law, theta_alpha = 30 deg, and the brake off; 6 s) is also compared with the first-order
scheme at dt = 1e-5 s, the criterion of earlier versions. Cost is the kernel's steps per run and its
warm wall time on the paper's case: the best of ``--repeat`` runs, taken over ``--rounds`` rounds
that time every scheme and step in turn, so that a busy spell of the machine does not fall on one
of them alone. The random set: target 25-100 deg, stiffness 0.05-0.3 N m/deg, load 0-15 N,
the energy law (theta_alpha 10-40 deg, clipped to the span) or the brake off, coil lag 5-50 ms,
joint damping 0.005-0.02 N m s/rad; a draw the pressure controller cannot realise is drawn again.

Prints one markdown table per case group and writes ``work_precision.json`` and
``work_precision.png`` into ``--out`` (default: docs/).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from pamarm.control.pressure import InfeasibleError
from pamarm.io.config import load_rig
from pamarm.params import ParameterError
from pamarm.sim.engine import Setup, simulate
from pamarm.sim.reference import COMPARED_METRICS, simulate_reference
from pamarm.units import DEG_PER_RAD, RAD_PER_DEG

#: (scheme, steps) of the study: every step divides the 1 ms control period
GRID = {
    "euler": (1e-3, 5e-4, 2.5e-4, 2e-4, 1e-4, 5e-5),
    "midpoint": (1e-3, 5e-4, 2.5e-4, 1e-4),
}
#: today's default and the previous one (marked in the tables)
DEFAULTS = {("midpoint", 1e-3): "default", ("euler", 2e-4): "default before 0.2"}


def random_scenarios(rig, n: int, seed: int, duration: float) -> list[tuple[str, object]]:
    """``n`` realisable random scenarios (see the module docstring), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        target = rng.uniform(25.0, 100.0) * RAD_PER_DEG
        stiffness = rng.uniform(0.05, 0.3) / RAD_PER_DEG
        load = rng.uniform(0.0, 15.0)
        law = "energy" if rng.uniform() < 0.5 else "none"
        section = min(rng.uniform(10.0, 40.0) * RAD_PER_DEG, target - rig.task.initial_angle)
        coil = rng.uniform(0.005, 0.05)
        damping = rng.uniform(0.005, 0.02)
        try:
            r = rig.replace(task={"target": target, "stiffness": stiffness, "load": load},
                            controller={"law": law, "dissipation_section": section},
                            brake={"coil_time_constant": coil}, arm={"joint_damping": damping},
                            sim={"duration": duration})
            Setup(r)  # the pressure controller can realise it
        except (InfeasibleError, ParameterError):
            continue
        name = (f"R{len(out):02d} {law} {target * DEG_PER_RAD:.0f}deg {stiffness * RAD_PER_DEG:.3f}Nm/deg "
                f"{load:.1f}N")
        out.append((name, r))
    return out


def reference_run(name: str, rig, cache: Path, rtol: float) -> tuple[np.ndarray, dict]:
    """The reference solver's angle at the control samples and its metrics (cached by rig)."""
    from pamarm.io.config import rig_hash

    path = cache / f"ref-{rig_hash(rig)[:16]}-{rtol:g}.npz"
    if path.is_file():
        d = np.load(path)
        return d["theta"], json.loads(str(d["metrics"]))
    t0 = time.perf_counter()
    ref = simulate_reference(rig, rtol=rtol)
    np.savez(path, theta=ref["theta"], metrics=json.dumps(ref.metrics))
    print(f"  reference {name}: {time.perf_counter() - t0:.1f} s", flush=True)
    return ref["theta"], ref.metrics


def kernel_costs(rigs: dict, repeat: int, rounds: int) -> dict:
    """{key: (steps, best warm wall time [ms])} of the kernel on each rig of ``rigs``."""
    setups = {key: Setup(rig) for key, rig in rigs.items()}
    outs = {key: s.output() for key, s in setups.items()}
    steps = {key: s.run_kernel(outs[key])[2] for key, s in setups.items()}  # compile or load once
    best = {key: math.inf for key in rigs}
    for _ in range(rounds):
        for key, setup in setups.items():
            for _ in range(repeat):
                t0 = time.perf_counter()
                setup.run_kernel(outs[key])
                best[key] = min(best[key], time.perf_counter() - t0)
    return {key: (steps[key], best[key] * 1e3) for key in rigs}


def rms_deg(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))
    return float(np.sqrt(np.mean((a[:n] - b[:n]) ** 2)) * DEG_PER_RAD)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=30)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--duration", type=float, default=3.0, help="horizon of the random scenarios [s]")
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--repeat", type=int, default=5, help="warm kernel runs timed per scheme, step and round")
    ap.add_argument("--rounds", type=int, default=6, help="rounds of timing over every scheme and step")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs")
    ap.add_argument("--cache", type=Path)
    args = ap.parse_args()
    cache = args.cache or Path(tempfile.gettempdir()) / "pamarm-work-precision"
    cache.mkdir(parents=True, exist_ok=True)
    base = load_rig()
    paper = [("paper, energy law 30 deg", base), ("paper, brake off", base.replace(controller={"law": "none"}))]
    randoms = random_scenarios(base, args.scenarios, args.seed, args.duration)

    print(f"references: {len(paper) + len(randoms)} cases (Radau, rtol {args.rtol:g})", flush=True)
    refs = {name: reference_run(name, rig, cache, args.rtol) for name, rig in paper + randoms}
    fine = {name: simulate(rig.replace(sim={"scheme": "euler", "dt": 1e-5}))["theta"] for name, rig in paper}

    grid = [(scheme, dt) for scheme, steps in GRID.items() for dt in steps]
    print(f"timing the kernel: {args.rounds} rounds of {args.repeat} runs per scheme and step", flush=True)
    costs = kernel_costs({key: base.replace(sim={"scheme": key[0], "dt": key[1]}) for key in grid}, args.repeat,
                         args.rounds)
    rows = []
    for scheme, dt in grid:
        def at(rig):
            return rig.replace(sim={"scheme": scheme, "dt": dt})

        n_steps, ms = costs[(scheme, dt)]
        row = {"scheme": scheme, "dt": dt, "steps": n_steps, "kernel_ms": ms,
               "note": DEFAULTS.get((scheme, dt), "")}
        for name, rig in paper:
            r = simulate(at(rig))
            key, rel = worst_metric(r.metrics, refs[name][1])
            row[name] = {"rms_vs_reference_deg": rms_deg(r["theta"], refs[name][0]),
                         "rms_vs_euler_1e-5_deg": rms_deg(r["theta"], fine[name]),
                         "worst_metric": key, "worst_metric_rel": rel}
        errors = []
        for name, rig in randoms:
            r = simulate(at(rig), throw=False)
            errors.append(rms_deg(r["theta"], refs[name][0]) if r.ok else math.inf)
        errors = np.array(errors)
        worst = int(np.argmax(errors))
        row["random"] = {"median_deg": float(np.median(errors)), "worst_deg": float(errors[worst]),
                         "worst_case": randoms[worst][0], "p90_deg": float(np.quantile(errors, 0.9)),
                         "over_0.01_deg": int(np.sum(errors > 0.01)), "errors_deg": errors.tolist()}
        rows.append(row)
        print(f"  {scheme} dt {dt:g}: {n_steps} steps, {ms:.3f} ms, paper {row[paper[0][0]]['rms_vs_reference_deg']:.4f} "
              f"deg, random median {row['random']['median_deg']:.4f} worst {row['random']['worst_deg']:.4f} deg",
              flush=True)

    print_tables(rows, [n for n, _ in paper], len(randoms), args)
    document = {"rows": rows, "random_scenarios": [n for n, _ in randoms], "seed": args.seed,
                "duration_random_s": args.duration, "rtol": args.rtol}
    (args.out / "work_precision.json").write_text(json.dumps(document, indent=1) + "\n")
    figure(rows, [n for n, _ in paper], args.out / "work_precision.png", len(randoms))


def worst_metric(metrics: dict, reference: dict) -> tuple[str, float]:
    """The compared metric (:data:`pamarm.sim.reference.COMPARED_METRICS`) farthest, relatively,
    from the reference's, and that relative difference."""
    worst, rel = "", 0.0
    for key in COMPARED_METRICS:
        a, b = metrics[key], reference[key]
        if (math.isnan(a) and math.isnan(b)) or a == b:
            continue
        d = math.inf if (math.isnan(a) or math.isnan(b) or b == 0.0) else abs(a - b) / abs(b)
        if d > rel:
            worst, rel = key, d
    return worst, rel


def print_tables(rows, paper_names, n_random, args) -> None:
    print(f"\n| scheme | dt [s] | steps | kernel [ms] | {paper_names[0]} [deg RMS] | {paper_names[1]} [deg RMS] | "
          f"vs euler 1e-5 s, energy / off [deg RMS] | worst metric, energy law | random set of {n_random}: median [deg RMS] | "
          f"worst [deg RMS] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        mark = f" ({r['note']})" if r["note"] else ""
        a, b = r[paper_names[0]], r[paper_names[1]]
        print(f"| {r['scheme']}{mark} | {r['dt']:g} | {r['steps']} | {r['kernel_ms']:.3f} | "
              f"{a['rms_vs_reference_deg']:.4f} | {b['rms_vs_reference_deg']:.4f} | "
              f"{a['rms_vs_euler_1e-5_deg']:.4f} / {b['rms_vs_euler_1e-5_deg']:.4f} | "
              f"{a['worst_metric']} ({100 * a['worst_metric_rel']:.2f} %) | "
              f"{r['random']['median_deg']:.4f} | {r['random']['worst_deg']:.4f} |")


def figure(rows, paper_names, path: Path, n_random: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FormatStrFormatter

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    for scheme, marker in (("euler", "o"), ("midpoint", "s")):
        rs = [r for r in rows if r["scheme"] == scheme]
        cost = [r["kernel_ms"] for r in rs]
        axes[0].loglog(cost, [r[paper_names[0]]["rms_vs_reference_deg"] for r in rs], marker=marker, label=f"{scheme}, energy law")
        axes[0].loglog(cost, [r[paper_names[1]]["rms_vs_reference_deg"] for r in rs], marker=marker, ls="--",
                       label=f"{scheme}, brake off")
        axes[1].loglog(cost, [r["random"]["median_deg"] for r in rs], marker=marker, label=f"{scheme}, median")
        axes[1].loglog(cost, [r["random"]["worst_deg"] for r in rs], marker=marker, ls="--", label=f"{scheme}, worst")
        for r in rs:
            axes[0].annotate(f"{r['dt'] * 1e3:g} ms", (r["kernel_ms"], r[paper_names[0]]["rms_vs_reference_deg"]),
                             fontsize=6, xytext=(3, 3), textcoords="offset points")
    for ax, title in zip(axes, ("the paper's case (6 s)", f"{n_random} random scenarios")):
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.tick_params(axis="x", which="minor", labelsize=7)
        ax.set_xlabel("kernel time per run of the paper's case [ms] (warm, this machine)")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("RMS angle error against the reference solver [deg]")
    fig.suptitle("Work-precision of the fixed-step schemes (labels: dt)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
