"""The bad-input corpus: every malformed input ends in exit status 2 and ONE line on stderr that
names the field, the value and what is allowed; never a traceback, never a partial output file."""

import math
import os
import re
import subprocess
import sys

import pytest

from pamarm.cli import main
from pamarm.io.config import builtin_rig_path

RIG_TEXT = builtin_rig_path().read_text()


def _edit(section, key, value):
    """The built-in rig with ``key`` of ``[section]`` set to the TOML text ``value`` (None: removed)."""
    out, current = [], None
    for line in RIG_TEXT.splitlines():
        m = re.match(r"^\[(\w+)\]", line)
        if m:
            current = m.group(1)
        if current == section and re.match(rf"^{key}\s*=", line):
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def _drop_section(section):
    out, skip = [], False
    for line in RIG_TEXT.splitlines():
        m = re.match(r"^\[(\w+)\]", line)
        if m:
            skip = m.group(1) == section
        if not skip:
            out.append(line)
    return "\n".join(out) + "\n"


def _add(section, text):
    return RIG_TEXT.replace(f"[{section}]\n", f"[{section}]\n{text}\n", 1)


CSV_HEADER = "time_s,theta_deg\n"

# (id, kind, payload, substrings the one-line message must contain: field, value, what is allowed)
# kind "rig": payload is the rig file text (str) or bytes; "args": extra command-line arguments of
# ``pamarm simulate``; "csv": the text or bytes of a measured-run CSV given to ``pamarm plot``.
CORPUS = [
    # --- rig file: keys and sections
    ("unknown key", "rig", _add("muscle", "colour = 1.0"), ["muscle.colour", "known keys"]),
    ("unknown section", "rig", RIG_TEXT + "\n[motor]\ngain = 1.0\n", ["[motor]", "known sections"]),
    ("missing key", "rig", _edit("sim", "dt", None), ["sim.dt", "missing", "(0, 0.01]"]),
    ("missing key with choices", "rig", _edit("controller", "law", None), ["controller.law", "missing", "none, energy"]),
    ("missing section", "rig", _drop_section("brake"), ["[brake]", "missing"]),
    ("section not a table", "rig", "muscle = 3\n" + _drop_section("muscle"), ["[muscle]", "table", "int"]),
    # --- rig file: types
    ("string for a number", "rig", _edit("muscle", "n_segments", '"three"'), ["muscle.n_segments", "'three'", "[1, 20]"]),
    ("boolean for a number", "rig", _edit("arm", "link_mass", "true"), ["arm.link_mass", "True", "[0, 100]"]),
    ("list for a number", "rig", _edit("arm", "link_length", "[0.25, 0.3]"), ["arm.link_length", "[0.25, 0.3]", "[0.01, 5]"]),
    ("table for a number", "rig", _edit("arm", "gravity", "{ x = 1 }"), ["arm.gravity", "{'x': 1}", "[0, 30]"]),
    ("non-integer count", "rig", _edit("muscle", "n_segments", "2.5"), ["muscle.n_segments", "2.5", "integer"]),
    ("number for a choice", "rig", _edit("controller", "law", "1"), ["controller.law", "1", "none, energy"]),
    ("unknown choice", "rig", _edit("muscle", "rubber_law", '"steel"'), ["muscle.rubber_law", "steel", "linear"]),
    ("date for a number", "rig", _edit("sim", "duration", "2024-01-01"), ["sim.duration", "2024", "(0, 3600]"]),
    # --- rig file: non-finite and out of range
    ("NaN", "rig", _edit("arm", "link_mass", "nan"), ["arm.link_mass", "nan", "[0, 100]"]),
    ("infinity", "rig", _edit("pneumatics", "dead_volume", "inf"), ["pneumatics.dead_volume", "inf", "[0, 0.001]"]),
    ("minus infinity", "rig", _edit("task", "load", "-inf"), ["task.load", "-inf", "[0, 1000]"]),
    ("overflowing literal", "rig", _edit("arm", "link_inertia_com", "1e400"), ["arm.link_inertia_com", "inf", "[0, 100]"]),
    ("negative mass", "rig", _edit("arm", "link_mass", "-0.168"), ["arm.link_mass", "-0.168", "[0, 100]"]),
    ("negative load", "rig", _edit("task", "load", "-9.6"), ["task.load", "-9.6", "[0, 1000]"]),
    ("zero step", "rig", _edit("sim", "dt", "0.0"), ["sim.dt", "0", "(0, 0.01]"]),
    ("negative step", "rig", _edit("sim", "dt", "-1e-4"), ["sim.dt", "-0.0001", "(0, 0.01]"]),
    ("step above the control period", "rig", _edit("sim", "dt", "0.002"), ["sim.dt", "0.002", "sample_period"]),
    ("step not dividing the period", "rig", _edit("sim", "dt", "0.0003"), ["sim.dt", "0.0003", "whole number"]),
    ("zero control period", "rig", _edit("controller", "sample_period", "0.0"), ["controller.sample_period", "0", "(1e-05, 0.1]"]),
    ("target outside the movable range", "rig", _edit("task", "target", "2.5"), ["task.target", "143.2", "[0, 120]"]),
    ("initial angle outside the range", "rig", _edit("task", "initial_angle", "-0.2"), ["task.initial_angle", "-11.4", "[0, 120]"]),
    ("end stops reversed", "rig", _edit("arm", "angle_min", "2.5"), ["arm.angle_min", "2.5", "below arm.angle_max"]),
    ("off torque above max torque", "rig", _edit("brake", "off_torque", "6.0"), ["brake.off_torque", "6", "below brake.max_torque"]),
    ("contraction beyond the arc's limit", "rig", _edit("muscle", "eps_max", "0.4"), ["muscle.eps_max", "0.4", "0.363"]),
    ("brake map not increasing", "rig", _edit("brake", "torque_map", '"table"\nmap_voltage = [0.0, 3.0, 2.0, 5.0]\nmap_torque = [0.05, 1.0, 2.0, 5.6]'), ["brake.map_voltage", "[0.0, 3.0, 2.0, 5.0]", "strictly increasing"]),
    ("zero reference tolerance", "rig", _edit("sim", "reference_rtol", "0.0"), ["sim.reference_rtol", "0", "[1e-12, 0.001]"]),
    ("unknown integrator", "rig", _edit("sim", "integrator", '"rk4"'), ["sim.integrator", "rk4", "fixed, reference"]),
    # --- rig file: not a rig file at all
    ("empty file", "rig", "", ["empty"]),
    ("only comments", "rig", "# nothing here\n", ["empty"]),
    ("binary file", "rig", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", ["not a text file"]),
    ("NUL byte in text", "rig", RIG_TEXT.replace("[sim]", "[sim]\x00", 1), ["not a text file", "NUL"]),
    ("not UTF-8", "rig", RIG_TEXT.encode() + b"\n# \xff\xfe\n", ["not a text file", "UTF-8"]),
    ("invalid TOML", "rig", RIG_TEXT.replace("dt = 0.001 ", "dt = = 0.001 "), ["not valid TOML", "line"]),
    ("duplicate key", "rig", _add("sim", "dt = 0.0001"), ["not valid TOML"]),
    ("no such file", "path", "missing.toml", ["--rig", "missing.toml", "no such file"]),
    ("a directory", "path", "folder", ["--rig", "is a directory", "rig.toml file"]),
    ("path through a file", "path", "rig.toml/inner.toml", ["--rig", "inner.toml", "cannot be read"]),
    # --- infeasible tasks
    ("stiffness too low to hold", "args", ["--stiffness", "0.001"], ["task.stiffness = 0.001 N m/deg", "feasible task.stiffness at 60 deg: 0.03926 to 0.3042 N m/deg"]),
    ("stiffness beyond the valve", "args", ["--stiffness", "5"], ["task.stiffness = 5 N m/deg", "pneumatics.max_pressure = 500 kPa", "feasible task.stiffness at 60 deg"]),
    ("target beyond the muscles", "args", ["--target", "110"], ["task.target = 110 deg", "contraction", "(0.01, 0.32)", "no task.stiffness is feasible"]),
    # --- theta_alpha
    ("theta_alpha zero", "args", ["--theta-alpha", "0"], ["--theta-alpha", "0", "(0, theta_d]"]),
    ("theta_alpha negative", "args", ["--theta-alpha", "-10"], ["--theta-alpha", "-10", "(0, theta_d]"]),
    ("theta_alpha above theta_d", "args", ["--theta-alpha", "70"], ["controller.dissipation_section", "70", "(0, theta_d - theta_0 = 60] deg"]),
    ("theta_alpha beyond 180 deg", "args", ["--theta-alpha", "200"], ["controller.dissipation_section", "in degrees: 200 outside (0, 180]"]),
    ("target beyond 180 deg", "args", ["--target", "200"], ["task.target", "in degrees: 200 outside [-180, 180]"]),
    ("theta_alpha not a number", "args", ["--theta-alpha", "thirty"], ["--theta-alpha", "thirty", "number"]),
    # --- command-line options
    ("duration NaN", "args", ["--duration", "nan"], ["--duration", "nan", "finite number"]),
    ("duration zero", "args", ["--duration", "0"], ["sim.duration", "0", "(0, 3600]"]),
    ("duration negative", "args", ["--duration", "-1"], ["sim.duration", "-1", "(0, 3600]"]),
    ("load infinite", "args", ["--load", "inf"], ["--load", "inf", "finite number"]),
    ("target not a number", "args", ["--target", "sixty"], ["--target", "sixty", "number"]),
    ("unknown controller", "args", ["--controller", "fuzzy_logic"], ["--controller", "fuzzy_logic", "none"]),
    ("--set without =", "args", ["--set", "sim.dt"], ["--set sim.dt", "section.key=value"]),
    ("--set without section", "args", ["--set", "dt=1e-4"], ["--set dt=1e-4", "section.key=value"]),
    ("--set unknown section", "args", ["--set", "motor.gain=1"], ["motor", "known"]),
    ("--set unknown key", "args", ["--set", "sim.step=1e-4"], ["sim.step", "known keys"]),
    ("--set empty value", "args", ["--set", "sim.dt="], ["--set sim.dt=", "empty"]),
    ("--set word for a number", "args", ["--set", "sim.dt=small"], ["sim.dt=small", "(0, 0.01]"]),
    ("--set NaN", "args", ["--set", "sim.dt=nan"], ["sim.dt", "nan", "(0, 0.01]"]),
    ("--set infinity", "args", ["--set", "brake.max_torque=inf"], ["brake.max_torque", "inf", "[0.01, 100]"]),
    ("--set unknown choice", "args", ["--set", "controller.law=pid"], ["controller.law", "pid", "none, energy"]),
    ("--set bad table", "args", ["--set", "brake.map_voltage=0,x,5"], ["brake.map_voltage", "0,x,5", "comma-separated numbers"]),
    ("--out is a file", "outfile", [], ["--out", "cannot create"]),
    # --- measured-run CSV (pamarm plot)
    ("CSV empty", "csv", "", ["no header"]),
    ("CSV binary", "csv", b"\x00\x01\x02\xff", ["not a text file"]),
    ("CSV unknown column", "csv", "time_s,theta_rad\n0,1\n0.1,2\n", ["theta_rad", "unknown column", "theta_deg"]),
    ("CSV missing theta", "csv", "time_s,omega_rad_s\n0,1\n0.1,2\n", ["theta_deg", "required"]),
    ("CSV duplicate column", "csv", "time_s,theta_deg,theta_deg\n0,1,1\n0.1,2,2\n", ["theta_deg", "twice"]),
    ("CSV word for a number", "csv", CSV_HEADER + "0,1\n0.1,abc\n", ["theta_deg", "'abc'", "not a number"]),
    ("CSV NaN", "csv", CSV_HEADER + "0,1\n0.1,nan\n", ["theta_deg", "'nan'", "not finite"]),
    ("CSV time not increasing", "csv", CSV_HEADER + "0,1\n0.1,2\n0.1,3\n", ["time_s", "0.1", "strictly increasing"]),
    ("CSV short row", "csv", CSV_HEADER + "0,1\n0.1\n", ["expected 2 values", "got 1"]),
    ("CSV header only", "csv", CSV_HEADER, ["not followed by any data"]),
    ("CSV field over the csv limit", "csv", CSV_HEADER + "0," + "1" * 200_000 + "\n0.1,2\n", ["run.csv:2", "not a valid CSV line", "field limit"]),
    ("CSV no such file", "csvpath", "missing.csv", ["missing.csv", "no such file"]),
    ("CSV folder without timeseries.csv", "csvpath", ".", ["no timeseries.csv", "pamarm simulate --out"]),
    ("massless arm", "args", ["--load", "0", "--set", "arm.link_mass=0", "--set", "arm.link_inertia_com=0"], ["arm.link_inertia_com", "= 0 kg m^2", "allowed: > 0"]),
    ("CSV all before the step", "csv", CSV_HEADER + "-0.2,1\n-0.1,2\n", ["fewer than two samples", "time 0"]),
]
assert len(CORPUS) >= 40


#: the longest one-line message allowed (the longest today lists the known CSV columns: about 570)
MAX_LINE = 1000


def _one_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err[:2000]}"
    assert "Traceback" not in err
    assert len(lines[0]) <= MAX_LINE, f"a line of {len(lines[0])} characters: {lines[0][:300]}..."
    assert "\x1b" not in lines[0], "a terminal escape reached stderr"
    return lines[0]


