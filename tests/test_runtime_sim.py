"""The loop against the simulated rig (a separate process over UDP): agreement with the
simulation, late frames survived, and every fault reaching the safe state within the watchdog's
budget plus one period of its onset, logged, with no exception.

The machine running the tests may be loaded: nothing here asserts zero deadline misses. Faults run
at 10-100 Hz with the default (hazard-budget) watchdog, so that a scheduling stall is not mistaken
for the injected fault; if the machine stalls longer than the budget before the fault, the
watchdog's trip on the stall is checked and the rest of the test is skipped, saying so.
"""

import math
import re
import os
import signal
import threading

import numpy as np
import pytest

from pamarm.control.laws import BrakeController
from pamarm.runtime.backends import SimBackend
from pamarm.runtime.interface import RigBackend, SensorFrame
from pamarm.runtime.log import RunLog
from pamarm.runtime.loop import run_loop
from pamarm.runtime.plant import Fault, sleep_until
from pamarm.sim.engine import simulate
from sim_rig import RELAXED, run



def slow(rig, **safety):
    """The rig at 10 Hz for 0.8 s (the rig's command timeout must exceed the 100 ms period)."""
    return rig.replace(controller={"sample_period": 0.1}, sim={"duration": 0.8},
                       safety={"command_timeout": 0.5, **safety})

# the watchdog's trips on timing, as a loaded machine may cause them before an injected fault
TIMING_TRIPS = re.compile(r"missing sensor frame|late sensor frame|\d+ (deadline misses|samples) in a row|"
                          r"the rig reported error 3")


def timing_trip(reason) -> bool:
    """Whether the safe state's reason is one of the watchdog's trips on timing."""
    return reason is not None and TIMING_TRIPS.match(reason) is not None
# how late a loaded machine may run the loop on top of the watchdog's own deadline: this shared
# machine has descheduled a bare sleep loop for 120 ms (benchmarks/runtime_faults.py measures the
# real figures at 1 kHz)
SCHEDULING_SLACK = 0.25


def test_lockstep_run_reproduces_the_simulation_with_the_default_settings(rig):
    """A rig that waits for every command gives the simulation's samples (float32 commands on the
    wire), with the default watchdog, however loaded the machine: its physics wait too."""
    r = rig.replace(sim={"duration": 0.5})
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None and report.complete and report.loops == len(sim)
    theta_sim = sim["theta"]
    theta_run = report.data[:, 1]
    assert np.max(np.abs(theta_run - theta_sim)) < 1e-6  # rad; float32 pressure commands on the wire
    summary = report.summary(r)
    for key in ("speed_integral_rad", "difference_area_rad_s", "rise_time_s", "peak_brake_command_nm"):
        assert summary[key] == pytest.approx(sim.metrics[key], rel=1e-5), key
    for key in ("loops", "deadline_misses", "period_jitter_p50_us", "period_jitter_p99_us", "period_jitter_max_us",
                "compute_p99_us", "safe_state", "late_frames", "skipped_frames", "frame_age_max_us"):
        assert key in summary
    assert summary["complete"] is True and summary["skipped_frames"] == 0  # a lockstep rig never skips
    assert summary["watchdog"]["lockstep"] and summary["watchdog"]["profile"] == "budget"
    assert summary["brake_energy_j"] is None  # a rig measures no brake torque


