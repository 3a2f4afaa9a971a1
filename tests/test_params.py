import math

import pytest

from pamarm.io.config import ConfigFileError, load_rig, rig_from_toml, rig_to_toml
from pamarm.params import ParameterError, parameter_info


def _edit(rig, section, key, value):
    d = rig.to_dict()
    d[section][key] = value
    return d


def test_builtin_rig_loads_and_round_trips(rig):
    again = rig_from_toml(rig_to_toml(rig))
    assert again == rig
    assert rig_to_toml(again) == rig_to_toml(rig)


@pytest.mark.parametrize(
    "section,key,value,pattern",
    [
        ("brake", "coil_time_constant", -0.01, r"brake\.coil_time_constant = -0\.01 s is outside the allowed range \[1e-05, 1\] s"),
        ("arm", "link_mass", float("nan"), r"arm\.link_mass = nan kg is not finite"),
        ("sim", "dt", float("inf"), r"sim\.dt = inf s is not finite"),
        ("task", "load", "heavy", r"task\.load = 'heavy': expected a number"),
        ("controller", "law", "magic", r"controller\.law = 'magic' is not one of"),
        ("muscle", "n_segments", 2.5, r"muscle\.n_segments = 2\.5: expected an integer"),
    ],
)
def test_bad_values_name_key_value_unit_and_range(rig, section, key, value, pattern):
    from pamarm.params import rig_from_dict

    with pytest.raises(ParameterError, match=pattern):
        rig_from_dict(_edit(rig, section, key, value))


def test_unknown_and_missing_keys(rig):
    from pamarm.params import rig_from_dict

    d = rig.to_dict()
    d["brake"]["coil_lag"] = 0.1
    with pytest.raises(ParameterError, match=r"unknown key brake\.coil_lag; known keys of \[brake\]: max_torque"):
        rig_from_dict(d)
    d = rig.to_dict()
    del d["arm"]["pulley_radius"]
    with pytest.raises(ParameterError, match=r"missing key arm\.pulley_radius"):
        rig_from_dict(d)
    d = rig.to_dict()
    del d["sim"]
    with pytest.raises(ParameterError, match=r"missing section \[sim\]"):
        rig_from_dict(d)


def test_cross_field_checks(rig):
    with pytest.raises(ParameterError, match="larger than controller.sample_period"):
        rig.replace(sim={"dt": 0.002})
    with pytest.raises(ParameterError, match="whole number of steps"):
        rig.replace(sim={"dt": 3e-4})
    with pytest.raises(ParameterError, match="dissipation_section = 70 deg is outside"):
        rig.replace(controller={"dissipation_section": math.radians(70)})


def test_set_overrides(rig):
    r = load_rig(None, ["brake.coil_time_constant=0.005", "sim.dt=5e-5"])
    assert r.brake.coil_time_constant == 0.005 and r.sim.dt == 5e-5
    for bad, pattern in [("brake.coil_time_constant", "expected section.key=value"), ("nosuch.key=1", "unknown section"),
                         ("sim.dt=fast", "expected a number"), ("sim.dt=", "value is empty")]:
        with pytest.raises(ParameterError, match=pattern):
            load_rig(None, [bad])


def test_file_errors(tmp_path):
    with pytest.raises(ConfigFileError, match="no such file"):
        load_rig(tmp_path / "missing.toml")
    (tmp_path / "empty.toml").write_text("")
    with pytest.raises(ConfigFileError, match="empty"):
        load_rig(tmp_path / "empty.toml")
    (tmp_path / "bin.toml").write_bytes(b"\x00\xff\xfe")
    with pytest.raises(ConfigFileError, match="not a text file"):
        load_rig(tmp_path / "bin.toml")
    (tmp_path / "bad.toml").write_text("[arm\nx=")
    with pytest.raises(ConfigFileError, match="not valid TOML"):
        load_rig(tmp_path / "bad.toml")


def test_every_parameter_is_documented_in_the_rig_readme():
    from pamarm.io.config import builtin_rig_path

    readme = (builtin_rig_path().parent / "README.md").read_text()
    for row in parameter_info():
        assert f"`{row['key']}`" in readme, row["key"]


def test_task_must_be_an_upward_step_of_whole_control_samples(rig):
    with pytest.raises(ParameterError, match=r"task.target = 30 deg must be above task.initial_angle = 60 deg"):
        rig.replace(task={"target": math.radians(30), "initial_angle": math.radians(60)},
                    controller={"dissipation_section": math.radians(10)})
    with pytest.raises(ParameterError, match=r"sim.duration = 0.0004 s must be a whole multiple \(at least 1\)"):
        rig.replace(sim={"duration": 0.0004})
    with pytest.raises(ParameterError, match=r"sim.duration = 1.2345 s must be a whole multiple"):
        rig.replace(sim={"duration": 1.2345})
    assert rig.replace(sim={"duration": 1.234}).sim.duration == 1.234


def test_params_lists_every_parameter_with_unit_range_value_and_source(capsys):
    import dataclasses
    import json

    from pamarm.cli import main
    from pamarm.params import SECTIONS

    assert main(["params", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    keys = [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)]
    assert [r["key"] for r in rows] == keys
    rig = load_rig()
    for r in rows:
        section, name = r["key"].split(".")
        assert r["allowed"] and r["doc"]
        value = getattr(getattr(rig, section), name)
        if value is None or value == ():  # a key of another muscle model
            assert r["value"] is None
            continue
        assert r["source"], f"{r['key']}: no source from the rig's README"
        assert r["value"] == (list(value) if isinstance(value, tuple) else value)
    by_key = {r["key"]: r for r in rows}
    assert by_key["controller.dissipation_section"]["value_deg"] == pytest.approx(30.0)
    assert by_key["pneumatics.sonic_conductance"]["source"] == "calibrated assumption"
    assert by_key["task.load"]["unit"] == "N" and by_key["task.load"]["allowed"] == "[0, 1000] N"


@pytest.mark.parametrize("key,expected", [("brake", 15), ("theta_alpha_deg", 1), ("brake.max_torque", 1),
                                          ("*time_constant", 2)])
def test_params_key_selects(key, expected, capsys):
    import json

    from pamarm.cli import main

    assert main(["params", key, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == expected
    assert main(["params", "brake.nope"]) == 2
    assert "unknown key brake.nope" in capsys.readouterr().err
