"""The real-time control loop: the simulation's controllers, against a rig, on a deadline grid.

Timing model. The rig samples on its own clock and sends frame k at its k-th sample instant. The
host keeps an absolute grid of due times d_k = t0 + k T on the monotonic clock, anchored at the
first frame and corrected towards the earliest arrivals (so that it follows the rig's clock drift,
``backend.clock_follow`` = 1e-3 of a late offset per sample, but not its latency jitter). Iteration k:

1. waits for frame k until d_k + ``safety.frame_timeout`` (absolute deadline); none, or one the
   loop only gets later than that (a stall of the host): safe state;
2. checks it (:class:`~pamarm.runtime.safety.Watchdog`); a bad frame: safe state;
3. runs the pressure controller and the brake law (the very objects the simulation uses), clips
   the command into the rig file's limits and writes it;
4. a command written after the next due time d_{k+1} is a deadline miss; ``safety.max_deadline_misses``
   in a row: safe state.

Period jitter is |(release_k − release_{k−1}) − T|, compute time is release to command written.
Any fault, an exception in the controller or Ctrl-C sends the safe command at once (well within
one control period of its detection), logs the reason and ends the run; no exception escapes
:func:`run_loop` once the rig is open.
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
from pamarm.runtime.interface import FrameError, RigBackend, TransportError
from pamarm.runtime.log import RUN_COLUMNS, RunLog
from pamarm.runtime.safety import CommandLimiter, Watchdog

FIRST_FRAME_TIMEOUT = 1.0  # s from START to frame 0
PROGRESS_INTERVAL = 0.25  # s between console updates

COL = {name: i for i, (name, _) in enumerate(RUN_COLUMNS)}


@dataclass
class RunReport:
    """What a run did: loop statistics, the safe state (None or its reason), the recorded samples."""

    loops: int
    deadline_misses: int
    period_jitter_us: tuple[float, float, float]  # p50, p99, max
    compute_us: tuple[float, float, float]  # p50, p99, max
    safe_state: str | None
    safe_state_latency_us: float | None
    late_frames: int
    data: np.ndarray  # rows x RUN_COLUMNS (SI), time zero at the step command
    interrupted: bool = False
    timing: dict = field(default_factory=dict)

    def summary(self, rig: Rig) -> dict:
        """The ``--json`` object: loop statistics, safe state and the metrics of ``pamarm simulate``."""
        out = {
            "loops": self.loops,
            "deadline_misses": self.deadline_misses,
            "period_jitter_p50_us": self.period_jitter_us[0],
            "period_jitter_p99_us": self.period_jitter_us[1],
            "period_jitter_max_us": self.period_jitter_us[2],
            "compute_p50_us": self.compute_us[0],
            "compute_p99_us": self.compute_us[1],
            "compute_max_us": self.compute_us[2],
            "late_frames": self.late_frames,
            "safe_state": self.safe_state,
            "safe_state_latency_us": self.safe_state_latency_us,
        }
        out.update(run_metrics(rig, self.data))
        return out


def run_metrics(rig: Rig, data: np.ndarray) -> dict:
    """The metric keys of ``pamarm simulate --json`` from a measured run (rows at t >= 0).

    A rig measures no brake torque and no energy balance: ``peak_brake_torque_nm``,
    ``brake_energy_j`` and ``energy_residual_ratio`` are None (null)."""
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
    return {k: (None if isinstance(out[k], float) and not math.isfinite(out[k]) else out[k]) for k in M.METRIC_KEYS}


def _stats(values_us: np.ndarray) -> tuple[float, float, float]:
    if values_us.size == 0:
        return (None, None, None)
    p50, p99 = np.percentile(values_us, [50, 99])
    return (round(float(p50), 1), round(float(p99), 1), round(float(values_us.max()), 1))


class _Interrupt:
    """Ctrl-C sets a flag the loop reads once a period (no exception inside the loop)."""

    def __init__(self):
        self.flag = False
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        self.flag = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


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


def run_loop(rig: Rig, backend: RigBackend, *, law: str | None = None, settle: float = 0.0,
             log: RunLog | None = None, progress=None, stop: threading.Event | None = None) -> RunReport:
    """Run the step task of ``rig`` on ``backend`` in real time; ``rig.sim.duration`` after the step,
    preceded by ``settle`` seconds at the initial pressures. The backend must be opened."""
    from pamarm.sim.engine import Setup

    setup = Setup(rig, law)
    period = rig.controller.sample_period
    pressure = setup.pressure
    tgt = pressure.target
    brake = BrakeController(rig, tgt.area_slope_flexor, tgt.area_slope_extensor, setup.law,
                            tgt.resistance_slope_flexor, tgt.resistance_slope_extensor)
    limiter = CommandLimiter(rig)
    use_rig_velocity = rig.sensors.velocity == "true"
    if use_rig_velocity and not backend.provides_velocity:
        from pamarm.params import ParameterError

        raise ParameterError(f"sensors.velocity = true needs a rig that sends its velocity; {backend.name} does not: "
                             f"use --set sensors.velocity=difference")
    watchdog = Watchdog(rig, period, use_rig_velocity)
    # the first call compiles (or loads) the law: do it before the clock starts
    brake.step(Frame(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    brake.reset()
    frame_timeout = rig.safety.frame_timeout
    max_misses = rig.safety.max_deadline_misses
    n_pre = int(round(settle / period))
    total = n_pre + setup.n_periods + 1

    data = np.zeros((total, len(RUN_COLUMNS)))
    release = np.zeros(total)
    compute = np.zeros(total)
    initial = (pressure.initial.flexor, pressure.initial.extensor)

    safe_reason = None
    safe_latency = None
    interrupted = False
    misses = misses_in_row = late_frames = 0
    previous_angle = math.nan
    t0 = 0.0
    k = 0
    next_progress = 0.0
    wall_start = time.monotonic()
    done = wall_start  # when the last command was written

    def trip(reason: str, detected: float) -> None:
        nonlocal safe_reason, safe_latency
        cmd = limiter.safe_command(initial)
        backend.safe_state(cmd)
        safe_latency = (time.monotonic() - detected) * 1e6
        safe_reason = reason
        if log is not None:
            t_run = (k - n_pre) * period
            try:
                log.event(f"safe state at t = {t_run:.6f} s (sample {k}, {safe_latency:.0f} us after detection): {reason}; "
                          f"command p_flexor {cmd.p_flexor / 1e3:.1f} kPa, p_extensor {cmd.p_extensor / 1e3:.1f} kPa, "
                          f"brake {cmd.brake:.2f} V")
            except OSError:  # the rig is already safe; a full disk must not hide that
                pass

    gc_was_enabled = gc.isenabled()
    gc.disable()  # no collector pauses inside the loop (it allocates no reference cycles)
    with _Interrupt() as interrupt:
        try:
            backend.start()
            while k < total:
                if interrupt.flag or (stop is not None and stop.is_set()):
                    interrupted = True
                    trip("interrupted (Ctrl-C)", time.monotonic())
                    break
                due = t0 + k * period if k else time.monotonic() + FIRST_FRAME_TIMEOUT
                limit = due + frame_timeout if k else due
                if k and backend.clock_follow >= 1.0:
                    # a rig that waits for the host sends frame k only after command k - 1 arrived: a
                    # stall of the host delays it, so the timeout counts from that command (the loop's
                    # own lateness is caught by safety.max_deadline_misses)
                    limit = max(limit, done + frame_timeout)
                try:
                    frame = backend.read(limit)
                except FrameError as exc:
                    trip(str(exc), time.monotonic())
                    break
                except TransportError as exc:
                    trip(str(exc), time.monotonic())
                    break
                if frame is None:
                    detected = time.monotonic()
                    reason = backend.health() or (
                        f"missing sensor frame: sequence {k} not received within {frame_timeout * 1e3:.3g} ms of its due time"
                        if k else f"no first sensor frame within {FIRST_FRAME_TIMEOUT:g} s of START")
                    trip(reason, detected)
                    break
                now = frame.received
                if k and backend.clock_follow < 1.0 and now > limit:
                    # it came in time but the loop took it too late (a stall of the host): stale when used
                    trip(f"late sensor frame: sequence {frame.seq} read {(now - due) * 1e3:.3g} ms after its due time "
                         f"(safety.frame_timeout = {frame_timeout * 1e3:.3g} ms)", now)
                    break
                if k == 0:
                    t0 = now
                else:
                    offset = now - (t0 + k * period)
                    if offset < 0.0:
                        t0 += offset
                    else:
                        t0 += backend.clock_follow * offset
                    if offset > 0.5 * frame_timeout:
                        late_frames += 1
                reason = watchdog.check(frame, k)
                if reason is not None:
                    trip(reason, now)
                    break
                t_run = (k - n_pre) * period
                try:
                    if use_rig_velocity:
                        velocity = frame.velocity
                    else:  # backward difference of the encoder, as the simulation's "difference" sensor
                        velocity = 0.0 if math.isnan(previous_angle) else (frame.angle - previous_angle) / period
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
                release[k] = now
                compute[k] = done - now
                late = done > t0 + (k + 1) * period
                if late:
                    misses += 1
                    misses_in_row += 1
                else:
                    misses_in_row = 0
                out = brake.output
                row = data[k]
                row[:] = (t_run, frame.angle, sensed.velocity, frame.pressure_flexor, frame.pressure_extensor,
                          cmd.p_flexor, cmd.p_extensor, frame.force_flexor, frame.force_extensor, cmd.brake,
                          out.torque, out.elastic_energy, out.kinetic_energy + out.elastic_energy, out.active,
                          frame.angle)
                if log is not None:
                    log.row(row, (k, t_run, now, (now - (t0 + k * period)) * 1e6,
                                  (now - release[k - 1]) * 1e6 if k else period * 1e6, compute[k] * 1e6, late))
                k += 1
                if misses_in_row >= max_misses:
                    trip(f"{misses_in_row} deadline misses in a row (safety.max_deadline_misses = {max_misses})",
                         time.monotonic())
                    break
                if progress is not None and done >= next_progress:
                    next_progress = done + PROGRESS_INTERVAL
                    progress(t_run, k, misses, release[:k], compute[:k], period)
        except (TransportError, FrameError) as exc:
            trip(str(exc), time.monotonic())
        except Exception as exc:  # anything else: still reach the safe state and report
            trip(f"runtime error: {type(exc).__name__}: {exc}", time.monotonic())
        finally:
            if gc_was_enabled:
                gc.enable()
            if safe_reason is None and not backend.safe_on_stop:
                # a rig without a safe state of its own (a DAQ card holds its last outputs): the
                # end of a run, even a normal one, leaves it in the defined safe state
                backend.safe_state(limiter.safe_command(initial))
    periods = np.diff(release[:k]) if k > 1 else np.zeros(0)
    jitter = np.abs(periods - period) * 1e6
    return RunReport(
        loops=k,
        deadline_misses=misses,
        period_jitter_us=_stats(jitter),
        compute_us=_stats(compute[:k] * 1e6),
        safe_state=safe_reason,
        safe_state_latency_us=None if safe_latency is None else round(safe_latency, 1),
        late_frames=late_frames,
        data=data[:k],
        interrupted=interrupted,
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