def test_real_time_run_agrees_with_the_simulation_within_tolerance(rig):
    """The rig keeps its own clock; commands that arrive late are held, as on a real rig."""
    r = rig.replace(sim={"duration": 0.6}, safety=RELAXED)
    report = run(r)
    sim = simulate(r)
    assert report.safe_state is None and report.complete
    assert report.loops + report.skipped_frames == len(sim)
    if report.skipped_frames > 0.05 * len(sim):  # the stated tolerance is for a machine that keeps up
        pytest.skip(f"the machine let {report.skipped_frames} of {len(sim)} samples go unanswered: too loaded to "
                    f"check the real-time tolerance (lockstep agreement is checked exactly above)")
    s = report.summary(r)
    # the tolerance stated in docs/runtime.md for real-time runs (J_v, J_e within 5 %, angles within 1.5 deg)
    assert s["speed_integral_rad"] == pytest.approx(sim.metrics["speed_integral_rad"], rel=0.05)
    assert s["difference_area_rad_s"] == pytest.approx(sim.metrics["difference_area_rad_s"], rel=0.05)
    assert abs(s["overshoot_deg"] - sim.metrics["overshoot_deg"]) < 1.5
    assert abs(s["final_angle_deg"] - sim.metrics["final_angle_deg"]) < 1.5
    assert report.period_jitter_us[1] is not None and report.compute_us[1] > 0


def check_safe(report, rig, needle, log_dir=None, after=None, budget=None):
    """The safe state was entered for ``needle``, the safe command went out within one period of
    the detection and, when the fault's onset ``after`` is known, within ``budget`` plus one period
    of the onset; a trip on the machine's own stall before the fault skips the rest, saying so."""
    period = rig.controller.sample_period
    assert report.safe_state is not None
    # the safe command went out within one period of the detection (plus the machine's scheduling)
    assert report.safe_state_latency_us <= (period + SCHEDULING_SLACK) * 1e6
    assert not report.complete
    if (after is not None and (len(report.data) == 0 or report.data[-1, 0] < after - 1e-9 - period)
            and timing_trip(report.safe_state)):
        pytest.skip(f"the machine stalled for longer than the budget before the fault was injected; the "
                    f"watchdog tripped on the stall ({report.safe_state})")
    assert needle in report.safe_state, report.safe_state
    if after is not None:  # it tripped on the injected fault, not before it, and within the budget
        assert report.data[-1, 0] >= after - 1e-9 - period
        assert report.safe_state_at_s - after <= (budget or 0.0) + period + SCHEDULING_SLACK
    if log_dir is not None:
        text = (log_dir / "run.csv").read_text()
        assert "# safe state at t = " in text and needle in text
    s = report.summary(rig)
    assert s["complete"] is False and s["overshoot_deg"] is None and s["final_angle_deg"] is None


@pytest.mark.parametrize("kind,needle", [
    ("nan", "non-finite sensor value: angle"),
    ("range", "sensor out of range: angle"),
    ("crc", "corrupted frame: CRC mismatch"),
    ("stale", "stale sensor frame"),
])
def test_bad_frames_reach_the_safe_state(rig, tmp_path, kind, needle):
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.4})
    report = run(r, fault=Fault(kind, 0.2), log_dir=tmp_path)
    check_safe(report, r, needle, tmp_path, after=0.2, budget=0.0)
    # exactly the samples before the fault were used (a stale fault repeats sample 20 as 21)
    assert report.loops + report.skipped_frames == (21 if kind == "stale" else 20)


def test_frozen_readings_reach_the_safe_state(rig, tmp_path):
    r = slow(rig, frozen_frames=3)
    report = run(r, fault=Fault("frozen", 0.3), log_dir=tmp_path)
    check_safe(report, r, "frozen sensor values", tmp_path, after=0.3, budget=2 * r.controller.sample_period)


def test_dropout_reaches_the_safe_state_within_the_budget(rig, tmp_path):
    r = slow(rig)
    report = run(r, fault=Fault("dropout", 0.3), log_dir=tmp_path)
    check_safe(report, r, "sensor frame: sequence 3 ", tmp_path, after=0.3, budget=r.safety.frame_timeout)


def test_transport_delay_beyond_the_budget_reaches_the_safe_state(rig, tmp_path):
    r = slow(rig)
    report = run(r, fault=Fault("delay", 0.3, 0.2), log_dir=tmp_path)
    check_safe(report, r, "sensor frame: sequence 3 ", tmp_path, after=0.3, budget=r.safety.frame_timeout)


