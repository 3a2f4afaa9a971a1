"""The loop against the simulated rig (a separate process over UDP): agreement with the
simulation, and every fault reaching the safe state within one period, logged, with no exception.

The machine running the tests may be loaded: nothing here asserts zero deadline misses. Timing-
sensitive faults run at 10 Hz (frame timeout 90 ms) so that a scheduling stall is not mistaken for
the injected fault; if the machine stalls longer than that before the fault, the watchdog's trip on
the stall is checked and the rest of the test is skipped, saying so.
"""

import math
import os
import signal
import threading

import numpy as np
import pytest

from pamarm.control.laws import BrakeController
from pamarm.runtime.backends import SimBackend
from pamarm.runtime.log import RunLog
from pamarm.runtime.loop import run_loop
from pamarm.runtime.plant import Fault
from pamarm.sim.engine import simulate

# relaxed watchdog for runs that must not trip on a loaded machine
RELAXED = {"frame_timeout": 0.5, "max_deadline_misses": 100000, "command_timeout": 5.0}


def run(rig, *, fault=None, lockstep=False, log_dir=None, **kw):
    backend = SimBackend(rig, fault=fault, lockstep=lockstep)
    log = RunLog(log_dir, {"backend": backend.name}) if log_dir else None
    try:
        backend.open(rig.controller.sample_period, rig.safety.command_timeout)
        report = run_loop(rig, backend, log=log, **kw)
    finally:
        backend.close()
        if log:
            log.close()
    return report


def test_lockstep_run_reproduces_the_simulation(rig):
    """A rig that waits for every command gives the simulation's samples (float32 commands on the wire)."""
    r = rig.replace(sim={"duration": 0.5}, safety=RELAXED)
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None and report.loops == len(sim)
    theta_sim = sim["theta"]
    theta_run = report.data[:, 1]
    assert np.max(np.abs(theta_run - theta_sim)) < 1e-6  # rad; float32 pressure commands on the wire
    summary = report.summary(r)
    for key in ("speed_integral_rad", "difference_area_rad_s", "rise_time_s", "peak_brake_command_nm"):
        assert summary[key] == pytest.approx(sim.metrics[key], rel=1e-5), key
    for key in ("loops", "deadline_misses", "period_jitter_p50_us", "period_jitter_p99_us", "period_jitter_max_us",
                "compute_p99_us", "safe_state"):
        assert key in summary
    assert summary["brake_energy_j"] is None  # a rig measures no brake torque


def test_real_time_run_agrees_with_the_simulation_within_tolerance(rig):
    """The rig keeps its own clock; commands that arrive late are held, as on a real rig."""
    r = rig.replace(sim={"duration": 0.6}, safety=RELAXED)
    report = run(r)
    sim = simulate(r)
    assert report.safe_state is None and report.loops == len(sim)
    s = report.summary(r)
    # the tolerance stated in the README for real-time runs (J_v, J_e within 5 %, angles within 1.5 deg)
    assert s["speed_integral_rad"] == pytest.approx(sim.metrics["speed_integral_rad"], rel=0.05)
    assert s["difference_area_rad_s"] == pytest.approx(sim.metrics["difference_area_rad_s"], rel=0.05)
    assert abs(s["overshoot_deg"] - sim.metrics["overshoot_deg"]) < 1.5
    assert abs(s["final_angle_deg"] - sim.metrics["final_angle_deg"]) < 1.5
    assert report.period_jitter_us[1] is not None and report.compute_us[1] > 0


SLOW = {"controller": {"sample_period": 0.1}, "sim": {"duration": 0.8}}


def strict(rig, **safety):
    values = dict(RELAXED, frame_timeout=0.09, **safety)
    return rig.replace(safety=values, **SLOW)


