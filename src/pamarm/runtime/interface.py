"""The rig interface of the real-time runtime: what a loop needs from a rig, and nothing more.

A rig samples its sensors on its own clock and sends one :class:`SensorFrame` per sample; the host
answers each with a :class:`Command`. Every backend (the simulated rig over UDP, a
microcontroller on a serial line, a DAQ card) implements :class:`RigBackend`.
"""

from __future__ import annotations

from dataclasses import dataclass

from pamarm.params import PamarmError


class RigError(PamarmError):
    """The rig cannot be reached or refuses the connection (reported before the loop starts)."""


class TransportError(PamarmError, OSError):
    """The transport to the rig was lost while running."""


class FrameError(PamarmError, ValueError):
    """A frame arrived corrupted (bad CRC) or malformed, or the rig reported an error."""


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One sample of the rig's sensors (SI): encoder angle [rad], the rig's velocity estimate
    [rad/s] (NaN when it gives none), the two load cells [N], the two gauge pressures [Pa], the
    rig's own timestamp [s] and the sequence number; ``received`` is the host's monotonic time."""

    seq: int
    time: float
    angle: float
    velocity: float
    force_flexor: float
    force_extensor: float
    pressure_flexor: float
    pressure_extensor: float
    received: float

    def analog(self) -> tuple[float, float, float, float, float]:
        return (self.angle, self.force_flexor, self.force_extensor, self.pressure_flexor, self.pressure_extensor)


@dataclass(frozen=True, slots=True)
class Command:
    """One command: the two valve gauge pressures [Pa] and the brake command voltage [V]."""

    p_flexor: float
    p_extensor: float
    brake: float
    safe: bool = False


class RigBackend:
    """A rig behind the runtime. ``pamarm run`` calls, in order: :meth:`prepare` (before the
    handshake's clock starts), :meth:`open`, :meth:`start`, then per sample :meth:`read` (the loop
    reads again with a deadline in the past to drain frames that are already there) and
    :meth:`write`, and at the end :meth:`safe_state` (on a fault) and :meth:`close` (always)."""

    #: short name for logs ("sim", "serial:/dev/ttyACM0@921600", ...)
    name = "rig"
    #: True if the rig's frames carry its own velocity estimate
    provides_velocity = False
    #: fraction of a late arrival the loop's deadline grid follows per sample: small for a rig with
    #: its own clock (follow its drift, not its jitter), 1 for a rig that waits for the host
    clock_follow = 1e-3
    #: True if the rig enters its own safe state when the host stops it (serial and sim rigs on
    #: STOP or a command timeout); False if only the host can put it there (a DAQ card holds its
    #: last outputs), so the loop sends the safe command at the end of every run
    safe_on_stop = True

    def prepare(self, sample_period: float | None = None) -> None:
        """Get ready to answer at once: compile or load whatever the rig side runs in this process
        (the simulated rig's plant). Nothing for a real rig."""

    def open(self, sample_period: float, command_timeout: float, notify=None) -> None:
        """Connect and agree on the protocol (version handshake); raise :class:`RigError`.
        ``notify(line)``, if given, is told about a slow start (a rig that says it is starting)."""
        raise NotImplementedError

    def start(self) -> None:
        """Start sampling: the next frame read has sequence number 0."""
        raise NotImplementedError

    def read(self, deadline: float) -> SensorFrame | None:
        """The next sensor frame, waiting until ``deadline`` (monotonic) at most; None if none came
        (a deadline in the past: only a frame that is already there). Raises :class:`FrameError` on
        a corrupted frame or an ERROR from the rig and :class:`TransportError` on a lost link."""
        raise NotImplementedError

    def write(self, seq: int, command: Command) -> None:
        """Send the command answering frame ``seq``."""
        raise NotImplementedError

    def safe_state(self, command: Command) -> None:
        """Drive the rig to its safe state with ``command`` (flagged as safe); must not raise."""
        raise NotImplementedError

    def health(self) -> str | None:
        """Why the rig is unreachable, if the backend can tell (e.g. its process died); else None."""
        return None

    def close(self) -> None:
        """Stop the connection and release the transport; must not raise."""
