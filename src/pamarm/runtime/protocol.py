"""The pamarm rig protocol: framed binary messages between the host loop and a rig.

The same frames travel over a serial line (a microcontroller, or ``pamarm rig-emulator`` on a
pseudo-terminal) and, one frame per datagram, over UDP to the simulated rig. ``docs/serial_protocol.md``
is the specification firmware is written against (with a checklist of what a rig must do); this
module is its reference implementation, and each decision the document states is marked here too.

Frame (every multi-byte field little-endian, the CRC included: low byte first)::

    offset  size  field
    0       2     sync bytes 0xA5 0x5A
    2       1     protocol version (PROTOCOL_VERSION)
    3       1     message type
    4       4     sequence number, uint32
    8       1     payload length N (0..255)
    9       N     payload
    9+N     2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2 .. 8+N, uint16 little-endian

A receiver hunts for the sync bytes and takes a header as a frame only if its version is 1..15 and
its length is one its type allows (so it resynchronises after garbage, and an unknown type is
garbage); a frame whose CRC does not match is reported (never silently used). A frame with a
matching CRC but a version other than PROTOCOL_VERSION is *malformed*: a rig that changes its
protocol mid-run is a fault, which a receiver that discarded such frames would hide.
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass

PROTOCOL_VERSION = 1
SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<2sBBIB")  # sync, version, type, seq, length
HEADER_SIZE = HEADER.size  # 9
CRC = struct.Struct("<H")  # the CRC is sent little-endian like every other field: low byte first
MAX_PAYLOAD = 255

# message types
HELLO = 0x01  # host -> rig: u16 version, u32 sample period [us], u32 command timeout [us]
HELLO_ACK = 0x02  # rig -> host: u16 version, u32 sample period [us], u8 flags (bit 0: velocity, 1: float64, 2: lockstep)
START = 0x03  # host -> rig: empty; the rig starts sampling with seq 0
STOP = 0x04  # host -> rig: empty; the rig enters its safe state and waits for a new HELLO
SENSOR = 0x10  # rig -> host: u32 time [us], 6 x f32 (angle, velocity, 2 forces, 2 pressures)
COMMAND = 0x20  # host -> rig: 3 x f32 (p_flexor, p_extensor [Pa gauge], brake [V]), u8 flags (bit 0: safe state)
ERROR = 0x7F  # rig -> host: u8 code, UTF-8 text (untrusted: escaped before it is shown or logged)

TYPE_NAMES = {HELLO: "HELLO", HELLO_ACK: "HELLO_ACK", START: "START", STOP: "STOP", SENSOR: "SENSOR",
              COMMAND: "COMMAND", ERROR: "ERROR"}

HELLO_PAYLOAD = struct.Struct("<HII")
HELLO_ACK_PAYLOAD = struct.Struct("<HIB")
SENSOR_PAYLOAD = struct.Struct("<I6f")
SENSOR_PAYLOAD_F64 = struct.Struct("<I6d")  # same layout in float64 (simulated rig over UDP, flag bit 1)
COMMAND_PAYLOAD = struct.Struct("<3fB")
ACK_VELOCITY = 0x01
ACK_FLOAT64 = 0x02
ACK_LOCKSTEP = 0x04  # the rig waits for each command before it steps (an emulator, never real hardware)
#: s either side of a lockstep connection waits for the other before giving up. A lockstep rig's
#: physics stand still while it waits, so a stall of either process endangers nothing: it is held
#: to this liveness limit instead of the hazard budget (``safety.frame_timeout``, ``command_timeout``)
LOCKSTEP_TIMEOUT = 2.0
COMMAND_SAFE = 0x01

# sequence numbers of the messages that are not samples (a receiver must not rely on them):
# HELLO counts the host's HELLOs of one handshake from 0 (resends included), HELLO_ACK echoes the
# HELLO it answers, START and STOP are 0, ERROR carries the rig's current sample number (0 before
# START), a COMMAND the SENSOR frame it answers, or SAFE_SEQ for a safe command
SAFE_SEQ = 0xFFFFFFFF

# ERROR codes. 1-6 are defined here; 7-127 are reserved for later versions; 128-255 are the
# firmware's own (shown with their number and the rig's text). Codes are shown in decimal.
ERR_VERSION = 1  # handshake: the rig cannot serve the HELLO's protocol version
ERR_PERIOD = 2  # handshake: the rig cannot sample at the HELLO's sample period
ERR_COMMAND_TIMEOUT = 3  # running: no COMMAND for the command timeout; the rig is in its safe state (latched)
ERR_RIG_FAULT = 4  # any time: the rig detected a fault of its own (sensor, driver, supply); it is in its safe state
ERR_TIMEOUT_RANGE = 5  # handshake: the rig cannot honour the HELLO's command timeout (too short or too long for it)
ERR_STARTING = 6  # handshake: the rig is still starting (booting, calibrating); the host keeps waiting
ERROR_NAMES = {ERR_VERSION: "protocol version not supported", ERR_PERIOD: "sample period differs",
               ERR_COMMAND_TIMEOUT: "command timeout", ERR_RIG_FAULT: "rig fault",
               ERR_TIMEOUT_RANGE: "command timeout not supported", ERR_STARTING: "starting"}

#: allowed payload lengths per message type: a header announcing anything else is not a frame
PAYLOAD_SIZES = {
    HELLO: (HELLO_PAYLOAD.size,), HELLO_ACK: (HELLO_ACK_PAYLOAD.size,), START: (0,), STOP: (0,),
    SENSOR: (SENSOR_PAYLOAD.size, SENSOR_PAYLOAD_F64.size), COMMAND: (COMMAND_PAYLOAD.size,),
    ERROR: tuple(range(1, MAX_PAYLOAD + 1)),
}

SENSOR_FRAME_SIZE = HEADER_SIZE + SENSOR_PAYLOAD.size + CRC.size  # 39 bytes
COMMAND_FRAME_SIZE = HEADER_SIZE + COMMAND_PAYLOAD.size + CRC.size  # 24 bytes


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor); check value
    of b"123456789" is 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(msg_type: int, seq: int, payload: bytes = b"", version: int = PROTOCOL_VERSION) -> bytes:
    """One frame."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes is longer than {MAX_PAYLOAD}")
    head = HEADER.pack(SYNC, version, msg_type, seq & 0xFFFFFFFF, len(payload))
    body = head[2:] + payload
    return head + payload + CRC.pack(crc16(body))


