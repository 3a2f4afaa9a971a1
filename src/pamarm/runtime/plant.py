"""The simulated rig: the pamarm plant stepped in real time behind the rig protocol.

A :class:`RealtimePlant` behaves like the rig's microcontroller: on its own monotonic clock it
samples the sensors every period and sends a SENSOR frame, applies the newest COMMAND that arrived
before the next sample instant (holding the last one otherwise), and enters its own safe state if
commands stop for the handshake's command timeout. The physics are those of the simulation kernel:
the control tick of :mod:`pamarm.sim.tick` (sensors, the valve dead time as the same ring of
samples, the valve clip, the drive map) and the rig's fixed-step scheme
(:func:`pamarm.sim.schemes.advance`), so a run whose commands all arrive in time reproduces
``pamarm simulate`` sample for sample.

With ``lockstep`` the rig waits for each command before it steps (its clock slips instead of the
host's commands arriving late): a run then reproduces ``pamarm simulate`` exactly whatever the
machine's load, while the loop still runs, and is timed, in real time.

It serves one connection over a :class:`Link` (UDP for the ``sim`` backend, a pseudo-terminal for
``pamarm rig-emulator``). Faults can be injected for tests: see :class:`Fault`.
"""

from __future__ import annotations

import collections
import math
import os
import select
import socket
import time
from dataclasses import dataclass

from pamarm._jit import call, jit
from pamarm.params import PamarmError, Rig
from pamarm.runtime import protocol as P
from pamarm.models.sensors import noise_draws
from pamarm.sim import tick as T
from pamarm.sim.model import NO_WORK, initial_state, state_sample
from pamarm.sim.schemes import advance as advance_plant


@jit
def sense(plant, table, state, noise, noise_row):
    """The sensor frame of ``state``, as the kernel's tick measures it; the velocity is the true
    sampled rate (the rig's own estimate: the host differentiates the encoder itself when its rig
    file asks for ``sensors.velocity = "difference"``)."""
    sample = state_sample(plant, table, state)
    return T.sense(plant, state, sample, noise_draws(noise, noise_row), math.nan, 0)


@jit
def advance(scheme, plant, driver, drive_substeps, table, state, ring, slot, delay_periods, p_flexor_cmd,
            p_extensor_cmd, brake_voltage, map_voltage, map_yield, n_steps):
    """Apply one sample's commands as the kernel's tick does (dead-time ring, valve clip, drive map)
    and step the plant to the next sample by the rig's scheme, exactly as
    :func:`pamarm.sim.kernel.simulate_kernel` does within a period. Returns (state, next slot)."""
    held, slot = T.apply_commands(plant, ring, slot, delay_periods, p_flexor_cmd, p_extensor_cmd, brake_voltage,
                                  map_voltage, map_yield)
    sample = state_sample(plant, table, state)
    state, _, _ = advance_plant(scheme, plant, driver, drive_substeps, table, state, held, n_steps, sample, NO_WORK)
    return state, slot


def prepare(rig: Rig):
    """The :class:`~pamarm.sim.setup.Setup` of the simulated rig, with its compiled stepping
    compiled (or loaded from the cache) now, not at the first sample: call it before forking a rig
    process, and the process starts at once."""
    from pamarm.sim.setup import Setup

    setup = Setup(rig)
    warm = initial_state(setup.plant, *setup.p_initial)
    call(sense, setup.plant, setup.packed_table, warm, setup.noise(), 0)
    call(advance, setup.scheme, setup.plant, setup.driver, setup.drive_substeps, setup.packed_table, warm,
         setup.ring(), 0, setup.delay_periods, *setup.p_initial, 0.0, setup.map_voltage, setup.map_yield, 1)
    return setup


FAULT_KINDS = ("dropout", "nan", "frozen", "stale", "crc", "delay", "range", "exit")