def test_transport_delay_within_the_budget_is_counted_logged_and_survived(rig, tmp_path):
    """Frames 30 ms late (a third of the budget) from t = 0.1 s: every one is late, the run goes on,
    the log says so."""
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.5})
    report = run(r, fault=Fault("delay", 0.1, 0.03), log_dir=tmp_path)
    if timing_trip(report.safe_state):
        pytest.skip(f"the machine stalled for longer than the budget on top of the delay ({report.safe_state})")
    assert report.safe_state is None and report.complete
    assert report.late_frames >= 30 and report.deadline_misses >= 30  # every frame from 0.1 s on
    assert report.frame_age_max_us >= 30e3 + 10e3 - 1e3  # the newest frame was 30 ms late plus a period old
    text = (tmp_path / "run.csv").read_text()
    # the log notes late frames once a second of run time (LATE_LOG_INTERVAL): its one line in this
    # run is the delay's, or that of a stall of the loaded machine before it
    lines = [line for line in text.splitlines() if line.startswith("# late frames at t = ")]
    assert len(lines) == 1, text[:2000]
    t_noted = float(lines[0].removeprefix("# late frames at t = ").split(" s:")[0])
    assert t_noted <= 0.1 + 2 * r.controller.sample_period, lines[0]
    if t_noted >= 0.1:  # the delay's: a frame 30 ms late
        assert re.search(r"read 3\d(\.\d+)? ms after its due time", lines[0]), lines[0]


def test_killed_rig_process_reaches_the_safe_state(rig, tmp_path):
    r = slow(rig)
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
    check_safe(report, r, "the simulated rig process died (killed by signal 9)", tmp_path, after=killed[0],
               budget=r.safety.frame_timeout + r.controller.sample_period)