def check_safe(report, rig, needle, log_dir=None, after=None):
    period = rig.controller.sample_period
    assert report.safe_state is not None
    assert report.safe_state_latency_us <= period * 1e6  # the safe command went out within one period
    if (after is not None and (len(report.data) == 0 or report.data[-1, 0] < after - 1e-9 - period)
            and report.safe_state.startswith(("missing sensor frame", "late sensor frame"))):
        pytest.skip(f"the machine stalled for longer than the frame timeout before the fault was injected; the "
                    f"watchdog tripped on the stall ({report.safe_state})")
    assert needle in report.safe_state, report.safe_state
    if after is not None:  # it tripped on the injected fault, not before it
        assert report.data[-1, 0] >= after - 1e-9 - period
    if log_dir is not None:
        text = (log_dir / "run.csv").read_text()
        assert "# safe state at t = " in text and needle in text


@pytest.mark.parametrize("kind,needle", [
    ("nan", "non-finite sensor value: angle"),
    ("range", "sensor out of range: angle"),
    ("crc", "corrupted frame: CRC mismatch"),
    ("stale", "stale sensor frame"),
])
def test_bad_frames_reach_the_safe_state(rig, tmp_path, kind, needle):
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.4}, safety=RELAXED)
    report = run(r, fault=Fault(kind, 0.2), log_dir=tmp_path)
    check_safe(report, r, needle, tmp_path, after=0.2)
    # exactly the samples before the fault were used (a stale fault repeats sample 20 as 21)
    assert report.loops == (21 if kind == "stale" else 20)


def test_frozen_readings_reach_the_safe_state(rig, tmp_path):
    r = rig.replace(safety=dict(RELAXED, frozen_frames=3), **SLOW)
    report = run(r, fault=Fault("frozen", 0.3), log_dir=tmp_path)
    check_safe(report, r, "frozen sensor values", tmp_path, after=0.3)


def test_dropout_reaches_the_safe_state_within_one_period(rig, tmp_path):
    r = strict(rig)
    report = run(r, fault=Fault("dropout", 0.3), log_dir=tmp_path)
    check_safe(report, r, "sensor frame: sequence 3 ", tmp_path, after=0.3)


def test_transport_delay_reaches_the_safe_state(rig, tmp_path):
    r = strict(rig)
    report = run(r, fault=Fault("delay", 0.3, 0.095), log_dir=tmp_path)
    check_safe(report, r, "sensor frame: sequence 3 ", tmp_path, after=0.3)


def test_killed_rig_process_reaches_the_safe_state(rig, tmp_path):
    r = strict(rig)
    backend = SimBackend(r)
    log = RunLog(tmp_path, {})
    killed = []

    def kill_once_running(t_run, *_):  # the loop's progress callback: SIGKILL the rig 0.2 s into the run
        if t_run >= 0.2 and not killed:
            os.kill(backend.pid, signal.SIGKILL)
            killed.append(t_run)

    try:
        backend.open(r.controller.sample_period, r.safety.command_timeout)
        report = run_loop(r, backend, log=log, progress=kill_once_running)
    finally:
        backend.close()
        log.close()
    assert killed
    check_safe(report, r, "the simulated rig process died (killed by signal 9)", tmp_path, after=killed[0])