def _argv(case, tmp_path):
    _, kind, payload, _ = case
    out = tmp_path / "out"
    if kind == "rig":
        f = tmp_path / "rig.toml"
        f.write_bytes(payload if isinstance(payload, bytes) else payload.encode())
        return ["simulate", "--rig", str(f), "--duration", "0.2", "--out", str(out)], out
    if kind == "path":
        (tmp_path / "rig.toml").write_text(RIG_TEXT)
        (tmp_path / "folder").mkdir()  # a folder without a rig.toml (a folder with one is a rig)
        return ["simulate", "--rig", str(tmp_path / payload), "--out", str(out)], out
    if kind == "args":
        return ["simulate", "--duration", "0.2", *payload, "--out", str(out)], out
    if kind == "outfile":
        blocker = tmp_path / "blocker"
        blocker.write_text("keep me\n")
        return ["simulate", "--duration", "0.2", "--out", str(blocker / "sub")], tmp_path / "none"
    if kind == "csvpath":
        return ["plot", str(tmp_path / payload), "--out", str(out)], out
    if kind == "csv":
        f = tmp_path / "run.csv"
        f.write_bytes(payload if isinstance(payload, bytes) else payload.encode())
        return ["plot", str(f), "--out", str(out)], out
    raise AssertionError(kind)