def test_controller_exception_reaches_the_safe_state_and_leaves_the_metrics_undefined(rig, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = BrakeController.step

    def failing(self, frame):
        calls["n"] += 1
        if calls["n"] > 4:  # the first call is the warm-up
            raise FloatingPointError("law diverged")
        return original(self, frame)

    monkeypatch.setattr(BrakeController, "step", failing)
    r = slow(rig, **RELAXED)
    report = run(r, log_dir=tmp_path)
    check_safe(report, r, "controller error: FloatingPointError: law diverged", tmp_path)
    assert report.loops == 3
    s = report.summary(r)
    # a run cut short after 3 loops measures no step response: no overshoot of -60 deg, no J_v of 0
    for key in ("speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "settling_time_s", "rise_time_s",
                "t90_s", "final_angle_deg", "final_error_deg", "rms_brake_cmd_v"):
        assert s[key] is None, key


def test_slow_controller_reaches_the_safe_state(rig, monkeypatch):
    import time

    original = BrakeController.step

    def slow(self, frame):
        time.sleep(0.012)  # longer than a 5 ms period
        return original(self, frame)

    monkeypatch.setattr(BrakeController, "step", slow)
    r = rig.replace(controller={"sample_period": 0.005}, sim={"duration": 0.5},
                    safety=dict(RELAXED, max_deadline_misses=3))
    report = run(r)
    assert report.safe_state is not None and "in a row" in report.safe_state and "limit 3" in report.safe_state
    assert report.deadline_misses >= 3
    assert report.safe_state_latency_us <= (0.005 + SCHEDULING_SLACK) * 1e6


def test_stop_request_reaches_the_safe_state(rig):
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    r = slow(rig, **RELAXED)
    report = run(r, stop=stop)
    assert report.interrupted and report.safe_state == "interrupted (stop requested)"
    assert report.safe_state_latency_us <= (0.1 + SCHEDULING_SLACK) * 1e6


def test_a_ctrl_c_that_reaches_the_rig_process_before_it_ignores_it_leaves_it_running(rig, monkeypatch,
                                                                                     ctrl_c_raises):
    # the rig process started with the host's Ctrl-C handler: a Ctrl-C (to the whole process group)
    # just after the fork killed it before it ignored Ctrl-C. It is forked with the stops deferred,
    # so it starts with a handler that only records them, until it ignores them
    from pamarm.runtime import plant

    serve = plant.serve_udp

    def interrupted_first(*args):
        os.kill(os.getpid(), signal.SIGINT)  # the Ctrl-C comes before the rig has set its handlers
        serve(*args)

    monkeypatch.setattr(plant, "serve_udp", interrupted_first)
    r = rig.replace(sim={"duration": 0.1})
    report = run(r, lockstep=True)
    assert report.safe_state is None and report.complete


def test_a_stop_signal_while_the_rig_process_forks_stops_the_command(rig, signal_after_fork):
    # a SIGTERM that came while the host forked the rig process was raised in the fork's own
    # callbacks, which print "Exception ignored" and go on: the run started anyway. Deferred over
    # the fork, it is raised as the fork ends, and the rig process is stopped with the backend
    from pamarm.runtime.loop import Interrupted, StopSignals

    r = rig.replace(sim={"duration": 0.1})
    backend = SimBackend(r, lockstep=True)
    backend.prepare(r.controller.sample_period)
    signal_after_fork(signal.SIGTERM)
    try:
        with StopSignals() as signals, pytest.raises(Interrupted):
            backend.open(r.controller.sample_period, r.safety.command_timeout)
    finally:
        backend.close()
    assert signals.exit_status == 128 + signal.SIGTERM
    assert not backend.process.is_alive()


def test_difference_velocity_when_the_loop_estimates_it(rig):
    r = rig.replace(sensors={"velocity": "difference"}, sim={"duration": 0.3})
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None
    # the loop differentiates the encoder exactly as the simulation's "difference" sensor does
    expected = np.r_[0.0, np.diff(sim["theta"]) / r.controller.sample_period]
    np.testing.assert_allclose(report.data[:, 2], expected, atol=5e-3)
    assert np.max(np.abs(expected)) > 1.0  # the arm does move
    assert math.isfinite(report.summary(r)["speed_integral_rad"])


def test_settle_rows_precede_the_step_and_leave_the_metrics_unchanged(rig):
    r = rig.replace(sim={"duration": 0.4})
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


def stalling(monkeypatch, at_call, seconds):
    """Make the brake law sleep ``seconds`` once, at its ``at_call``-th call (the host stalls)."""
    import time

    from pamarm.runtime import loop as L

    original = L.BrakeController.step
    calls = [0]

    def step(self, frame):
        calls[0] += 1
        if calls[0] == at_call:
            time.sleep(seconds)
        return original(self, frame)

    monkeypatch.setattr(L.BrakeController, "step", step)
    return calls


def test_a_host_stall_leaves_a_lockstep_run_exact(rig, monkeypatch):
    """A lockstep rig sends frame k only after command k - 1, and its physics wait: a 150 ms stall of
    the host (beyond the 80 ms frame timeout and the 96.6 ms budget) is neither blamed on the rig nor seen in the result."""
    calls = stalling(monkeypatch, 200, 0.15)
    r = rig.replace(sim={"duration": 0.5})
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert calls[0] > 200 and report.safe_state is None and report.complete and report.loops == len(sim)
    assert report.frame_age_max_us >= 150e3  # the stall is measured
    assert report.summary(r)["speed_integral_rad"] == pytest.approx(sim.metrics["speed_integral_rad"], rel=1e-5)


def test_a_host_stall_within_the_budget_is_survived_by_skipping_ahead(rig, monkeypatch, tmp_path):
    """A 40 ms stall of the host at 1 kHz (within the 80 ms frame timeout): the loop answers the newest
    frame when it wakes, skipping the samples it could not answer, and the run goes on."""
    calls = stalling(monkeypatch, 100, 0.04)
    r = rig.replace(sim={"duration": 0.5})
    report = run(r, log_dir=tmp_path)
    if timing_trip(report.safe_state):
        pytest.skip(f"the machine stalled for longer than the budget on top of the injected stall ({report.safe_state})")
    if calls[0] < 100:  # the loop answered fewer samples than that: it skipped ahead past the rest
        pytest.skip(f"the machine let {report.deadline_misses} of {report.samples} samples go unanswered: too loaded "
                    "for the loop to reach the injected stall")
    assert report.safe_state is None and report.complete
    assert report.skipped_frames >= 35 and report.loops + report.skipped_frames == len(simulate(r))
    assert report.frame_age_max_us >= 40e3
    assert "skipped" in (tmp_path / "run.csv").read_text()


def test_the_strict_profile_trips_on_a_stall_the_budget_survives(rig, monkeypatch):
    stalling(monkeypatch, 100, 0.01)
    r = rig.replace(sim={"duration": 0.3}, safety={"profile": "strict"})
    report = run(r)
    assert timing_trip(report.safe_state), report.safe_state
    assert report.loops <= 100  # at the stall at the latest (or at an earlier stall of the machine itself)
    assert report.summary(r)["watchdog"]["frame_timeout_s"] == 0.0008


class ScriptedRig(RigBackend):
    """A rig that sends the frames of ``seqs`` at their sample instants (its own clock), e.g. with
    a gap where it fell behind its clock and skipped sequence numbers."""

    name = "scripted"
    provides_velocity = True

    def __init__(self, seqs, period):
        self.seqs = list(seqs)
        self.period = period
        self.commands = []
        self.safe = None

    def open(self, sample_period, command_timeout, notify=None):
        pass

    def start(self):
        import time

        self.start_time = time.monotonic() + 0.01
        self.i = 0

    def read(self, deadline):
        import time

        if self.i >= len(self.seqs):
            sleep_until(deadline)
            return None
        seq = self.seqs[self.i]
        due = self.start_time + seq * self.period
        if due > deadline:
            sleep_until(deadline)
            return None
        sleep_until(due)
        self.i += 1
        return SensorFrame(seq, seq * self.period, 0.0, 0.0, 50.0, 40.0, 9e4, 1.6e5, time.monotonic())

    def write(self, seq, command):
        self.commands.append(seq)

    def safe_state(self, command):
        self.safe = command

    def close(self):
        pass


def test_skipped_sequence_numbers_are_counted_and_survived(rig):
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.3})  # 31 samples
    seqs = [*range(10), *range(15, 31)]  # the rig fell behind its clock at sample 10 and skipped 5
    backend = ScriptedRig(seqs, 0.01)
    report = run_loop(r, backend)
    assert report.safe_state is None and report.complete
    assert report.skipped_frames == 5 and report.loops == 26 and backend.commands == seqs
    assert report.deadline_misses >= 5
    np.testing.assert_allclose(report.data[:, 0], [s * 0.01 for s in seqs])  # the rows keep their sample times


def test_too_many_skipped_samples_in_a_row_trip(rig):
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 1.5},
                    safety={"frame_timeout": 1.0, "max_deadline_misses": 90})
    backend = ScriptedRig([*range(10), *range(105, 151)], 0.01)  # 95 samples skipped at once
    report = run_loop(r, backend)
    assert report.safe_state == "95 samples in a row without a command in time (95 skipped; limit 90)"
    assert report.loops == 10 and backend.safe is not None and backend.safe.safe


def test_the_strict_profile_trips_on_a_skipped_sequence_number(rig):
    r = rig.replace(controller={"sample_period": 0.01}, sim={"duration": 0.3},
                    safety={"profile": "strict", "strict_frame_timeout": 0.2})
    report = run_loop(r, ScriptedRig([*range(10), *range(15, 31)], 0.01))
    assert report.safe_state == "missing sensor frame: sequence 15 arrived, expected 10"
