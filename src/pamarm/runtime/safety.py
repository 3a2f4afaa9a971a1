"""Safety of the real-time loop: sensor-frame checks, command limits and the safe state.

All limits come from the rig file's ``[safety]`` section (:class:`pamarm.params.SafetyParams`).
"""

from __future__ import annotations

import math

from pamarm.params import Rig
from pamarm.units import RAD_PER_DEG
from pamarm.runtime.interface import Command, SensorFrame

CHANNELS = ("angle", "force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor")


class Watchdog:
    """Checks every sensor frame; :meth:`check` returns None or the reason to enter the safe state."""

    def __init__(self, rig: Rig, sample_period: float, use_rig_velocity: bool):
        s, a = rig.safety, rig.arm
        self.period = sample_period
        self.use_rig_velocity = use_rig_velocity
        self.angle_lo = a.angle_min - s.angle_margin
        self.angle_hi = a.angle_max + s.angle_margin
        self.force_max = s.max_force_reading
        self.p_lo, self.p_hi = s.min_pressure_reading, s.max_pressure_reading
        self.frozen_frames = s.frozen_frames
        self._last_analog = None
        self._same = 0
        self._last_time = None

    def check(self, frame: SensorFrame, expected_seq: int) -> str | None:
        if frame.seq != expected_seq:
            if frame.seq < expected_seq:
                return f"stale sensor frame: sequence {frame.seq} again, expected {expected_seq}"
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
            if values == self._last_analog:
                self._same += 1
                if self._same + 1 >= self.frozen_frames:  # _same counts repeats: N frames = N - 1 repeats
                    return f"frozen sensor values: identical readings in {self._same + 1} frames in a row (sequence {frame.seq})"
            else:
                self._same = 0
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
