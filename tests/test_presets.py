"""The shipped rigs (``rigs/<name>/``): found by name, folder or file; every number documented in
their README; and the whole pipeline (pressure controller, engine, energy balance, reference
solver, lockstep runtime, studies) running on the McKibben presets, with a force-map copy of the
lab preset giving the same step response."""

import json
import math
import pathlib
import re

import numpy as np
import pytest

from pamarm.cli import main
from pamarm.control import laws as L
from pamarm.control.pressure import InfeasibleError, solve_pressures
from pamarm.io.config import builtin_rig_path, builtin_rigs, load_rig, rig_from_toml, rig_to_toml
from pamarm.models import mckibben as MK
from pamarm.models.arm import gravity_torque
from pamarm.models.muscle import MuscleGeometry, build_muscle_table
from pamarm.models.muscles import mckibben_muscle
from pamarm.models.sensors import Frame
from pamarm.sim.model import muscle_sample
from pamarm.sim.engine import Setup, muscle_table, simulate
from pamarm.sim.reference import agreement, simulate_reference
from pamarm.units import RAD_PER_DEG
from test_force_map import table_rig, table_rig_folder  # a table copy of a McKibben rig

TOP = pathlib.Path(__file__).resolve().parents[1] / "rigs"
PRESETS = ("festo_dmsp20", "mckibben_lab")


@pytest.fixture(scope="module", params=PRESETS)
def preset(request):
    return load_rig(request.param)


def test_the_presets_ship_like_the_built_in_rig():
    assert set(builtin_rigs()) >= {"tomori2013", *PRESETS}
    for name in builtin_rigs():
        by_name = load_rig(name)
        assert load_rig(TOP / name) == by_name  # the top-level folder (the repository's rigs/)
        assert load_rig(TOP / name / "rig.toml") == by_name
        assert load_rig(builtin_rig_path(name)) == by_name
        assert rig_from_toml(rig_to_toml(by_name)) == by_name


def _readme_rows(name):
    rows = {}
    for line in (builtin_rig_path(name).parent / "README.md").read_text().splitlines():
        m = re.match(r"\| `([a-z_]+\.[a-z_]+)` \| (.*?) \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


@pytest.mark.parametrize("name", ["tomori2013", *PRESETS])
def test_every_key_of_a_shipped_rig_is_in_its_readme_with_its_value(name):
    rows = _readme_rows(name)
    for section, table in load_rig(name).to_dict().items():
        for key, value in table.items():
            shown = rows.get(f"{section}.{key}")
            assert shown is not None, f"{name}: {section}.{key} is not documented"
            assert shown == (f"{len(value)} values" if isinstance(value, list) else str(value)), (section, key)


def test_unknown_rig_names_list_the_built_in_ones(capsys):
    assert main(["simulate", "--rig", "festo_dmsp21", "--duration", "0.2"]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and len(err.strip().splitlines()) == 1


def test_the_built_in_rig_keeps_the_straight_fibre_table_and_the_papers_spring(rig):
    """The default model is the old code path: the same table, bit for bit, and K_i = Ka_i P_i."""
    m = rig.muscle
    direct = build_muscle_table(MuscleGeometry(segment_length=m.segment_length, n_segments=m.n_segments,
                                               rest_radius=m.rest_radius, wall_thickness=m.wall_thickness,
                                               elastic_modulus=m.elastic_modulus, rubber_law=m.rubber_law,
                                               profile=m.profile), eps_min=m.eps_min, eps_max=m.eps_max,
                                n=m.table_points)
    assert np.array_equal(muscle_table(m).packed(), direct.packed())
    assert muscle_table(m).operating_range == (0.01, 0.32)
    p = Setup(rig).law_params
    assert p.resistance_slope_flexor == 0.0 and p.resistance_slope_extensor == 0.0


def test_the_energy_law_uses_the_mckibben_muscles_own_stiffness(preset):
    """W_e = F_e²/(2 K) with K = Ka P + k_b: the bladder's stiffness is part of the spring."""
    s = Setup(preset)
    k_b = preset.muscle.bladder_stiffness
    p = s.law_params
    assert p.resistance_slope_flexor == pytest.approx(-k_b) and p.resistance_slope_extensor == pytest.approx(-k_b)
    load = preset.gravity_moment * math.sin(preset.task.target) / preset.arm.pulley_radius
    frame = Frame(angle=preset.task.target, velocity=0.0, force_flexor=load + 50.0,  # F_e = 50 N carried by the flexor
                  force_extensor=0.0, pressure_flexor=2e5, pressure_extensor=0.0)
    _, elastic = L.vibration_energy(s.law_params, frame)
    ka = s.pressure.target.area_slope_flexor
    assert elastic == pytest.approx(50.0**2 / (2 * (ka * 2e5 + k_b)), rel=1e-12)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 60.0])
