"""Energy accounting: every result carries kinetic, potential, elastic energy, the work of every
torque and the balance residual; the balance must close to 0.5 % of the peak energy."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pamarm.control.pressure import InfeasibleError
from pamarm.sim.engine import simulate
from pamarm.sim.reference import simulate_reference

DEG = math.pi / 180.0
PAPER_CASES = [("none", 30.0), ("energy", 10.0), ("energy", 20.0), ("energy", 30.0), ("energy", 40.0)]


def _gained(r):
    return r["kinetic_energy"] + r["potential_energy"] - r["potential_energy"][0]


def _check_signals_are_the_physics(r, rig):
    inertia, gm = rig.inertia, rig.gravity_moment
    assert np.allclose(r["kinetic_energy"], 0.5 * inertia * r["omega"] ** 2, rtol=1e-12, atol=0.0)
    # cos θ is carried with the state, turned by each step (pamarm.sim.model.PlantState): within a
    # few 1e-15 of the library's over a run, whence the absolute term
    assert np.allclose(r["potential_energy"], gm * (1.0 - np.cos(r["theta"])), rtol=1e-12, atol=1e-14 * gm)
    works = r["work_muscle"] + r["work_brake"] + r["work_damping"] + r["work_stop"]
    assert np.allclose(r["energy_residual"], _gained(r) - works, rtol=0.0, atol=1e-12)
    # dissipative elements never give energy back
    assert np.all(np.diff(r["work_brake"]) <= 1e-12)
    assert np.all(np.diff(r["work_damping"]) <= 1e-12)
    assert np.all(np.diff(r["work_stop"]) <= 1e-12)
    assert np.all(r["elastic_energy"] >= 0.0)
    # the muscles' work is the integral of their power (trapezoid over the 1 ms samples)
    power = r["tau_muscle"] * r["omega"]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(r["time"]))])
    scale = np.max(np.abs(r["work_muscle"]))
    assert np.max(np.abs(integral - r["work_muscle"])) < 0.05 * scale


# the balance residual as a share of the peak energy: the second-order default at 1 ms, and the
# first-order scheme at its 0.2 ms step
SCHEMES = {"midpoint": ({"scheme": "midpoint", "dt": 1e-3}, 1e-4), "euler": ({"scheme": "euler", "dt": 2e-4}, 0.005)}


@pytest.mark.parametrize("scheme", sorted(SCHEMES))
@pytest.mark.parametrize("law,alpha", PAPER_CASES)
def test_balance_closes_on_paper_cases(rig, law, alpha, scheme):
    sim, bound = SCHEMES[scheme]
    case = rig.replace(controller={"law": law, "dissipation_section": alpha * DEG}, sim=sim)
    r = simulate(case)
    _check_signals_are_the_physics(r, case)
    peak = np.max(np.abs(_gained(r)))
    assert peak > 1.0  # the arm lifts the 9.6 N load by 60 deg: about 1.4 J
    assert np.max(np.abs(r["energy_residual"])) < bound * peak
    assert r.metrics["energy_residual_ratio"] < bound
    if law == "energy":
        # the brake took a sizeable part of the energy the muscles put in
        assert -r["work_brake"][-1] > 0.2 * r["work_muscle"][-1]


def test_reference_balance_is_tight(rig):
    case = rig.replace(sim={"duration": 1.0})
    r = simulate_reference(case)
    _check_signals_are_the_physics(r, case)
    assert np.max(np.abs(r["energy_residual"])) < 1e-6 * np.max(np.abs(_gained(r)))


@pytest.mark.parametrize("scheme,order", [("euler", 1), ("midpoint", 2)])
def test_residual_shrinks_with_the_step_at_the_scheme_order(rig, scheme, order):
    # the residual is the scheme's discretisation error: halving dt divides it by 2**order
    ratios = [simulate(rig.replace(sim={"dt": dt, "duration": 2.0, "scheme": scheme})).metrics["energy_residual_ratio"]
              for dt in (1e-3, 5e-4, 2.5e-4)]
    assert ratios[0] > ratios[1] > ratios[2]
    for a, b in zip(ratios, ratios[1:]):
        assert 0.8 * 2**order < a / b < 1.25 * 2**order


# The residual is the scheme's discretisation error. With the first-order scheme it is about dt
# times the natural frequency: a stiff unloaded arm (0.3 N m/deg, no load: about 40 rad/s) reached 1 %
# at its 0.2 ms step. The second-order default closes the balance on random scenarios to about 1e-5 at
# its 1 ms step (200 of them: at most 1.0e-5); every one must close to 1e-4.
@settings(max_examples=30, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(
    law=st.sampled_from(["none", "energy"]),
    target_deg=st.floats(25.0, 100.0),
    stiffness=st.floats(0.05, 0.3),  # N m/deg
    load=st.floats(0.0, 15.0),
    alpha_frac=st.floats(0.1, 1.0),
    coil=st.floats(0.002, 0.08),
    damping=st.floats(0.0, 0.1),
    initial_deg=st.floats(0.0, 20.0),
)
def test_balance_closes_on_random_scenarios(rig, law, target_deg, stiffness, load, alpha_frac, coil, damping,
                                            initial_deg):
    assume(target_deg - initial_deg > 5.0)
    try:
        case = rig.replace(
            task={"target": target_deg * DEG, "stiffness": stiffness / DEG, "load": load, "initial_angle": initial_deg * DEG},
            controller={"law": law, "dissipation_section": alpha_frac * (target_deg - initial_deg) * DEG},
            brake={"coil_time_constant": coil},
            arm={"joint_damping": damping},
            sim={"duration": 2.0},
        )
        r = simulate(case, throw=False)
    except InfeasibleError:
        assume(False)
        return
    assume(r.ok)
    _check_signals_are_the_physics(r, case)
    peak = np.max(np.abs(_gained(r)))
    assume(peak > 1e-3)
    assert np.max(np.abs(r["energy_residual"])) < 1e-4 * peak
