"""``pamarm run`` against rigs written from docs/serial_protocol.md that misbehave: hostile text in
ERROR frames and refusals, a rig that never answers, a rig that says it is starting. A small
firmware in a thread speaks the protocol on the master side of a pseudo-terminal."""

import json
import os
import subprocess
import sys
import threading
import time
import tty

import pytest

from pamarm.io.measured import load_measured_run
from pamarm.runtime import protocol as P

PAMARM = [sys.executable, "-m", "pamarm.cli"]
# 10 Hz: the rig's command timeout must be longer than the 100 ms period; the frame timeout is
# relaxed because the firmware is a thread of this (possibly descheduled) test process
SLOW = ["--rate", "10", "--set", "safety.command_timeout=0.5", "--set", "safety.max_deadline_misses=9",
        "--set", "safety.frame_timeout=0.9"]
HOSTILE = "boom\n# backend: forged\n# injected: 1\r\x1b[2J\x1b[31mred\x00nul\u2028sep\u202eevil"


class Firmware(threading.Thread):
    """A rig: answers HELLO (after ``starting`` ERROR 6 replies), refuses with ``refuse`` text, or
    samples at ``period`` after START, sending ``error`` (code 4) after ``frames`` frames; ends on
    STOP or after ``lifetime`` seconds. ``silent``: never answers anything."""

    def __init__(self, period=0.1, *, frames=None, error=None, refuse=None, starting=0, silent=False, lifetime=600):
        super().__init__(daemon=True)
        self.stop = threading.Event()  # set by close(): the host may take long to start (a cold numba cache)
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.period, self.frames, self.error, self.refuse = period, frames, error, refuse
        self.starting, self.silent, self.lifetime = starting, silent, lifetime
        self.received = []  # (type, seq, payload) of every frame from the host
        self.start()

    def run(self):
        parser = P.FrameParser()
        end = time.monotonic() + self.lifetime
        sampling, k, next_tick, hellos = False, 0, 0.0, 0
        import select

        while time.monotonic() < end and not self.stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.005)
            if r:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    return
                for m in parser.feed(data):
                    self.received.append((m.type, m.seq, m.payload))
                    if self.silent:
                        continue
                    if m.type == P.HELLO:
                        hellos += 1
                        if hellos <= self.starting:
                            os.write(self.master, P.error(0, P.ERR_STARTING, "calibrating the encoder"))
                            continue
                        os.write(self.master, P.hello_ack(m.seq, self.period, P.ACK_VELOCITY))
                        if self.refuse is not None:
                            os.write(self.master, P.error(0, P.ERR_PERIOD, self.refuse))
                    elif m.type == P.START:
                        sampling, k, next_tick = True, 0, time.monotonic()
                    elif m.type == P.STOP:
                        return
            if sampling and time.monotonic() >= next_tick:
                if self.frames is not None and k >= self.frames:
                    os.write(self.master, P.error(k, P.ERR_RIG_FAULT, self.error))
                    sampling = False
                    continue
                os.write(self.master, P.sensor(k, round(k * self.period * 1e6), [0.0, 0.0, 50.0, 40.0, 9.15e4, 1.58e5]))
                k += 1
                next_tick += self.period

    def close(self):
        self.stop.set()
        self.join(timeout=10)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def pamarm(*args, timeout=120):
    return subprocess.run([*PAMARM, *args], capture_output=True, text=True, timeout=timeout)


def assert_clean(text):
    """No raw control character reached the terminal (stdout, stderr) except the newline ending lines."""
    assert all(ch == "\n" or ch.isprintable() for ch in text), repr(text)
    assert "\x1b" not in text and "\x00" not in text and "\r" not in text


def test_hostile_error_text_is_escaped_everywhere_and_the_log_loads(tmp_path):
    rig = Firmware(frames=4, error=HOSTILE)
    log = tmp_path / "log"
    p = pamarm("run", "--backend", f"serial:{rig.port}", *SLOW, "--duration", "2", "--log", str(log), "--json")
    rig.close()
    assert p.returncode == 1, p.stderr
    assert_clean(p.stdout)
    assert_clean(p.stderr)
    s = json.loads(p.stdout)
    assert s["safe_state"].startswith("the rig reported error 4 (rig fault): boom\\n# backend: forged")
    assert "\\x1b[2J" in s["safe_state"] and "\\x00" in s["safe_state"] and "\\u2028" in s["safe_state"]
    assert s["complete"] is False and s["overshoot_deg"] is None
    # the reason is one line on stderr too
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("pamarm: safe state")]
    assert len(lines) == 1 and "error 4 (rig fault)" in lines[0]
    # the log: loadable, nothing injected, the safe state and the summary each one line
    text = (log / "run.csv").read_text()
    assert_clean(text)
    run = load_measured_run(log / "run.csv")
    assert run.metadata["backend"].startswith("serial:/dev/") and "injected" not in run.metadata
    assert [ln for ln in text.splitlines() if ln.startswith("# backend")] == [f"# backend: {s['backend']}"]
    assert sum(ln.startswith("# safe state at t = ") for ln in text.splitlines()) == 1
    summary = json.loads((log / "summary.json").read_text())
    assert summary["safe_state"] == s["safe_state"]
    q = subprocess.run([*PAMARM, "plot", str(log / "run.csv"), "--out", str(tmp_path / "p.png")], capture_output=True,
                       text=True, timeout=120)
    assert q.returncode == 0, q.stderr
    # the safe command went out before STOP
    types = [t for t, _, _ in rig.received]
    safe = [payload for t, seq, payload in rig.received if t == P.COMMAND and seq == P.SAFE_SEQ]
    assert safe and P.decode_command(safe[0])[3] is True and types[-1] == P.STOP


