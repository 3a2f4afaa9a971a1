"""The reference solver (solve_ivp, event-located stick-slip) against physics and the fixed-step engine."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pamarm.control.pressure import InfeasibleError
from pamarm.params import ParameterError

from pamarm.params import PamarmError
from pamarm.sim import signals as S
from pamarm.sim.engine import simulate
from pamarm.sim.reference import COMPARED_METRICS, agreement, simulate_reference
from test_properties import scenarios  # the random valid rigs of the property tests

DEG = math.pi / 180.0

#: the paper's cases: no brake, and the energy law with theta_alpha = 10..40 deg
PAPER_CASES = [("none", 30.0), ("energy", 10.0), ("energy", 20.0), ("energy", 30.0), ("energy", 40.0)]


#: metrics that are small differences of two angles (the overshoot above the target, the final
#: error); 1 % of a 0.3 deg overshoot is 0.003 deg, below what the angle criterion resolves, so
#: these are held to the angle criterion itself (0.05 deg) when that is looser than 1 %
ANGLE_DIFFERENCES = ("overshoot_deg", "final_error_deg")


def _within_one_percent(key, fixed, reference, rel):
    if rel <= 0.01:
        return True
    return key in ANGLE_DIFFERENCES and abs(fixed - reference) <= 0.05


def _case(rig, law, alpha_deg, duration):
    return rig.replace(controller={"law": law, "dissipation_section": alpha_deg * DEG}, sim={"duration": duration})


@pytest.mark.parametrize("law,alpha", PAPER_CASES)
def test_fixed_step_agrees_with_reference_on_paper_cases(rig, law, alpha):
    # 1.5 s covers the rise, the overshoot, the whole brake action and the stop (the README table
    # covers the full 6 s); Radau at rtol 1e-8 takes about 3 s here
    case = _case(rig, law, alpha, 1.5)
    fixed = simulate(case)
    ref = simulate_reference(case)
    a = agreement(fixed, ref)
    assert a["rms_deg"] < 0.005
    bad = {k: v for k, v in a["metrics"].items() if not _within_one_percent(k, *v)}
    assert not bad, f"metrics differing by more than 1 %: {bad}"
    # the second-order default meets 1 % on every metric in the strict sense, too
    strict = {k: v for k, v in a["metrics"].items() if not v[2] <= 0.01}
    assert not strict, f"metrics differing by more than 1 %: {strict}"
    # the comparison is not vacuous: the runs move, and the brake acts in the energy-law cases
    assert ref.metrics["speed_integral_rad"] > 0.9
    if law == "energy":
        assert ref.metrics["brake_energy_j"] > 0.3
    assert len(ref) == len(fixed) == 1501
    # a quarter of the default step brings the angle closer still
    fine = agreement(simulate(case.replace(sim={"dt": 2.5e-4})), ref)
    assert fine["rms_deg"] < 0.5 * a["rms_deg"]
    # and the first-order scheme at 50 us is within 1 % in the strict sense as well
    first = agreement(simulate(case.replace(sim={"dt": 5e-5, "scheme": "euler"})), ref)
    strict = {k: v for k, v in first["metrics"].items() if not v[2] <= 0.01}
    assert not strict, f"euler at dt = 50 us, metrics differing by more than 1 %: {strict}"


def test_agreement_flags_a_different_run(rig):
    case = _case(rig, "energy", 30.0, 0.5)
    ref = simulate_reference(case, method="LSODA", rtol=1e-6)
    other = simulate(case.replace(task={"stiffness": 0.12 / DEG}))
    a = agreement(other, ref)
    assert a["rms_deg"] > 0.05 or max(v[2] for v in a["metrics"].values()) > 0.01
    assert set(a["metrics"]) == set(COMPARED_METRICS)


def test_lsoda_baseline_matches_radau(rig):
    case = _case(rig, "energy", 30.0, 0.6)
    radau = simulate_reference(case)
    lsoda = simulate_reference(case, method="LSODA", rtol=1e-6)
    assert np.max(np.abs(radau["theta"] - lsoda["theta"])) < 0.01 * DEG
    assert lsoda.provenance["method"] == "LSODA" and lsoda.provenance["rtol"] == 1e-6


def test_held_arm_does_not_creep(rig):
    # a brake whose idle torque exceeds anything the muscles can do holds the arm exactly (no smoothing)
    case = rig.replace(brake={"off_torque": 5.0}, controller={"law": "none", "dissipation_section": 5 * DEG},
                       task={"target": 20 * DEG}, sim={"duration": 0.5})
    ref = simulate_reference(case)
    assert np.all(ref["theta"] == case.task.initial_angle)
    assert np.all(ref["omega"] == 0.0)
    # the brake carries the whole external torque, and it does no work
    net = ref["tau_muscle"] + ref["tau_gravity"] + ref["tau_damping"]
    assert np.allclose(ref["tau_brake"] + ref["tau_stop"], -net, atol=1e-12)
    assert np.all(ref["work_brake"] == 0.0)
    assert ref.stats["mode_switches"] == 0


def test_slip_stick_switches_are_events_and_sticking_is_exact(rig):
    case = _case(rig, "energy", 30.0, 1.5)
    ref = simulate_reference(case)
    assert ref.stats["mode_switches"] >= 1
    # once stuck at the end, the angle is constant to the last bit and the velocity is exactly 0
    tail = ref["omega"][-200:]
    assert np.all(tail == 0.0)
    assert np.ptp(ref["theta"][-200:]) == 0.0
    # stuck: the brake holds a net torque within its capacity
    net = ref["tau_muscle"] + ref["tau_gravity"] + ref["tau_damping"]
    assert np.all(np.abs(net[-200:]) <= ref["brake_capacity"][-200:] + 1e-12)


def test_brake_never_adds_energy(rig):
    ref = simulate_reference(_case(rig, "energy", 20.0, 1.0))
    power = ref["tau_brake"] * ref["omega"]
    assert np.all(power <= 1e-15)
    assert np.all(np.diff(ref["work_brake"]) <= 1e-12)
    assert ref["work_brake"][-1] < -0.1


def test_end_stop_impact_is_plastic_and_accounted(rig):
    # the no-brake overshoot (about 70 deg) runs into a stop put at 65 deg
    case = rig.replace(arm={"angle_max": 65.0 * DEG}, controller={"law": "none"}, sim={"duration": 0.6})
    ref = simulate_reference(case)
    fixed = simulate(case)
    assert ref.stats["impacts"] >= 1
    assert ref["theta"].max() <= 65.0 * DEG + 1e-12
    assert ref["work_stop"][-1] < -0.01  # the stop absorbed kinetic energy
    assert fixed["work_stop"][-1] == pytest.approx(ref["work_stop"][-1], rel=0.05)
    gained = ref["kinetic_energy"] + ref["potential_energy"] - ref["potential_energy"][0]
    assert np.max(np.abs(ref["energy_residual"])) < 1e-6 * np.max(np.abs(gained))
    assert agreement(fixed, ref)["rms_deg"] < 0.05


def test_same_signals_and_provenance(rig):
    case = _case(rig, "energy", 30.0, 0.2)
    ref = simulate_reference(case)
    fixed = simulate(case)
    assert ref.names == fixed.names == S.NAMES
    assert ref.data.shape == fixed.data.shape
    assert np.array_equal(ref["time"], fixed["time"])
    assert ref.provenance["integrator"] == "reference" and ref.provenance["version"]
    assert set(ref.metrics) == set(fixed.metrics)


def test_integrator_setting_dispatches(rig):
    case = _case(rig, "energy", 30.0, 0.2).replace(sim={"integrator": "reference", "reference_method": "LSODA",
                                                         "reference_rtol": 1e-6})
    r = simulate(case)
    assert r.provenance["integrator"] == "reference" and r.provenance["method"] == "LSODA"
    direct = simulate_reference(case, method="LSODA", rtol=1e-6)
    assert np.array_equal(r.data, direct.data)


def test_bad_method_and_tolerance_are_user_errors(rig):
    with pytest.raises(PamarmError, match="method"):
        simulate_reference(rig, method="RK45x")
    with pytest.raises(PamarmError, match="rtol"):
        simulate_reference(rig, rtol=0.5)
    with pytest.raises(PamarmError, match="atol"):
        simulate_reference(rig, atol=-1.0)


def test_command_line_selects_the_reference(tmp_path, capsys):
    import json

    from pamarm.cli import main

    code = main(["simulate", "--duration", "0.1", "--set", "sim.integrator=reference", "--set",
                 "sim.reference_method=LSODA", "--set", "sim.reference_rtol=1e-6", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "ok"
    assert out["provenance"]["integrator"] == "reference" and out["provenance"]["method"] == "LSODA"
    assert out["stats"]["restarts"] >= 100  # restarted at every one of the 100 controller ticks


@settings(max_examples=12, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(data=st.data())
def test_reference_on_random_valid_rigs(rig, data):
    changes = data.draw(scenarios(rig))
    changes["sim"]["duration"] = 0.3
    try:
        case = rig.replace(**changes)
        fixed = simulate(case, throw=False)
    except (ParameterError, InfeasibleError):
        assume(False)
        return
    assume(fixed.ok)
    ref = simulate_reference(case, method="LSODA", rtol=1e-7, throw=False)
    assert ref.ok, ref.message
    assert np.all(np.isfinite(ref.data))
    assert np.all(ref["tau_brake"] * ref["omega"] <= 1e-12)
    gained = ref["kinetic_energy"] + ref["potential_energy"] - ref["potential_energy"][0]
    assert np.max(np.abs(ref["energy_residual"])) <= 1e-4 * np.max(np.abs(gained)) + 1e-9


def test_reference_refuses_the_current_driver_it_does_not_model(rig):
    from pamarm.params import ParameterError
    from pamarm.sim.reference import simulate_reference

    with pytest.raises(ParameterError, match="brake.driver = 'current' is not modelled"):
        simulate_reference(rig.replace(brake={"driver": "current"}, sim={"duration": 0.01}))
