"""Watchdog checks, command limits, the safe state and the [safety] section."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pamarm.params import ParameterError
from pamarm.units import RAD_PER_DEG
from pamarm.runtime.interface import SensorFrame
from pamarm.runtime.safety import CommandLimiter, Watchdog


def frame(seq, **kw):
    values = dict(time=seq * 1e-3, angle=0.5, velocity=0.0, force_flexor=100.0, force_extensor=90.0,
                  pressure_flexor=2e5, pressure_extensor=1e5, received=0.0)
    values.update(kw)
    return SensorFrame(seq=seq, **values)


def test_a_good_frame_passes(rig):
    assert Watchdog(rig, 1e-3, True).check(frame(0), 0) is None


@pytest.mark.parametrize("kw,seq,expected,needle", [
    ({}, 3, 4, "stale sensor frame: sequence 3 again"),
    ({}, 6, 4, "missing sensor frame"),
    ({"angle": math.nan}, 0, 0, "non-finite sensor value: angle"),
    ({"pressure_extensor": math.inf}, 0, 0, "non-finite sensor value: pressure_extensor"),
    ({"velocity": math.nan}, 0, 0, "non-finite sensor value: velocity"),
    ({"angle": 130 * RAD_PER_DEG}, 0, 0, "sensor out of range: angle"),
    ({"force_flexor": -5000.0}, 0, 0, "sensor out of range: force_flexor"),
    ({"pressure_flexor": 9e5}, 0, 0, "sensor out of range: pressure_flexor"),
])
def test_bad_frames_trip_with_their_reason(rig, kw, seq, expected, needle):
    assert needle in Watchdog(rig, 1e-3, True).check(frame(seq, **kw), expected)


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
    assert "identical readings in 3 frames in a row" in results[2]  # the third identical frame trips
    off = Watchdog(rig, 1e-3, True)  # the built-in rig has the check off
    assert all(off.check(frame(k), k) is None for k in range(50))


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