def _files(path):
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


@pytest.mark.parametrize("case", CORPUS, ids=[c[0] for c in CORPUS])
def test_malformed_input_is_one_clear_line(case, tmp_path, capsys):
    argv, out = _argv(case, tmp_path)
    if case[1] in ("csv", "csvpath"):
        out.mkdir()
    with pytest.raises(SystemExit) if case[0] in ARGPARSE_CASES else _nullcontext() as exc:
        code = main(argv)
    if case[0] in ARGPARSE_CASES:
        code = exc.value.code
    captured = capsys.readouterr()
    assert code == 2, captured.err
    line = _one_line(captured.err)
    for part in case[3]:
        assert part in line, f"{part!r} not in: {line}"
    assert captured.out == ""
    assert _files(out) == [], "a partial output file was left"
    if case[1] == "outfile":
        assert (tmp_path / "blocker").read_text() == "keep me\n"


class _nullcontext:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


#: cases rejected by argparse itself (it exits with status 2 through SystemExit)
ARGPARSE_CASES = {"theta_alpha not a number", "duration NaN", "load infinite", "target not a number",
                  "unknown controller"}


@pytest.mark.parametrize("index", [0, 8, 14, 35, 45, 55, 66, 70])
def test_malformed_input_in_a_real_process(index, tmp_path):
    case = CORPUS[index]
    argv, out = _argv(case, tmp_path)
    if case[1] in ("csv", "csvpath"):
        out.mkdir()
    r = subprocess.run([sys.executable, "-m", "pamarm.cli", *argv], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONWARNINGS="error::RuntimeWarning"))
    assert r.returncode == 2
    line = _one_line(r.stderr)
    assert all(part in line for part in case[3]), line
    assert _files(out) == []