@dataclass(frozen=True)
class Fault:
    """A fault the simulated rig injects from ``at`` seconds after the step command.

    dropout: stop sending frames; nan: the angle reads NaN; frozen: the analog readings stop
    changing (sequence and time still advance); stale: the same frame is sent again (sequence
    frozen); crc: one frame with a corrupted CRC; delay: frames are delayed by ``value`` seconds;
    range: the angle reads 90 deg beyond the upper end stop; exit: the rig process exits at once.
    """

    kind: str
    at: float
    value: float = 0.0

    @classmethod
    def parse(cls, text: str) -> "Fault":
        """``KIND@SECONDS[:VALUE]``, e.g. ``nan@0.2`` or ``delay@0.2:0.004``."""
        from pamarm.runtime.text import untrusted

        shown = untrusted(text, 60)
        kind, _, rest = text.partition("@")
        if kind not in FAULT_KINDS or not rest:
            raise PamarmError(f"--fault {shown}: expected KIND@SECONDS[:VALUE] with KIND one of {', '.join(FAULT_KINDS)}")
        at, _, value = rest.partition(":")
        try:
            at_s = float(at)
            value_f = float(value) if value else 0.0
        except ValueError:
            raise PamarmError(f"--fault {shown}: SECONDS and VALUE must be numbers") from None
        if not (math.isfinite(at_s) and math.isfinite(value_f)) or value_f < 0:
            raise PamarmError(f"--fault {shown}: SECONDS must be finite and VALUE finite and >= 0")
        return cls(kind, at_s, value_f)


class Link:
    """A frame transport of the rig side: ``send(bytes)``, ``receive(deadline) -> list[Message]``."""

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def receive(self, deadline: float) -> list[P.Message]:
        raise NotImplementedError

    def close(self) -> None:
        pass


class UdpLink(Link):
    """One frame per datagram on 127.0.0.1 (rig side of the ``sim`` backend)."""

    def __init__(self, sock: socket.socket, peer):
        self.sock = sock
        self.peer = peer
        self.sock.setblocking(False)
        self.parser = P.FrameParser()

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            pass  # the host is gone; its absence is noticed by the command timeout

    def receive(self, deadline: float) -> list[P.Message]:
        out: list[P.Message] = []
        while True:
            wait = max(0.0, deadline - time.monotonic()) if not out else 0.0
            r, _, _ = select.select([self.sock], [], [], wait)
            if not r:
                return out
            try:
                data = self.sock.recv(4096)
            except OSError:
                return out
            out.extend(self.parser.feed(data))
            if time.monotonic() >= deadline:
                return out  # bounded even while data keeps arriving

    def close(self) -> None:
        self.sock.close()


class FdLink(Link):
    """A byte stream on a file descriptor (the master side of a pseudo-terminal)."""

    def __init__(self, fd: int):
        self.fd = fd
        self.parser = P.FrameParser()

    def send(self, data: bytes) -> None:
        try:
            os.write(self.fd, data)
        except OSError:
            pass

    def receive(self, deadline: float) -> list[P.Message]:
        out: list[P.Message] = []
        while True:
            wait = max(0.0, deadline - time.monotonic()) if not out else 0.0
            r, _, _ = select.select([self.fd], [], [], wait)
            if not r:
                return out
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # EIO: nobody has the other side open
                time.sleep(min(wait, 0.001))
                if time.monotonic() >= deadline:
                    return out
                continue
            if not data:
                return out
            out.extend(self.parser.feed(data))
            if time.monotonic() >= deadline:
                return out  # bounded even while data keeps arriving