def test_pressure_controller_holds_the_pose_with_the_requested_stiffness(preset, angle_deg):
    s = Setup(preset)
    angle = angle_deg * RAD_PER_DEG
    ps = solve_pressures(preset, s.table, angle, preset.task.stiffness)
    patm = preset.pneumatics.atmospheric_pressure
    r = preset.arm.pulley_radius

    def tau(th):
        m = muscle_sample(s.plant, s.packed_table, th, patm + ps.flexor, patm + ps.extensor)
        f1, f2 = m.force_flexor, m.force_extensor
        return r * (f1 - f2)

    assert abs(tau(angle) + gravity_torque(angle, preset.gravity_moment)) < 1e-6
    h = 1e-5
    assert -(tau(angle + h) - tau(angle - h)) / (2 * h) == pytest.approx(preset.task.stiffness, rel=2e-3)


def test_infeasible_requests_name_the_mckibben_limits(preset):
    t = muscle_table(preset.muscle)
    with pytest.raises(InfeasibleError, match=rf"outside the model's range \(0.0001, {preset.muscle.eps_max:g}\)"):
        # the flexor beyond the muscle's maximum contraction, where it is slack
        solve_pressures(preset.replace(arm={"neutral_contraction": 0.3}), t, 60 * RAD_PER_DEG, preset.task.stiffness)
    with pytest.raises(InfeasibleError, match="above pneumatics.max_pressure"):
        solve_pressures(preset, t, preset.task.target, 100 * preset.task.stiffness)


@pytest.mark.parametrize("law", ["none", "energy"])
def test_energy_balance_closes_on_the_presets(preset, law):
    r = simulate(preset.replace(controller={"law": law}))
    gained = r["kinetic_energy"] + r["potential_energy"] - r["potential_energy"][0]
    peak = np.max(np.abs(gained))
    assert peak > 0.5
    assert r.metrics["energy_residual_ratio"] < 0.005  # as on the built-in rig (0.13-0.22 % there)
    assert np.all(np.diff(r["work_brake"]) <= 1e-12)
    if law == "energy":
        assert -r["work_brake"][-1] > 0.2 * r["work_muscle"][-1]
        assert abs(r.metrics["final_error_deg"]) < 1.0
        none = simulate(preset.replace(controller={"law": "none"}))
        assert r.metrics["speed_integral_rad"] < 0.6 * none.metrics["speed_integral_rad"]
        assert r.metrics["overshoot_deg"] < 0.5 * none.metrics["overshoot_deg"]


def test_fixed_step_agrees_with_the_reference_on_the_presets(preset):
    case = preset.replace(sim={"duration": 1.5})
    fixed, ref = simulate(case), simulate_reference(case)
    a = agreement(fixed, ref)
    assert a["rms_deg"] < 0.05
    for key, (f, r, rel) in a["metrics"].items():
        assert rel <= 0.01 or (key in ("overshoot_deg", "final_error_deg") and abs(f - r) <= 0.05), (key, f, r)
    assert ref.metrics["brake_energy_j"] > 0.3 and ref.metrics["energy_residual_ratio"] < 1e-6


