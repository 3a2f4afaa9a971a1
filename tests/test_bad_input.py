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
    ("a directory", "path", ".", ["--rig", "is a directory", "rig.toml file"]),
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


def _one_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err}"
    assert "Traceback" not in err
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
        return ["simulate", "--rig", str(tmp_path / payload), "--out", str(out)], out
    if kind == "args":
        return ["simulate", "--duration", "0.2", *payload, "--out", str(out)], out
    if kind == "outfile":
        blocker = tmp_path / "blocker"
        blocker.write_text("keep me\n")
        return ["simulate", "--duration", "0.2", "--out", str(blocker / "sub")], tmp_path / "none"
    if kind == "csvpath":
        return ["plot", str(tmp_path / payload), "--out", str(out / "panels.png")], out
    if kind == "csv":
        f = tmp_path / "run.csv"
        f.write_bytes(payload if isinstance(payload, bytes) else payload.encode())
        return ["plot", str(f), "--out", str(out / "panels.png")], out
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
