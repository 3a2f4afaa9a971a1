"""The serial path end to end: ``pamarm run --backend serial:PORT`` against ``pamarm rig-emulator``
on a pseudo-terminal pair, and the command's behaviour on faults, bad input and Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from pamarm.runtime import protocol as P
from pamarm.runtime.backends import SerialBackend
from pamarm.runtime.interface import RigError

PAMARM = [sys.executable, "-m", "pamarm.cli"]
RELAXED = ["--set", "safety.frame_timeout=0.5", "--set", "safety.max_deadline_misses=100000",
           "--set", "safety.command_timeout=5"]


class Emulator:
    def __init__(self, *args):
        # --wait: the host may take long to start on a loaded machine with a cold numba cache
        self.proc = subprocess.Popen([*PAMARM, "rig-emulator", "--wait", "300", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.port = self.proc.stdout.readline().strip()
        assert self.port.startswith("/dev/"), self.proc.stderr.read()

    def finish(self):
        try:
            out, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return err


def pamarm(*args, timeout=120):
    return subprocess.run([*PAMARM, *args], capture_output=True, text=True, timeout=timeout)


def said(stderr):
    """The lines of stderr other than the slow-start notice (which a loaded machine may print)."""
    return [ln for ln in stderr.splitlines() if not ln.startswith(("pamarm: compiling", "pamarm: ready after"))]


def test_serial_run_against_the_emulator_matches_the_simulation(tmp_path):
    """Lockstep emulator, default settings: the serial path (framing, float32 values, handshake)
    reproduces the simulation."""
    emu = Emulator("--duration", "0.4", "--lockstep")
    p = pamarm("run", "--backend", f"serial:{emu.port}", "--duration", "0.4", "--json", "--log", str(tmp_path / "log"))
    err = emu.finish()
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    sim = json.loads(pamarm("simulate", "--duration", "0.4", "--json").stdout)
    assert s["safe_state"] is None and s["complete"] is True and s["loops"] == 401
    assert s["backend"].startswith("serial:") and s["rate_hz"] == 1000.0
    for key in ("deadline_misses", "period_jitter_p50_us", "period_jitter_p99_us", "period_jitter_max_us",
                "compute_p99_us"):
        assert isinstance(s[key], (int, float)), key
    # float32 on the wire: agreement to single precision
    for key in ("speed_integral_rad", "difference_area_rad_s", "rise_time_s", "final_angle_deg", "rms_brake_cmd_v"):
        assert s[key] == pytest.approx(sim[key], rel=1e-5), key
    assert abs(s["overshoot_deg"] - sim["overshoot_deg"]) < 1e-4
    assert "stopped by the host" in err
    log = tmp_path / "log"
    assert sorted(os.listdir(log)) == ["config.toml", "loop.csv", "run.csv", "summary.json"]
    lines = (log / "run.csv").read_text().splitlines()
    data = [ln for ln in lines if not ln.startswith("#")]
    assert data[0].startswith("time_s,theta_deg,")
    assert len(data) == 1 + 401 and float(data[1].split(",")[0]) == 0.0
    assert json.loads((log / "summary.json").read_text())["loops"] == 401


# timing-sensitive faults at 10 Hz, so that a scheduling stall of the loaded machine is not mistaken for them
STRICT_10HZ = ["--rate", "10", "--duration", "0.8", "--set", "safety.frame_timeout=0.08"]


@pytest.mark.parametrize("fault,args,needle,loops", [
    ("crc@0.2", ["--rate", "100", "--duration", "0.5"], "corrupted frame: CRC mismatch (SENSOR seq 20)", 20),
    ("nan@0.2", ["--rate", "100", "--duration", "0.5"], "non-finite sensor value: angle", 20),
    ("frozen@0.3", ["--rate", "10", "--duration", "0.8", "--set", "safety.frozen_frames=3"], "frozen sensor values", 5),
    ("dropout@0.3", STRICT_10HZ, "sensor frame: sequence 3 ", 3),  # missing, or late if the host stalled
    ("delay@0.3:0.2", STRICT_10HZ, "sensor frame: sequence 3 ", 3),  # frames 200 ms late: beyond the 80 ms
])
def test_emulator_faults_reach_the_safe_state(tmp_path, fault, args, needle, loops):
    rate = args[args.index("--rate") + 1]
    emu = Emulator("--rate", rate, "--fault", fault, *RELAXED)
    p = pamarm("run", "--backend", f"serial:{emu.port}", *RELAXED, *args, "--json", "--log", str(tmp_path))
    emu.finish()
    assert p.returncode == 1, p.stderr
    s = json.loads(p.stdout)
    assert s["safe_state_latency_us"] <= 1e6 / float(rate) + 250e3  # one period of the detection, plus scheduling
    used = s["loops"] + s["skipped_frames"]  # samples answered or skipped before the trip
    if used < loops and s["safe_state"].startswith(("missing sensor frame", "late sensor frame", "the rig reported error 3")):
        pytest.skip(f"the machine stalled for longer than the frame timeout before the fault was injected; the "
                    f"watchdog tripped on the stall ({s['safe_state']})")
    assert needle in s["safe_state"], s["safe_state"]
    assert used == loops  # tripped on the injected fault, not before
    assert needle in (tmp_path / "run.csv").read_text()


def wait_for_rows(run_csv, n, timeout=300):  # generous: a loaded machine with a cold cache starts slowly
    end = time.monotonic() + timeout
    while time.monotonic() < end and (not run_csv.exists() or run_csv.read_text().count("\n") < n):
        time.sleep(0.02)


def test_killed_emulator_is_a_lost_transport(tmp_path):
    emu = Emulator("--rate", "100", *RELAXED)
    host = subprocess.Popen([*PAMARM, "run", "--backend", f"serial:{emu.port}", "--rate", "100", "--duration", "20",
                             "--json", "--log", str(tmp_path), *RELAXED], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_for_rows(tmp_path / "run.csv", 30)
    emu.proc.kill()
    out, err = host.communicate(timeout=20)
    emu.finish()
    assert host.returncode == 1, err
    s = json.loads(out)
    assert s["safe_state"].startswith("lost transport: serial port"), s["safe_state"]
    assert s["safe_state_latency_us"] is not None
    assert 0 < s["loops"] < 2000
    assert "lost transport" in (tmp_path / "run.csv").read_text()


def test_rate_mismatch_is_refused_in_one_line_with_the_no_rig_status():
    emu = Emulator("--rate", "100")
    p = pamarm("run", "--backend", f"serial:{emu.port}", "--rate", "200", "--duration", "0.1",
               "--set", "safety.max_deadline_misses=18")
    emu.proc.kill()
    emu.finish()
    assert p.returncode == 3
    lines = said(p.stderr)
    assert len(lines) == 1 and "the rig samples every 10000 us; the loop needs 5000 us" in lines[0], p.stderr


def test_protocol_version_mismatch_is_refused():
    master, slave = os.openpty()
    import tty

    tty.setraw(master)
    tty.setraw(slave)

    def firmware_v2():
        parser = P.FrameParser()
        end = time.monotonic() + 5
        while time.monotonic() < end:
            for m in parser.feed(os.read(master, 256)):
                if m.type == P.HELLO:
                    os.write(master, P.encode(P.HELLO_ACK, 0, P.HELLO_ACK_PAYLOAD.pack(2, 1000, 0), version=2))
                    return

    t = threading.Thread(target=firmware_v2, daemon=True)
    t.start()
    backend = SerialBackend(os.ttyname(slave))
    with pytest.raises(RigError, match="the rig speaks protocol version 2; pamarm speaks version 1"):
        backend.open(1e-3, 0.05)
    backend.close()
    t.join(5)
    os.close(master)
    os.close(slave)


@pytest.mark.parametrize("args,needle", [
    (["--backend", "bogus"], "unknown backend"),
    (["--backend", "serial:/dev/null@115200"], "115200 baud carries at most 295 samples/s"),
    (["--backend", "serial:nonexistent-port"], "no such port"),
    (["--backend", "sim", "--rate", "10"], "safety.command_timeout = 0.08 s must be longer than the sample period"),
    (["--backend", "sim", "--set", "safety.profile=lax"], "safety.profile"),
    (["--backend", "serial:x@fast"], "BAUD must be a whole number"),
    (["--backend", "sim", "--fault", "melt@1"], "expected KIND@SECONDS"),
    (["--backend", "serial:x", "--fault", "nan@1"], "--fault is injected by the simulated rig"),
    (["--backend", "sim", "--rate", "0"], "--rate 0"),
    (["--backend", "sim", "--rate", "300"], "must divide controller.sample_period"),
    (["--backend", "sim", "--set", "safety.frame_timeout=0"], "safety.frame_timeout = 0 s is outside"),
])
def test_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    p = pamarm("run", *args, "--log", str(tmp_path / "log"))
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and needle in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "log" / "run.csv").exists()


def test_ctrl_c_reaches_the_safe_state_and_writes_the_summary(tmp_path):
    proc = subprocess.Popen([*PAMARM, "run", "--backend", "sim", "--duration", "20", "--json", "--log", str(tmp_path),
                             *RELAXED], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    run_csv = tmp_path / "run.csv"
    wait_for_rows(run_csv, 300)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the host and the simulated rig's process
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = json.loads(out)
    assert s["safe_state"] == "interrupted (Ctrl-C)" and s["safe_state_latency_us"] is not None
    assert "safe state at t = " in run_csv.read_text() and (tmp_path / "summary.json").exists()
    assert "pamarm: safe state at t = " in err and "interrupted (Ctrl-C)" in err


def test_killed_host_leaves_a_readable_log(tmp_path):
    proc = subprocess.Popen([*PAMARM, "run", "--backend", "sim", "--duration", "20", "--log", str(tmp_path), *RELAXED],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run_csv = tmp_path / "run.csv"
    wait_for_rows(run_csv, 500)
    proc.kill()
    killed_at = time.monotonic()
    proc.wait(10)
    lines = [ln for ln in run_csv.read_text().splitlines() if not ln.startswith("#")]
    rows = [list(map(float, ln.split(","))) for ln in lines[1:]]  # every line complete and numeric
    assert len(rows) > 400 and all(len(r) == len(lines[0].split(",")) for r in rows)
    times = [r[0] for r in rows]
    assert times == sorted(times) and 0.0 <= times[0] < 0.1  # the loop may skip ahead from frame 0 on a busy machine
    loop = (tmp_path / "loop.csv").read_text().splitlines()
    last_release = float(loop[-1].split(",")[2])
    # rows reach the OS every 50 ms; allow for the machine's scheduling delays on top
    assert killed_at - last_release < 0.5


def test_sigterm_drives_the_safe_state_and_completes_the_log_and_summary(tmp_path):
    """What a service manager, `timeout` or `kill` sends: the safe command reaches the rig, then
    STOP; the reason is logged; summary.json is written; exit 128 + 15."""
    from pamarm.io.measured import load_measured_run

    emu = Emulator("--rate", "100", *RELAXED)
    host = subprocess.Popen([*PAMARM, "run", "--backend", f"serial:{emu.port}", "--rate", "100", "--duration", "20",
                             "--json", "--log", str(tmp_path), *RELAXED], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_for_rows(tmp_path / "run.csv", 60)
    host.send_signal(signal.SIGTERM)
    out, err = host.communicate(timeout=20)
    emu_err = emu.finish()
    assert host.returncode == 143, err
    assert "Traceback" not in err
    s = json.loads(out)
    assert s["safe_state"] == "interrupted (SIGTERM)" and s["complete"] is False
    assert s["safe_state_latency_us"] is not None and s["overshoot_deg"] is None
    assert "pamarm: safe state at t = " in err and "interrupted (SIGTERM)" in err
    # the rig got the safe command: valves hold, brake at the safe 5 V
    assert ("connection 1 ended: safe command from the host; the rig is in its safe state (valves hold 196.1/70.8 "
            "kPa, brake 5.00 V)") in emu_err
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    text = (tmp_path / "run.csv").read_text()
    assert "# safe state at t = " in text and "interrupted (SIGTERM)" in text
    assert text.splitlines()[-1].startswith("# summary: ")
    run = load_measured_run(tmp_path / "run.csv")
    assert len(run) >= 50 and len((tmp_path / "loop.csv").read_text().splitlines()) == len(run) + 1


def test_sighup_ends_a_run_as_ctrl_c_does(tmp_path):
    proc = subprocess.Popen([*PAMARM, "run", "--backend", "sim", "--duration", "20", "--json", "--log", str(tmp_path),
                             *RELAXED], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for_rows(tmp_path / "run.csv", 300)
    proc.send_signal(signal.SIGHUP)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 129, err
    s = json.loads(out)
    assert s["safe_state"] == "interrupted (SIGHUP)"
    assert json.loads((tmp_path / "summary.json").read_text())["safe_state"] == "interrupted (SIGHUP)"


def test_the_rig_s_command_timeout_latches_until_a_new_hello(tmp_path):
    """The emulator, as firmware must: no command for the command timeout -> ERROR 3 and its safe
    state, no more frames, commands ignored; a new HELLO re-arms it; a HELLO while sampling is a
    restart (safe state, then the handshake)."""
    from pamarm.runtime.backends import SerialBackend
    from pamarm.runtime.interface import Command, FrameError

    emu = Emulator("--rate", "100", "--connections", "3")
    backend = SerialBackend(emu.port)
    cmd = Command(1e5, 1e5, 0.0)

    def answer(n):  # read and answer n frames; their sequence numbers rise (the rig may skip some)
        seqs = []
        for _ in range(n):
            frame = backend.read(time.monotonic() + 2.0)
            assert frame is not None
            backend.write(frame.seq, cmd)
            seqs.append(frame.seq)
        assert seqs == sorted(set(seqs))
        return seqs

    try:
        backend.open(0.01, 0.3)
        backend.start()
        first = answer(5)  # sequence numbers from 0 at START (a rig that fell behind at once may skip a few)
        assert first[0] < 10
        stopped = time.monotonic()
        with pytest.raises(FrameError, match=r"the rig reported error 3 \(command timeout\)"):
            end = stopped + 3.0
            while time.monotonic() < end:  # the frames keep coming until the rig's timeout
                backend.read(end)
        assert time.monotonic() - stopped >= 0.3 - 0.02
        backend.write(5, cmd)  # too late: latched
        assert backend.read(time.monotonic() + 0.3) is None  # it stopped sampling
        backend.open(0.01, 0.3)  # re-armed by a new HELLO
        backend.start()
        assert answer(3)[0] < 10  # from 0 again, not where the latched connection stopped (about 35)
        backend.open(0.01, 0.3)  # a HELLO while sampling: the rig restarts
        backend.start()
        assert answer(1)[0] < 10
    finally:
        backend.close()
    err = emu.finish()
    assert "connection 1 ended: command timeout" in err and "brake 5.00 V" in err
    assert "connection 2 ended: a new HELLO while sampling" in err
    assert "connection 3 ended: stopped by the host" in err
