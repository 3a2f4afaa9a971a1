"""``pamarm explore`` without a browser: the controls' meaning, the page's state, the command's errors.

The browser tests (test_explore_browser.py) drive the served page; these check the pieces they
rest on, quickly and on any machine.
"""

from __future__ import annotations

import html
import math
import socket
import sys

import pytest

from pamarm.cli import build_parser, main
from pamarm.errors import error_line
from pamarm.commands.common import rig_from_args
from pamarm.explore.settings import ExplorerModel
from pamarm.params import field_metadata

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def model(rig):
    return ExplorerModel(rig, None)


def _cli_rig(command: list[str]):
    """The rig `pamarm simulate` builds from this command line."""
    assert command[:2] == ["pamarm", "simulate"]
    return rig_from_args(build_parser().parse_args(command[1:]))


def _new_value(c, value: float) -> float:
    """A value of the control inside its slider range and different from ``value``."""
    lo, hi = c.soft
    new = lo + 0.37 * (hi - lo)
    return new if new != value else lo + 0.61 * (hi - lo)


def test_unchanged_settings_are_the_rig_itself(model, rig):
    s = model.initial_settings()
    assert model.command(s) == ["pamarm", "simulate"]
    assert model.rig_for(s) is model.rig
    assert s.law == rig.controller.law == "energy"
    assert s.values["theta_alpha"] == 30 and s.values["target"] == 60 and s.values["stiffness"] == 0.1


def test_every_control_runs_what_its_command_line_says(model):
    """For every control of every law, the rig the page runs is the one `pamarm simulate` builds
    from the command line the page shows: the same floats, key by key."""
    seen = set()
    for law in model.laws:
        for c in model.active(law):
            s = model.initial_settings()
            s.law = law
            s.values[c.name] = _new_value(c, s.values[c.name])
            command = model.command(s)
            assert model.rig_for(s).to_dict() == _cli_rig(command).to_dict(), command
            section, key = c.key.split(".")
            expected = c.to_si(s.values[c.name])
            assert getattr(getattr(model.rig_for(s), section), key) == pytest.approx(expected, rel=1e-12)
            seen.add(c.name)
    assert {"theta_alpha", "constant_torque", "skyhook_damping", "bangbang_torque", "lqr_angle_weight",
            "lqr_speed_weight", "gaussian_width", "gaussian_torque", "target", "stiffness", "load",
            "sonic_conductance", "valve_time_constant", "valve_dead_time", "coil_time_constant",
            "joint_damping"} <= seen


def test_named_options_and_set_in_si(model):
    s = model.initial_settings()
    s.values.update(theta_alpha=31.0, stiffness=0.12, valve_time_constant=25.0, sonic_conductance=0.5)
    assert model.command(s) == ["pamarm", "simulate", "--theta-alpha", "31", "--stiffness", "0.12",
                                "--set", "pneumatics.sonic_conductance=5e-09",
                                "--set", "pneumatics.valve_time_constant=0.025"]
    s.law = "skyhook"  # theta_alpha does not act in this law: not sent
    assert model.command(s)[:4] == ["pamarm", "simulate", "--controller", "skyhook"]
    assert "--theta-alpha" not in model.command(s)


def test_controls_carry_unit_and_the_rig_parameters_bounds(model):
    for c in model.controls.values():
        meta = field_metadata(c.key)
        lo, hi = meta["bounds"]
        assert c.bounds == pytest.approx((c.to_display(lo), c.to_display(hi)), rel=1e-9)
        assert c.open_lo == bool(meta.get("open_lo"))
        assert c.bounds[0] <= c.soft[0] < c.soft[1] <= c.bounds[1], c
        assert c.soft[0] <= model.initial.values[c.name] <= c.soft[1], c
        assert c.unit and c.unit in c.allowed
    by = model.controls
    assert by["stiffness"].unit == "N m/deg" and by["stiffness"].bounds == pytest.approx((1e-3 * DEG, 1e3 * DEG))
    assert by["theta_alpha"].allowed == "(0, 180] deg"
    assert by["sonic_conductance"].unit == "dm³/(s bar)" and model.initial.values["sonic_conductance"] == 0.4
    assert model.initial.values["valve_time_constant"] == 20 and model.initial.values["coil_time_constant"] == 20
    assert by["valve_time_constant"].to_si(25) == 0.025  # exact decimal scaling, not 25 / 1000 in binary


