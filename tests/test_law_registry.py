"""Adding a brake law is one step function and one registry entry: a toy law registered here runs
through ``simulate``, the reference solver, ``compare`` (its sweep and figures) and the runtime's
lockstep backend, and every list of laws (the rig's choices, the command line, the comparison's
free parameters) sees it."""

import json
import math

import numpy as np
import pytest

from pamarm._jit import jit
from pamarm.cli import main
from pamarm.control.registry import LAW_NAMES, LAWS, BrakeLaw, FreeParameter, get_law, register_law, unregister_law
from pamarm.params import ControllerParams, ParameterError
from pamarm.sim.engine import simulate

DEG = math.pi / 180.0
GAIN = 1.5  # N m s/rad


@jit
def toy_law(p, s, frame, kinetic, elastic):
    """A viscous brake inside the dissipation section only: τ = c |θ̇| for θ ≥ θd − θα, else 0
    [gains: c]."""
    if frame.angle >= p.target - p.section:
        return p.gains[0] * abs(frame.velocity), 1.0
    return 0.0, 0.0


@pytest.fixture
def toy():
    law = register_law(BrakeLaw(
        "toy", toy_law, "toy: tau = c |omega| inside the section", gains=("skyhook_damping",),
        free=(FreeParameter("skyhook_damping", "c", "N m s/rad", 1.0, 0.1, 5.0, (0.5, 3.0)),)))
    yield law
    unregister_law("toy")


def _toy_rig(rig, **sim):
    return rig.replace(controller={"law": "toy", "skyhook_damping": GAIN}, sim=sim or {})


def test_a_registered_law_is_a_choice_everywhere(rig, toy):
    assert toy.law_id == len(LAWS) - 1 and get_law("toy") is toy
    assert "toy" in LAW_NAMES and list(LAW_NAMES)[-1] == "toy"
    choices = {f.name: f for f in __import__("dataclasses").fields(ControllerParams)}["law"].metadata["choices"]
    assert "toy" in choices
    assert _toy_rig(rig).controller.law == "toy"


def test_an_unregistered_law_is_refused_by_name(rig):
    assert "toy" not in LAW_NAMES
    with pytest.raises(ParameterError, match="controller.law = 'toy' is not one of none, energy"):
        rig.replace(controller={"law": "toy"})


def test_simulate_runs_the_registered_law(rig, toy):
    r = simulate(_toy_rig(rig, duration=1.5))
    assert r.ok and r.law == "toy"
    inside = r["angle_measured"] >= rig.task.target - rig.controller.dissipation_section
    expected = np.where(inside, np.minimum(GAIN * np.abs(r["omega"]), rig.brake.max_torque), 0.0)
    np.testing.assert_allclose(r["brake_torque_cmd"], expected, rtol=1e-12, atol=1e-12)
    assert np.any(inside) and np.all(r["brake_active"][~inside] == 0.0)
    off = simulate(rig.replace(sim={"duration": 1.5}), law="none")
    assert r.metrics["brake_energy_j"] > 2 * off.metrics["brake_energy_j"]  # it brakes
    assert r.metrics["overshoot_deg"] < off.metrics["overshoot_deg"]
    assert np.all(np.diff(r["work_brake"]) <= 1e-12)  # and the brake stays passive


def test_the_command_line_runs_it(rig, toy, capsys):
    assert main(["simulate", "--controller", "toy", "--duration", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["law"] == "toy" and out["status"] == "ok"


def test_the_reference_solver_runs_it_and_agrees(rig, toy):
    from pamarm.sim.reference import agreement, simulate_reference

    case = _toy_rig(rig, duration=0.6)
    ref = simulate_reference(case, rtol=1e-8)
    fixed = simulate(case)
    assert ref.law == "toy" and ref.ok
    assert np.max(ref["brake_torque_cmd"]) > 0.1
    assert agreement(fixed, ref)["rms_deg"] < 0.05


def test_compare_sweeps_it_and_draws_it(rig, toy):
    from pamarm.study import compare as C
    from pamarm.study.comparison_figures import pareto_figure

    scenarios = [C.Scenario("paper", rig.task.load, rig.task.target, rig.task.stiffness)]
    c = C.compare(_toy_rig(rig, duration=2.0), scenarios, ["toy"])
    settings = sorted(s["setting"]["skyhook_damping"] for s in c.summary if s["law"] == "toy")
    assert settings == [0.5, GAIN, 3.0]  # its grid and the rig's own value
    assert "toy" in c.best and c.best["toy"]["jv_ratio"] < 1.0
    fig = pareto_figure(c)
    assert "toy" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_the_lockstep_runtime_runs_it_as_the_simulation_does(rig, toy):
    from sim_rig import RELAXED, run

    r = _toy_rig(rig, duration=0.5).replace(safety=RELAXED)
    report = run(r, lockstep=True)
    sim = simulate(r)
    assert report.safe_state is None and report.loops == len(sim)
    assert np.max(np.abs(report.data[:, 1] - sim["theta"])) < 1e-6  # float32 commands on the wire
    summary = report.summary(r)
    assert summary["peak_brake_command_nm"] == pytest.approx(sim.metrics["peak_brake_command_nm"], rel=1e-5)
    assert sim.metrics["peak_brake_command_nm"] > 0.1


@pytest.mark.parametrize("law", ["none", "energy", "constant", "onoff", "skyhook", "bangbang", "clipped", "gaussian",
                                 "remaining"])
def test_a_law_says_it_reads_the_section_exactly_when_the_section_changes_its_run(rig, law):
    # the registry's ``section`` flag decides whether --theta-alpha is accepted, and what the
    # explorer shows: it must agree with what the law does (constant in its section window)
    base = rig.replace(controller={"law": law, "constant_window": "section"}, sim={"duration": 0.8})
    runs = [simulate(base.replace(controller={"dissipation_section": d * DEG})).data for d in (5.0, 30.0)]
    assert get_law(law).uses_section(base) == (not np.array_equal(*runs))