def test_controller_exception_reaches_the_safe_state(rig, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = BrakeController.step

    def failing(self, frame):
        calls["n"] += 1
        if calls["n"] > 4:  # the first call is the loop's warm-up
            raise FloatingPointError("law diverged")
        return original(self, frame)

    monkeypatch.setattr(BrakeController, "step", failing)
    r = rig.replace(safety=RELAXED, **SLOW)
    report = run(r, log_dir=tmp_path)
    check_safe(report, r, "controller error: FloatingPointError: law diverged", tmp_path)
    assert report.loops == 3


def test_deadline_misses_in_a_row_reach_the_safe_state(rig, monkeypatch):
    import time

    original = BrakeController.step

    def slow(self, frame):
        time.sleep(0.012)  # longer than a 5 ms period
        return original(self, frame)

    monkeypatch.setattr(BrakeController, "step", slow)
    r = rig.replace(controller={"sample_period": 0.005}, sim={"duration": 0.5},
                    safety=dict(RELAXED, max_deadline_misses=3))
    report = run(r)
    assert report.safe_state == "3 deadline misses in a row (safety.max_deadline_misses = 3)"
    assert report.deadline_misses >= 3
    assert report.safe_state_latency_us <= 5000


def test_stop_request_reaches_the_safe_state(rig):
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    r = rig.replace(safety=RELAXED, **SLOW)
    report = run(r, stop=stop)
    assert report.interrupted and report.safe_state == "interrupted (Ctrl-C)"
    assert report.safe_state_latency_us <= 0.1e6


def test_difference_velocity_when_the_loop_estimates_it(rig):
    r = rig.replace(sensors={"velocity": "difference"}, sim={"duration": 0.3}, safety=RELAXED)
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None
    # the loop differentiates the encoder exactly as the simulation's "difference" sensor does
    expected = np.r_[0.0, np.diff(sim["theta"]) / r.controller.sample_period]
    np.testing.assert_allclose(report.data[:, 2], expected, atol=5e-3)
    assert np.max(np.abs(expected)) > 1.0  # the arm does move
    assert math.isfinite(report.summary(r)["speed_integral_rad"])


def test_settle_rows_precede_the_step_and_leave_the_metrics_unchanged(rig):
    r = rig.replace(sim={"duration": 0.4}, safety=RELAXED)
    backend = SimBackend(r, lockstep=True, pre_step=0.05)
    try:
        backend.open(r.controller.sample_period, r.safety.command_timeout)
        report = run_loop(r, backend, settle=0.05)
    finally:
        backend.close()
    sim = simulate(r)
    assert report.safe_state is None and report.loops == 50 + len(sim)
    assert report.data[0, 0] == pytest.approx(-0.05) and report.data[50, 0] == 0.0
    # before the step the valves get the initial pressures; from t = 0 the target's
    assert report.data[0, 5] == pytest.approx(sim.provenance["pressures_initial_pa"][0], rel=1e-6)
    assert report.data[50, 5] == pytest.approx(sim.provenance["pressures_target_pa"][0], rel=1e-6)
    s = report.summary(r)
    assert s["speed_integral_rad"] == pytest.approx(sim.metrics["speed_integral_rad"], rel=1e-5)


def test_console_progress_line():
    import io

    from pamarm.runtime.loop import console_progress

    out = io.StringIO()
    release = np.arange(10) * 1e-3
    release[5] += 2e-4
    console_progress(out)(0.009, 10, 1, release, np.full(10, 5e-5), 1e-3)
    line = out.getvalue()
    assert line.startswith("\r") and "loops 10" in line and "misses 1" in line
    assert "jitter p99 200 us" in line and "compute p99 50 us" in line  # two periods 200 us off


def test_a_host_stall_is_not_blamed_on_a_lockstep_rig(rig, monkeypatch):
    """A lockstep rig sends frame k only after command k - 1: a 20 ms stall of the host delays that
    frame, and must not be reported as the rig's missing frame (5 ms timeout). Timed from the grid
    instead, the stall trips the watchdog. The machine also stalls by itself now and then, so of
    three runs at least one must complete."""
    import time

    from pamarm.runtime import loop as L
    from pamarm.runtime.backends import SimBackend

    original = L.BrakeController.step
    calls = [0]

    def stalling_step(self, frame):
        calls[0] += 1
        if calls[0] == 200:
            time.sleep(0.02)
        return original(self, frame)

    monkeypatch.setattr(L.BrakeController, "step", stalling_step)
    r = rig.replace(sim={"duration": 0.5}, safety={"frame_timeout": 0.005})
    outcomes = []
    for _ in range(3):
        calls[0] = 0
        backend = SimBackend(r, lockstep=True)
        backend.open(r.controller.sample_period, r.safety.command_timeout)
        try:
            report = L.run_loop(r, backend)
        finally:
            backend.close()
        outcomes.append((report.loops, report.safe_state))
        if report.safe_state is None:
            break
    assert outcomes[-1] == (501, None), outcomes
