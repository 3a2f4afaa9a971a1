"""Killed, failed and disk-full runs: the output folder holds one consistent set, nothing stray is
left once the next run has been there, no worker outlives its sweep, and two sweeps into one
output do not both run.

The kill moments are random, uniform from 0.1 to 1.5 times what a complete run took on this
machine, so that they land in every phase (start-up, computing, writing, committing, done); the
seed is printed on failure and can be set with PAMARM_KILL_SEED.
"""

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pamarm import _files as F
from pamarm.cli import main
from pamarm.io.config import load_rig, rig_hash
from pamarm.study import sweep as W

PAMARM = [sys.executable, "-m", "pamarm.cli"]
SEED = int(os.environ.get("PAMARM_KILL_SEED", random.SystemRandom().randrange(2**32)))
FOREIGN = "notes.txt"  # a file of the user's in the output folder: never touched


@pytest.fixture
def rng():
    return random.Random(SEED)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _visible(folder: Path) -> dict:
    return {p.name: _sha(p) for p in folder.iterdir() if not p.name.startswith(".") and p.is_file()}


def _strays(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and p.name != F.MANIFEST)


def _run(argv, timeout=600):
    start = time.monotonic()
    r = subprocess.run([*PAMARM, *argv], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return time.monotonic() - start


def _run_and_kill(argv, delay: float) -> int:
    """Start ``pamarm ARGV`` and SIGKILL it after ``delay`` seconds (if it is still running)."""
    proc = subprocess.Popen([*PAMARM, *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        proc.kill()
    proc.communicate(timeout=120)
    return proc.returncode


def _one_set(folder: Path, old: dict, old_run: str, why: str) -> tuple[str, dict, str]:
    """The folder holds the old set or one whole new set (checked file by file against the
    manifest's SHA-256), and the user's file is untouched. Killed inside the commit (a window of
    a few renames), it holds a commit folder that the next pamarm command on it completes: done
    here as a reader would, then checked."""
    if (folder / F.COMMIT).exists():
        with F.settled_folder(folder, "test"):
            pass
    visible = _visible(folder)
    assert visible.pop(FOREIGN) == old[FOREIGN], why
    manifest = F.verify_folder(folder)
    assert set(visible) == set(manifest["files"]), f"{why}: files outside the manifest's set: {sorted(visible)}"
    stray = [s for s in _strays(folder) if not (s.startswith(F.STAGING_PREFIX) or s.endswith(".tmp"))]
    assert not stray, f"{why}: {stray}"
    if manifest["run"] == old_run:
        assert {**visible, FOREIGN: old[FOREIGN]} == old, why
        return "old", old, old_run
    return "new", {**visible, FOREIGN: old[FOREIGN]}, manifest["run"]


def _kill_cycle(folder: Path, argv_of, check_content, rng, kills: int = 2) -> list[str]:
    """A complete run; ``kills`` runs killed at random moments, each followed by the checks; a
    final complete run, after which nothing stray is left. Returns the outcomes ("old"/"new")."""
    took = _run(argv_of(0))
    (folder / FOREIGN).write_text("the user's own file\n")
    old, run = _visible(folder), F.read_manifest(folder)["run"]
    check_content(folder, 0)
    outcomes = []
    for i in range(1, kills + 1):
        delay = rng.uniform(0.1 * took, 1.5 * took)  # from start-up to past the end of a run
        why = f"kill {i} after {delay:.2f} s of a {took:.2f} s run (PAMARM_KILL_SEED={SEED})"
        _run_and_kill(argv_of(i), delay)
        outcome, old, run = _one_set(folder, old, run, why)
        check_content(folder, i if outcome == "new" else None)
        outcomes.append(outcome)
    _run(argv_of(kills + 1))
    assert _strays(folder) == [], f"left after the next run: {_strays(folder)} (PAMARM_KILL_SEED={SEED})"
    assert (folder / FOREIGN).read_text() == "the user's own file\n"
    check_content(folder, kills + 1)
    return outcomes


# --- simulate --out ------------------------------------------------------------------------------

LOADS = (9.6, 8.0, 7.0, 6.0, 5.0)


def _simulate_consistent(folder: Path, i):
    """metrics.json, config.toml and timeseries.csv are of one run."""
    metrics = json.loads((folder / "metrics.json").read_text())
    rig = load_rig(folder / "config.toml")
    assert metrics["provenance"]["rig_sha256"] == rig_hash(rig)
    last = (folder / "timeseries.csv").read_text().rstrip().splitlines()[-1].split(",")
    assert abs(float(last[1]) - metrics["final_angle_deg"]) < 1e-6
    if i is not None:
        assert rig.task.load == LOADS[i]


def test_simulate_out_killed_at_random_moments(tmp_path, rng):
    folder = tmp_path / "run"
    _kill_cycle(folder, lambda i: ["simulate", "--duration", "1", "--load", str(LOADS[i]), "--out", str(folder),
                                  "--overwrite"],
                _simulate_consistent, rng, kills=2)


def test_a_kill_inside_the_commit_is_completed_by_the_next_command(tmp_path):
    """Deterministic: the process dies after moving the first file of its commit (as kill -9
    would there); the raw folder says so, and `pamarm plot` on it completes the commit first."""
    folder = tmp_path / "run"
    _run(["simulate", "--duration", "0.5", "--load", "9.6", "--out", str(folder), "--no-plot"])
    code = ("import os, sys\nfrom pamarm import _files as F\nreal = os.replace\n"
            "def replace(a, b):\n    if F.COMMIT in str(a):\n        os._exit(9)\n    return real(a, b)\n"
            "os.replace = replace\nfrom pamarm.cli import main\nmain(sys.argv[1:])\n")
    r = subprocess.run([sys.executable, "-c", code, "simulate", "--duration", "0.5", "--load", "7", "--out",
                        str(folder), "--no-plot", "--overwrite"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 9, r.stderr
    assert (folder / F.COMMIT).is_dir()
    with pytest.raises(F.OutputError, match="unfinished commit"):
        F.verify_folder(folder)
    _run(["plot", str(folder)])
    F.verify_folder(folder)
    _simulate_consistent(folder, None)
    assert load_rig(folder / "config.toml").task.load == 7.0 and (folder / "panels.png").is_file()
    assert _strays(folder) == []


# --- reproduce ------------------------------------------------------------------------------------


def _reproduce_consistent(folder: Path, i):
    rig = load_rig(folder / "config.toml")
    report = (folder / "report.md").read_text()
    assert rig_hash(rig) in report and rig_hash(rig) in (folder / "report.html").read_text()
    assert len((folder / "sweep.csv").read_text().splitlines()) == 52
    if i is not None:
        assert rig.task.load == LOADS[i]


REPRODUCE = ["reproduce", "--duration", "1", "--no-sensitivity", "--quiet", "--overwrite"]


def test_reproduce_killed_at_random_moments(tmp_path, rng):
    folder = tmp_path / "results"
    _kill_cycle(folder, lambda i: [*REPRODUCE, "--load", str(LOADS[i]), "--out", str(folder)],
                _reproduce_consistent, rng, kills=2)


# --- compare --------------------------------------------------------------------------------------

SCENARIO = "[[scenario]]\nname = \"paper\"\nload_n = {}\ntarget_deg = 60\nstiffness_nm_per_deg = 0.1\n"


def _compare_consistent(folder: Path, i):
    doc = json.loads((folder / "comparison.json").read_text())
    load = doc["scenarios"][0]["load_n"]
    rows = (folder / "runs.csv").read_text().splitlines()
    assert all(r.split(",")[1] == f"{load:g}" for r in rows[1:])
    assert pq.read_table(folder / "runs.parquet").column("load_n").to_pylist() == [load] * (len(rows) - 1)
    if i is not None:
        assert load == LOADS[i]


def test_compare_killed_at_random_moments(tmp_path, rng):
    folder = tmp_path / "cmp"

    def argv(i):
        sc = tmp_path / f"scenarios{i}.toml"
        sc.write_text(SCENARIO.format(LOADS[i]))
        return ["compare", "--scenarios", str(sc), "--controller", "energy", "--no-sweep", "--duration", "1",
                "--out", str(folder), "--overwrite"]

    _kill_cycle(folder, argv, _compare_consistent, rng, kills=2)


# --- a full disk ----------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A 16 MiB tmpfs (needs root and a system that lets it mount one; else the test is skipped
    with the reason)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mnt)], capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=30)


def _fill(disk: Path, leave: int) -> Path:
    filler = disk / "filler"
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    with open(filler, "wb") as fh:
        fh.write(b"\0" * max(0, free - leave))
    return filler


def test_a_full_disk_leaves_the_previous_set(small_disk):
    folder = small_disk / "results"
    _run([*REPRODUCE, "--load", "9.6", "--out", str(folder)])
    old, run = _visible(folder), F.read_manifest(folder)["run"]
    filler = _fill(small_disk, leave=300_000)  # less than the new set's figures and report need
    r = subprocess.run([*PAMARM, *REPRODUCE, "--load", "8", "--out", str(folder)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 2 and "No space left on device" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert _visible(folder) == old and F.verify_folder(folder)["run"] == run and _strays(folder) == []
    assert load_rig(folder / "config.toml").task.load == 9.6
    # simulate --out on the same full disk: refused before the run, or failed while writing; the
    # folder keeps its set either way
    sim = small_disk / "run"
    r = subprocess.run([*PAMARM, "simulate", "--duration", "5", "--out", str(sim)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert ("needs about" in r.stderr or "No space left" in r.stderr) and _visible(sim) == {} and _strays(sim) == []
    # a sweep: the table is never half written; what was finished stays for the resume
    filler.unlink()
    _fill(small_disk, leave=20_000)
    table = small_disk / "mc" / "sweep.parquet"
    r = subprocess.run([*PAMARM, "sweep", "--duration", "0.3", "--sample", "task.load=4:12", "--n", "400",
                        "--chunk-size", "2", "--workers", "1", "--quiet", "--out", str(table.parent)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "No space left" in r.stderr, r.stderr
    assert not table.exists()
    assert not table.parent.exists() or not [p for p in table.parent.iterdir() if p.name.endswith(".tmp")]
    for p in W.parts_dir(table).glob("*.parquet"):
        assert W.read_fingerprint(p) is not None, p


# --- sweep ----------------------------------------------------------------------------------------


def _children(pid: int) -> set[int]:
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent has not collected it


# long enough (4,000 cases in 1,000 chunks: about 3.5 s on two idle cores, four times the latest
# kill) that the kill lands while the workers compute
SWEEP = ["sweep", "--duration", "1", "--sample", "task.load=4:12", "--sample", "brake.coil_time_constant=0.005:0.04",
         "--n", "4000", "--seed", "5", "--chunk-size", "4", "--workers", "2", "--quiet", "--json"]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the worker processes")
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_sweep_killed_at_a_random_moment_leaves_no_worker_and_resumes(tmp_path, rng, how):
    out = tmp_path / "mc" / "sweep.parquet"
    parts = W.parts_dir(out)
    log = tmp_path / "stderr.txt"  # a file, not a pipe: a worker left alive would hold a pipe open
    with open(log, "wb") as err_file:
        proc = subprocess.Popen([*PAMARM, *SWEEP, "--out", str(out.parent)], stdout=subprocess.DEVNULL, stderr=err_file)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not (len(workers) >= 2 and any(parts.glob("chunk-*.parquet"))):
            assert proc.poll() is None, log.read_text()
            workers |= _children(proc.pid)
            time.sleep(0.01)
        assert len(workers) >= 2, "the sweep started no workers"
        time.sleep(rng.uniform(0.0, 0.5))  # somewhere among the chunks
        workers |= _children(proc.pid)
        assert proc.poll() is None, "the sweep finished before the kill"
        os.kill(proc.pid, how)
        proc.wait(timeout=120)
        err = log.read_text()
        gone = time.monotonic() + 10
        while time.monotonic() < gone and any(_alive(w) for w in workers):
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)], f"workers left alive after {how.name} of the sweep"
    finally:
        for w in workers:  # never leave them behind, even when the test fails
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
    whole = out.exists() and not parts.exists()  # a much faster machine: the sweep had finished
    if how == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    elif whole:  # the handler covers the report; only the interpreter's exit is left unguarded
        assert proc.returncode in (0, 143, -signal.SIGTERM), err
    else:
        assert proc.returncode == 143 and err.strip().endswith("run the same command again to resume"), err
    assert not out.exists() or pq.read_table(out).num_rows == 4000
    for p in parts.glob("*.parquet"):  # every part left is whole (it has its fingerprint)
        assert W.read_fingerprint(p) is not None, p
    r = subprocess.run([*PAMARM, *SWEEP, "--out", str(out.parent)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert pq.read_table(out).num_rows == 4000 and not parts.exists()
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]



def test_a_sigterm_while_the_report_is_written_ends_in_143(tmp_path, capsys, monkeypatch):
    """The sweep's SIGTERM handler stays until its report is written: a SIGTERM that lands after
    the table is whole ends in 143 and one line saying the table is whole, not in the default
    death by signal (which a faster machine met in the test above)."""
    from pamarm.commands import sweep as C

    landed = []
    guard = signal.signal(signal.SIGTERM, lambda *a: landed.append("after the handler was restored"))

    def report_then_term(args, report):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1.0)  # the handler runs between two bytecodes, well within this
        landed.append("not raised")

    monkeypatch.setattr(C, "_write_report", report_then_term)
    out = tmp_path / "mc"
    try:
        code = main(["sweep", "--duration", "0.2", "--sample", "task.load=4:12", "--n", "4", "--workers", "1",
                     "--quiet", "--out", str(out)])
    finally:
        restored = signal.signal(signal.SIGTERM, guard)
    assert not landed and code == 143, landed
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"pamarm: terminated; the sweep had finished: its table {out / 'sweep.parquet'} is whole"], err
    assert pq.read_table(out / "sweep.parquet").num_rows == 4
    assert restored is not C._on_sigterm  # the handler is put back after the command

def test_two_sweeps_into_one_output(tmp_path, capsys):
    """While a sweep runs, a second one into the same --out (the same arguments, forced with
    --overwrite, or other arguments) is refused at once, naming the first; once the first has
    stopped, the lock is free again."""
    out = tmp_path / "mc" / "sweep.parquet"
    argv = ["sweep", "--duration", "1", "--sample", "task.load=4:12", "--n", "20000", "--chunk-size", "50", "--quiet",
            "--out", str(out.parent)]
    first = subprocess.Popen([*PAMARM, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not list(W.parts_dir(out).glob("chunk-*.parquet")):
            assert first.poll() is None, first.communicate()
            time.sleep(0.01)
        start = time.monotonic()
        other = [*argv[:6], "10", *argv[7:]]
        for args in (argv, [*argv, "--overwrite"], other):
            assert main(args) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and f"in use by process {first.pid} (" in err[0] and "sweep" in err[0], err
        assert time.monotonic() - start < 30  # told at once, not after computing
        assert first.poll() is None  # and the first goes on undisturbed
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 143, err
    assert main(other) == 2  # free again: now the other arguments are the problem
    assert "holds an unfinished sweep with other arguments" in capsys.readouterr().err
