import json
import os
import subprocess
import sys

import pytest

PAMARM = [sys.executable, "-m", "pamarm.cli"]
KEYS = ["speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "settling_time_s", "rise_time_s",
        "final_angle_deg", "peak_brake_torque_nm", "brake_energy_j", "status"]


def run(*args, cwd=None):
    return subprocess.run([*PAMARM, *args], capture_output=True, text=True, cwd=cwd)


def test_simulate_json_contract():
    p = run("simulate", "--controller", "energy", "--theta-alpha", "30", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for k in KEYS:
        assert k in d
    assert d["status"] == "ok"
    assert d["provenance"]["version"]


_FROZEN = ("import atexit, gc, sys; import pamarm.cli as c; run = c._main; "
           "c._main = lambda argv, parser: "
           "(sys.stderr.write(f'before {gc.get_freeze_count()}\\n'), run(argv, parser))[1]; "
           "atexit.register(lambda: sys.stderr.write(f'at exit {gc.get_freeze_count()}\\n')); "
           "sys.argv = ['pamarm', 'simulate', '--duration', '0.05', '--json']; raise SystemExit(c.ENTRY())")


@pytest.mark.parametrize("entry, freezes", [("entry", True), ("main", False)])
def test_the_command_freezes_what_its_imports_made_and_exits_without_collecting(entry, freezes):
    # the command freezes the collector's objects once its parser (numba, most of pamarm) is built,
    # so that no full collection walks them again, and once its work is done, for an exit that
    # collects nothing (it took numba's compiled code apart, 0.3 s after the output); main(), which
    # programs and tests call, leaves the collector alone
    p = subprocess.run([sys.executable, "-c", _FROZEN.replace("ENTRY", entry)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["status"] == "ok"  # the whole output, before the exit
    before = int(p.stderr.rsplit("before ", 1)[1].split()[0])
    at_exit = int(p.stderr.rsplit("at exit ", 1)[1].split()[0])
    if freezes:
        assert 10_000 < before < at_exit  # the command's own objects are frozen at its end only
    else:
        assert before == at_exit == 0
    assert p.stderr.count("at exit") == 1  # the exit handlers ran


def test_python_m_pamarm_and_the_console_script_are_the_entry():
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "pamarm"]
    assert script.value == "pamarm.cli:entry"
    source = (__import__("pathlib").Path(__import__("pamarm").__file__).parent / "__main__.py").read_text()
    assert "entry()" in source


def test_simulate_out_writes_loadable_files(tmp_path):
    out = tmp_path / "run"
    p = run("simulate", "--controller", "none", "--duration", "1", "--out", str(out))
    assert p.returncode == 0, p.stderr
    names = sorted(os.listdir(out))
    assert names == [".pamarm-manifest.json", "config.toml", "metrics.json", "response.png", "timeseries.csv"]
    manifest = json.loads((out / ".pamarm-manifest.json").read_text())  # the set, file by file
    assert sorted(manifest["files"]) == names[1:] and manifest["command"][1:3] == ["simulate", "--controller"]
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ["time_s", "theta_deg", "omega_rad_s", "p_flexor_kpa", "p_extensor_kpa", "f_flexor_n", "f_extensor_n",
                "brake_cmd_v", "tau_muscle_nm", "tau_brake_nm", "tau_damping_nm", "tau_gravity_nm",
                "kinetic_energy_j", "potential_energy_j", "elastic_energy_j"]:
        assert col in header
    # config.toml reruns to the same metrics
    again = run("simulate", "--rig", str(out / "config.toml"), "--json")
    first = json.loads((out / "metrics.json").read_text())
    assert json.loads(again.stdout)["speed_integral_rad"] == first["speed_integral_rad"]


@pytest.mark.parametrize(
    "args,needle",
    [
        (["simulate", "--bogus"], "unrecognized arguments"),
        (["simulate", "--set", "brake.nope=1"], "unknown key brake.nope"),
        (["simulate", "--set", "sim.dt=-1"], "sim.dt = -1 s is outside"),
        (["simulate", "--target", "150"], "outside the movable range"),
        (["simulate", "--stiffness", "0.01"], "below 0 kPa"),
        (["simulate", "--theta-alpha", "0"], "dissipation section"),
        (["simulate", "--theta-alpha", "nan"], "finite number"),
        (["simulate", "--rig", "/nonexistent/rig.toml"], "no such file"),
        (["simulate", "--controller", "magic"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    p = run(*args, "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_output_files_get_ordinary_permissions(tmp_path):
    out = tmp_path / "run"
    assert run("simulate", "--duration", "0.2", "--no-plot", "--out", str(out)).returncode == 0
    mode = (out / "metrics.json").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


def test_rig_folder_is_reachable_at_the_top_level():
    import pathlib

    top = pathlib.Path(__file__).resolve().parents[1] / "rigs" / "tomori2013"
    assert (top / "rig.toml").is_file() and (top / "README.md").is_file()


def test_help_names_the_units_and_every_registered_law(capsys, monkeypatch):
    import pytest

    from pamarm.cli import main
    from pamarm.control.registry import LAWS

    monkeypatch.setenv("COLUMNS", "4000")  # no line wrapping inside a description
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--theta-alpha DEG" in text and "--target DEG" in text and "--stiffness NM_PER_DEG" in text
    for name, law in LAWS.items():
        assert f"{name}: {law.description}" in text


def test_pamarm_help_says_what_pamarm_is_how_to_start_and_lists_every_command(capsys, monkeypatch):
    from pamarm.cli import COMMANDS, main

    monkeypatch.setenv("COLUMNS", "200")
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "pneumatic artificial muscles" in text and "magnetorheological brake" in text and "2013" in text
    assert "pamarm reproduce --out results" in text and "pamarm COMMAND --help" in text
    assert "130 interrupted" in text
    assert "thin; it parses" not in text  # the module's docstring is for developers
    for name in COMMANDS:
        assert f"    {name.replace('_', '-')}" in text, name
