"""The first run after an install: with an empty numba cache (each test its own NUMBA_CACHE_DIR)
the rig answers the handshake, the run completes, and the compiled code reaches the cache.

The watchdog is relaxed here: these tests are about start-up, and must not fail because the
machine running them stalls during the run (the watchdog's own tests are elsewhere)."""

import json
import os
import re
import subprocess
import sys

PAMARM = [sys.executable, "-m", "pamarm.cli"]
RELAXED = ["--set", "safety.frame_timeout=0.5", "--set", "safety.max_deadline_misses=100000",
           "--set", "safety.command_timeout=5"]


def cold_env(tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("PAMARM_NOJIT", None)
    return env, cache


def check_notice(stderr):
    """A slow start says what it does, and when it is ready (at least SLOW_START_NOTICE s later)."""
    from pamarm.commands.run import SLOW_START_NOTICE

    if "compiling" in stderr:
        ready = re.search(r"ready after ([0-9.]+) s", stderr)
        assert ready and float(ready.group(1)) >= SLOW_START_NOTICE - 0.1, stderr


def test_first_sim_run_with_an_empty_numba_cache_completes(tmp_path):
    env, cache = cold_env(tmp_path)
    p = subprocess.run([*PAMARM, "run", "--backend", "sim", "--duration", "0.5", "--json", *RELAXED],
                       capture_output=True, text=True, env=env, timeout=900)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["complete"] is True and s["safe_state"] is None
    assert "no answer" not in p.stderr
    check_notice(p.stderr)
    assert list(cache.rglob("*.nbi")), "the compiled code did not reach the cache"


def test_first_serial_run_against_a_fresh_emulator_with_an_empty_numba_cache_completes(tmp_path):
    env, _ = cold_env(tmp_path)
    emu = subprocess.Popen([*PAMARM, "rig-emulator", "--lockstep", "--duration", "0.3", "--wait", "600"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        port = emu.stdout.readline().strip()  # printed once the emulator can answer at once
        assert port.startswith("/dev/"), emu.stderr.read()
        p = subprocess.run([*PAMARM, "run", "--backend", f"serial:{port}", "--duration", "0.3", "--json"],
                           capture_output=True, text=True, env=env, timeout=900)
        _, emu_err = emu.communicate(timeout=60)
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["complete"] is True
    assert "connection 1 ended: stopped by the host" in emu_err
    check_notice(emu_err)
