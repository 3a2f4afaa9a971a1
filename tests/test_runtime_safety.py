"""Watchdog checks, command limits, the safe state and the [safety] section."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pamarm.params import ParameterError
from pamarm.units import RAD_PER_DEG
from pamarm.runtime.interface import SensorFrame
from pamarm.runtime.safety import CommandLimiter, Watchdog, budget_warnings, hazard_budget
from pamarm.runtime.text import untrusted


def frame(seq, **kw):
    values = dict(time=seq * 1e-3, angle=0.5, velocity=0.0, force_flexor=100.0, force_extensor=90.0,
                  pressure_flexor=2e5, pressure_extensor=1e5, received=0.0)
    values.update(kw)
    return SensorFrame(seq=seq, **values)


def test_a_good_frame_passes(rig):
    assert Watchdog(rig, 1e-3, True).check(frame(0), 0) is None


@pytest.mark.parametrize("kw,seq,expected,needle", [
    ({}, 3, 4, "stale sensor frame: sequence 3 again"),
    ({"angle": math.nan}, 0, 0, "non-finite sensor value: angle"),
    ({"pressure_extensor": math.inf}, 0, 0, "non-finite sensor value: pressure_extensor"),
    ({"velocity": math.nan}, 0, 0, "non-finite sensor value: velocity"),
    ({"angle": 130 * RAD_PER_DEG}, 0, 0, "sensor out of range: angle"),
    ({"force_flexor": -5000.0}, 0, 0, "sensor out of range: force_flexor"),
    ({"pressure_flexor": 9e5}, 0, 0, "sensor out of range: pressure_flexor"),
])
def test_bad_frames_trip_with_their_reason(rig, kw, seq, expected, needle):
    assert needle in Watchdog(rig, 1e-3, True).check(frame(seq, **kw), expected)


def test_skipped_sequence_numbers_are_survived_by_the_budget_profile_only(rig):
    """A rig that fell behind its clock skips sequence numbers: counted and survived in the budget
    profile, a trip in the strict one; a sequence number that goes back is stale in both."""
    assert rig.safety.profile == "budget"
    assert Watchdog(rig, 1e-3, True).check(frame(6), 4) is None
    strict = Watchdog(rig.replace(safety={"profile": "strict"}), 1e-3, True)
    assert "missing sensor frame: sequence 6 arrived, expected 4" in strict.check(frame(6), 4)
    assert "stale sensor frame" in Watchdog(rig, 1e-3, True).check(frame(3), 4)


def test_the_profile_selects_the_watchdog_limits(rig):
    s = rig.safety
    assert (s.watchdog_timeout, s.watchdog_misses) == (s.frame_timeout, s.max_deadline_misses)
    strict = rig.replace(safety={"profile": "strict"}).safety
    assert (strict.watchdog_timeout, strict.watchdog_misses) == (0.0008, 5)  # today's strict settings
    with pytest.raises(ParameterError, match="safety.profile"):
        rig.replace(safety={"profile": "lax"})


def test_hazard_budget_from_the_arm_the_brake_and_the_valves(rig):
    b = hazard_budget(rig)
    inertia = rig.inertia  # 0.0709 kg m^2
    stiffness = rig.task.stiffness + rig.gravity_moment * math.cos(rig.task.target)  # 5.73 + 1.40 N m/rad
    assert b.natural_period == pytest.approx(2 * math.pi * math.sqrt(inertia / stiffness))
    assert 0.62 < b.natural_period < 0.63
    assert b.brake_reaction == pytest.approx(3 * rig.brake.coil_time_constant)  # 95 % of the torque
    assert b.valve_reaction == 0.0  # the valves hold: nothing to wait for
    assert b.budget == pytest.approx(b.natural_period / 4 - 0.06)  # 96.6 ms
    vent = hazard_budget(rig.replace(safety={"safe_valves": "vent"}))
    p = rig.pneumatics
    assert vent.valve_reaction == pytest.approx(p.valve_dead_time + 3 * p.valve_time_constant)  # 90 ms
    assert vent.budget == pytest.approx(b.natural_period / 4 - vent.valve_reaction)
    stiff = hazard_budget(rig.replace(task={"stiffness": 2 * rig.task.stiffness}))
    assert stiff.natural_period < b.natural_period and stiff.budget < b.budget


def test_the_natural_period_is_the_simulated_arm_s_ringing_period(rig):
    """Physics against physics: the linearised period of the budget is the period of the
    simulated no-brake step response (peaks at 0.99, 1.62, 2.25 s)."""
    import numpy as np

    from pamarm.sim.engine import simulate

    r = rig.replace(sim={"duration": 3.0})
    result = simulate(r, law="none")
    theta, t = result["theta"], result.time
    peaks = [i for i in range(1, len(theta) - 1) if theta[i - 1] < theta[i] >= theta[i + 1] and t[i] > 0.5]
    measured = float(np.mean(np.diff(t[peaks])))
    assert measured == pytest.approx(hazard_budget(r).natural_period, rel=0.02)


def test_the_built_in_safety_defaults_keep_within_the_hazard_budget(rig):
    period = rig.controller.sample_period
    b = hazard_budget(rig).budget
    s = rig.safety
    assert s.frame_timeout + period <= b and s.command_timeout + period <= b
    assert s.max_deadline_misses * period <= b
    assert budget_warnings(rig, period) == []
    # the rig README states the budget the defaults come from
    from pamarm.io.config import builtin_rig_path

    readme = (builtin_rig_path().parent / "README.md").read_text()
    assert f"{b * 1e3:.1f} ms" in readme
    # what does not fit is said, naming the key
    slow = rig.replace(safety={"command_timeout": 0.5})
    assert any(w.startswith("safety.command_timeout = 500 ms") for w in budget_warnings(slow, period))
    vent = rig.replace(safety={"safe_valves": "vent"})
    assert any("hazard budget of 66.6 ms" in w for w in budget_warnings(vent, period))
    assert budget_warnings(rig.replace(safety={"frozen_frames": 50}), period) == []
    assert budget_warnings(rig.replace(safety={"frozen_frames": 200}), period)[0].startswith(
        "safety.frozen_frames = 200 samples = 200 ms")


@pytest.mark.parametrize("raw,expected", [
    ("plain text, 5 V", "plain text, 5 V"),
    ("line\n# backend: forged", "line\\n# backend: forged"),
    ("\x1b[2Jred\x1b[0m", "\\x1b[2Jred\\x1b[0m"),
    ("nul\x00byte\r", "nul\\x00byte\\r"),
    ("sep\u2028par\u2029bidi\u202e", "sep\\u2028par\\u2029bidi\\u202e"),
    (b"bad \xff utf-8", "bad \ufffd utf-8"),
])
def test_untrusted_text_becomes_one_printable_line(raw, expected):
    out = untrusted(raw)
    assert out == expected
    assert out.isprintable() and len(out.splitlines()) <= 1


def test_untrusted_text_is_bounded():
    out = untrusted("\n" * 1000, limit=50)
    assert len(out) <= 53 and out.endswith("...")


def test_rig_velocity_is_not_required_when_the_loop_differentiates(rig):
    assert Watchdog(rig, 1e-3, False).check(frame(0, velocity=math.nan), 0) is None


def test_time_must_advance(rig):
    w = Watchdog(rig, 1e-3, True)
    assert w.check(frame(0, time=1.0), 0) is None
    assert "did not advance" in w.check(frame(1, time=1.0), 1)


def test_frozen_readings_trip_after_the_configured_run(rig):
    w = Watchdog(rig.replace(safety={"frozen_frames": 3}), 1e-3, True)
    results = [w.check(frame(k), k) for k in range(5)]
    assert results[:2] == [None, None]
    assert "identical readings over 3 samples in a row (sequences 0 to 2)" in results[2]  # the third trips
    off = Watchdog(rig, 1e-3, True)  # the built-in rig has the check off
    assert all(off.check(frame(k), k) is None for k in range(50))


def test_frozen_readings_are_counted_in_samples_so_skips_do_not_delay_the_trip(rig):
    w = Watchdog(rig.replace(safety={"frozen_frames": 10}), 1e-3, True)
    assert w.check(frame(0, angle=0.4), 0) is None  # different readings before
    assert [w.check(frame(k), k) for k in (1, 4)] == [None, None]
    assert "over 10 samples in a row (sequences 1 to 10)" in w.check(frame(10), 5)  # 3 frames, 10 samples
    fresh = Watchdog(rig.replace(safety={"frozen_frames": 10}), 1e-3, True)
    assert all(fresh.check(frame(k, angle=0.5 + 1e-3 * (k % 2)), k) is None for k in range(30))  # noise: never frozen


@given(p1=st.floats(allow_nan=False), p2=st.floats(allow_nan=False), v=st.floats(allow_nan=False))
def test_commands_never_exceed_the_limits(rig, p1, p2, v):
    lim = CommandLimiter(rig)
    s = rig.safety
    if not all(math.isfinite(x) for x in (p1, p2, v)):
        with pytest.raises(ValueError, match="non-finite"):
            lim.limit(p1, p2, v)
        return
    c = lim.limit(p1, p2, v)
    assert s.min_pressure_command <= c.p_flexor <= s.max_pressure_command
    assert s.min_pressure_command <= c.p_extensor <= s.max_pressure_command
    assert 0.0 <= c.brake <= s.max_brake_command


def test_safe_command_holds_the_last_pressures_with_the_brake_on(rig):
    lim = CommandLimiter(rig)
    assert lim.safe_command((1.0, 2.0)).p_flexor == 1.0  # nothing issued yet: the initial pressures
    lim.issued(lim.limit(2e5, 7e4, 1.0))
    safe = lim.safe_command((1.0, 2.0))
    assert (safe.p_flexor, safe.p_extensor, safe.brake, safe.safe) == (2e5, 7e4, rig.brake.max_voltage, True)
    vent = CommandLimiter(rig.replace(safety={"safe_valves": "vent"})).safe_command((1.0, 2.0))
    assert (vent.p_flexor, vent.p_extensor) == (0.0, 0.0)


def test_safety_section_validation(rig):
    with pytest.raises(ParameterError, match=r"safety.frame_timeout = -1 s is outside the allowed range"):
        rig.replace(safety={"frame_timeout": -1})
    with pytest.raises(ParameterError, match="safety.min_pressure_command"):
        rig.replace(safety={"min_pressure_command": 3e5, "max_pressure_command": 2e5})
    with pytest.raises(ParameterError, match="safety.safe_brake_command"):
        rig.replace(safety={"safe_brake_command": 5.0, "max_brake_command": 4.0})
    with pytest.raises(ParameterError, match="brake.max_voltage"):
        CommandLimiter(rig.replace(safety={"max_brake_command": 10.0}))
