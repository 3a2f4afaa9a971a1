"""Safety of the real-time loop: the hazard budget, sensor-frame checks, command limits and the safe state.

All limits come from the rig file's ``[safety]`` section (:class:`pamarm.params.SafetyParams`); its
timing defaults come from :func:`hazard_budget`, derived in the rig's README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pamarm.params import Rig
from pamarm.units import RAD_PER_DEG
from pamarm.runtime.interface import Command, SensorFrame

CHANNELS = ("angle", "force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor")

#: time for a first-order lag to reach 95 % of a step: 3 time constants
SETTLED_LAGS = 3.0


@dataclass(frozen=True)
class HazardBudget:
    """How long the rig may go without a fresh sensor frame or a fresh command before anything
    unsafe can happen (the derivation is in the rig's README, "Hazard budget").

    A fault that begins while the rig is unsupervised can at most set the arm swinging: in a
    quarter of its natural period the arm turns its stored (elastic and gravitational) energy into
    speed. The safe state must therefore be fully in force within a quarter period of the fault's
    onset: the budget is ``quarter_period - reaction``, where the reaction is the slower of the
    brake reaching 95 % of its torque (three coil lags) and the valves reaching their safe state
    (nothing to do when they hold; the dead time plus three lags when they vent)."""

    natural_period: float  # s, 2 pi sqrt(I / (S_d + gravity's stiffness at the target))
    brake_reaction: float  # s, 3 tau_c
    valve_reaction: float  # s, 0 (hold) or L_v + 3 tau_v (vent)
    budget: float  # s, natural_period / 4 - max(brake_reaction, valve_reaction)

    @property
    def quarter_period(self) -> float:
        return self.natural_period / 4.0


def hazard_budget(rig: Rig) -> HazardBudget:
    """The hazard budget of ``rig`` at its task (see :class:`HazardBudget`)."""
    stiffness = rig.task.stiffness + rig.gravity_moment * math.cos(rig.task.target)
    period = 2.0 * math.pi * math.sqrt(rig.inertia / stiffness) if stiffness > 0 else math.inf
    brake = SETTLED_LAGS * rig.brake.coil_time_constant
    p = rig.pneumatics
    valves = 0.0 if rig.safety.safe_valves == "hold" else p.valve_dead_time + SETTLED_LAGS * p.valve_time_constant
    return HazardBudget(period, brake, valves, period / 4.0 - max(brake, valves))


def budget_warnings(rig: Rig, sample_period: float) -> list[str]:
    """What in the ``[safety]`` section lets the safe state come later than the hazard budget
    allows (one line each; the run goes on, the user decides)."""
    b = hazard_budget(rig)
    s = rig.safety
    out = []
    checks = (
        ("safety.command_timeout", s.command_timeout + sample_period, f"{s.command_timeout * 1e3:g} ms"),
        (f"safety.{'strict_' if s.profile == 'strict' else ''}frame_timeout", s.watchdog_timeout + sample_period,
         f"{s.watchdog_timeout * 1e3:g} ms"),
        (f"safety.{'strict_' if s.profile == 'strict' else ''}max_deadline_misses", s.watchdog_misses * sample_period,
         f"{s.watchdog_misses} samples = {s.watchdog_misses * sample_period * 1e3:g} ms"),
    )
    if s.frozen_frames:
        checks += (("safety.frozen_frames", s.frozen_frames * sample_period,
                    f"{s.frozen_frames} samples = {s.frozen_frames * sample_period * 1e3:g} ms"),)
    for key, reaction, shown in checks:
        if reaction > b.budget + 1e-12:
            out.append(f"{key} = {shown} lets the safe state come later than this rig's hazard budget of "
                       f"{b.budget * 1e3:.1f} ms (a quarter of the arm's {b.natural_period * 1e3:.0f} ms period minus "
                       f"{max(b.brake_reaction, b.valve_reaction) * 1e3:.0f} ms for the safe state to act)")
    return out


class Watchdog:
    """Checks every sensor frame; :meth:`check` returns None or the reason to enter the safe state."""

    def __init__(self, rig: Rig, sample_period: float, use_rig_velocity: bool, allow_skips: bool | None = None):
        s, a = rig.safety, rig.arm
        self.period = sample_period
        self.use_rig_velocity = use_rig_velocity
        # the budget profile survives skipped sequence numbers (a rig that fell behind its clock, or
        # frames the loop skipped after a stall of its own); the strict profile trips on them
        self.allow_skips = s.profile == "budget" if allow_skips is None else allow_skips
        self.angle_lo = a.angle_min - s.angle_margin
        self.angle_hi = a.angle_max + s.angle_margin
        self.force_max = s.max_force_reading
        self.p_lo, self.p_hi = s.min_pressure_reading, s.max_pressure_reading
        self.frozen_frames = s.frozen_frames
        self._last_analog = None
        self._same_since = 0  # sequence number of the first frame of the current run of identical readings
        self._last_time = None

    def check(self, frame: SensorFrame, expected_seq: int) -> str | None:
        """None if ``frame`` may be used as the next frame (sequence ``expected_seq`` or, in the
        budget profile, a later one), else the reason to enter the safe state."""
        if frame.seq != expected_seq:
            if frame.seq < expected_seq:
                return f"stale sensor frame: sequence {frame.seq} again, expected {expected_seq}"
            if not self.allow_skips:
                return f"missing sensor frame: sequence {frame.seq} arrived, expected {expected_seq}"
        if self._last_time is not None and frame.time <= self._last_time:
            return f"stale sensor frame: rig time {frame.time:.6f} s did not advance (sequence {frame.seq})"
        self._last_time = frame.time
        values = frame.analog()
        for name, v in zip(CHANNELS, values):
            if not math.isfinite(v):
                return f"non-finite sensor value: {name} = {v} (sequence {frame.seq})"
        if self.use_rig_velocity and not math.isfinite(frame.velocity):
            return f"non-finite sensor value: velocity = {frame.velocity} (sequence {frame.seq})"
        if not self.angle_lo <= frame.angle <= self.angle_hi:
            return (f"sensor out of range: angle = {frame.angle / RAD_PER_DEG:.3f} deg outside "
                    f"[{self.angle_lo / RAD_PER_DEG:.3f}, {self.angle_hi / RAD_PER_DEG:.3f}] deg (sequence {frame.seq})")
        for name, v in (("force_flexor", frame.force_flexor), ("force_extensor", frame.force_extensor)):
            if abs(v) > self.force_max:
                return f"sensor out of range: {name} = {v:.1f} N outside +-{self.force_max:g} N (sequence {frame.seq})"
        for name, v in (("pressure_flexor", frame.pressure_flexor), ("pressure_extensor", frame.pressure_extensor)):
            if not self.p_lo <= v <= self.p_hi:
                return (f"sensor out of range: {name} = {v / 1e3:.1f} kPa outside [{self.p_lo / 1e3:g}, "
                        f"{self.p_hi / 1e3:g}] kPa (sequence {frame.seq})")
        if self.frozen_frames:
            # counted in samples (sequence numbers), not in frames received: skipped samples must not
            # stretch the time the check takes beyond frozen_frames periods
            if values != self._last_analog:
                self._same_since = frame.seq
            elif frame.seq - self._same_since + 1 >= self.frozen_frames:
                return (f"frozen sensor values: identical readings over {frame.seq - self._same_since + 1} samples "
                        f"in a row (sequences {self._same_since} to {frame.seq})")
            self._last_analog = values
        return None


class CommandLimiter:
    """Clips every command into the rig file's limits and defines the safe command."""

    def __init__(self, rig: Rig):
        s = rig.safety  # the rig guarantees max_brake_command <= brake.max_voltage
        self.p_lo, self.p_hi = s.min_pressure_command, s.max_pressure_command
        self.brake_hi = s.max_brake_command
        self.safe_valves = s.safe_valves
        self.safe_brake = s.safe_brake_command
        self.last_safe = None  # the last command issued (always within the limits)

    def limit(self, p_flexor: float, p_extensor: float, brake: float) -> Command:
        """The command clipped into the limits; a non-finite value raises ValueError (never sent)."""
        for name, v in (("flexor pressure", p_flexor), ("extensor pressure", p_extensor), ("brake voltage", brake)):
            if not math.isfinite(v):
                raise ValueError(f"the controller produced a non-finite {name} command ({v})")
        cmd = Command(min(max(p_flexor, self.p_lo), self.p_hi), min(max(p_extensor, self.p_lo), self.p_hi),
                      min(max(brake, 0.0), self.brake_hi))
        return cmd

    def issued(self, cmd: Command) -> None:
        self.last_safe = cmd

    def safe_command(self, initial: tuple[float, float]) -> Command:
        """Valves hold the last safe pressures (or vent), brake at the safe voltage."""
        if self.safe_valves == "vent":  # venting is always safe: not clipped up to min_pressure_command
            return Command(0.0, 0.0, self.safe_brake, safe=True)
        if self.last_safe is not None:
            p1, p2 = self.last_safe.p_flexor, self.last_safe.p_extensor
        else:
            p1, p2 = initial
        p1 = min(max(p1, self.p_lo), self.p_hi)
        p2 = min(max(p2, self.p_lo), self.p_hi)
        return Command(p1, p2, self.safe_brake, safe=True)
