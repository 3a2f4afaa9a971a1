"""Thin DAQ adapters: NI-DAQmx (``nidaqmx``) and LabJack (``labjack-ljm``), imported lazily.

UNTESTED WITHOUT HARDWARE. These adapters are written against the libraries' documented APIs but
have never run against a card: the tests only cover the channel map and the missing-library
message. Check every channel, scale and sign on the bench (brake off, valves vented) before
closing the loop.

A DAQ card has no clock of its own here: the adapter samples on demand at the host's absolute
deadlines (software timing), so the frame's time is the host's monotonic clock and the loop's
jitter includes the driver's call time. It gives no velocity: use ``sensors.velocity = difference``.

Channel map (TOML, one file per installation, named on the command line as
``--backend nidaqmx:MAP.toml`` or ``labjack:MAP.toml``; kept out of the rig file because it
describes wiring, not the rig's physics)::

    [channels]                # physical channel names of the driver
    encoder = "Dev1/ctr0"     # quadrature counter (LabJack: the DIO_EF index's register, e.g. "DIO0_EF_READ_A_F")
    force_flexor = "Dev1/ai0"
    force_extensor = "Dev1/ai1"
    pressure_flexor = "Dev1/ai2"
    pressure_extensor = "Dev1/ai3"
    valve_flexor = "Dev1/ao0"
    valve_extensor = "Dev1/ao1"
    brake = "Dev1/ao2"

    [scale]                   # SI = gain * volts + offset for inputs; volts = (SI - offset) / gain for outputs
    force_flexor = [100.0, 0.0]          # N per V, N
    force_extensor = [100.0, 0.0]
    pressure_flexor = [100000.0, 0.0]    # Pa per V, Pa
    pressure_extensor = [100000.0, 0.0]
    valve_flexor = [100000.0, 0.0]       # Pa per V, Pa
    valve_extensor = [100000.0, 0.0]
    brake = [1.0, 0.0]                   # V per V (the brake command is already in volts)

    [encoder]
    counts_per_rev = 4096     # after quadrature decoding
    zero_angle = 0.0          # rad at count 0 (the arm hanging)
"""

from __future__ import annotations

import math
import time
import tomllib
from pathlib import Path

from pamarm.params import PamarmError, ParameterError, Rig
from pamarm.runtime.interface import Command, RigBackend, RigError, SensorFrame, TransportError

INPUTS = ("force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor")
OUTPUTS = ("valve_flexor", "valve_extensor", "brake")
CHANNELS = ("encoder", *INPUTS, *OUTPUTS)