def test_lockstep_runtime_reproduces_the_simulation_on_the_presets(preset):
    from sim_rig import RELAXED, run

    # SimBackend.open compiles (or loads) the rig's plant before it forks the rig, so its answer to
    # HELLO does not wait for a compilation on a cold cache and a busy machine
    r = preset.replace(sim={"duration": 0.5}, safety=RELAXED)
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None and report.loops == len(sim)
    assert np.max(np.abs(report.data[:, 1] - sim["theta"])) < 1e-6
    summary = report.summary(r)
    for key in ("speed_integral_rad", "difference_area_rad_s", "peak_brake_command_nm"):
        assert summary[key] == pytest.approx(sim.metrics[key], rel=1e-5), key


def test_a_force_map_copy_of_the_mckibben_preset_gives_its_step_response(tmp_path):
    """The lab preset against a ``table`` copy of it: the map of its McKibben muscle at 50 kPa and
    0.02 contraction steps (as digitised from a datasheet), written as CSV and read by the rig file."""
    lab = load_rig("mckibben_lab")
    folder, _ = table_rig_folder(tmp_path, lab)
    copy = load_rig(folder)
    assert copy.muscle.model == "table"
    for law in ("none", "energy"):
        a, b = simulate(lab.replace(controller={"law": law})), simulate(copy.replace(controller={"law": law}))
        rms = math.degrees(math.sqrt(np.mean((a["theta"] - b["theta"]) ** 2)))
        assert rms < 0.1, (law, rms)
        assert rms < 0.01  # measured 0.0009 deg (no brake) and 0.0004 deg (energy law)
        assert a.metrics["overshoot_deg"] > 1.0  # the runs move


def test_studies_run_on_the_presets(preset):
    from pamarm.study.selection import Weights
    from pamarm.study.sensitivity import run_sensitivity

    variants = run_sensitivity(preset, Weights(0.75, 0.25), variants=(("pneumatics.sonic_conductance", (0.9, 1.1)),),
                               angles_deg=(0.0, 20.0, 30.0))
    assert len(variants) == 2
    low, high = variants
    assert math.isfinite(low.quantities["overshoot_none_deg"])
    assert high.quantities["overshoot_none_deg"] > low.quantities["overshoot_none_deg"]  # faster air, more overshoot


def test_compare_runs_on_the_dmsp20_preset(tmp_path, capsys):
    assert main(["compare", "--rig", "festo_dmsp20", "--controller", "energy,clipped", "--no-sweep", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    laws = {s["law"] for s in doc["summary"]}
    assert {"none", "energy", "clipped"} <= laws
    energy = next(s for s in doc["summary"] if s["law"] == "energy")
    assert energy["jv_ratio"] < 1.0


def test_pamarm_muscle_describes_a_rig_and_writes_a_map_that_makes_a_table_copy(tmp_path, capsys):
    out = tmp_path / "lab"
    assert main(["muscle", "--rig", "mckibben_lab", "--step", "0.02", "--pressures", "50,100,200,300,400,500",
                 "--out", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    lab = load_rig("mckibben_lab")
    m = mckibben_muscle(lab.muscle)
    assert info["model"] == "mckibben" and info["force_at_max_pressure_n"] == pytest.approx(
        float(MK.force(5e5, 1e-4, m)), rel=1e-9)
    assert info["slack_contraction_at_max_pressure"] == pytest.approx(0.2901, abs=2e-4)
    assert info["threshold_pressure_pa"] == pytest.approx((15.0 + 300.0 * 1e-4 * 0.25) / float(MK.pressure_area(1e-4, m)),
                                                          rel=1e-9)
    for name in ("force_map.csv", "force_map.png", "muscle.json"):
        assert (out / name).stat().st_size > 100
    # the written map is a table copy of the muscle
    from pamarm.io.force_map import read_force_map

    columns = read_force_map(out / "force_map.csv")
    copy = muscle_table(table_rig(lab, (columns["map_pressure"], columns["map_contraction"], columns["map_force"]),
                                  tolerance=1e-3).muscle)
    e = copy.eps
    assert np.max(np.abs(copy.force(3e5, e) - MK.force(3e5, e, m))) < 1e-4 * info["force_at_max_pressure_n"]
    assert main(["muscle", "--rig", "tomori2013"]) == 0
    text = capsys.readouterr().out
    assert "straight_fibre" in text and "(0.01, 0.32)" in text
    assert main(["muscle", "--pressures", "lots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--pressures lots" in err[0]