def test_feasible_stiffness_bounds_are_the_solver_limits(rig):
    from pamarm.control.pressure import InfeasibleError, feasible_stiffness, solve_pressures
    from pamarm.sim.engine import muscle_table

    table = muscle_table(rig.muscle)
    for angle in (0.3, rig.task.target, 1.5):
        lo, hi = feasible_stiffness(rig, table, angle)
        solve_pressures(rig, table, angle, lo * (1 + 1e-6))
        solve_pressures(rig, table, angle, hi * (1 - 1e-6))
        for outside in (lo * (1 - 1e-3), hi * (1 + 1e-3)):
            with pytest.raises(InfeasibleError):
                solve_pressures(rig, table, angle, outside)
    assert feasible_stiffness(rig, table, 110 * math.pi / 180) is None


def test_a_run_that_fails_at_once_still_reports_in_one_piece(tmp_path, capsys, monkeypatch, rig):
    # a run that stops within its first control period has no defined metrics (JSON null):
    # the summary line must still print (it used to raise TypeError on None)
    import pamarm.sim.engine as engine

    real = engine.simulate

    def failing(r, **kw):
        res = real(r.replace(sim={"duration": 0.001}), throw=False)
        res = engine.SimulationResult(**{**res.__dict__, "data": res.data[:1], "status": "nonfinite",
                                         "metrics": {k: float("nan") for k in res.metrics}})
        raise engine.SimulationError("simulation stopped at t = 0.0000 s: the state became non-finite", res)

    monkeypatch.setattr(engine, "simulate", failing)
    code = main(["simulate", "--duration", "0.2", "--out", str(tmp_path / "out"), "--no-plot"])
    captured = capsys.readouterr()
    assert code == 1
    assert "status nonfinite" in captured.out and "nan" in captured.out
    assert _one_line(captured.err).startswith("pamarm: simulation failed")
    # nothing is lost: what was computed is written
    assert (tmp_path / "out" / "timeseries.csv").is_file() and (tmp_path / "out" / "metrics.json").is_file()


