"""The conventions of the command line (docs/cli.md, "Conventions"), one test per rule. The
parsers of every registered sub-command are walked, so a command added later is held to the same
rules without a line here."""

import argparse
import json
import math
import re

import pytest

from pamarm.cli import build_parser, main

DEG = math.pi / 180.0


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


COMMANDS = _subparsers()


def _options(p):
    return [a for a in p._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]


def _option(p, name):
    return next((a for a in _options(p) if name in a.option_strings), None)


#: Former spellings kept as hidden aliases (the primary spelling comes first).
ALIASES = {"--log": "--out"}
#: Spellings of ideas that have another name in pamarm.
FORBIDDEN = {"--law": "--controller", "--laws": "--controller", "--output": "--out", "--outdir": "--out",
             "--output-dir": "--out", "--lower": "--param KEY=LO:HI", "--upper": "--param KEY=LO:HI",
             "--silent": "--quiet", "--no-progress": "--quiet", "-o": "--out", "--verbose": "--quiet"}
#: The minimal arguments a command needs to get past argparse.
NEEDS = {"plot": ["missing.csv"], "sweep": ["--param", "task.load=1,2", "--out", "SWEEP"], "run": ["--backend", "sim"]}


def _argv(name, *extra, tmp=None):
    needs = [str(tmp / "sweep") if a == "SWEEP" and tmp else a for a in NEEDS.get(name, [])]
    if "--out" in extra and "--out" in needs:
        i = needs.index("--out")
        del needs[i:i + 2]
    return [name, *needs, *extra]


def test_there_are_commands_to_check():
    assert {"simulate", "reproduce", "plot", "sweep", "compare", "tune", "run", "rig-emulator", "params"} <= set(COMMANDS)


# rule 1: one spelling per idea --------------------------------------------------------------------
def test_the_same_idea_is_spelled_the_same_in_every_command():
    spelling: dict[str, set] = {}
    metavar: dict[str, set] = {}
    for name, p in COMMANDS.items():
        for a in _options(p):
            primary = [o for o in a.option_strings if o not in ALIASES]
            assert len(primary) == 1, f"pamarm {name}: {a.option_strings} has more than one spelling"
            spelling.setdefault(a.dest, set()).add(primary[0])
            if a.nargs != 0:
                metavar.setdefault(primary[0], set()).add(a.metavar)
            for o in a.option_strings:
                assert o not in FORBIDDEN, f"pamarm {name} {o}: spelled {FORBIDDEN[o]} in pamarm"
                if o in ALIASES:
                    assert ALIASES[o] in a.option_strings, f"pamarm {name}: alias {o} without {ALIASES[o]}"
    for dest, names in spelling.items():
        assert len(names) == 1, f"the idea {dest!r} is spelled {sorted(names)} in different commands"
    for option, kinds in metavar.items():
        kinds.discard(None)
        if option == "--controller":  # one law, or a list of them where a command takes several
            assert kinds <= {"LAW", "LAW[,LAW...]"}, kinds
            continue
        if option == "--param":  # a key and its values: a list or range (sweep), a range (tune); rule 3
            assert all(k.startswith("KEY") for k in kinds), kinds
            continue
        if option == "--weights":  # the terms of each study's objective: J_v, J_e (and settling for tune)
            assert all(k.startswith("W_V,W_E") for k in kinds), kinds
            continue
        assert len(kinds) <= 1, f"{option} has the metavars {sorted(kinds)} in different commands"


# rule 2: the brake law is --controller ------------------------------------------------------------
def test_the_brake_law_is_controller_in_every_command():
    choosing = {"simulate", "sweep", "compare", "tune", "run", "bench"}
    for name, p in COMMANDS.items():
        for a in _options(p):
            if "law" in a.dest or any("law" in o for o in a.option_strings):
                pytest.fail(f"pamarm {name}: {a.option_strings} names a brake law; the option is --controller")
        if name in choosing:
            assert _option(p, "--controller") is not None, f"pamarm {name} chooses a law without --controller"
    assert _option(COMMANDS["compare"], "--controller").metavar == "LAW[,LAW...]"


def test_compare_takes_a_list_of_laws_comma_separated_or_repeated():
    from pamarm.commands.common import laws_from_args

    p = build_parser()
    for argv in (["compare", "--controller", "energy,skyhook"], ["compare", "--controller", "energy", "--controller",
                                                                  "skyhook"]):
        assert laws_from_args(p.parse_args(argv)) == ["energy", "skyhook"]


