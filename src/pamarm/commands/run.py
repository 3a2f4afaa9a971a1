"""``pamarm run``: the controller on a rig (or the simulated rig) in real time.

Exit status: 0 a complete run; 1 the safe state was entered (a fault: the reason is on stderr, in
the log and the summary); 2 bad input (one line on stderr, nothing sent to a rig); 3 the rig was
not reached (no answer to the handshake, or it refused it; nothing was commanded); 128 + N a stop
signal N ended the run (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP), after the safe command, STOP, the
reason in the log and ``summary.json``.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time

from pamarm.commands.common import _finite, add_rig_options, rig_from_args

EXIT_COMPLETE, EXIT_SAFE_STATE, EXIT_BAD_INPUT, EXIT_NO_RIG = 0, 1, 2, 3
SLOW_START_NOTICE = 5.0  # s of preparation after which the command says what it is doing (a warm start: 1-3 s)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run", help="run the controller on a rig in real time",
        description="Run the step task's controllers in real time against a rig: the simulated rig (sim), a "
                    "microcontroller on a serial port (serial:PORT[@BAUD]) or a DAQ card (nidaqmx:MAP.toml, "
                    "labjack:MAP.toml). Faults, a watchdog trip, Ctrl-C, SIGTERM and SIGHUP drive the rig to its "
                    "safe state. Exit status: 0 complete, 1 safe state, 2 bad input, 3 the rig did not answer or "
                    "refused the handshake, 128+N stopped by signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP).")
    p.add_argument("--backend", required=True, metavar="BACKEND",
                   help="sim | sim:lockstep | serial:PORT[@BAUD] (default 921600 baud) | nidaqmx:MAP.toml | labjack:MAP.toml")
    add_rig_options(p)
    p.add_argument("--rate", type=_finite, metavar="HZ", help="control rate [Hz] (default: 1/controller.sample_period)")
    p.add_argument("--settle", type=_finite, default=0.0, metavar="S",
                   help="hold the initial pressures this long before the step command [s] (default 0)")
    p.add_argument("--out", "--log", dest="log", metavar="DIR",
                   help="folder to write run.csv, loop.csv (as the run goes), summary.json and config.toml into, "
                        "which must be empty or new (see --overwrite; --log is the former name)")
    p.add_argument("--overwrite", action="store_true",
                   help="with --out: replace an earlier run's log in DIR (only pamarm run's own files are removed)")
    p.add_argument("--fault", metavar="KIND@S[:VALUE]",
                   help="sim backend only: the simulated rig injects a fault (dropout, nan, frozen, stale, crc, "
                        "delay, range, exit) S seconds after the step")
    p.add_argument("--realtime", action="store_true",
                   help="request real-time (SCHED_FIFO) scheduling for the loop and the simulated rig (Linux, needs "
                        "CAP_SYS_NICE); if refused, say so on stderr and run without it")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--quiet", action="store_true",
                   help="no console line, notices or warnings on stderr (errors and the safe-state reason still)")
    p.set_defaults(func=run)


def rig_for_run(args, host: bool = True):
    """The rig of the command line with ``--rate`` applied (the sim step must divide the period),
    checked for what a real-time run needs (``host``: the command timeout the host will send)."""
    from pamarm.params import ParameterError

    rig = rig_from_args(args)
    if args.rate is not None:
        if not 1.0 <= args.rate <= 20000.0:
            raise ParameterError(f"--rate {args.rate:g}: the control rate must be in [1, 20000] Hz")
        rig = rig.replace(controller={"sample_period": 1.0 / args.rate})
    period = rig.controller.sample_period
    if host and rig.safety.command_timeout <= period:
        raise ParameterError(
            f"safety.command_timeout = {rig.safety.command_timeout:g} s must be longer than the sample period "
            f"{period:g} s: the rig would time out between two commands")
    return rig


class SlowStart:
    """Says on ``stream`` what a slow preparation is doing: nothing if it takes less than
    ``after`` seconds (None: never), else one line when that time has passed and one when it is done."""

    def __init__(self, what: str, stream=None, after: float = SLOW_START_NOTICE, prog: str = "pamarm"):
        self.what = what
        self.stream = sys.stderr if stream is None else stream
        self.after = after
        self.prog = prog
        self.said = False
        self._lock = threading.Lock()

    def _say(self):
        with self._lock:
            if not self.done:
                self.said = True
                self.stream.write(f"{self.prog}: {self.what} ...\n")
                self.stream.flush()

    def __enter__(self):
        self.done = False
        self.start = time.monotonic()
        self._timer = threading.Timer(self.after, self._say) if self.after is not None else None  # None: silent
        if self._timer is not None:
            self._timer.daemon = True
            self._timer.start()
        return self

    def __exit__(self, exc_type, *rest):
        if self._timer is not None:
            self._timer.cancel()
        with self._lock:
            self.done = True
            if self.said and exc_type is None:
                self.stream.write(f"{self.prog}: ready after {time.monotonic() - self.start:.1f} s\n")
                self.stream.flush()


PREPARE_WHAT = ("compiling the controller and the simulated rig before contacting the rig (the first run after an "
                "install compiles them, 10-30 s; later runs load them from the cache)")


def _warn(args, text: str) -> None:
    if not args.quiet:
        sys.stderr.write(f"pamarm: warning: {text}\n")


def _notice(args, line: str) -> None:
    if not args.quiet:
        sys.stderr.write(f"pamarm: {line}\n")


def run(args) -> int:
    from pamarm.runtime.loop import StopSignals

    with StopSignals() as signals:
        try:
            return _run(args, signals)
        except KeyboardInterrupt:  # a stop signal before or after the loop: nothing was left running
            status = signals.exit_status or 130
            sys.stderr.write(f"pamarm: {signals.reason if signals.signum else 'interrupted'} before the run started; "
                             f"nothing was commanded\n")
            return status


def _run(args, signals) -> int:
    from pamarm.io.config import rig_hash, rig_to_toml
    from pamarm.io.output import OutputError, atomic_write_text, json_safe
    from pamarm.params import ParameterError
    from pamarm.runtime.backends import open_backend
    from pamarm.runtime.interface import RigError
    from pamarm.runtime.log import RunLog, prepare_log_dir
    from pamarm.runtime.loop import console_progress, prepare_controllers, request_realtime, run_loop
    from pamarm.runtime.plant import Fault
    from pamarm.runtime.safety import budget_warnings
    from pamarm.runtime.text import untrusted

    rig = rig_for_run(args)
    if not (math.isfinite(args.settle) and 0.0 <= args.settle <= 3600.0):
        raise ParameterError(f"--settle {args.settle:g}: must be in [0, 3600] s")
    if args.overwrite and not args.log:
        raise ParameterError("--overwrite: only with --out DIR")
    fault = Fault.parse(args.fault) if args.fault else None
    backend = open_backend(args.backend, rig, fault=fault, pre_step=args.settle)
    log_dir = prepare_log_dir(args.log, args.overwrite) if args.log else None
    period = rig.controller.sample_period
    for text in budget_warnings(rig, period):
        _warn(args, text)
    realtime = None
    if args.realtime:
        refused = request_realtime()
        realtime = refused is None
        if refused:
            _warn(args, f"{refused}; running without it")
    command = ["pamarm", *sys.argv[1:]]
    law = args.controller or rig.controller.law
    # everything compiled (or loaded from the cache) before the handshake's clock starts
    with SlowStart(PREPARE_WHAT, after=None if args.quiet else SLOW_START_NOTICE):
        controllers = prepare_controllers(rig, args.controller)
        backend.prepare(period)
    log = None
    log_failed = False
    try:
        backend.open(period, rig.safety.command_timeout, notify=lambda line: _notice(args, line))
    except RigError as exc:  # not reached or refused: nothing was commanded (the STOP below leaves it idle)
        backend.close()
        sys.stderr.write(f"pamarm: error: {exc}\n")
        return EXIT_NO_RIG
    except BaseException:  # bad input found by the handshake, or a stop signal: release the transport and the rig
        backend.close()
        raise
    # from here on a stop signal is a flag: the loop turns it into the safe state, and the log and
    # the summary are written whatever comes
    signals.deferred = True
    progress = None
    try:
        if log_dir is not None:
            atomic_write_text(log_dir / "config.toml", rig_to_toml(rig))
            setup = controllers.setup
            log = RunLog(log_dir, {
                "backend": backend.name, "law": law, "sample_period_s": period, "settle_s": args.settle,
                "hold_pressures_kpa": [round(float(p) / 1e3, 3) for p in setup.p_initial],
                "step_pressures_kpa": [round(float(p) / 1e3, 3) for p in setup.p_target],
                "rig_sha256": rig_hash(rig), "command": json.dumps(command)})
        progress = console_progress() if sys.stderr.isatty() and not args.quiet else None
        report = run_loop(rig, backend, law=args.controller, settle=args.settle, log=log, progress=progress,
                          signals=signals, controllers=controllers)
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
    if report.safe_state is not None:  # one line on stderr too, whatever else is printed
        at = f" at t = {report.safe_state_at_s:.3f} s" if report.safe_state_at_s is not None else ""
        sys.stderr.write(f"pamarm: safe state{at}: {report.safe_state}\n")
    s = report.summary(rig)
    s.update({"backend": backend.name, "rate_hz": 1.0 / period, "law": law, "realtime": realtime,
              "rig_sha256": rig_hash(rig), "command": [untrusted(a, 4000) for a in command]})
    s = json_safe(s)
    if log_dir is not None and not log_failed:
        try:
            with open(log_dir / "run.csv", "a", encoding="utf-8") as fh:
                fh.write(f"# summary: {json.dumps(s)}\n")
        except OSError as exc:
            raise OutputError(f"--out {untrusted(str(log_dir / 'run.csv'))}: cannot be written "
                              f"({exc.strerror or exc})") from None
        atomic_write_text(log_dir / "summary.json", json.dumps(s, indent=2) + "\n")
    if args.json:
        sys.stdout.write(json.dumps(s) + "\n")
    else:
        sys.stdout.write(human_summary(s, period) + "\n")
    if report.exit_status:
        return report.exit_status
    if log_failed:
        return EXIT_BAD_INPUT  # the log is incomplete (said on stderr above)
    return EXIT_COMPLETE if report.safe_state is None else EXIT_SAFE_STATE


def human_summary(s: dict, period: float) -> str:
    """The one-line summary of a run for a terminal (no raw outside text: the reason is escaped)."""
    state = "completed" if s["safe_state"] is None else f"SAFE STATE: {s['safe_state']}"
    head = (f"{s['backend']} at {1 / period:g} Hz, {s['loops']} of {s['samples']} samples, {state}; deadline misses "
            f"{s['deadline_misses']}, late frames {s['late_frames']}, skipped {s['skipped_frames']}, period jitter "
            f"p50/p99/max {s['period_jitter_p50_us']}/{s['period_jitter_p99_us']}/{s['period_jitter_max_us']} us, "
            f"compute p99 {s['compute_p99_us']} us")
    if not s["complete"]:
        return head + "; incomplete run: no step-response metrics"
    return (head + f"; overshoot {s['overshoot_deg']:.2f} deg, J_v {s['speed_integral_rad']:.4f} rad"
            if s["overshoot_deg"] is not None and s["speed_integral_rad"] is not None else head)
