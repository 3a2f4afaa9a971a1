"""``pamarm run``: the controller on a rig (or the simulated rig) in real time."""

from __future__ import annotations

import json
import math
import sys

from pamarm.commands.common import _finite, add_rig_options, rig_from_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="run the controller on a rig in real time",
        description="Run the step task's controllers in real time against a rig: the simulated rig (sim), a "
                    "microcontroller on a serial port (serial:PORT[@BAUD]) or a DAQ card (nidaqmx:MAP.toml, "
                    "labjack:MAP.toml). Faults, deadline misses and Ctrl-C drive the rig to its safe state.")
    p.add_argument("--backend", required=True, metavar="BACKEND",
                   help="sim | sim:lockstep | serial:PORT[@BAUD] (default 921600 baud) | nidaqmx:MAP.toml | labjack:MAP.toml")
    add_rig_options(p)
    p.add_argument("--rate", type=_finite, metavar="HZ", help="control rate [Hz] (default: 1/controller.sample_period)")
    p.add_argument("--settle", type=_finite, default=0.0, metavar="S",
                   help="hold the initial pressures this long before the step command [s] (default 0)")
    p.add_argument("--out", "--log", dest="log", metavar="DIR",
                   help="folder to write run.csv, loop.csv (as the run goes), summary.json and config.toml into "
                        "(--log is the former name)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier log in --out")
    p.add_argument("--fault", metavar="KIND@S[:VALUE]",
                   help="sim backend only: the simulated rig injects a fault (dropout, nan, frozen, stale, crc, "
                        "delay, range, exit) S seconds after the step")
    p.add_argument("--realtime", action="store_true",
                   help="request real-time (SCHED_FIFO) scheduling for the loop and the simulated rig (Linux, needs "
                        "CAP_SYS_NICE); if refused, say so on stderr and run without it")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no console line or warnings on stderr (errors still)")
    p.set_defaults(func=run)


def rig_for_run(args):
    """The rig of the command line with ``--rate`` applied (the sim step must divide the period)."""
    from pamarm.params import ParameterError

    rig = rig_from_args(args)
    if args.rate is not None:
        if not 1.0 <= args.rate <= 20000.0:
            raise ParameterError(f"--rate {args.rate:g}: the control rate must be in [1, 20000] Hz")
        rig = rig.replace(controller={"sample_period": 1.0 / args.rate})
    return rig


def run(args) -> int:
    from pamarm.io.config import rig_hash, rig_to_toml
    from pamarm.io.output import OutputError, atomic_write_text, json_safe, prepare_dir
    from pamarm.params import ParameterError
    from pamarm.runtime.backends import open_backend
    from pamarm.runtime.log import RunLog
    from pamarm.runtime.loop import console_progress, request_realtime, run_loop
    from pamarm.runtime.plant import Fault

    rig = rig_for_run(args)
    if not (math.isfinite(args.settle) and 0.0 <= args.settle <= 3600.0):
        raise ParameterError(f"--settle {args.settle:g}: must be in [0, 3600] s")
    fault = Fault.parse(args.fault) if args.fault else None
    log_dir = prepare_dir(args.log) if args.log else None
    if log_dir is not None and not args.overwrite:
        from pamarm._files import check_no_output

        check_no_output(log_dir, ("run.csv", "loop.csv", "summary.json", "config.toml"), f"--out {log_dir}")
    realtime = None
    if args.realtime:
        refused = request_realtime()
        realtime = refused is None
        if refused and not args.quiet:
            sys.stderr.write(f"pamarm: warning: {refused}; running without it\n")
    backend = open_backend(args.backend, rig, fault=fault, pre_step=args.settle)
    command = ["pamarm", *sys.argv[1:]]
    period = rig.controller.sample_period
    log = None
    log_failed = False
    try:
        backend.open(period, rig.safety.command_timeout)
    except BaseException:  # a refused handshake or Ctrl-C: release the transport and the rig process
        backend.close()
        raise
    try:
        if log_dir is not None:
            atomic_write_text(log_dir / "config.toml", rig_to_toml(rig))
            log = RunLog(log_dir, {"backend": backend.name, "law": args.controller or rig.controller.law,
                                   "sample_period_s": period, "settle_s": args.settle, "rig_sha256": rig_hash(rig),
                                   "command": " ".join(command)})
        progress = console_progress() if sys.stderr.isatty() and not args.quiet else None
        report = run_loop(rig, backend, law=args.controller, settle=args.settle, log=log, progress=progress)
    finally:
        backend.close()
        if log is not None:
            try:
                log.close()
            except OutputError as exc:  # the rig is already safe and stopped; the summary still follows
                sys.stderr.write(f"pamarm: error: {exc}\n")
                log_failed = True
    if progress is not None:
        sys.stderr.write("\n")
    s = report.summary(rig)
    s.update({"backend": backend.name, "rate_hz": 1.0 / period, "law": args.controller or rig.controller.law,
              "realtime": realtime, "rig_sha256": rig_hash(rig), "command": command})
    s = json_safe(s)
    if log_dir is not None and not log_failed:
        try:
            with open(log_dir / "run.csv", "a", encoding="utf-8") as fh:
                fh.write(f"# summary: {json.dumps(s)}\n")
        except OSError as exc:
            raise OutputError(f"--log {log_dir / 'run.csv'}: cannot be written ({exc.strerror or exc})") from None
        atomic_write_text(log_dir / "summary.json", json.dumps(s, indent=2) + "\n")
    if args.json:
        sys.stdout.write(json.dumps(s) + "\n")
    else:
        state = "completed" if s["safe_state"] is None else f"SAFE STATE: {s['safe_state']}"
        sys.stdout.write(
            f"{backend.name} at {1 / period:g} Hz, {s['loops']} loops, {state}; deadline misses {s['deadline_misses']}, "
            f"period jitter p50/p99/max {s['period_jitter_p50_us']}/{s['period_jitter_p99_us']}/"
            f"{s['period_jitter_max_us']} us, compute p99 {s['compute_p99_us']} us; overshoot "
            f"{s['overshoot_deg'] if s['overshoot_deg'] is not None else float('nan'):.2f} deg, "
            f"J_v {s['speed_integral_rad'] if s['speed_integral_rad'] is not None else float('nan'):.4f} rad\n"
        )
    if report.interrupted:
        return 130
    if log_failed:
        return 2  # the log is incomplete (said on stderr above)
    return 0 if report.safe_state is None else 1