# --- hostile input: what a tester trying to break pamarm gives it ------------------------------
# Each case builds its arguments in a fresh folder and must end in the given status with one line
# of bounded length containing the given parts, within a time limit, writing nothing.

class _Hang(BaseException):
    """Raised by the alarm when a case runs longer than its time limit."""


TIME_LIMIT_S = 60


def _rig_with(tmp, text_or_bytes, name="rig.toml"):
    f = tmp / name
    f.write_bytes(text_or_bytes if isinstance(text_or_bytes, bytes) else text_or_bytes.encode())
    return f


def _keep(tmp, name):
    """No arguments: a file the user keeps, where plot would write its PNG by default."""
    _rig_with(tmp, NOT_PNG, name)
    return []


def _fifo(tmp, name):
    f = tmp / name
    os.mkfifo(f)  # no writer: reading it would block forever
    return f


def _sparse(tmp, name, size):
    f = tmp / name
    with open(f, "wb") as fh:
        fh.truncate(size)
    return f


SIM = ["simulate", "--duration", "0.2"]
SWEEP = ["sweep", "--duration", "0.2", "--quiet"]
SCENARIO = "[[scenario]]\nname = \"{}\"\nload_n = 9.6\ntarget_deg = 60\nstiffness_nm_per_deg = 0.1\n"
NOT_PNG = "a text file the user keeps\n"