def sleep_until(deadline: float, spin: float = 1.5e-4) -> None:
    """Sleep to ``deadline`` on the monotonic clock: a coarse sleep, then a short spin."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0.0:
            return
        if left > spin:
            time.sleep(left - spin)


class RealtimePlant:
    """The pamarm plant as a rig with its own clock (see the module docstring)."""

    def __init__(self, rig: Rig, link: Link, *, fault: Fault | None = None, float64: bool = False,
                 guard: float = 5e-5, lockstep: bool = False):
        self.rig = rig
        self.link = link
        self.fault = fault
        self.float64 = float64
        self.guard = guard
        self.lockstep = lockstep
        self.setup = prepare(rig)
        self.period = rig.controller.sample_period
        self.late_commands = 0
        self.skipped_ticks = 0
        self.safe_entered = None
        self.safe_outputs = None
        self._pending: list[P.Message] = []  # messages read but not yet handled (a HELLO while sampling)

    def _advance(self, state, ring, slot, p_flexor, p_extensor, brake, n_steps):
        s = self.setup
        return call(advance, s.scheme, s.plant, s.driver, s.drive_substeps, s.packed_table, state, ring, slot,
                    s.delay_periods, float(p_flexor), float(p_extensor), float(brake), s.map_voltage, s.map_yield,
                    n_steps)

    # -- one connection ------------------------------------------------------------------------------
    def serve(self, *, hello_timeout: float = 30.0, pre_step: float = 0.0) -> str:
        """One connection, as the protocol's rig side: answer every HELLO (a refusal is an ERROR
        after the HELLO_ACK), wait for START, then sample until STOP, a safe COMMAND, a new HELLO
        or the command timeout. Returns why the connection ended; the rig is then in its safe state
        (latched: only a new HELLO and START re-arm it)."""
        deadline = time.monotonic() + hello_timeout
        command_timeout = None
        while True:
            if time.monotonic() > deadline:
                return "no HELLO from the host" if command_timeout is None else "no START from the host"
            msgs, self._pending = (self._pending or self.link.receive(min(deadline, time.monotonic() + 0.1))), []
            for m in msgs:
                if not m.crc_ok:
                    continue
                if m.type == P.HELLO:
                    command_timeout = self._answer_hello(m)
                elif m.type == P.START and command_timeout is not None:
                    return self._run(command_timeout, pre_step)
                elif m.type == P.STOP:
                    command_timeout = None  # STOP before START: back to waiting for HELLO

    def _answer_hello(self, m: P.Message) -> float | None:
        """HELLO_ACK (echoing the HELLO's sequence number), then an ERROR if the rig cannot serve
        the HELLO; returns the command timeout [s], or None if refused."""
        version, period_us, timeout_us = P.HELLO_PAYLOAD.unpack(m.payload)
        flags = P.ACK_VELOCITY | (P.ACK_FLOAT64 if self.float64 else 0) | (P.ACK_LOCKSTEP if self.lockstep else 0)
        self.link.send(P.hello_ack(m.seq, self.period, flags))
        if version != P.PROTOCOL_VERSION or m.version != P.PROTOCOL_VERSION:
            self.link.send(P.error(0, P.ERR_VERSION, f"protocol version {version} not supported; this rig speaks "
                                                     f"version {P.PROTOCOL_VERSION}"))
            return None
        if period_us != round(self.period * 1e6):
            self.link.send(P.error(0, P.ERR_PERIOD, f"sample period {period_us} us differs from the rig's "
                                                    f"{round(self.period * 1e6)} us"))
            return None
        if timeout_us <= round(self.period * 1e6):
            self.link.send(P.error(0, P.ERR_TIMEOUT_RANGE, f"command timeout {timeout_us} us is not longer than the "
                                                           f"sample period {round(self.period * 1e6)} us"))
            return None
        return timeout_us * 1e-6

    def _run(self, command_timeout: float, pre_step: float) -> str:
        """Sample on the rig's own clock until the connection ends (see :meth:`serve`).

        Decisions of the protocol, as firmware should make them: the command timeout runs from
        START and restarts at every valid COMMAND; a rig that falls behind its clock (this process
        was not scheduled in time) steps its physics through the missed sample instants with the
        held command and sends only the frame of the current instant, skipping sequence numbers
        (never a burst of stale frames); once in its safe state it stops sampling."""
        setup, rig = self.setup, self.rig
        n_pre = int(round(pre_step / self.period))
        p_init = setup.p_initial
        state = initial_state(setup.plant, *p_init)
        ring = setup.ring()
        slot = 0
        noise = setup.noise(setup.n_periods + n_pre + 2)
        held = (float(p_init[0]), float(p_init[1]), 0.0)
        # a lockstep rig's physics stand still while it waits: it is held to a liveness limit, not the budget
        silence = max(command_timeout, P.LOCKSTEP_TIMEOUT) if self.lockstep else command_timeout
        fault = self.fault
        frozen_values = None
        stale_frame = None
        crc_done = False
        delayed: collections.deque = collections.deque()  # (release time, frame) of the delay fault
        start = time.monotonic()
        last_command_time = start
        k = 0
        while True:
            tick = start + k * self.period
            self._wait_until(tick, delayed)
            if not self.lockstep:
                behind = int((time.monotonic() - start) / self.period) - k
                for _ in range(max(behind, 0)):  # fell behind its own clock: skip, never burst
                    state, slot = self._advance(state, ring, slot, held[0], held[1], held[2], setup.steps_per_period)
                    k += 1
                    self.skipped_ticks += 1
            t_step = (k - n_pre) * self.period
            faulty = fault is not None and t_step >= fault.at - 1e-12
            if faulty and fault.kind == "exit":
                os._exit(3)
            values = list(call(sense, setup.plant, setup.packed_table, state, noise,
                               min(k, noise.shape[0] - 1) if noise.shape[0] else 0))
            if faulty and fault.kind == "nan":
                values[0] = math.nan
            elif faulty and fault.kind == "range":
                values[0] = rig.arm.angle_max + math.pi / 2
            elif faulty and fault.kind == "frozen":
                frozen_values = frozen_values or values
                values = frozen_values
            data = P.sensor(k, round(k * self.period * 1e6), values, float64=self.float64)
            if faulty and fault.kind == "stale":
                stale_frame = stale_frame or data
                data = stale_frame
            if faulty and fault.kind == "crc" and not crc_done:
                data = data[:-2] + bytes([data[-2] ^ 0xFF, data[-1]])
                crc_done = True
            if faulty and fault.kind == "delay":  # transport latency: the frame leaves later, the clock keeps going
                delayed.append((time.monotonic() + (fault.value or 3 * self.period), data))
            elif not (faulty and fault.kind == "dropout"):
                self.link.send(data)
            # wait for this sample's command until just before the next sample instant
            got = False
            next_tick = start + (k + 1) * self.period
            wait_until = next_tick - self.guard if not self.lockstep else last_command_time + silence
            while not got:
                msgs = self.link.receive(min(wait_until, delayed[0][0]) if delayed else wait_until)
                self._flush(delayed)
                for i, m in enumerate(msgs):
                    if not m.crc_ok:
                        continue
                    if m.type == P.STOP:
                        self._enter_safe("STOP from the host", held)
                        return "stopped by the host"
                    if m.type == P.HELLO:  # the host restarted: safe state, then answer it as a new connection
                        self._enter_safe("a new HELLO while sampling", held)
                        self._pending = msgs[i:]
                        return "a new HELLO while sampling (the host restarted)"
                    if m.type == P.COMMAND:
                        p1, p2, brake, safe = P.decode_command(m.payload)
                        last_command_time = time.monotonic()
                        if safe:
                            self._enter_safe("safe command from the host", (p1, p2, brake), brake)
                            return "safe command from the host"
                        held = (p1, p2, brake)
                        if m.seq >= k:
                            got = True
                if time.monotonic() >= wait_until:
                    break
            if got and self.lockstep and time.monotonic() > next_tick - self.guard:
                start += time.monotonic() - (next_tick - self.guard)  # lockstep: the clock waits for the host
            if not got:
                self.late_commands += 1
                if time.monotonic() - last_command_time > silence:
                    self._enter_safe("command timeout", held)
                    self.link.send(P.error(k, P.ERR_COMMAND_TIMEOUT, (
                        f"command timeout: no command for {silence * 1e3:g} ms; the rig is in its safe state "
                        f"until a new HELLO")))
                    return "command timeout: the host stopped sending commands"
            # apply: dead-time ring of pressure commands (clipped by the valve), coil drive map; step
            state, slot = self._advance(state, ring, slot, held[0], held[1], held[2], setup.steps_per_period)
            k += 1

    def _wait_until(self, when: float, delayed) -> None:
        """Sleep until ``when``, sending the delay fault's frames as they come due. No spinning: on a
        busy machine a process that spins is the one the scheduler makes wait, and the rig would
        then skip samples; a plain sleep costs the simulated rig some 50-100 us of jitter."""
        while True:
            self._flush(delayed)
            if time.monotonic() >= when:
                return
            sleep_until(min(when, delayed[0][0]) if delayed else when, spin=0.0)

    def _flush(self, delayed) -> None:
        now = time.monotonic()
        while delayed and delayed[0][0] <= now:
            self.link.send(delayed.popleft()[1])

    def _enter_safe(self, reason: str, held, brake: float | None = None) -> None:
        """The rig's own safe state (latched until a new HELLO): valves hold the last commanded
        pressures, the brake at its full-scale command (``brake.max_voltage``), or the values of
        the host's safe command."""
        self.safe_entered = self.safe_entered or reason
        self.safe_outputs = (held[0], held[1], self.rig.brake.max_voltage if brake is None else brake)

    def describe_safe_state(self) -> str:
        """The rig's safe outputs, e.g. "valves hold 196.1/70.8 kPa, brake 5.00 V" ("" if not safe)."""
        if self.safe_entered is None:
            return ""
        p1, p2, brake = self.safe_outputs
        return f"valves hold {p1 / 1e3:.1f}/{p2 / 1e3:.1f} kPa, brake {brake:.2f} V"


def serve_udp(plant: RealtimePlant, sock: socket.socket, host_port: int, pre_step: float = 0.0) -> None:
    """Entry point of the ``sim`` backend's rig process (forked from the host, with ``plant``
    already built and its code compiled): serve one connection on ``sock`` (bound on 127.0.0.1 by
    the parent) to the host's UDP port."""
    import signal

    # Ctrl-C, SIGTERM and SIGHUP are the host's: it stops this rig with STOP (or, if it dies, the
    # rig's own command timeout does)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)
    link = UdpLink(sock, ("127.0.0.1", host_port))
    plant.link = link
    try:
        plant.serve(pre_step=pre_step)
    finally:
        link.close()
