"""The rig protocol: CRC, framing, resynchronisation, payload layouts."""

import math
import struct

from hypothesis import given
from hypothesis import strategies as st

from pamarm.runtime import protocol as P


def test_crc_is_ccitt_false():
    # the published check value of CRC-16/CCITT-FALSE
    assert P.crc16(b"123456789") == 0x29B1


def test_frame_layout_matches_the_specification():
    frame = P.encode(P.COMMAND, 0x01020304, b"\xaa\xbb")
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2] == P.PROTOCOL_VERSION
    assert frame[3] == P.COMMAND
    assert frame[4:8] == b"\x04\x03\x02\x01"  # little-endian sequence number
    assert frame[8] == 2
    assert frame[9:11] == b"\xaa\xbb"
    assert struct.unpack("<H", frame[11:])[0] == P.crc16(frame[2:11])
    assert len(P.sensor(0, 0, [0.0] * 6)) == P.SENSOR_FRAME_SIZE == 39
    assert len(P.command(0, 0.0, 0.0, 0.0)) == P.COMMAND_FRAME_SIZE == 24


finite32 = st.floats(-1e6, 1e6, width=32)


@given(seq=st.integers(0, 2**32 - 1), t=st.integers(0, 2**32 - 1), values=st.lists(finite32, min_size=6, max_size=6),
       junk=st.binary(max_size=40), split=st.integers(0, 80))
def test_sensor_round_trip_through_garbage_and_split_reads(seq, t, values, junk, split):
    data = junk + P.sensor(seq, t, values) + P.command(seq, 1.0, 2.0, 3.0, True)
    parser = P.FrameParser()
    msgs = parser.feed(data[:split]) + parser.feed(data[split:])
    sensors = [m for m in msgs if m.type == P.SENSOR and m.crc_ok]
    commands = [m for m in msgs if m.type == P.COMMAND and m.crc_ok]
    assert len(sensors) == 1 and len(commands) == 1
    assert sensors[0].seq == seq
    t2, v2 = P.decode_sensor(sensors[0].payload)
    assert t2 == t and list(v2) == values
    assert P.decode_command(commands[0].payload) == (1.0, 2.0, 3.0, True)


def test_a_corrupted_frame_is_reported_not_used_and_the_next_one_decodes():
    good = P.sensor(7, 7000, [0.5, 0.0, 10.0, 20.0, 1e5, 2e5])
    bad = bytearray(P.sensor(6, 6000, [0.4, 0.0, 10.0, 20.0, 1e5, 2e5]))
    bad[12] ^= 0x01  # one flipped bit in the payload
    msgs = P.FrameParser().feed(bytes(bad) + good)
    assert [(m.seq, m.crc_ok) for m in msgs] == [(6, False), (7, True)]


def test_float64_sensor_payload_for_the_simulated_rig():
    values = [math.pi, -1.0 / 3.0, 123.456789012345, 0.1, 1e5 / 3, 7e4 / 7]
    _, decoded = P.decode_sensor(P.FrameParser().feed(P.sensor(1, 1, values, float64=True))[0].payload)
    assert list(decoded) == values


def test_serial_rate_limit():
    # 39-byte frames at 10 bits a byte: 921600 baud carries 2363 frames/s, 115200 only 295
    assert 2300 < P.max_rate(921600) < 2400
    assert P.max_rate(115200) < 1000


def test_a_false_sync_in_garbage_does_not_swallow_the_next_frame():
    good = P.sensor(3604480, 0, [0.0] * 6)
    for junk in (P.SYNC, P.SYNC + b"\xa5", b"\x00" + P.SYNC + b"\x01\x10\xff\xff\xff\xff\xff"):
        msgs = P.FrameParser().feed(junk + good)
        assert [(m.type, m.seq, m.crc_ok) for m in msgs] == [(P.SENSOR, 3604480, True)], junk


def test_a_babbling_rig_cannot_hold_the_loop_past_its_deadline():
    """Garbage bytes or a stream of non-sensor frames that never stops: read() still returns (None)
    at its deadline, so the watchdog can trip instead of the loop hanging."""
    import time

    from pamarm.runtime import protocol as P
    from pamarm.runtime.backends import FramedBackend

    class Babble(FramedBackend):
        name = "babble"

        def __init__(self, payload):
            super().__init__()
            self.payload = payload

        def _send(self, data):
            pass

        def _recv(self, timeout):
            time.sleep(1e-4)
            return self.payload

    for payload in (b"\x00" * 16, P.hello_ack(0, 1e-3, 0)):
        backend = Babble(payload)
        start = time.monotonic()
        assert backend.read(start + 0.01) is None
        assert time.monotonic() - start < 0.5


def test_the_protocol_document_s_worked_examples_are_what_the_reference_implementation_sends():
    """docs/serial_protocol.md is what firmware is written from: its example bytes must be exact."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "serial_protocol.md").read_text()
    examples = [
        P.encode(P.START, 0), P.encode(P.STOP, 0), P.hello(0, 1e-3, 0.08), P.hello_ack(0, 1e-3, P.ACK_VELOCITY),
        P.sensor(7, 7000, [1.0, 0.5, 100.0, 90.0, 196137.0, 70819.0]), P.command(7, 196137.0, 70819.0, 2.5),
        P.command(P.SAFE_SEQ, 196137.0, 70819.0, 5.0, True), P.error(1234, P.ERR_COMMAND_TIMEOUT, "command timeout"),
    ]
    for frame in examples:
        assert f"`{frame.hex(' ')}`" in doc, frame.hex(" ")
        assert struct.unpack("<H", frame[-2:])[0] == P.crc16(frame[2:-2])  # the CRC is sent low byte first
    for code, name in P.ERROR_NAMES.items():
        assert f"| {code} | {name} |" in doc, name


def test_error_codes_are_shown_in_decimal_with_their_name_and_the_text_escaped():
    assert P.describe_error(bytes([200]) + b"pump\nfault") == "error 200 (firmware-specific): pump\\nfault"
    assert P.describe_error(bytes([3]) + b"no command") == "error 3 (command timeout): no command"
    assert P.describe_error(bytes([42])) == "error 42 (reserved)"
    assert P.describe_error(bytes([6]) + b"\x1b[2Jboot") == "error 6 (starting): \\x1b[2Jboot"