# rule 3: --param has one meaning: a key and the values it takes ------------------------------------
def test_param_is_a_key_and_its_values_everywhere():
    from pamarm.api import tune_parameter
    from pamarm.commands.tune import parse_param
    from pamarm.study.sweep import parse_param as sweep_param

    for name, p in COMMANDS.items():
        a = _option(p, "--param")
        if a is not None:
            assert a.metavar.startswith("KEY") and "=" in a.metavar, f"pamarm {name} --param: {a.metavar}"
    axis = sweep_param("theta_alpha_deg=10:40:10")
    assert axis.key == "controller.dissipation_section"
    key, lo, hi = tune_parameter("energy", *parse_param("theta_alpha_deg=10:40"), "--param", "--param")
    assert key == "dissipation_section" and lo == pytest.approx(axis.values[0]) and hi == pytest.approx(axis.values[-1])


# rule 4: --out is a folder -------------------------------------------------------------------------
WITH_OUT = sorted(n for n, p in COMMANDS.items() if _option(p, "--out") is not None)


def test_out_is_a_folder_in_every_command():
    assert {"simulate", "reproduce", "plot", "sweep", "compare", "tune", "run", "muscle"} <= set(WITH_OUT)
    for name in WITH_OUT:
        assert _option(COMMANDS[name], "--out").metavar == "DIR", f"pamarm {name} --out"