def load_channel_map(path: str | Path) -> dict:
    """Read and check a channel map strictly (unknown or missing keys are errors)."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParameterError(f"channel map {p}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"channel map {p}: cannot be read as TOML ({exc})") from None
    known = {"channels": CHANNELS, "scale": (*INPUTS, *OUTPUTS), "encoder": ("counts_per_rev", "zero_angle")}
    for section in known:
        if not isinstance(data.get(section), dict):
            raise ParameterError(f"channel map {p}: missing table [{section}]")
    for section, table in data.items():
        if section not in known:
            raise ParameterError(f"channel map {p}: unknown table [{section}]; known: {', '.join(known)}")
        for key in table:
            if key not in known[section]:
                raise ParameterError(f"channel map {p}: unknown key {section}.{key}; known: {', '.join(known[section])}")
        for key in known[section]:
            if key not in table:
                raise ParameterError(f"channel map {p}: missing key {section}.{key}")
    for key, value in data["channels"].items():
        if not isinstance(value, str) or not value:
            raise ParameterError(f"channel map {p}: channels.{key} = {value!r}: expected a channel name")
    for key, value in data["scale"].items():
        if (not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, (int, float)) for v in value)
                or not all(math.isfinite(v) for v in value) or value[0] == 0):
            raise ParameterError(f"channel map {p}: scale.{key} = {value!r}: expected [gain, offset], gain non-zero")
    cpr = data["encoder"]["counts_per_rev"]
    if not isinstance(cpr, int) or cpr <= 0:
        raise ParameterError(f"channel map {p}: encoder.counts_per_rev = {cpr!r}: expected a positive integer")
    return data


class DaqBackend(RigBackend):
    """Software-timed sampling of a DAQ card through a driver object with ``read_inputs()`` (volts
    of INPUTS), ``read_counter()`` (encoder counts) and ``write_outputs(volts)``."""

    safe_on_stop = False  # the card holds its last outputs: the loop must leave it safe

    provides_velocity = False

    def __init__(self, name: str, channel_map: dict):
        self.name = name
        self.map = channel_map
        self.driver = None
        self.period = 0.0
        self.start_time = 0.0
        self.seq = 0

    def _connect(self):
        raise NotImplementedError

    def open(self, sample_period: float, command_timeout: float, notify=None) -> None:
        self.period = sample_period
        self.driver = self._connect()

    def start(self) -> None:
        self.seq = 0
        self.start_time = time.monotonic() + self.period

    def read(self, deadline: float) -> SensorFrame | None:
        from pamarm.runtime.plant import sleep_until

        due = self.start_time + self.seq * self.period
        if due > deadline:
            return None
        behind = int((time.monotonic() - due) / self.period)
        if behind > 0:  # the host fell behind: sample now, under the current sample's number (skip, never burst)
            self.seq += behind
            due += behind * self.period
        sleep_until(due)
        try:
            volts = self.driver.read_inputs()
            counts = self.driver.read_counter()
        except Exception as exc:
            raise TransportError(f"lost transport: {self.name} read failed ({exc})") from None
        sc, enc = self.map["scale"], self.map["encoder"]
        values = [sc[n][0] * v + sc[n][1] for n, v in zip(INPUTS, volts)]
        angle = enc["zero_angle"] + 2.0 * math.pi * counts / enc["counts_per_rev"]
        now = time.monotonic()
        frame = SensorFrame(self.seq, now - self.start_time, angle, math.nan, *values, now)
        self.seq += 1
        return frame

    def _volts(self, command: Command) -> list[float]:
        sc = self.map["scale"]
        return [(v - sc[n][1]) / sc[n][0] for n, v in zip(OUTPUTS, (command.p_flexor, command.p_extensor, command.brake))]

    def write(self, seq: int, command: Command) -> None:
        try:
            self.driver.write_outputs(self._volts(command))
        except Exception as exc:
            raise TransportError(f"lost transport: {self.name} write failed ({exc})") from None

    def safe_state(self, command: Command) -> None:
        try:
            self.driver.write_outputs(self._volts(command))
        except Exception:
            pass

    def close(self) -> None:
        if self.driver is not None:
            try:
                self.driver.close()
            except Exception:
                pass
            self.driver = None


class _NidaqmxDriver:
    def __init__(self, nidaqmx, ch):
        from nidaqmx.constants import AngleUnits

        self.ai = nidaqmx.Task()
        for n in INPUTS:
            self.ai.ai_channels.add_ai_voltage_chan(ch[n])
        self.ci = nidaqmx.Task()
        self.ci.ci_channels.add_ci_ang_encoder_chan(ch["encoder"], units=AngleUnits.TICKS)  # counts, scaled here
        self.ao = nidaqmx.Task()
        for n in OUTPUTS:
            self.ao.ao_channels.add_ao_voltage_chan(ch[n])
        for t in (self.ai, self.ci, self.ao):
            t.start()

    def read_inputs(self):
        return [float(v) for v in self.ai.read()]

    def read_counter(self):
        return float(self.ci.read())

    def write_outputs(self, volts):
        self.ao.write([float(v) for v in volts])

    def close(self):
        for t in (self.ai, self.ci, self.ao):
            t.close()


class NidaqmxBackend(DaqBackend):
    def _connect(self):
        try:
            import nidaqmx
        except ImportError:
            raise RigError(f"--backend {self.name}: the NI-DAQmx adapter needs the nidaqmx package: "
                           f"pip install 'pamarm[nidaqmx]' (and NI's driver)") from None
        try:
            return _NidaqmxDriver(nidaqmx, self.map["channels"])
        except Exception as exc:
            raise RigError(f"--backend {self.name}: cannot set up the channels ({exc})") from None


class _LjmDriver:
    def __init__(self, ljm, ch):
        self.ljm = ljm
        self.handle = ljm.openS("ANY", "ANY", "ANY")
        self.inputs = [ch[n] for n in INPUTS]
        self.counter = ch["encoder"]
        self.outputs = [ch[n] for n in OUTPUTS]

    def read_inputs(self):
        return [float(v) for v in self.ljm.eReadNames(self.handle, len(self.inputs), self.inputs)]

    def read_counter(self):
        return float(self.ljm.eReadName(self.handle, self.counter))

    def write_outputs(self, volts):
        self.ljm.eWriteNames(self.handle, len(self.outputs), self.outputs, [float(v) for v in volts])

    def close(self):
        self.ljm.close(self.handle)


class LabjackBackend(DaqBackend):
    def _connect(self):
        try:
            from labjack import ljm
        except ImportError:
            raise RigError(f"--backend {self.name}: the LabJack adapter needs the labjack-ljm package: "
                           f"pip install 'pamarm[labjack]' (and LabJack's LJM library)") from None
        try:
            return _LjmDriver(ljm, self.map["channels"])
        except Exception as exc:
            raise RigError(f"--backend {self.name}: cannot open the LabJack ({exc})") from None


def open_daq_backend(spec: str, rig: Rig) -> RigBackend:
    kind, _, path = spec.partition(":")
    if not path:
        raise ParameterError(f"--backend {spec}: expected {kind}:MAP.toml (a channel map file)")
    channel_map = load_channel_map(path)
    cls = NidaqmxBackend if kind == "nidaqmx" else LabjackBackend
    return cls(spec, channel_map)


__all__ = ["DaqBackend", "NidaqmxBackend", "LabjackBackend", "load_channel_map", "open_daq_backend", "PamarmError"]