# (id, argv builder (tmp, out) -> argv, status, parts of the line)
HOSTILE = [
    # files that are not regular files, or too large
    ("rig is a FIFO", lambda t, o: [*SIM, "--rig", str(_fifo(t, "rig.toml")), "--out", str(o)], 2,
     ["--rig", "FIFO (named pipe)", "not a regular file"]),
    ("rig is /dev/zero", lambda t, o: [*SIM, "--rig", "/dev/zero", "--out", str(o)], 2,
     ["--rig /dev/zero", "character device"]),
    ("rig of 5 GiB", lambda t, o: [*SIM, "--rig", str(_sparse(t, "rig.toml", 5 * 2**30)), "--out", str(o)], 2,
     ["--rig", "is 5 GiB, more than the limit of 4 MiB"]),
    ("CSV is a FIFO", lambda t, o: ["plot", str(_fifo(t, "run.csv")), "--out", str(o)], 2,
     ["run.csv", "FIFO (named pipe)"]),
    ("CSV is /dev/zero", lambda t, o: ["plot", "/dev/zero", "--out", str(o)], 2,
     ["/dev/zero", "character device"]),
    ("CSV of 300 MiB", lambda t, o: ["plot", str(_sparse(t, "run.csv", 300 * 2**20)), "--out", str(o)], 2,
     ["run.csv", "300 MiB, more than the limit of 256 MiB", "--max-input-mb"]),
    ("CSV above a lowered limit", lambda t, o: ["plot", str(_sparse(t, "run.csv", 2 * 2**20)), "--max-input-mb", "1",
                                               "--out", str(o)], 2, ["more than the limit of 1 MiB"]),
    ("experiment is a FIFO", lambda t, o: ["reproduce", "--experiment", str(_fifo(t, "m.csv")), "--out", str(o)], 2,
     ["m.csv", "FIFO"]),
    ("scenarios is a FIFO", lambda t, o: ["compare", "--scenarios", str(_fifo(t, "s.toml")), "--out", str(o)], 2,
     ["--scenarios", "FIFO"]),
    ("scenario name with a terminal escape", lambda t, o: [
        "compare", "--scenarios", str(_rig_with(t, SCENARIO.format("\\u001b[31mred"), "s.toml")), "--out", str(o)], 2,
     ["scenario 1", "name", "\\x1b[31mred", "letters, digits"]),
    ("scenario name with markup", lambda t, o: [
        "compare", "--scenarios", str(_rig_with(t, SCENARIO.format("<script>x</script>"), "s.toml")), "--out", str(o)], 2,
     ["scenario 1", "<script>", "letters, digits"]),
    # values quoted in messages are bounded
    ("1 MB string for a choice", lambda t, o: [
        *SIM, "--rig", str(_rig_with(t, _edit("muscle", "rubber_law", '"' + "x" * 1_000_000 + '"'))), "--out", str(o)], 2,
     ["muscle.rubber_law", "(1000000 characters)", "linear"]),
    ("1 MB string for a number", lambda t, o: [
        *SIM, "--rig", str(_rig_with(t, _edit("arm", "link_mass", '"' + "9" * 1_000_000 + '"'))), "--out", str(o)], 2,
     ["arm.link_mass", "(1000000 characters)", "got str"]),
    ("1 MB key", lambda t, o: [*SIM, "--rig", str(_rig_with(t, _add("muscle", "k" * 1_000_000 + " = 1"))),
                               "--out", str(o)], 2, ["unknown key muscle.", "(1000000 characters)", "known keys"]),
    ("1 MB --set value", lambda t, o: [*SIM, "--set", "sim.dt=" + "x" * 1_000_000, "--out", str(o)], 2,
     ["--set sim.dt=xxx", "...", "expected a number"]),
    ("1 MB --set number", lambda t, o: [*SIM, "--set", "sim.dt=" + "1" * 1_000_000, "--out", str(o)], 2,
     ["sim.dt = inf s is not finite"]),
    ("1 MB CSV column name", lambda t, o: ["plot", str(_rig_with(t, "time_s," + "c" * 100_000 + "\n0,1\n", "run.csv")),
                                          "--out", str(o)], 2, ["unknown column", "(100000 characters)"]),
    ("300-digit count", lambda t, o: [*SWEEP, "--param", "task.load=1:2:1e-300", "--out", str(o / "x")], 2,
     ["--param task.load=1:2:1e-300", "1e+300 values", "10,000,000"]),
    ("step of the smallest float", lambda t, o: [*SWEEP, "--param", "task.load=1:2:5e-324", "--out", str(o / "x")],
     2, ["values, more than 10,000,000"]),
    # values in range whose combination cannot run
    ("dt 5e-324", lambda t, o: [*SIM, "--set", "sim.dt=5e-324", "--out", str(o)], 2,
     ["sim.dt = 4.94066e-324 s", "steps per controller.sample_period", "sim.dt >= 1e-09 s"]),
    ("dt 1e-300", lambda t, o: [*SIM, "--set", "sim.dt=1e-300", "--out", str(o)], 2, ["sim.dt = 1e-300 s", "1e+297 steps"]),
    ("dt 1e-25", lambda t, o: [*SIM, "--set", "sim.dt=1e-25", "--out", str(o)], 2, ["sim.dt = 1e-25 s", "at most 1,000,000"]),
    ("dt 1e-15", lambda t, o: [*SIM, "--set", "sim.dt=1e-15", "--out", str(o)], 2, ["sim.dt = 1e-15 s", "1e+12 steps"]),
    ("dt 1e-9 for 6 s", lambda t, o: ["simulate", "--set", "sim.dt=1e-9", "--out", str(o)], 2,
     ["6e+09 integration steps", "sim.dt = 1e-09 s", "limit of 1e+09", "--allow-large"]),
    ("an hour at 20 us", lambda t, o: ["simulate", "--duration", "3600", "--set", "controller.sample_period=2e-5",
                                       "--set", "sim.dt=2e-5", "--out", str(o)], 2,
     ["sim.duration = 3600 s", "GiB of memory", "180,000,001 recorded samples"]),
    ("muscle table of 100000 points", lambda t, o: [*SIM, "--set", "muscle.table_points=100000", "--out", str(o)], 2,
     ["muscle.table_points = 100000", "[50, 10000]"]),
    ("sweep case with dt 1e-9", lambda t, o: [*SWEEP, "--duration", "6", "--param", "sim.dt=2e-4,1e-9",
                                              "--out", str(o / "x")], 2,
     ["case 1 of the sweep (sim.dt = 1e-09)", "integration steps", "--allow-large"]),
    # integers
    ("seed above 2**63-1", lambda t, o: [*SIM, "--set", "sensors.seed=9223372036854775808", "--out", str(o)], 2,
     ["sensors.seed = 9223372036854775808", "[0, 9223372036854775807]"]),
    ("seed with a digit separator", lambda t, o: [*SIM, "--set", "sensors.seed=1_0", "--out", str(o)], 2,
     ["--set sensors.seed=1_0", "expected an integer in [0, 9223372036854775807]"]),
    ("full-width digits", lambda t, o: [*SIM, "--set", "sim.dt=\uff11e-4", "--out", str(o)], 2,
     ["--set sim.dt=\uff11e-4", "expected a number"]),
    ("duration with a digit separator", lambda t, o: ["simulate", "--duration", "1_0", "--out", str(o)], 2,
     ["--duration", "'1_0'", "expected a number"]),
    ("CSV cell with a digit separator", lambda t, o: [
        "plot", str(_rig_with(t, CSV_HEADER + "0,1\n0.1,1_0\n", "run.csv")), "--out", str(o)], 2,
     ["run.csv:3: column theta_deg: '1_0' is not a number"]),
    ("CSV cell in full-width digits", lambda t, o: [
        "plot", str(_rig_with(t, CSV_HEADER + "0,1\n0.1,\uff12\n", "run.csv")), "--out", str(o)], 2,
     ["run.csv:3: column theta_deg", "is not a number"]),
    ("sweep seed -1", lambda t, o: [*SWEEP, "--sample", "task.load=1:2", "--n", "3", "--seed", "-1",
                                    "--out", str(o / "x")], 2, ["--seed", "-1", "[0, 9223372036854775807]"]),
    ("sweep --n 1_0", lambda t, o: [*SWEEP, "--sample", "task.load=1:2", "--n", "1_0", "--out", str(o / "x")], 2,
     ["--n", "'1_0'"]),
    ("sweep --workers 0", lambda t, o: [*SWEEP, "--param", "task.load=1,2", "--workers", "0",
                                        "--out", str(o / "x")], 2, ["--workers", "[1, 100000]"]),
    ("sweep scheduler garbage", lambda t, o: [*SWEEP, "--param", "task.load=1,2", "--scheduler", "garbage",
                                              "--out", str(o / "x")], 2,
     ["--scheduler 'garbage'", "HOST:PORT"]),
    # outputs
    ("plot over a file that is not a PNG", lambda t, o: [
        "plot", str(_rig_with(t, CSV_HEADER + "0,1\n0.1,2\n", "run.csv")), *_keep(t, "run.png")],
     2, ["run.png", "exists", "--overwrite"]),
    ("plot into a file named as the folder", lambda t, o: [
        "plot", str(_rig_with(t, CSV_HEADER + "0,1\n0.1,2\n", "run.csv")), "--out", str(_rig_with(t, NOT_PNG, "x.txt"))],
     2, ["x.txt", "is not a folder"]),
    ("plot into a file as a folder", lambda t, o: [
        "plot", str(_rig_with(t, CSV_HEADER + "0,1\n0.1,2\n", "run.csv")),
        "--out", str(_rig_with(t, NOT_PNG, "afile") / "x")], 2, ["afile", "cannot create the directory"]),
    ("sweep into a .parquet name", lambda t, o: [*SWEEP, "--param", "task.load=1,2", "--out", str(o / "x.parquet")], 2,
     ["x.parquet", "--out is the folder", "sweep.parquet"]),
]


