"""Property tests (hypothesis) over random valid parameters and scenarios."""

import dataclasses
import hashlib
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pamarm.control.pressure import InfeasibleError
from pamarm.io.config import load_rig, rig_hash, rig_to_toml
from pamarm.models.brake import coulomb_projection
from pamarm.models.muscle import muscle_state
from pamarm.params import SECTIONS, ParameterError
from pamarm.sim.engine import muscle_table, simulate

DEG = math.pi / 180.0
#: examples of the simulation properties; raise it for a longer campaign (PAMARM_PROPERTY_EXAMPLES=400)
SLOW = settings(max_examples=int(os.environ.get("PAMARM_PROPERTY_EXAMPLES", "40")), suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

#: numeric parameters varied around the paper's values (factor 0.5-2, clipped to the bounds)
VARIED = (
    "muscle.wall_thickness", "muscle.elastic_modulus", "muscle.rest_radius", "arm.link_mass", "arm.link_com",
    "arm.link_inertia_com", "arm.pulley_radius", "arm.joint_damping", "pneumatics.sonic_conductance",
    "pneumatics.critical_pressure_ratio", "pneumatics.polytropic_index", "pneumatics.valve_time_constant",
    "pneumatics.valve_dead_time", "pneumatics.dead_volume", "brake.max_torque", "brake.off_torque",
    "brake.coil_time_constant", "brake.viscous_coefficient", "sensors.encoder_resolution", "sensors.angle_noise",
    "sensors.force_noise", "sensors.pressure_noise", "controller.stiffness_floor", "controller.remaining_floor",
    "task.stiffness", "task.load",
)
CHOICES = ("muscle.rubber_law", "muscle.profile", "sensors.velocity", "controller.law", "controller.denominator",
           "controller.spring", "controller.load_model", "task.initial_pressure")


def _meta(key):
    section, name = key.split(".")
    return {f.name: f for f in dataclasses.fields(SECTIONS[section])}[name].metadata


@st.composite
def scenarios(draw, base):
    changes: dict = {}
    for key in VARIED:
        section, name = key.split(".")
        value = getattr(getattr(base, section), name)
        lo, hi = _meta(key)["bounds"]
        if value == 0.0:
            value = draw(st.sampled_from([0.0, min(hi, max(lo, 1e-3 * hi))]))
        else:
            value = value * 2.0 ** draw(st.floats(-1.0, 1.0))
        changes.setdefault(section, {})[name] = min(max(value, lo), hi)
    for key in CHOICES:
        section, name = key.split(".")
        changes.setdefault(section, {})[name] = draw(st.sampled_from(_meta(key)["choices"]))
    target = draw(st.floats(20.0, 110.0))
    initial = draw(st.floats(0.0, 15.0))
    changes["task"].update(target=target * DEG, initial_angle=initial * DEG)
    changes["controller"]["dissipation_section"] = draw(st.floats(0.05, 1.0)) * (target - initial) * DEG
    changes["sensors"]["seed"] = draw(st.integers(0, 2**32))
    changes["sim"] = {"duration": 0.6}
    return changes


@SLOW
@given(data=st.data())
def test_no_non_finite_value_for_random_valid_parameters(rig, data):
    changes = data.draw(scenarios(rig))
    try:
        case = rig.replace(**changes)
        r = simulate(case, throw=False)
    except (ParameterError, InfeasibleError):
        assume(False)
        return
    assert len(r) >= 1
    assert np.all(np.isfinite(r.data)), "a recorded signal is NaN or infinite"
    assert isinstance(r.message, str) and r.message
    if r.ok:
        assert len(r) == round(case.sim.duration / case.controller.sample_period) + 1
        for key in ("speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "final_angle_deg",
                    "brake_energy_j", "peak_brake_torque_nm", "energy_residual_ratio"):
            assert math.isfinite(r.metrics[key]), key
        # the brake never gives energy to the arm
        assert np.all(np.diff(r["work_brake"]) <= 1e-12)
        assert r.metrics["brake_energy_j"] >= 0.0


@settings(max_examples=500)
@given(omega=st.floats(-50, 50), capacity=st.floats(0, 20), viscous=st.floats(0, 5), inertia=st.floats(1e-4, 10),
       dt=st.floats(1e-6, 1e-2))
def test_brake_power_is_never_positive(omega, capacity, viscous, inertia, dt):
    omega_new, torque = coulomb_projection(omega, capacity, viscous, inertia, dt)
    assert torque * omega_new <= 0.0
    assert abs(torque) <= capacity + viscous * abs(omega_new) + 1e-9 * (1 + capacity)
    # the brake only slows: it never reverses or speeds up the free motion
    assert abs(omega_new) <= abs(omega) + 1e-12 and omega_new * omega >= 0.0


@st.composite
def muscles(draw, base):
    return base.muscle.__class__(**dict(
        base.muscle.to_dict(),
        wall_thickness=base.muscle.wall_thickness * 2.0 ** draw(st.floats(-1, 1)),
        elastic_modulus=base.muscle.elastic_modulus * 2.0 ** draw(st.floats(-2, 2)),
        rest_radius=base.muscle.rest_radius * 2.0 ** draw(st.floats(-0.5, 0.5)),
        segment_length=base.muscle.segment_length * 2.0 ** draw(st.floats(-0.5, 0.5)),
        rubber_law=draw(st.sampled_from(["linear", "plane_strain", "neo_hookean"])),
        profile=draw(st.sampled_from(["arc", "sine"])),
        eps_max=0.33,
        table_points=300,
    ))


@settings(max_examples=25, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_force_rises_with_pressure_and_falls_with_contraction(rig, data):
    m = data.draw(muscles(rig))
    table = muscle_table(m)
    packed = table.packed()
    inv_step = (table.n - 1) / (table.eps_max - table.eps_min)

    def force(p, eps):
        return muscle_state(packed, table.eps_min, table.eps_max, inv_step, m.fibre_stiffness, m.total_length,
                            m.muscles_per_side, p, eps)[0]

    pressures = np.sort(data.draw(st.lists(st.floats(0.0, 6e5), min_size=2, max_size=6)))
    contractions = np.sort(data.draw(st.lists(st.floats(-0.01, 0.3), min_size=2, max_size=6)))
    for eps in contractions:
        forces = [force(p, eps) for p in pressures]
        assert all(np.diff(forces) >= -1e-9), f"force falls with pressure at eps = {eps}"
    for p in pressures:
        forces = [force(p, eps) for eps in contractions]
        assert all(np.diff(forces) <= 1e-9 * (1 + max(forces))), f"force rises with contraction at P = {p}"
    assert all(force(p, e) >= 0.0 for p in pressures for e in contractions)


@settings(max_examples=40, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_rig_file_round_trip_is_identical(rig, data, tmp_path_factory):
    changes = data.draw(scenarios(rig))
    try:
        case = rig.replace(**changes)
    except ParameterError:
        assume(False)
        return
    text = rig_to_toml(case)
    path = tmp_path_factory.mktemp("rig") / "rig.toml"
    path.write_text(text)
    back = load_rig(path)
    assert back == case
    assert back.to_dict() == case.to_dict()
    assert rig_to_toml(back) == text
    assert rig_hash(back) == rig_hash(case)


def _digest(directory):
    return {name: hashlib.sha256((directory / name).read_bytes()).hexdigest()
            for name in ("timeseries.csv", "config.toml", "response.png")}


def _run(args, cwd, env_extra=None):
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "pamarm.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_result_does_not_depend_on_output_dir_or_process(tmp_path, rig):
    args = ["simulate", "--duration", "1.5", "--set", "sensors.angle_noise=1e-4", "--set", "sensors.seed=7"]
    a, b = tmp_path / "a", tmp_path / "deeper" / "b"
    ra = _run([*args, "--out", str(a)], tmp_path)
    rb = _run([*args, "--out", str(b)], tmp_path / "..", {"PYTHONHASHSEED": "123"})
    assert ra.returncode == 0 and rb.returncode == 0, ra.stderr + rb.stderr
    assert _digest(a) == _digest(b)
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    # only the recorded command line (it names the output directory) differs
    assert ma["provenance"].pop("command") != mb["provenance"].pop("command")
    assert ma == mb
    # and the same run in this process gives the same numbers to the last bit
    case = load_rig(None, ["sim.duration=1.5", "sensors.angle_noise=1e-4", "sensors.seed=7"])
    r = simulate(case)
    assert r.metrics["overshoot_deg"] == ma["overshoot_deg"]
    assert r.metrics["difference_area_rad_s"] == ma["difference_area_rad_s"]


def test_every_output_records_version_parameters_and_seed(tmp_path):
    out = tmp_path / "run"
    r = _run(["simulate", "--duration", "0.3", "--set", "sensors.seed=42", "--out", str(out), "--no-plot"], tmp_path)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    import pamarm

    assert m["provenance"]["version"] == pamarm.__version__
    assert m["provenance"]["seed"] == 42
    config = load_rig(out / "config.toml")
    assert config.sensors.seed == 42 and config.sim.duration == 0.3
    assert m["provenance"]["rig_sha256"] == rig_hash(config)
    # the same inputs again: bit-identical files
    out2 = tmp_path / "run2"
    r2 = _run(["simulate", "--duration", "0.3", "--set", "sensors.seed=42", "--out", str(out2), "--no-plot"], tmp_path)
    assert r2.returncode == 0
    for name in ("timeseries.csv", "config.toml"):
        assert (out / name).read_bytes() == (out2 / name).read_bytes()


@pytest.mark.parametrize("seed", [1, 2])
def test_seed_changes_noisy_runs_only_through_the_noise(rig, seed):
    base = rig.replace(sensors={"angle_noise": 2e-4, "seed": seed}, sim={"duration": 0.5})
    r1, r2 = simulate(base), simulate(base)
    assert np.array_equal(r1.data, r2.data)
    other = simulate(base.replace(sensors={"seed": seed + 100}))
    assert not np.array_equal(r1["angle_measured"], other["angle_measured"])
