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

from pamarm._interrupt import StopsDeferred
from pamarm.params import ParameterError, Rig
from pamarm.runtime import protocol as P
from pamarm.runtime.interface import Command, FrameError, RigBackend, RigError, SensorFrame, TransportError
from pamarm.runtime.text import untrusted

DEFAULT_BAUD = 921600
HANDSHAKE_TIMEOUT = 5.0  # s to wait for the rig's HELLO_ACK (a board that resets when its port opens boots in 1-3 s)
HELLO_RESEND = 0.2  # s between HELLOs while no answer comes
STARTING_TIMEOUT = 60.0  # s the host waits in all for a rig that answers ERROR 6 ("starting")
ACK_ERROR_WAIT = 0.02  # s the host waits after HELLO_ACK for an ERROR stating the rig's objection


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
    def open(self, sample_period: float, command_timeout: float, notify=None) -> None:
        """The handshake: HELLO every ``HELLO_RESEND`` s until HELLO_ACK, for ``HANDSHAKE_TIMEOUT`` s
        (up to ``STARTING_TIMEOUT`` s while the rig answers ERROR 6, "starting": ``notify`` gets
        one line about it). Raises :class:`RigError` (``pamarm run`` exits with status 3)."""
        self.period = sample_period
        begin = time.monotonic()
        end = begin + HANDSHAKE_TIMEOUT
        said_starting = False
        n = 0
        while time.monotonic() < end:
            self._send(P.hello(n, sample_period, command_timeout))
            n += 1
            resend = min(end, time.monotonic() + HELLO_RESEND)
            while True:
                m = self._next(resend)
                if m is None:
                    break
                if not m.crc_ok:
                    continue
                if m.type == P.ERROR and m.payload[:1] == bytes([P.ERR_STARTING]):
                    # the rig is alive but not ready: wait longer, and say so once
                    end = max(end, min(begin + STARTING_TIMEOUT, time.monotonic() + HANDSHAKE_TIMEOUT))
                    if notify is not None and not said_starting:
                        notify(f"{self.name}: the rig is starting ({P.describe_error(m.payload)}); waiting up to "
                               f"{STARTING_TIMEOUT:g} s")
                        said_starting = True
                    continue
                if m.type == P.ERROR:
                    raise RigError(f"{self.name}: the rig refused the connection: {P.describe_error(m.payload)}")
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
                    m2 = self._next(time.monotonic() + ACK_ERROR_WAIT)
                    if m2 is not None and m2.type == P.ERROR and m2.crc_ok:
                        raise RigError(f"{self.name}: the rig refused the connection: {P.describe_error(m2.payload)}")
                    if m2 is not None:
                        self.queue.appendleft(m2)
                    return
        raise RigError(f"{self.name}: no answer to HELLO within {time.monotonic() - begin:.3g} s (is the rig running "
                       f"and speaking pamarm protocol version {P.PROTOCOL_VERSION}?)")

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
                raise FrameError(f"corrupted frame: CRC mismatch ({P.TYPE_NAMES.get(m.type, f'type {m.type}')} seq {m.seq})")
            if m.type == P.ERROR:
                raise FrameError(f"the rig reported {P.describe_error(m.payload)}")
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
            self._send(P.command(P.SAFE_SEQ, command.p_flexor, command.p_extensor, command.brake, True))
        except Exception:  # the link may be gone; the rig's own command timeout takes over
            pass

    def close(self) -> None:
        try:
            self._send(P.encode(P.STOP, 0))
        except Exception:
            pass