def test_law_free_parameters(model):
    names = {law: [c.name for c in model.free[law]] for law in model.laws}
    assert names["energy"] == names["remaining"] == names["onoff"] == ["theta_alpha"]
    assert names["none"] == [] and names["skyhook"] == ["skyhook_damping"]
    assert names["gaussian"] == ["theta_alpha", "gaussian_width", "gaussian_torque"]
    assert names["clipped"] == ["lqr_angle_weight", "lqr_speed_weight"]


# the page's state, built without a server or a browser ---------------------------------------
@pytest.fixture
def explorer(model):
    pytest.importorskip("panel", reason="the explorer needs Panel: pip install -e '.[test]'")
    from pamarm.explore.app import Explorer

    return Explorer(model)


def test_page_shows_the_cli_line_for_an_infeasible_stiffness(explorer, capsys):
    explorer.sliders["stiffness"].value = 0.03
    assert main(["simulate", "--stiffness", "0.03"]) == 2
    line = capsys.readouterr().err.strip()
    assert explorer.message.visible and html.unescape(explorer.message.text) == line
    assert explorer.result is None and len(explorer.current.data["theta_deg"]) == 0
    assert explorer.pin.disabled and explorer.download_config.disabled
    explorer.sliders["stiffness"].value = 0.1
    assert not explorer.message.visible and explorer.result.ok


def test_page_refuses_what_the_cli_refuses(explorer):
    """A theta_alpha beyond the step is the rig's own cross-check, shown as the CLI's line."""
    explorer.sliders["theta_alpha"].value = 61.0
    from pamarm.params import ParameterError

    with pytest.raises(ParameterError) as exc:
        _cli_rig(["pamarm", "simulate", "--theta-alpha", "61"])
    assert html.unescape(explorer.message.text) == error_line(exc.value)


def test_pin_keeps_the_run_and_the_table_compares(explorer):
    first = explorer.result
    explorer._on_pin(None)
    explorer.sliders["theta_alpha"].value = 20.0
    assert explorer.pinned[1] is first and explorer.result is not first
    assert len(explorer.pinned_source.data["theta_deg"]) == len(first) == 6001
    assert f"data-pinned='{first.metrics['speed_integral_rad']!r}'" in explorer.metrics.text
    explorer._on_unpin(None)
    assert explorer.pinned is None and len(explorer.pinned_source.data["theta_deg"]) == 0


def test_sweep_progress_is_shown(explorer):
    explorer.sweep_progress.visible = True
    explorer._sweep_progress("sweep: 20/51 cases (theta_alpha = 19 deg)")
    assert explorer.sweep_progress.value == 39 and "20/51" in explorer.sweep_status.text


# the command ---------------------------------------------------------------------------------
def _one_line_exit_2(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_bad_port_and_rig_are_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["explore", "--port", "70000"])
    assert exc.value.code == 2 and "port number" in capsys.readouterr().err
    pytest.importorskip("panel")
    err = _one_line_exit_2(["explore", "--rig", str(tmp_path / "missing.toml"), "--no-browser"], capsys)
    assert "missing.toml" in err


def test_port_in_use_is_one_line(capsys):
    pytest.importorskip("panel")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        err = _one_line_exit_2(["explore", "--port", str(port), "--no-browser"], capsys)
    assert f"--port {port}" in err and "already in use" in err and "--port 0" in err


def test_missing_panel_says_what_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "panel", None)  # import panel now fails
    err = _one_line_exit_2(["explore", "--no-browser"], capsys)
    assert "pip install 'pamarm[explore]'" in err


def test_json_prints_the_address_as_one_object_and_quiet_silences_the_notices(tmp_path):
    """`pamarm explore --json --quiet`: one JSON object with the live address on stdout, nothing on stderr."""
    import json
    import signal
    import subprocess
    import sys
    import urllib.request

    p = subprocess.Popen([sys.executable, "-m", "pamarm", "explore", "--no-browser", "--port", "0", "--json", "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        info = json.loads(line)
        assert info["address"] == "127.0.0.1" and info["url"] == f"http://127.0.0.1:{info['port']}/"
        with urllib.request.urlopen(info["url"], timeout=60) as page:
            assert page.status == 200
    finally:
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    assert out == "" and err == ""
