"""Backends speaking the pamarm rig protocol: the simulated rig over UDP and a serial rig.

``open_backend("sim" | "serial:PORT[@BAUD]" | "nidaqmx:MAP.toml" | "labjack:MAP.toml", rig)``
returns a :class:`~pamarm.runtime.interface.RigBackend`.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import select
import socket
import time

from pamarm.params import ParameterError, Rig
from pamarm.runtime import protocol as P
from pamarm.runtime.interface import Command, FrameError, RigBackend, RigError, SensorFrame, TransportError

DEFAULT_BAUD = 921600
HANDSHAKE_TIMEOUT = 5.0  # s to wait for the rig's HELLO_ACK (resending HELLO every 0.2 s)


class FramedBackend(RigBackend):
    """Protocol logic shared by every framed transport; subclasses give ``_send`` and ``_recv``."""

    def __init__(self):
        self.parser = P.FrameParser()
        self.queue: collections.deque = collections.deque()
        self.period = 0.0
        self._last_raw_us = None
        self._time_us = 0

    # transport primitives -----------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        raise NotImplementedError

    def _recv(self, timeout: float) -> bytes:
        """Bytes available within ``timeout`` seconds (b"" if none); raises TransportError."""
        raise NotImplementedError

    def _pump(self, deadline: float) -> None:
        # bounded by the deadline even while bytes keep arriving (line noise, a babbling rig): the
        # watchdog must get its chance to trip
        while not self.queue:
            wait = deadline - time.monotonic()
            data = self._recv(max(0.0, wait))
            if data:
                self.queue.extend(self.parser.feed(data))
            if wait <= 0.0 or (not self.queue and time.monotonic() >= deadline):
                return

    def _next(self, deadline: float) -> P.Message | None:
        self._pump(deadline)
        return self.queue.popleft() if self.queue else None

    # interface -----------------------------------------------------------------------------------
    def open(self, sample_period: float, command_timeout: float) -> None:
        self.period = sample_period
        end = time.monotonic() + HANDSHAKE_TIMEOUT
        while time.monotonic() < end:
            self._send(P.hello(0, sample_period, command_timeout))
            resend = min(end, time.monotonic() + 0.2)
            while True:
                m = self._next(resend)
                if m is None:
                    break
                if not m.crc_ok:
                    continue
                if m.type == P.ERROR:
                    raise RigError(f"{self.name}: the rig refused the connection: {m.payload[1:].decode(errors='replace')}")
                if m.type == P.HELLO_ACK:
                    version, period_us, flags = P.HELLO_ACK_PAYLOAD.unpack(m.payload)
                    if version != P.PROTOCOL_VERSION or m.version != P.PROTOCOL_VERSION:
                        raise RigError(f"{self.name}: the rig speaks protocol version {version}; "
                                       f"pamarm speaks version {P.PROTOCOL_VERSION}")
                    if period_us != round(sample_period * 1e6):
                        raise RigError(f"{self.name}: the rig samples every {period_us} us; the loop needs "
                                       f"{round(sample_period * 1e6)} us (--rate must match the rig)")
                    self.provides_velocity = bool(flags & P.ACK_VELOCITY)
                    if flags & P.ACK_LOCKSTEP:  # the rig's clock waits for ours: the grid follows it at once
                        self.clock_follow = 1.0
                    # an ERROR may follow an ACK (the rig states its objection after identifying itself)
                    m2 = self._next(time.monotonic() + 0.02)
                    if m2 is not None and m2.type == P.ERROR:
                        raise RigError(f"{self.name}: the rig refused the connection: "
                                       f"{m2.payload[1:].decode(errors='replace')}")
                    if m2 is not None:
                        self.queue.appendleft(m2)
                    return
        raise RigError(f"{self.name}: no answer to HELLO within {HANDSHAKE_TIMEOUT:g} s (is the rig running and "
                       f"speaking pamarm protocol version {P.PROTOCOL_VERSION}?)")

    def start(self) -> None:
        self.queue.clear()
        self._last_raw_us = None
        self._time_us = 0
        self._send(P.encode(P.START, 0))

    def read(self, deadline: float) -> SensorFrame | None:
        while True:
            m = self._next(deadline)
            if m is None:
                return None
            if not m.crc_ok:
                raise FrameError(f"corrupted frame: CRC mismatch ({P.TYPE_NAMES.get(m.type, hex(m.type))} seq {m.seq})")
            if m.type == P.ERROR:
                raise FrameError(f"the rig reported error {m.payload[:1].hex()}: {m.payload[1:].decode(errors='replace')}")
            if m.type != P.SENSOR:
                if time.monotonic() >= deadline:
                    return None  # a stream of other frames must not hold the loop past its deadline
                continue
            if m.version != P.PROTOCOL_VERSION:
                raise FrameError(f"malformed frame: protocol version {m.version}, expected {P.PROTOCOL_VERSION}")
            try:
                raw_us, values = P.decode_sensor(m.payload)
            except ValueError as exc:
                raise FrameError(f"malformed frame: {exc}") from None
            if self._last_raw_us is not None:
                self._time_us += (raw_us - self._last_raw_us) & 0xFFFFFFFF  # unwrap the 32-bit clock
            else:
                self._time_us = raw_us
            self._last_raw_us = raw_us
            return SensorFrame(m.seq, self._time_us * 1e-6, values[0], values[1], values[2], values[3], values[4],
                               values[5], time.monotonic())

    def write(self, seq: int, command: Command) -> None:
        self._send(P.command(seq, command.p_flexor, command.p_extensor, command.brake, command.safe))

    def safe_state(self, command: Command) -> None:
        try:
            self._send(P.command(0xFFFFFFFF, command.p_flexor, command.p_extensor, command.brake, True))
        except Exception:  # the link may be gone; the rig's own command timeout takes over
            pass

    def close(self) -> None:
        try:
            self._send(P.encode(P.STOP, 0))
        except Exception:
            pass


class SimBackend(FramedBackend):
    """The pamarm plant in a separate process, stepped in real time, over UDP on 127.0.0.1."""

    name = "sim"

    def __init__(self, rig: Rig, *, fault=None, pre_step: float = 0.0, lockstep: bool = False):
        super().__init__()
        self.lockstep = lockstep
        self.name = "sim:lockstep" if lockstep else "sim"
        self.clock_follow = 1.0 if lockstep else 1e-3
        self.rig = rig
        self.fault = fault
        self.pre_step = pre_step
        self.process = None
        self.sock = None

    def open(self, sample_period: float, command_timeout: float) -> None:
        from pamarm.runtime.plant import prepare, serve_udp

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        rig_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rig_sock.bind(("127.0.0.1", 0))
        self.peer = rig_sock.getsockname()
        methods = multiprocessing.get_all_start_methods()
        if "fork" not in methods:
            raise RigError("the sim backend needs a POSIX system (fork)")
        ctx = multiprocessing.get_context("fork")
        rig = self.rig.replace(controller={"sample_period": sample_period})
        prepare(rig)  # compile the rig's stepping here: the forked rig answers HELLO at once
        self.process = ctx.Process(target=serve_udp, name="pamarm-sim-rig", daemon=True,
                                   args=(rig, rig_sock, self.sock.getsockname()[1], self.fault, self.pre_step,
                                         self.lockstep))
        self.process.start()
        rig_sock.close()
        super().open(sample_period, command_timeout)

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError as exc:
            raise TransportError(f"lost transport: UDP send failed ({exc.strerror})") from None

    def _recv(self, timeout: float) -> bytes:
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return b""
        try:
            return self.sock.recv(4096)
        except ConnectionRefusedError:
            raise TransportError(f"lost transport: {self.health() or 'the simulated rig refuses datagrams'}") from None
        except OSError as exc:
            raise TransportError(f"lost transport: UDP receive failed ({exc.strerror})") from None

    def health(self) -> str | None:
        if self.process is not None and not self.process.is_alive():
            code = self.process.exitcode
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit status {code}"
            return f"lost transport: the simulated rig process died ({how})"
        return None

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None

    def close(self) -> None:
        if self.sock is not None:
            super().close()
        if self.process is not None:
            self.process.join(timeout=1.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join(timeout=1.0)
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class SerialBackend(FramedBackend):
    """A microcontroller (or ``pamarm rig-emulator``) on a serial port, via pyserial."""

    def __init__(self, port: str, baud: int = DEFAULT_BAUD):
        super().__init__()
        self.port = port
        self.baud = baud
        self.name = f"serial:{port}@{baud}"
        self.ser = None

    def open(self, sample_period: float, command_timeout: float) -> None:
        import serial

        rate = 1.0 / sample_period
        if rate > P.max_rate(self.baud):
            raise ParameterError(
                f"--backend {self.name}: {self.baud} baud carries at most {P.max_rate(self.baud):.0f} samples/s "
                f"({P.SENSOR_FRAME_SIZE}-byte frames, 8N1); --rate {rate:g} needs at least "
                f"{rate * 10 * P.SENSOR_FRAME_SIZE:.0f} baud"
            )
        try:
            self.ser = serial.Serial(self.port, self.baud, timeout=0, write_timeout=0.1)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RigError(f"--backend {self.name}: cannot open the port ({exc})") from None
        self.ser.reset_input_buffer()
        super().open(sample_period, command_timeout)

    def _send(self, data: bytes) -> None:
        import serial

        try:
            self.ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise TransportError(f"lost transport: serial write failed ({exc})") from None

    def _recv(self, timeout: float) -> bytes:
        import serial

        try:
            r, _, _ = select.select([self.ser.fileno()], [], [], timeout)
            if not r:
                return b""
            data = os.read(self.ser.fileno(), 4096)
        except (serial.SerialException, OSError) as exc:
            raise TransportError(f"lost transport: serial port {self.port} failed ({exc})") from None
        if not data:
            raise TransportError(f"lost transport: serial port {self.port} closed (the rig disconnected)")
        return data

    def close(self) -> None:
        if self.ser is not None:
            super().close()
            try:
                self.ser.flush()
                self.ser.close()
            except Exception:
                pass
            self.ser = None


def parse_serial_spec(spec: str) -> tuple[str, int]:
    body = spec[len("serial:"):]
    port, sep, baud_text = body.rpartition("@") if "@" in body else (body, "", "")
    if not port:
        raise ParameterError(f"--backend {spec}: expected serial:PORT[@BAUD], e.g. serial:/dev/ttyACM0@921600")
    if not sep:
        return port, DEFAULT_BAUD
    try:
        baud = int(baud_text)
    except ValueError:
        raise ParameterError(f"--backend {spec}: BAUD must be a whole number of bits per second, got {baud_text!r}") from None
    if not 1200 <= baud <= 20_000_000:
        raise ParameterError(f"--backend {spec}: BAUD = {baud} is outside the allowed range [1200, 20000000]")
    return port, baud


BACKEND_FORMS = "sim, sim:lockstep, serial:PORT[@BAUD], nidaqmx:MAP.toml, labjack:MAP.toml"


def open_backend(spec: str, rig: Rig, *, fault=None, pre_step: float = 0.0) -> RigBackend:
    """A backend from its command-line form (not yet opened)."""
    if spec in ("sim", "sim:lockstep"):
        return SimBackend(rig, fault=fault, pre_step=pre_step, lockstep=spec == "sim:lockstep")
    if fault is not None:
        raise ParameterError(f"--fault is injected by the simulated rig: use it with --backend sim or with "
                             f"pamarm rig-emulator, not with --backend {spec}")
    if spec.startswith("serial:"):
        return SerialBackend(*parse_serial_spec(spec))
    if spec.startswith("nidaqmx:") or spec.startswith("labjack:"):
        from pamarm.runtime.daq import open_daq_backend

        return open_daq_backend(spec, rig)
    raise ParameterError(f"--backend {spec}: unknown backend; expected one of {BACKEND_FORMS}")