@pytest.mark.parametrize("name", WITH_OUT)
def test_out_naming_a_file_is_refused(name, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("keep me\n")
    code = main(_argv(name, "--duration", "0.05", "--out", str(blocker), tmp=tmp_path)
                if "--duration" in _option_names(name) else _argv(name, "--out", str(blocker), tmp=tmp_path))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "afile" in err[0] and re.search(r"not a (folder|directory)|is not a directory|Not a directory", err[0]), err[0]
    assert blocker.read_text() == "keep me\n"


def _option_names(name):
    return {o for a in _options(COMMANDS[name]) for o in a.option_strings}


# rule 5: an earlier output is replaced only with --overwrite -----------------------------------------
def test_every_command_with_out_has_overwrite():
    for name in WITH_OUT:
        assert _option(COMMANDS[name], "--overwrite") is not None, f"pamarm {name} has --out but no --overwrite"


@pytest.fixture(scope="module")
def earlier(tmp_path_factory):
    """A folder holding an earlier pamarm output (a simulate result)."""
    out = tmp_path_factory.mktemp("earlier") / "run"
    assert main(["simulate", "--duration", "0.05", "--no-plot", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("name", [n for n in WITH_OUT if n not in ("sweep", "muscle", "run")])
def test_an_earlier_output_is_refused_without_overwrite(name, earlier, tmp_path, capsys):
    before = {p.name: p.read_bytes() for p in earlier.iterdir() if p.is_file()}
    extra = ["--duration", "0.05"] if "--duration" in _option_names(name) else []
    if name == "plot":
        argv = ["plot", str(earlier / "timeseries.csv"), "--out", str(earlier)]
    else:
        argv = _argv(name, *extra, "--out", str(earlier), tmp=tmp_path)
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pass --overwrite" in err[0], err
    assert {p.name: p.read_bytes() for p in earlier.iterdir() if p.is_file()} == before


def test_overwrite_replaces_and_the_others_refuse_too(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.05", "--no-plot", "--out", str(out)]) == 0
    assert main(["simulate", "--duration", "0.05", "--no-plot", "--out", str(out), "--overwrite", "--load", "5"]) == 0
    assert "load = 5.0" in (out / "config.toml").read_text()
    # the sweep: another table in the folder
    assert main(["sweep", "--duration", "0.05", "--param", "task.load=1,2", "--out", str(tmp_path / "s"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["sweep", "--duration", "0.05", "--param", "task.load=3,4", "--out", str(tmp_path / "s"), "--quiet"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    # muscle and run: their files in the folder
    assert main(["muscle", "--out", str(tmp_path / "m"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["muscle", "--out", str(tmp_path / "m")]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    log = tmp_path / "log"
    log.mkdir()
    (log / "run.csv").write_text("# an earlier log\n")
    assert main(["run", "--backend", "sim", "--out", str(log)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert (log / "run.csv").read_text() == "# an earlier log\n"


# rule 6: --json and --quiet on every command ---------------------------------------------------------
def test_json_and_quiet_on_every_command():
    for name, p in COMMANDS.items():
        assert _option(p, "--json") is not None, f"pamarm {name} has no --json"
        assert _option(p, "--quiet") is not None, f"pamarm {name} has no --quiet"


@pytest.mark.parametrize("argv", [["params", "brake", "--json"], ["simulate", "--duration", "0.05", "--json"],
                                  ["muscle", "--json"]])
def test_json_is_one_object_on_stdout(argv, capsys):
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])


# rule 7: one progress style, and a notice when the kernel compiles ------------------------------------
@pytest.mark.parametrize("argv,desc", [
    (["compare", "--duration", "0.3", "--controller", "skyhook", "--no-sweep", "--workers", "1"], "compare"),
    (["tune", "--paper", "--duration", "0.3", "--points", "3", "--workers", "1"], "tune"),
    (["reproduce", "--duration", "0.3", "--no-sensitivity"], "reproduce: sweep"),
    (["sweep", "--duration", "0.3", "--param", "task.load=1,2,3", "--workers", "1"], "sweep"),
])
def test_long_commands_show_one_tqdm_bar_and_quiet_silences_it(argv, desc, tmp_path, capsys):
    out = ["--out", str(tmp_path / "o")]
    assert main([*argv, *out]) == 0
    err = capsys.readouterr().err
    assert re.search(rf"{re.escape(desc)}: .*\d+/\d+ \[[0-9:]+<[0-9:]+, .*/s\]", err), err[-600:]
    assert main([*argv, "--out", str(tmp_path / "q"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_a_ctrl_c_while_a_bar_is_built_comes_after_it_is_whole(monkeypatch, ctrl_c_raises):
    # tqdm's bar cut half-built by Ctrl-C printed "Exception ignored ... has no attribute 'pos'" and a
    # traceback when it was collected: the bar is built with the stops deferred, raised right after
    import os
    import signal

    from pamarm import _progress

    class Bar:
        def __init__(self, **kw):
            os.kill(os.getpid(), signal.SIGINT)  # the Ctrl-C comes in the middle of the bar's set-up
            self.n, self.total, self.whole = 0, kw["total"], True

        def close(self):
            pass

    progress = _progress.Progress("sweep")
    monkeypatch.setattr(progress, "_tqdm", lambda: Bar)
    with pytest.raises(KeyboardInterrupt):
        progress(0, 10)
    assert progress.bar.whole and progress.bar.total == 10
    progress.close()


def test_a_notice_says_when_the_first_run_compiles(monkeypatch, capsys, rig):
    from pamarm import _progress
    from pamarm.sim import setup

    # as if numba's disk cache did not hold the kernel (a real first compile is tested through a
    # terminal in tests/test_bench.py)
    monkeypatch.setattr(setup, "is_cached", lambda fn: False)
    monkeypatch.setattr(_progress, "_prepared", False)
    monkeypatch.setattr(setup, "_cache_checked", False)
    assert main(["simulate", "--duration", "0.05"]) == 0
    assert "compiling the simulation kernel" in capsys.readouterr().err
    monkeypatch.setattr(_progress, "_prepared", False)
    monkeypatch.setattr(setup, "_cache_checked", False)
    assert main(["simulate", "--duration", "0.05", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


# rule 8: units ---------------------------------------------------------------------------------------
#: metavars of values that are not physical quantities (files, keys, names, counts, choices)
NOT_QUANTITIES = {"FILE", "DIR", "CSV", "KEY=VALUE", "LAW", "LAW[,LAW...]", "RUN", "LOG", "SIGNAL", "BACKEND", "N",
                  "KIND@S[:VALUE]", "tcp://HOST:PORT", "W_V,W_E", "W_V,W_E,W_S", "KEY", "KEY[=LO:HI]",
                  "KEY=START:STOP:STEP|KEY=v1,v2,...", "KEY=LO:HI", "PORT", "HOST"}


def test_every_value_typed_says_its_unit():
    for name, p in COMMANDS.items():
        for a in _options(p):
            if a.nargs == 0 or a.choices:
                continue
            help_text = a.help or ""
            if a.metavar in NOT_QUANTITIES:
                if a.metavar.startswith("KEY") and a.metavar != "KEY=VALUE" and name != "params":
                    assert "unit" in help_text, f"pamarm {name} {a.option_strings[0]}: say the key's unit"
                continue
            assert re.search(r"\[[^\]]+\]", help_text), \
                f"pamarm {name} {a.option_strings[0]} {a.metavar}: the help says no unit ([...]): {help_text!r}"


def test_degrees_are_accepted_where_a_key_is_typed_and_converted_once():
    from pamarm.io.config import load_rig, parse_overrides
    from pamarm.study.sweep import parse_param, parse_sample

    deg = parse_param("theta_alpha_deg=10:40:10")
    si = parse_param(f"controller.dissipation_section={10 * DEG!r},{20 * DEG!r},{30 * DEG!r},{40 * DEG!r}")
    assert deg.values == pytest.approx(si.values, rel=1e-15) and deg.column == "theta_alpha_deg"
    assert parse_param("controller.dissipation_section_deg=10,20").values == pytest.approx((10 * DEG, 20 * DEG))
    assert parse_sample("target_deg=50:70").lo == pytest.approx(50 * DEG)
    assert parse_overrides(["controller.dissipation_section_deg=20"]) == {"controller": {"dissipation_section": 20 * DEG}}
    assert parse_overrides(["pneumatics.max_pressure_kpa=400"]) == {"pneumatics": {"max_pressure": 400e3}}
    assert parse_overrides(["brake.coil_time_constant_ms=5"])["brake"]["coil_time_constant"] == pytest.approx(5e-3)
    assert load_rig(overrides=["theta_alpha_deg=20"]).controller.dissipation_section == pytest.approx(20 * DEG)


@pytest.mark.parametrize("argv", [
    ["simulate", "--set", "controller.dissipation_section=30"],
    ["sweep", "--param", "controller.dissipation_section=10:40:10", "--out", "SWEEP"],
    ["sweep", "--sample", "task.target=50:70", "--n", "3", "--out", "SWEEP"],
    ["tune", "--param", "controller.dissipation_section=5:40"],
])
def test_an_si_angle_only_plausible_in_degrees_is_refused(argv, tmp_path, capsys):
    argv = [str(tmp_path / "s") if a == "SWEEP" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a plausible angle" in err[0] and "_deg=" in err[0], err


def test_sweep_table_columns_carry_units(tmp_path):
    import pyarrow.parquet as pq

    from pamarm.metrics import METRIC_KEYS

    assert main(["sweep", "--duration", "0.05", "--param", "theta_alpha_deg=20,30", "--param", "controller.law=energy,onoff",
                 "--sample", "task.load=4:8", "--n", "2", "--series", "theta", "--out", str(tmp_path / "s"),
                 "--quiet"]) == 0
    table = pq.read_table(tmp_path / "s" / "sweep.parquet")
    assert table.column_names[:4] == ["case", "theta_alpha_deg", "controller.law", "task.load_n"]
    assert sorted(set(table.column("theta_alpha_deg").to_pylist())) == pytest.approx([20.0, 30.0])
    assert "series_theta_rad" in table.column_names
    units = ("_rad", "_deg", "_s", "_n", "_nm", "_j", "_v", "_rad_s", "_rad2_s", "_ratio")
    for name in METRIC_KEYS:
        assert name in table.column_names and name.endswith(units), name


def test_written_config_keeps_the_unit_comments_of_the_rig_file(tmp_path):
    import tomllib

    from pamarm.io.config import builtin_rig_path, load_rig

    assert main(["simulate", "--duration", "0.05", "--no-plot", "--out", str(tmp_path / "r")]) == 0
    written = (tmp_path / "r" / "config.toml").read_text()
    assert load_rig(tmp_path / "r" / "config.toml") == load_rig(overrides={"sim.duration": 0.05})
    tomllib.loads(written)

    def comments(text):
        out, section = {}, None
        for line in text.splitlines():
            m = re.match(r"^\[(\w+)\]", line)
            if m:
                section = m.group(1)
            m = re.match(r"^(\w+)\s*=.*?#\s*(.+)$", line)
            if m and section:
                out[f"{section}.{m.group(1)}"] = m.group(2)
        return out

    from pamarm.params import field_metadata

    mine, theirs = comments(written), comments(builtin_rig_path().read_text())
    checked = 0
    for key, comment in theirs.items():
        unit = field_metadata(key)["unit"]
        first = re.split(r"[ ,:;(]", comment, maxsplit=1)[0]
        if unit and first == unit.split()[0]:  # the rig file's comment opens with the unit
            assert mine[key].startswith(unit), f"{key}: {mine[key]!r} lost the unit {unit!r}"
            checked += 1
    assert checked >= 40
    assert "rad = 30 deg" in mine["controller.dissipation_section"]


# rule 9: an option the chosen law ignores is an error -------------------------------------------------
@pytest.mark.parametrize("name", sorted(n for n, p in COMMANDS.items() if _option(p, "--theta-alpha") is not None))
def test_theta_alpha_with_a_law_without_a_section_is_refused(name, tmp_path, capsys):
    argv = _argv(name, "--controller", "skyhook", "--theta-alpha", "20", tmp=tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--theta-alpha 20" in err[0] and "no dissipation section" in err[0], err


def test_theta_alpha_with_a_law_with_a_section_is_used(capsys):
    assert main(["simulate", "--duration", "0.05", "--controller", "onoff", "--theta-alpha", "20", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["law"] == "onoff"


# rule 10: a sweep in which every case is invalid exits non-zero ----------------------------------------
def test_a_sweep_of_invalid_cases_only_exits_2(tmp_path, capsys):
    # 0.3 ms and 0.7 ms do not divide the 1 ms control period: every case is refused
    assert main(["sweep", "--duration", "0.05", "--param", "sim.dt=0.0003,0.0007", "--out", str(tmp_path / "s"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "every case of the sweep is invalid" in err[0] and "sim.dt" in err[0], err
    assert (tmp_path / "s" / "sweep.parquet").is_file()  # the table keeps every case's message
    assert main(["sweep", "--duration", "0.05", "--param", "sim.dt=0.0003,0.0002", "--out", str(tmp_path / "m"),
                 "--quiet"]) == 0  # one case runs: the sweep did its work