class SimBackend(FramedBackend):
    """The pamarm plant in a separate process, stepped in real time, over UDP on 127.0.0.1.

    :meth:`prepare` builds the plant in this process (compiling, or loading from numba's cache,
    its stepping functions); :meth:`open` forks the rig process, which inherits the compiled code
    and so answers the handshake at once, however cold the cache was."""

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
        self.plant = None

    def prepare(self, sample_period: float | None = None) -> None:
        from pamarm.runtime.plant import RealtimePlant

        if sample_period is not None:
            self.rig = self.rig.replace(controller={"sample_period": sample_period})
        if self.plant is None or self.plant.period != self.rig.controller.sample_period:
            self.plant = RealtimePlant(self.rig, None, fault=self.fault, float64=True, lockstep=self.lockstep)

    def open(self, sample_period: float, command_timeout: float, notify=None) -> None:
        from pamarm.runtime.plant import serve_udp

        methods = multiprocessing.get_all_start_methods()
        if "fork" not in methods:
            raise RigError("the sim backend needs a POSIX system (fork)")
        self.prepare(sample_period)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        rig_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rig_sock.bind(("127.0.0.1", 0))
        self.peer = rig_sock.getsockname()
        ctx = multiprocessing.get_context("fork")
        self.process = ctx.Process(target=serve_udp, name="pamarm-sim-rig", daemon=True,
                                   args=(self.plant, rig_sock, self.sock.getsockname()[1], self.pre_step))
        # a stop signal in the fork would reach the rig process before it ignores it (and kill
        # it), or be swallowed here by the fork's callbacks: deferred, it is raised once the fork is done
        with StopsDeferred():
            self.process.start()
        rig_sock.close()
        super().open(sample_period, command_timeout, notify)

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
        self.name = untrusted(f"serial:{port}@{baud}")  # for messages and logs; the port is opened as given
        self.ser = None

    def check(self, sample_period: float) -> None:
        """Bad input, found before anything is prepared or sent: a rate the baud rate cannot carry,
        a port path that does not exist."""
        rate = 1.0 / sample_period
        if rate > P.max_rate(self.baud):
            raise ParameterError(
                f"--backend {self.name}: {self.baud} baud carries at most {P.max_rate(self.baud):.0f} samples/s "
                f"({P.SENSOR_FRAME_SIZE}-byte frames, 8N1); --rate {rate:g} needs at least "
                f"{rate * 10 * P.SENSOR_FRAME_SIZE:.0f} baud"
            )
        if "://" not in self.port and not os.path.exists(self.port):  # a path, not one of pyserial's URLs
            raise ParameterError(f"--backend {self.name}: no such port")

    def open(self, sample_period: float, command_timeout: float, notify=None) -> None:
        import serial

        self.check(sample_period)
        try:
            self.ser = serial.Serial(self.port, self.baud, timeout=0, write_timeout=0.1)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RigError(f"--backend {untrusted(self.name)}: cannot open the port ({untrusted(str(exc))})") from None
        self.ser.reset_input_buffer()
        super().open(sample_period, command_timeout, notify)

    def _send(self, data: bytes) -> None:
        import serial

        try:
            self.ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise TransportError(f"lost transport: serial write failed ({untrusted(str(exc))})") from None

    def _recv(self, timeout: float) -> bytes:
        import serial

        try:
            r, _, _ = select.select([self.ser.fileno()], [], [], timeout)
            if not r:
                return b""
            data = os.read(self.ser.fileno(), 4096)
        except (serial.SerialException, OSError) as exc:
            raise TransportError(f"lost transport: serial port {untrusted(self.port)} failed ({untrusted(str(exc))})") from None
        if not data:
            raise TransportError(f"lost transport: serial port {untrusted(self.port)} closed (the rig disconnected)")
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
        raise ParameterError(f"--backend {untrusted(spec)}: expected serial:PORT[@BAUD], e.g. serial:/dev/ttyACM0@921600")
    if not sep:
        return port, DEFAULT_BAUD
    try:
        if not (baud_text.isascii() and baud_text.isdigit()):  # no "1_0", no full-width digits
            raise ValueError(baud_text)
        baud = int(baud_text)
    except ValueError:
        raise ParameterError(f"--backend {untrusted(spec)}: BAUD must be a whole number of bits per second, "
                             f"got {untrusted(repr(baud_text))}") from None
    if not 1200 <= baud <= 20_000_000:
        raise ParameterError(f"--backend {untrusted(spec)}: BAUD = {baud} is outside the allowed range [1200, 20000000]")
    return port, baud


BACKEND_FORMS = "sim, sim:lockstep, serial:PORT[@BAUD], nidaqmx:MAP.toml, labjack:MAP.toml"


def open_backend(spec: str, rig: Rig, *, fault=None, pre_step: float = 0.0) -> RigBackend:
    """A backend from its command-line form (not yet opened)."""
    if spec in ("sim", "sim:lockstep"):
        return SimBackend(rig, fault=fault, pre_step=pre_step, lockstep=spec == "sim:lockstep")
    if fault is not None:
        raise ParameterError(f"--fault is injected by the simulated rig: use it with --backend sim or with "
                             f"pamarm rig-emulator, not with --backend {untrusted(spec)}")
    if spec.startswith("serial:"):
        backend = SerialBackend(*parse_serial_spec(spec))
        backend.check(rig.controller.sample_period)
        return backend
    if spec.startswith("nidaqmx:") or spec.startswith("labjack:"):
        from pamarm.runtime.daq import open_daq_backend

        return open_daq_backend(spec, rig)
    raise ParameterError(f"--backend {untrusted(spec)}: unknown backend; expected one of {BACKEND_FORMS}")