@pytest.mark.parametrize("case", HOSTILE, ids=[c[0] for c in HOSTILE])
def test_hostile_input_is_one_bounded_line_within_a_time_limit(case, tmp_path, capsys):
    import signal

    name, build, status, parts = case
    work = tmp_path / "in"
    work.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    argv = build(work, out)
    before = {p: p.read_bytes() for p in work.iterdir() if p.is_file() and p.stat().st_size < 2**20}

    def hang(signum, frame):
        raise _Hang(f"{name}: still running after {TIME_LIMIT_S} s")

    previous = signal.signal(signal.SIGALRM, hang)
    signal.alarm(TIME_LIMIT_S)
    try:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    captured = capsys.readouterr()
    assert code == status, captured.err[:2000]
    line = _one_line(captured.err)
    for part in parts:
        assert part in line, f"{part!r} not in: {line}"
    assert captured.out == ""
    assert _files(out) == [], "output was written"
    assert not list(out.glob("*.parts")), "a sweep's parts folder was left"
    for p, data in before.items():  # a refused --out is left as it was
        assert p.read_bytes() == data


def test_a_rig_file_with_a_byte_order_mark_runs(tmp_path, capsys):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + RIG_TEXT.encode())
    assert main(["simulate", "--rig", str(f), "--duration", "0.1", "--json"]) == 0
    assert '"status": "ok"' in capsys.readouterr().out


