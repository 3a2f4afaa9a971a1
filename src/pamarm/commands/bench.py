"""``pamarm bench``: the engine's speed on this machine, with its solve_ivp baseline measured in the
same run, the time of a first run (the kernel compiled into an empty cache), of later whole
``pamarm simulate`` processes, and sweep throughput."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pamarm.commands.common import add_report_options, add_rig_options, prepare, progress_for, rig_from_args

#: The Monte Carlo of the sweep figure: four rig keys drawn by Latin hypercube (SI).
SWEEP_SAMPLES = (
    "task.load=4:12",
    "brake.coil_time_constant=0.01:0.04",
    "pneumatics.valve_time_constant=0.01:0.04",
    "controller.dissipation_section=0.3:0.9",
)

#: The targets on the 2-core development machine, idle, for the paper case at the default accuracy
#: (docs/performance.md): upper bounds, except the speed-up and the sweep rate per core.
TARGETS = {"single_run_ms": 0.5, "single_simulate_ms": 1.0, "speedup_vs_solve_ivp": 100.0, "first_run_s": 15.0,
           "process_start_s": 1.5, "sweep_runs_per_s_per_core": 1000.0, "sweep_steady_runs_per_s_per_core": 1000.0}
#: the figures whose target is a lower bound
AT_LEAST = ("speedup_vs_solve_ivp", "sweep_runs_per_s_per_core", "sweep_steady_runs_per_s_per_core")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench", help="measure the engine's speed on this machine",
        description="Warm time of one run in the compiled kernel (default: the paper case, 6 s simulated), the "
                    "same run by scipy's solve_ivp (LSODA, rtol 1e-6, restarted at every controller tick, plain "
                    "Python right-hand side) and their ratio, the time of a first 'pamarm simulate' process (the "
                    "kernel compiled into an empty cache), of later whole 'pamarm simulate' processes, and the "
                    "throughput and peak memory of a Monte Carlo sweep on all cores.")
    add_rig_options(p)
    p.add_argument("--repeat", type=int, default=30, metavar="N", help="warm kernel runs to time (default 30)")
    p.add_argument("--ivp-repeat", type=int, default=1, metavar="N", help="solve_ivp runs to time (default 1)")
    p.add_argument("--cold-repeat", type=int, default=3, metavar="N", help="cold simulate processes (default 3)")
    p.add_argument("--sweep-cases", type=int, default=1000, metavar="N", help="cases of the sweep figure (default 1000)")
    p.add_argument("--no-first-run", action="store_true",
                   help="skip the first-run figure (a process that compiles the kernel, 10-20 s)")
    p.add_argument("--workers", type=int, metavar="N", help="sweep workers (default: all usable cores)")
    add_report_options(p, "the figures")
    p.set_defaults(func=run)


#: The command's progress: one bar over the four measurements, each named as it starts.
_PROGRESS = None
MEASUREMENTS = 4


def _say(msg: str) -> None:
    if _PROGRESS is None:
        return
    _PROGRESS(_PROGRESS.done, MEASUREMENTS)
    _PROGRESS.note(msg)
    _PROGRESS.done += 1


def _check_counts(args) -> None:
    from pamarm.params import ParameterError

    for name in ("repeat", "ivp_repeat", "cold_repeat", "sweep_cases"):
        v = getattr(args, name)
        if v < 1:
            raise ParameterError(f"--{name.replace('_', '-')} {v}: expected at least 1")
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"--workers {args.workers}: expected at least 1")


def _rig_cli_args(args) -> list[str]:
    """The rig options of this command, to pass on to the child processes."""
    out = []
    if args.rig:
        out += ["--rig", str(Path(args.rig).resolve())]
    for opt in ("controller", "theta_alpha", "target", "stiffness", "load", "duration"):
        v = getattr(args, opt, None)
        if v is not None:
            out += [f"--{opt.replace('_', '-')}", str(v)]
    for s in args.set:
        out += ["--set", s]
    return out


def measure_warm(rig, repeat: int) -> dict:
    """Best and median warm kernel time of one run, and the whole simulate() call."""
    from pamarm.sim.engine import Setup, simulate

    setup = Setup(rig)
    _, _, steps, out, _ = setup.run_kernel()  # compile or load the cached kernel
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        setup.run_kernel(out)
        times.append(time.perf_counter() - t0)
    whole = []
    for _ in range(max(3, repeat // 5)):
        t0 = time.perf_counter()
        simulate(rig, throw=False)
        whole.append(time.perf_counter() - t0)
    best = min(times)
    return {"single_run_ms": best * 1e3, "single_run_median_ms": statistics.median(times) * 1e3,
            "single_simulate_ms": min(whole) * 1e3, "steps": steps, "ns_per_step": best / max(steps, 1) * 1e9,
            "scheme": rig.sim.scheme}


def measure_solve_ivp(rig, repeat: int) -> float:
    """Best wall time [ms] of the same run by solve_ivp (LSODA, rtol 1e-6)."""
    from pamarm.sim.reference import simulate_reference

    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate_reference(rig, method="LSODA", rtol=1e-6, throw=False)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def _simulate_process(rig_args: list[str], extra: list[str], env: dict | None = None) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pamarm.cli", "simulate", *rig_args, *extra], capture_output=True,
                          text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"pamarm simulate failed: {proc.stderr.strip()}")
    return wall, proc.stderr


def measure_cold(rig_args: list[str], repeat: int, workdir: Path) -> float:
    """Median wall time [s] of a whole ``pamarm simulate --out DIR`` process (cached kernel)."""
    times = []
    for i in range(repeat):
        out = workdir / f"cold{i}"
        times.append(_simulate_process(rig_args, ["--out", str(out)])[0])
        if not (out / "metrics.json").is_file():
            raise RuntimeError("pamarm simulate wrote no metrics.json")
    return statistics.median(times)


def measure_process_start(rig_args: list[str], repeat: int) -> float:
    """Median wall time [s] of a whole ``pamarm simulate --json`` process (cached kernel): the
    start of a later process, its imports, the cache load, the run."""
    return statistics.median(_simulate_process(rig_args, ["--json"])[0] for _ in range(repeat))


def measure_first_run(rig_args: list[str], workdir: Path) -> dict:
    """Wall time [s] of a ``pamarm simulate --json`` process whose numba cache is empty (the first
    run after an install), with its stderr on a pseudo-terminal as at a shell, and whether it said
    it was compiling."""
    import pty

    env = dict(os.environ, NUMBA_CACHE_DIR=str(workdir / "empty-numba-cache"))
    master, slave = pty.openpty()
    try:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pamarm.cli", "simulate", *rig_args, "--json"],
                              stdout=subprocess.DEVNULL, stderr=slave, env=env)
        wall = time.perf_counter() - t0
        os.set_blocking(master, False)
        try:
            err = os.read(master, 65536).decode(errors="replace")
        except (BlockingIOError, OSError):
            err = ""
    finally:
        os.close(slave)
        os.close(master)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"pamarm simulate failed: {err.strip()}")
    return {"first_run_s": wall, "first_run_says_compiling": "compiling" in err}


def measure_sweep(rig_args: list[str], cases: int, workers: int | None, workdir: Path) -> dict:
    """Throughput and peak memory of a Monte Carlo sweep in its own process."""
    cmd = [sys.executable, "-m", "pamarm.cli", "sweep", *rig_args, "--n", str(cases), "--seed", "0",
           "--out", str(workdir / "sweep"), "--quiet", "--json"]
    for s in SWEEP_SAMPLES:
        cmd += ["--sample", s]
    if workers:
        cmd += ["--workers", str(workers)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"pamarm sweep failed: {proc.stderr.strip()}")
    report = json.loads(proc.stdout)
    return {"sweep_runs_per_s": report["runs_per_s"], "sweep_runs_per_s_per_core": report["runs_per_s"] / report["workers"],
            "sweep_steady_runs_per_s_per_core": report["steady_runs_per_s"] / report["workers"],
            "sweep_utilization": report["utilization"],
            "sweep_peak_mb": report["peak_mb"],
            "sweep_cases": report["cases"], "sweep_ok": report["ok"], "sweep_workers": report["workers"],
            "sweep_seconds": report["seconds"], "sweep_process_s": wall}


def run(args) -> int:
    global _PROGRESS
    _check_counts(args)
    rig = rig_from_args(args)
    _PROGRESS = progress_for(args, "bench", unit="measurement")
    _PROGRESS.done = 0
    prepare(args, rig, _PROGRESS)
    try:
        fig = _measure(args, rig)
        _PROGRESS(MEASUREMENTS, MEASUREMENTS)
    finally:
        _PROGRESS.close()
        _PROGRESS = None
    return _report(args, fig)


def _measure(args, rig) -> dict:
    from pamarm.study.sweep import default_workers

    rig_args = _rig_cli_args(args)
    fig: dict = {"cores": default_workers(), "cpu_count": os.cpu_count(), "duration_s": rig.sim.duration,
                 "dt_s": rig.sim.dt}
    _say(f"warm kernel: {args.repeat} runs of {rig.sim.duration:g} s simulated")
    fig.update(measure_warm(rig, args.repeat))
    _say(f"solve_ivp baseline (LSODA, rtol 1e-6): {args.ivp_repeat} run(s)")
    fig["solve_ivp_ms"] = measure_solve_ivp(rig, args.ivp_repeat)
    fig["speedup_vs_solve_ivp"] = fig["solve_ivp_ms"] / fig["single_run_ms"]
    fig["speedup_vs_solve_ivp_whole_call"] = fig["solve_ivp_ms"] / fig["single_simulate_ms"]
    with tempfile.TemporaryDirectory(prefix="pamarm-bench-") as tmp:
        _say(f"cold 'pamarm simulate --out': {args.cold_repeat} process(es)")
        fig["cold_simulate_s"] = measure_cold(rig_args, args.cold_repeat, Path(tmp))
        _say(f"process start, 'pamarm simulate --json': {args.cold_repeat} process(es)")
        fig["process_start_s"] = measure_process_start(rig_args, args.cold_repeat)
        if not args.no_first_run:
            _say("first run: 'pamarm simulate --json' with an empty numba cache (compiles the kernel)")
            fig.update(measure_first_run(rig_args, Path(tmp)))
        _say(f"sweep: {args.sweep_cases} Monte Carlo cases")
        fig.update(measure_sweep(rig_args, args.sweep_cases, args.workers, Path(tmp)))
    fig["targets"] = TARGETS
    return fig


def _report(args, fig: dict) -> int:
    if args.json:
        sys.stdout.write(json.dumps(fig) + "\n")
        return 0
    sys.stdout.write("\n".join(report_lines(fig, args)) + "\n")
    return 0


def report_lines(fig: dict, args) -> list[str]:
    """The figures in words, each with its target."""
    paper = abs(fig["duration_s"] - 6.0) < 1e-9

    def verdict(key: str, value: float) -> str:
        if not paper:
            return "targets are for the 6 s paper case"
        target = TARGETS[key]
        good = value >= target if key in AT_LEAST else value <= target
        return f"{'meets' if good else 'misses'} the target, {'>=' if key in AT_LEAST else '<='} {target:g}"

    lines = [
        f"pamarm bench: {fig['cores']} usable cores, {fig['duration_s']:g} s simulated, scheme {fig['scheme']} at dt "
        f"{fig['dt_s']:g} s ({fig['steps']} steps)",
        f"  warm run, compiled kernel     {fig['single_run_ms']:9.3f} ms  best of {args.repeat} (median "
        f"{fig['single_run_median_ms']:.3f} ms, {fig['ns_per_step']:.1f} ns/step; "
        f"{verdict('single_run_ms', fig['single_run_ms'])} ms)",
        f"  warm run, whole simulate()    {fig['single_simulate_ms']:9.3f} ms  (set-up, kernel, result; "
        f"{verdict('single_simulate_ms', fig['single_simulate_ms'])} ms)",
        f"  solve_ivp LSODA rtol 1e-6     {fig['solve_ivp_ms']:9.1f} ms  -> kernel {fig['speedup_vs_solve_ivp']:.0f}x "
        f"faster ({verdict('speedup_vs_solve_ivp', fig['speedup_vs_solve_ivp'])}x; whole call "
        f"{fig['speedup_vs_solve_ivp_whole_call']:.0f}x)",
        f"  cold 'pamarm simulate --out'  {fig['cold_simulate_s']:9.3f} s   median of {args.cold_repeat} (imports, "
        f"cache load, run, CSV, JSON, TOML, PNG)",
        f"  process start ('--json')      {fig['process_start_s']:9.3f} s   median of {args.cold_repeat} "
        f"({verdict('process_start_s', fig['process_start_s'])} s)",
    ]
    if "first_run_s" in fig:
        lines.append(f"  first run, empty cache        {fig['first_run_s']:9.3f} s   (compiles the kernel; "
                     f"{'said so' if fig['first_run_says_compiling'] else 'did NOT say so'}; "
                     f"{verdict('first_run_s', fig['first_run_s'])} s)")
    lines.append(f"  sweep of {fig['sweep_cases']} cases           {fig['sweep_runs_per_s']:9.1f} runs/s on "
                 f"{fig['sweep_workers']} workers ({fig['sweep_runs_per_s_per_core']:.0f} a core; "
                 f"{verdict('sweep_runs_per_s_per_core', fig['sweep_runs_per_s_per_core'])}), peak memory "
                 f"{fig['sweep_peak_mb']:.0f} MB")
    lines.append(f"    once every worker is busy   {fig['sweep_steady_runs_per_s_per_core']:9.1f} runs/s a core (after each "
                 f"worker's first chunk: no process start, pool or first imports; "
                 f"{verdict('sweep_steady_runs_per_s_per_core', fig['sweep_steady_runs_per_s_per_core'])})")
    lines.append(f"    workers running cases       {100 * fig['sweep_utilization']:9.0f} % of the sweep's time (the rest: "
                 f"their start, the last chunks, the final table)")
    return lines
