"""The real-time control loop: the simulation's controllers, against a rig, on a deadline grid.

Timing model. The rig samples on its own clock and sends frame k at its k-th sample instant. The
host keeps an absolute grid of due times d_k = t0 + k T on the monotonic clock, anchored at the
first frame and corrected towards the earliest arrivals (so that it follows the rig's clock drift,
``backend.clock_follow`` = 1e-3 of a late offset per sample, but not its latency jitter). Iteration k:

1. waits for the next frame until d_k + the watchdog's frame timeout (absolute deadline), then
   takes every frame that is already there and answers the newest (**skip ahead**, as ros2_control
   does: a frame the loop could not answer in time is never answered late; the rig holds the last
   command meanwhile). Skipped samples and frames read more than a period late are counted and
   logged, and survived; none by the deadline, or one the loop got later than that (a stall of the
   host longer than the budget): safe state;
2. checks every frame it read (:class:`~pamarm.runtime.safety.Watchdog`); a bad one: safe state;
3. runs the pressure controller and the brake law (the very objects the simulation uses), clips
   the command into the rig file's limits and writes it;
4. a command written after the next due time d_{k+1} is a deadline miss; the watchdog's limit of
   samples in a row without a command in time (misses and skipped samples): safe state.

The frame timeout and the miss limit are those of the rig file's watchdog profile (``budget``, from
the hazard budget, or ``strict``); a lockstep rig, whose physics wait for the host, is held to the
liveness limit :data:`pamarm.runtime.protocol.LOCKSTEP_TIMEOUT` instead.

Period jitter is |(release_k − release_j) − (k − j) T| between consecutive answered frames j, k;
compute time is release to command written. Any fault, an exception in the controller, Ctrl-C,
SIGTERM or SIGHUP sends the safe command at once (well within one control period of its
detection), logs the reason and ends the run; no exception escapes :func:`run_loop` once the rig
is open.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from pamarm import metrics as M
from pamarm.control.laws import BrakeController
from pamarm.models.sensors import Frame
from pamarm.params import Rig
from pamarm.runtime import protocol as P
from pamarm.runtime.interface import FrameError, RigBackend, TransportError
from pamarm.runtime.log import RUN_COLUMNS, RunLog
from pamarm.runtime.safety import CommandLimiter, Watchdog, hazard_budget
from pamarm.runtime.text import untrusted

FIRST_FRAME_TIMEOUT = 1.0  # s from START to frame 0
PROGRESS_INTERVAL = 0.25  # s between console updates
LATE_LOG_INTERVAL = 1.0  # s of run time between two "late frames" lines in the log (the counts are exact)
MAX_DRAIN = 100_000  # frames taken in one go when the loop catches up (bounded even against a flooding rig)

COL = {name: i for i, (name, _) in enumerate(RUN_COLUMNS)}

#: the signals that end a run as Ctrl-C does, and how a reason names them
STOP_SIGNALS = {signal.SIGINT: "Ctrl-C"}
for _name in ("SIGTERM", "SIGHUP"):
    if hasattr(signal, _name):
        STOP_SIGNALS[getattr(signal, _name)] = _name


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived outside the loop (set-up, handshake): the command cleans up and exits
    with 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(STOP_SIGNALS.get(signum, f"signal {signum}"))
        self.signum = signum


class StopSignals:
    """SIGINT (Ctrl-C), SIGTERM (a service manager, ``timeout``, ``kill``) and SIGHUP (a closing
    terminal) all end a run the same way. Inside the loop (``deferred``) a signal sets a flag the
    loop reads once a period, so no exception lands in the middle of a command; outside it, it
    raises :class:`Interrupted`. Installed only in the main thread."""

    def __init__(self):
        self.signum: int | None = None
        self.deferred = False
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self._old[signum] = signal.signal(signum, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.signum is None:
            self.signum = signum
        if not self.deferred:
            raise Interrupted(signum)

    def __exit__(self, *exc):
        for signum, old in self._old.items():
            signal.signal(signum, old)
        self._old.clear()

    @property
    def reason(self) -> str:
        return f"interrupted ({STOP_SIGNALS.get(self.signum, f'signal {self.signum}')})"

    @property
    def exit_status(self) -> int:
        return 128 + self.signum if self.signum else 0


@dataclass
class RunReport:
    """What a run did: loop statistics, the safe state (None or its reason), the recorded samples."""

    loops: int
    samples: int  # the run's length in samples (settle and step)
    deadline_misses: int
    period_jitter_us: tuple[float, float, float]  # p50, p99, max
    compute_us: tuple[float, float, float]  # p50, p99, max
    safe_state: str | None
    safe_state_latency_us: float | None
    late_frames: int
    data: np.ndarray  # rows x RUN_COLUMNS (SI), time zero at the step command; one row per answered frame
    interrupted: bool = False
    skipped_frames: int = 0  # samples left unanswered (frames skipped by the loop, and numbers the rig skipped)
    rig_skipped_frames: int = 0  # of those, sequence numbers the rig itself never sent
    frame_age_max_us: float | None = None
    safe_state_at_s: float | None = None
    complete: bool = False
    exit_status: int = 0  # 128 + N if a stop signal N ended the run
    watchdog: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)

    def summary(self, rig: Rig) -> dict:
        """The ``--json`` object: loop statistics, safe state and the metrics of ``pamarm simulate``."""
        out = {
            "complete": self.complete,
            "loops": self.loops,
            "samples": self.samples,
            "deadline_misses": self.deadline_misses,
            "late_frames": self.late_frames,
            "skipped_frames": self.skipped_frames,
            "rig_skipped_frames": self.rig_skipped_frames,
            "frame_age_max_us": self.frame_age_max_us,
            "period_jitter_p50_us": self.period_jitter_us[0],
            "period_jitter_p99_us": self.period_jitter_us[1],
            "period_jitter_max_us": self.period_jitter_us[2],
            "compute_p50_us": self.compute_us[0],
            "compute_p99_us": self.compute_us[1],
            "compute_max_us": self.compute_us[2],
            "safe_state": self.safe_state,
            "safe_state_at_s": self.safe_state_at_s,
            "safe_state_latency_us": self.safe_state_latency_us,
            "watchdog": dict(self.watchdog),
        }
        out.update(run_metrics(rig, self.data, self.complete))
        return out


#: metrics a run cut short still defines when the arm got there: first-passage times
FIRST_PASSAGE = ("rise_time_s", "t90_s")


def run_metrics(rig: Rig, data: np.ndarray, complete: bool = True) -> dict:
    """The metric keys of ``pamarm simulate --json`` from a measured run (rows at t >= 0).

    A rig measures no brake torque and no energy balance: ``peak_brake_torque_nm``,
    ``brake_energy_j`` and ``energy_residual_ratio`` are None (null). A run that ended before its
    duration (``complete`` False) defines no step-response metric (overshoot, settling, final angle,
    the integrals over the task's horizon, the brake's cost over it): they are None, except the
    rise time and t90 if the arm crossed those levels before the run ended."""
    rows = data[data[:, COL["time"]] >= -1e-12] if len(data) else data
    if len(rows) < 2:
        return {k: None for k in M.METRIC_KEYS}
    t = rig.task
    time_s, theta = rows[:, COL["time"]], rows[:, COL["theta"]]
    out = M.step_metrics(time_s, theta, t.target, t.initial_angle, rig.sim.settle_band)
    unmeasured = np.full(len(rows), math.nan)
    out.update(M.brake_metrics(time_s, unmeasured, rows[:, COL["brake_torque_cmd"]], rows[:, COL["brake_cmd"]],
                               unmeasured))
    out["peak_brake_torque_nm"] = None
    out["brake_energy_j"] = None
    out["energy_residual_ratio"] = None
    if not complete:
        out = {k: (out[k] if k in FIRST_PASSAGE else None) for k in M.METRIC_KEYS}
    return {k: (None if isinstance(out[k], float) and not math.isfinite(out[k]) else out[k]) for k in M.METRIC_KEYS}


def _stats(values_us: np.ndarray) -> tuple[float, float, float]:
    if values_us.size == 0:
        return (None, None, None)
    p50, p99 = np.percentile(values_us, [50, 99])
    return (round(float(p50), 1), round(float(p99), 1), round(float(values_us.max()), 1))


def request_realtime(priority: int = 50) -> str | None:
    """Ask for SCHED_FIFO scheduling of this process (Linux, needs CAP_SYS_NICE); processes forked
    afterwards (the simulated rig) inherit it. Returns None, or why it was not granted."""
    if not hasattr(os, "sched_setscheduler"):
        return "real-time scheduling is not available on this system"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, PermissionError) as exc:
        return f"real-time scheduling (SCHED_FIFO) not granted: {exc.strerror or exc}"
    return None


@dataclass
class Controllers:
    """The controllers of one run, built and compiled (or loaded from the cache) before the rig is
    contacted: :func:`prepare_controllers`."""

    setup: object  # pamarm.sim.engine.Setup
    brake: BrakeController


def prepare_controllers(rig: Rig, law: str | None = None) -> Controllers:
    """Build the pressure controller and the brake law of ``rig`` and run the law once, so that its
    compiled code is ready before the handshake's clock starts."""
    from pamarm.sim.engine import Setup

    setup = Setup(rig, law)
    tgt = setup.pressure.target
    brake = BrakeController(rig, tgt.area_slope_flexor, tgt.area_slope_extensor, setup.law,
                            tgt.resistance_slope_flexor, tgt.resistance_slope_extensor)
    brake.step(Frame(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    brake.reset()
    return Controllers(setup, brake)


def watchdog_settings(rig: Rig, backend: RigBackend | None = None) -> dict:
    """The watchdog's limits in force (the profile's, or the lockstep liveness limit)."""
    s = rig.safety
    lockstep = backend is not None and backend.clock_follow >= 1.0
    return {
        "profile": s.profile,
        "frame_timeout_s": max(s.watchdog_timeout, P.LOCKSTEP_TIMEOUT) if lockstep else s.watchdog_timeout,
        "max_deadline_misses": s.watchdog_misses,
        "command_timeout_s": s.command_timeout,
        "hazard_budget_s": round(hazard_budget(rig).budget, 6),
        "lockstep": lockstep,
    }


def run_loop(rig: Rig, backend: RigBackend, *, law: str | None = None, settle: float = 0.0,
             log: RunLog | None = None, progress=None, stop: threading.Event | None = None,
             signals: StopSignals | None = None, controllers: Controllers | None = None) -> RunReport:
    """Run the step task of ``rig`` on ``backend`` in real time; ``rig.sim.duration`` after the step,
    preceded by ``settle`` seconds at the initial pressures. The backend must be opened.
    ``signals`` (default: installed here) turns a stop signal into the safe state; ``stop`` is an
    event another thread may set to the same effect."""
    if controllers is None:
        controllers = prepare_controllers(rig, law)
    setup, brake = controllers.setup, controllers.brake
    period = rig.controller.sample_period
    pressure = setup.pressure
    limiter = CommandLimiter(rig)
    use_rig_velocity = rig.sensors.velocity == "true"
    if use_rig_velocity and not backend.provides_velocity:
        from pamarm.params import ParameterError

        raise ParameterError(f"sensors.velocity = true needs a rig that sends its velocity; {backend.name} does not: "
                             f"use --set sensors.velocity=difference")
    watchdog = Watchdog(rig, period, use_rig_velocity)
    settings = watchdog_settings(rig, backend)
    lockstep = settings["lockstep"]
    frame_timeout = settings["frame_timeout_s"]
    max_misses = settings["max_deadline_misses"]
    n_pre = int(round(settle / period))
    total = n_pre + setup.n_periods + 1
    brake.reset()

    data = np.zeros((total, len(RUN_COLUMNS)))
    seqs = np.zeros(total, dtype=np.int64)
    release = np.zeros(total)
    compute = np.zeros(total)
    initial = (pressure.initial.flexor, pressure.initial.extensor)

    safe_reason = None
    safe_latency = None
    safe_at = None
    interrupted = False
    misses = misses_in_row = late_frames = skipped_total = rig_skipped = 0
    frame_age_max = 0.0
    previous_angle = math.nan
    previous_seq = -1
    t0 = 0.0
    k = 0  # the next sample the loop expects
    n = 0  # frames answered (rows)
    next_progress = 0.0
    next_late_log = -math.inf
    wall_start = time.monotonic()
    done = wall_start  # when the last command was written

    def trip(reason: str, detected: float) -> None:
        nonlocal safe_reason, safe_latency, safe_at
        cmd = limiter.safe_command(initial)
        backend.safe_state(cmd)
        written = time.monotonic()
        safe_latency = (written - detected) * 1e6
        safe_reason = untrusted(reason, limit=400)
        if n:
            safe_at = written - (t0 + n_pre * period)
        if log is not None:
            t_run = (k - n_pre) * period
            try:
                log.event(f"safe state at t = {t_run:.6f} s (sample {k}, {safe_latency:.0f} us after detection): "
                          f"{safe_reason}; command p_flexor {cmd.p_flexor / 1e3:.1f} kPa, p_extensor "
                          f"{cmd.p_extensor / 1e3:.1f} kPa, brake {cmd.brake:.2f} V")
            except OSError:  # the rig is already safe; a full disk must not hide that
                pass

    def note_late(t_run: float, what: str) -> None:
        nonlocal next_late_log
        if log is not None and t_run >= next_late_log:
            next_late_log = t_run + LATE_LOG_INTERVAL
            try:
                log.event(f"late frames at t = {t_run:.6f} s: {what}; so far {late_frames} late, {skipped_total} "
                          f"skipped (the loop answers the newest frame; the rig holds the last command meanwhile)")
            except OSError:
                pass

    own_signals = signals is None
    if own_signals:
        signals = StopSignals().__enter__()
    gc_was_enabled = gc.isenabled()
    gc.disable()  # no collector pauses inside the loop (it allocates no reference cycles)
    was_deferred, signals.deferred = signals.deferred, True
    try:
        backend.start()
        while k < total:
            if signals.signum is not None or (stop is not None and stop.is_set()):
                interrupted = True
                trip(signals.reason if signals.signum is not None else "interrupted (stop requested)", time.monotonic())
                break
            if n == 0:
                due = time.monotonic() + (max(FIRST_FRAME_TIMEOUT, frame_timeout) if lockstep else FIRST_FRAME_TIMEOUT)
                limit = due
            else:
                due = t0 + k * period
                # a rig that waits for the host sends frame k only after command k - 1 arrived: a stall
                # of the host delays it, so the timeout counts from that command (the loop's own
                # lateness is caught by the miss limit)
                limit = max(due, done) + frame_timeout if lockstep else due + frame_timeout
            try:
                frame = backend.read(limit)
                if frame is None:
                    detected = time.monotonic()
                    reason = backend.health() or (
                        f"missing sensor frame: sequence {k} not received within {frame_timeout * 1e3:.3g} ms of its "
                        f"due time" if n else f"no first sensor frame within {due - wall_start:.3g} s of START")
                    trip(reason, detected)
                    break
                frames = [frame]
                while len(frames) < MAX_DRAIN:  # catch up: take what is already there, answer the newest
                    more = backend.read(-math.inf)
                    if more is None:
                        break
                    frames.append(more)
            except (FrameError, TransportError) as exc:
                trip(str(exc), time.monotonic())
                break
            got_at = frame.received
            if n and not lockstep and got_at > limit:
                # it came in time but the loop took it too late (a stall of the host): stale when used
                trip(f"late sensor frame: sequence {frame.seq} read {(got_at - due) * 1e3:.3g} ms after its due time "
                     f"(frame timeout {frame_timeout * 1e3:.3g} ms)", got_at)
                break
            expected = k
            reason = None
            for f in frames:
                reason = watchdog.check(f, expected)
                if reason is not None:
                    break
                rig_skipped += f.seq - expected  # numbers the rig itself skipped (it fell behind its clock)
                expected = f.seq + 1
            if reason is not None:
                trip(reason, time.monotonic())
                break
            frame = frames[-1]
            if frame.seq >= total:  # the rig's clock ran past the end of the run while the loop caught up
                skipped_total += total - k
                k = total
                break
            now = frame.received
            if n:
                frame_age_max = max(frame_age_max, got_at - (t0 + previous_seq * period))
            skipped = frame.seq - k
            k = frame.seq
            t_run = (k - n_pre) * period
            if n == 0:
                t0 = now - k * period
                lateness = 0.0
            else:
                lateness = now - (t0 + k * period)
                if lateness < 0.0:
                    t0 += lateness
                else:
                    t0 += backend.clock_follow * lateness
            if skipped:
                skipped_total += skipped
                misses += skipped
                misses_in_row += skipped
                note_late(t_run, f"skipped {skipped} sample(s) before sequence {k}")
                if misses_in_row >= max_misses:
                    trip(f"{misses_in_row} samples in a row without a command in time ({skipped} skipped; limit "
                         f"{max_misses})", time.monotonic())
                    break
            if lateness > period:
                late_frames += 1
                note_late(t_run, f"sequence {k} read {lateness * 1e3:.3g} ms after its due time")
            try:
                if use_rig_velocity:
                    velocity = frame.velocity
                elif math.isnan(previous_angle):
                    velocity = 0.0
                else:  # backward difference of the encoder, as the simulation's "difference" sensor
                    velocity = (frame.angle - previous_angle) / (period * (k - previous_seq))
                previous_angle = frame.angle
                sensed = Frame(frame.angle, velocity, frame.force_flexor, frame.force_extensor, frame.pressure_flexor,
                               frame.pressure_extensor)
                p1, p2 = pressure.command(t_run)
                volts = brake.step(sensed)
                cmd = limiter.limit(p1, p2, volts)
            except Exception as exc:  # the controller failed: never let it take the loop down
                trip(f"controller error: {type(exc).__name__}: {exc}", time.monotonic())
                break
            backend.write(k, cmd)
            limiter.issued(cmd)
            done = time.monotonic()
            seqs[n] = k
            release[n] = now
            compute[n] = done - now
            late = done > t0 + (k + 1) * period
            if late:
                misses += 1
                misses_in_row += 1
            else:
                misses_in_row = 0
            out = brake.output
            row = data[n]
            row[:] = (t_run, frame.angle, sensed.velocity, frame.pressure_flexor, frame.pressure_extensor,
                      cmd.p_flexor, cmd.p_extensor, frame.force_flexor, frame.force_extensor, cmd.brake,
                      out.torque, out.elastic_energy, out.kinetic_energy + out.elastic_energy, out.active,
                      frame.angle)
            if log is not None:
                log.row(row, (k, t_run, now, lateness * 1e6, (now - release[n - 1]) * 1e6 if n else period * 1e6,
                              compute[n] * 1e6, late, skipped))
            n += 1
            previous_seq = k
            k += 1
            if misses_in_row >= max_misses:
                trip(f"{misses_in_row} deadline misses in a row (limit {max_misses})", time.monotonic())
                break
            if progress is not None and done >= next_progress:
                next_progress = done + PROGRESS_INTERVAL
                progress(t_run, n, misses, release[:n], compute[:n], period)
    except (TransportError, FrameError) as exc:
        trip(str(exc), time.monotonic())
    except Exception as exc:  # anything else: still reach the safe state and report
        trip(f"runtime error: {type(exc).__name__}: {exc}", time.monotonic())
    finally:
        signals.deferred = was_deferred
        if gc_was_enabled:
            gc.enable()
        if safe_reason is None and not backend.safe_on_stop:
            # a rig without a safe state of its own (a DAQ card holds its last outputs): the
            # end of a run, even a normal one, leaves it in the defined safe state
            backend.safe_state(limiter.safe_command(initial))
        if own_signals:
            signals.__exit__(None, None, None)
    complete = safe_reason is None and k >= total
    jitter = (np.abs(np.diff(release[:n]) - np.diff(seqs[:n]) * period) * 1e6) if n > 1 else np.zeros(0)
    return RunReport(
        loops=n,
        samples=total,
        deadline_misses=misses,
        period_jitter_us=_stats(jitter),
        compute_us=_stats(compute[:n] * 1e6),
        safe_state=safe_reason,
        safe_state_latency_us=None if safe_latency is None else round(safe_latency, 1),
        late_frames=late_frames,
        data=data[:n],
        interrupted=interrupted,
        skipped_frames=skipped_total,
        rig_skipped_frames=rig_skipped,
        frame_age_max_us=round(frame_age_max * 1e6, 1) if n > 1 else None,
        safe_state_at_s=None if safe_at is None else round(safe_at, 6),
        complete=bool(complete),
        exit_status=signals.exit_status,
        watchdog=settings,
        timing={"wall_seconds": time.monotonic() - wall_start},
    )


def console_progress(stream=sys.stderr):
    """A progress callback writing one self-overwriting console line of live loop statistics."""

    def show(t_run, loops, misses, release, compute, period):
        if loops > 2:
            j = np.abs(np.diff(release[-2000:]) - period) * 1e6
            c = compute[-2000:] * 1e6
            stats = f"jitter p99 {np.percentile(j, 99):.0f} us, compute p99 {np.percentile(c, 99):.0f} us"
        else:
            stats = ""
        stream.write(f"\r t = {t_run:7.3f} s  loops {loops}  misses {misses}  {stats}   ")
        stream.flush()

    return show