def test_integers_from_set_are_exact(tmp_path, capsys):
    import json

    for seed in ("9007199254740993", "9223372036854775807"):  # 2**53 + 1, and the largest seed
        assert main(["simulate", "--duration", "0.01", "--set", f"sensors.seed={seed}", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["provenance"]["seed"] == int(seed)


@pytest.mark.parametrize("how,status,message", [
    ("full", 1, "cannot write to standard output (No space left on device)"),
    ("closed", 1, "cannot write to standard output (it is closed)"),
])
def test_an_unwritable_standard_output_is_one_line(how, status, message, tmp_path):
    argv = [sys.executable, "-m", "pamarm.cli", "simulate", "--duration", "0.01"]
    if how == "full":
        with open("/dev/full", "w") as full:
            r = subprocess.run(argv, stdout=full, stderr=subprocess.PIPE, text=True, timeout=120)
    else:
        r = subprocess.run(argv, stderr=subprocess.PIPE, text=True, timeout=120, close_fds=True,
                           preexec_fn=lambda: os.close(1))
    assert r.returncode == status
    assert _one_line(r.stderr) == f"pamarm: error: {message}"


def test_fifo_inputs_in_a_real_process_do_not_hang(tmp_path):
    fifo = _fifo(tmp_path, "rig.toml")
    for argv in (["simulate", "--rig", str(fifo)], ["plot", str(fifo), "--out", str(tmp_path / "p")]):
        r = subprocess.run([sys.executable, "-m", "pamarm.cli", *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "FIFO" in _one_line(r.stderr)
