"""What stopped a run: the status codes the compiled paths return, with their messages."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Outcome of a run; ``Status.X.message`` is the human explanation."""

    OK = 0
    NONFINITE = 1
    PRESSURE = 2
    ANGLE = 3

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.OK: "ok",
    Status.NONFINITE: "the state became non-finite (NaN or infinity); reduce sim.dt",
    Status.PRESSURE: "a chamber pressure fell to zero absolute or below; reduce sim.dt or check the pneumatics",
    Status.ANGLE: "the angle left the movable range despite the end stops",
}

# the same codes as plain integers, for the compiled code
STATUS_OK = int(Status.OK)
STATUS_NONFINITE = int(Status.NONFINITE)
STATUS_PRESSURE = int(Status.PRESSURE)
STATUS_ANGLE = int(Status.ANGLE)