@dataclass(frozen=True)
class Message:
    """A decoded frame; ``crc_ok`` False means the bytes arrived but failed the CRC."""

    version: int
    type: int
    seq: int
    payload: bytes
    crc_ok: bool = True


class FrameParser:
    """Incremental decoder of a byte stream into :class:`Message` objects (resynchronises on sync)."""

    def __init__(self):
        self._buf = bytearray()
        self.discarded = 0  # bytes skipped while hunting for sync

    def feed(self, data: bytes) -> list[Message]:
        self._buf += data
        out = []
        buf = self._buf
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i > 0:
                self.discarded += i
                del buf[:i]
            if len(buf) < HEADER_SIZE:
                break
            _, version, msg_type, seq, length = HEADER.unpack_from(buf)
            if not (1 <= version <= 15 and length in PAYLOAD_SIZES.get(msg_type, ())):
                # a false sync (in garbage, or a corrupted header): skip one byte and hunt again
                self.discarded += 1
                del buf[:1]
                continue
            total = HEADER_SIZE + length + CRC.size
            if len(buf) < total:
                break
            (crc,) = CRC.unpack_from(buf, HEADER_SIZE + length)
            ok = crc == crc16(bytes(buf[2 : HEADER_SIZE + length]))
            out.append(Message(version, msg_type, seq, bytes(buf[HEADER_SIZE : HEADER_SIZE + length]), ok))
            del buf[:total]
        return out


# payload builders ------------------------------------------------------------------------------

def error(seq: int, code: int, text: str) -> bytes:
    """ERROR frame: u8 code and UTF-8 text, cut to fit the 255-byte payload."""
    return encode(ERROR, seq, bytes([code]) + text.encode("utf-8")[: MAX_PAYLOAD - 1])


def describe_error(payload: bytes) -> str:
    """An ERROR payload as one safe line: ``error 3 (command timeout): TEXT``, the code in decimal,
    its name when the protocol defines it, the rig's text escaped (:func:`pamarm.runtime.text.untrusted`)."""
    from pamarm.runtime.text import untrusted

    code = payload[0] if payload else 0
    name = ERROR_NAMES.get(code, "reserved" if code < 128 else "firmware-specific")
    text = untrusted(payload[1:])
    return f"error {code} ({name})" + (f": {text}" if text else "")


def hello(seq: int, sample_period: float, command_timeout: float) -> bytes:
    return encode(HELLO, seq, HELLO_PAYLOAD.pack(PROTOCOL_VERSION, round(sample_period * 1e6),
                                                  round(command_timeout * 1e6)))


def hello_ack(seq: int, sample_period: float, flags: int) -> bytes:
    return encode(HELLO_ACK, seq, HELLO_ACK_PAYLOAD.pack(PROTOCOL_VERSION, round(sample_period * 1e6), flags))


def sensor(seq: int, time_us: int, values, *, float64: bool = False) -> bytes:
    """SENSOR frame: rig time [us] and angle [rad], velocity [rad/s] (NaN: none), force flexor,
    force extensor [N], pressure flexor, pressure extensor [Pa gauge]."""
    layout = SENSOR_PAYLOAD_F64 if float64 else SENSOR_PAYLOAD
    return encode(SENSOR, seq, layout.pack(time_us & 0xFFFFFFFF, *values))


def command(seq: int, p_flexor: float, p_extensor: float, brake: float, safe: bool = False) -> bytes:
    """COMMAND frame answering SENSOR ``seq`` (a safe command: ``SAFE_SEQ`` and ``safe=True``)."""
    return encode(COMMAND, seq, COMMAND_PAYLOAD.pack(p_flexor, p_extensor, brake, COMMAND_SAFE if safe else 0))


def decode_sensor(payload: bytes) -> tuple[int, tuple[float, ...]]:
    if len(payload) == SENSOR_PAYLOAD.size:
        t, *v = SENSOR_PAYLOAD.unpack(payload)
    elif len(payload) == SENSOR_PAYLOAD_F64.size:
        t, *v = SENSOR_PAYLOAD_F64.unpack(payload)
    else:
        raise ValueError(f"SENSOR payload of {len(payload)} bytes; expected {SENSOR_PAYLOAD.size} or {SENSOR_PAYLOAD_F64.size}")
    return t, tuple(v)


def decode_command(payload: bytes) -> tuple[float, float, float, bool]:
    if len(payload) != COMMAND_PAYLOAD.size:
        raise ValueError(f"COMMAND payload of {len(payload)} bytes; expected {COMMAND_PAYLOAD.size}")
    p1, p2, b, flags = COMMAND_PAYLOAD.unpack(payload)
    return p1, p2, b, bool(flags & COMMAND_SAFE)


def max_rate(baud: int) -> float:
    """Highest sample rate [Hz] a serial line of ``baud`` carries (8N1: 10 bits a byte, the
    larger of the two directions' frames)."""
    return baud / (10.0 * max(SENSOR_FRAME_SIZE, COMMAND_FRAME_SIZE))


def is_finite(values) -> bool:
    return all(math.isfinite(v) for v in values)