def test_hostile_refusal_in_the_handshake_is_one_escaped_line_and_exit_3(tmp_path):
    rig = Firmware(refuse=HOSTILE)
    p = pamarm("run", "--backend", f"serial:{rig.port}", *SLOW, "--duration", "1", "--log", str(tmp_path / "log"))
    rig.close()
    assert p.returncode == 3, p.stderr
    assert_clean(p.stderr)
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("pamarm: error")]
    assert len(errors) == 1
    assert "the rig refused the connection: error 2 (sample period differs): boom\\n# backend: forged" in errors[0]
    assert p.stdout == ""
    assert not (tmp_path / "log" / "run.csv").exists()  # nothing was run
    assert [t for t, _, _ in rig.received][-1] == P.STOP  # the host leaves a refusing rig idle


def test_a_rig_that_never_answers_is_exit_3_not_bad_input():
    rig = Firmware(silent=True)
    start = time.monotonic()
    p = pamarm("run", "--backend", f"serial:{rig.port}", "--duration", "1")
    rig.close()
    assert p.returncode == 3, p.stderr
    assert "no answer to HELLO within 5" in p.stderr and "Traceback" not in p.stderr
    hellos = [seq for t, seq, _ in rig.received if t == P.HELLO]
    assert len(hellos) >= 10 and hellos[:3] == [0, 1, 2]  # resent every 0.2 s, numbered
    assert time.monotonic() - start >= 5.0


def test_a_rig_that_says_it_is_starting_is_waited_for():
    rig = Firmware(starting=30)  # "starting" for 30 HELLOs = 6 s, longer than the 5 s handshake timeout
    p = pamarm("run", "--backend", f"serial:{rig.port}", *SLOW, "--duration", "0.3", "--json")
    rig.close()
    assert p.returncode == 0, p.stderr
    assert "the rig is starting (error 6 (starting): calibrating the encoder); waiting up to 60 s" in p.stderr
    s = json.loads(p.stdout)
    assert s["complete"] is True and s["loops"] + s["skipped_frames"] == 4
    commands = [seq for t, seq, _ in rig.received if t == P.COMMAND]
    assert commands[:1] == [0]


def test_a_log_path_with_a_newline_injects_nothing(tmp_path):
    log = tmp_path / "run\n# injected: 1\x1b[31m"
    p = pamarm("run", "--backend", "sim:lockstep", "--duration", "0.2", "--log", str(log), "--json")
    assert p.returncode == 0, p.stderr
    assert_clean(p.stdout)
    assert_clean(p.stderr)
    text = (log / "run.csv").read_text()
    assert_clean(text)
    run = load_measured_run(log / "run.csv")
    assert "injected" not in run.metadata
    command = json.loads(run.metadata["command"])  # the command line as a JSON list, one line
    assert str(log) in command
    assert json.loads((log / "summary.json").read_text())["complete"] is True
    # and an unusable path is one escaped line
    (tmp_path / "file\n#x").write_text("")
    q = pamarm("run", "--backend", "sim", "--log", str(tmp_path / "file\n#x" / "sub"), "--duration", "0.1")
    assert q.returncode == 2
    assert_clean(q.stderr)
    assert len(q.stderr.splitlines()) == 1 and "file\\n#x" in q.stderr


@pytest.mark.parametrize("setting", ["new", "reused", "overwrite", "foreign"])
def test_a_reused_log_folder_is_refused_without_overwrite(tmp_path, setting):
    log = tmp_path / "log"
    if setting != "new":
        log.mkdir()
        for name in ("run.csv", "loop.csv", "summary.json", "config.toml", ".summary.json.abc.tmp"):
            (log / name).write_text("earlier run\n")
        if setting == "foreign":
            (log / "notes.txt").write_text("mine\n")
    extra = ["--overwrite"] if setting in ("overwrite", "foreign") else []
    p = pamarm("run", "--backend", "sim:lockstep", "--duration", "0.1", "--log", str(log), *extra)
    if setting in ("new", "overwrite"):
        assert p.returncode == 0, p.stderr
        assert sorted(os.listdir(log)) == ["config.toml", "loop.csv", "run.csv", "summary.json"]
        assert json.loads((log / "summary.json").read_text())["complete"] is True
    else:
        assert p.returncode == 2, p.stderr
        errors = [ln for ln in p.stderr.splitlines() if ln.startswith("pamarm: error")]
        assert len(errors) == 1
        assert ("--overwrite" in errors[0]) and ("notes.txt" in errors[0] if setting == "foreign" else True)
        assert (log / "summary.json").read_text() == "earlier run\n"  # nothing touched
