import math
import os
import subprocess
import sys

import numpy as np
import pytest

from pamarm.sim.engine import simulate

DEG = math.pi / 180


@pytest.fixture(scope="module")
def runs(rig):
    return {"none": simulate(rig, law="none"), "energy": simulate(rig, law="energy")}


def test_no_brake_overshoots_and_rings(runs, rig):
    r = runs["none"]
    th = r["theta"]
    assert r.metrics["overshoot_deg"] > 5.0
    # several cycles: count maxima above the target
    peaks = np.nonzero((th[1:-1] > th[:-2]) & (th[1:-1] >= th[2:]) & (th[1:-1] > rig.task.target))[0]
    assert len(peaks) >= 3


def test_energy_law_suppresses_vibration(runs, rig):
    n, e = runs["none"].metrics, runs["energy"].metrics
    assert e["speed_integral_rad"] < 0.7 * n["speed_integral_rad"]
    assert e["settling_time_s"] < 0.5 * n["settling_time_s"]
    assert abs(e["final_angle_deg"] - rig.task.target / DEG) < 1.0
    assert e["speed_integral_rad"] >= (e["final_angle_deg"] * DEG - rig.task.initial_angle) * (1 - 1e-9)  # J_v >= the net motion


def test_regression_against_model_spec_section16(runs):
    # the independent implementation's figures (model_spec §16): they share the scheme, so agree closely
    n, e = runs["none"].metrics, runs["energy"].metrics
    assert n["overshoot_deg"] == pytest.approx(10.64, abs=0.05)
    assert n["speed_integral_rad"] == pytest.approx(2.141, rel=0.01)
    assert n["settling_time_s"] == pytest.approx(1.69, abs=0.01)
    assert e["speed_integral_rad"] == pytest.approx(1.044, rel=0.01)
    assert e["brake_energy_j"] == pytest.approx(0.90, abs=0.01)


@pytest.mark.parametrize("law", ["none", "energy"])
def test_energy_balance_closes(runs, law):
    r = runs[law]
    gained = r["kinetic_energy"] + r["potential_energy"] - r["potential_energy"][0]
    assert np.max(np.abs(r["energy_residual"])) < 0.005 * np.max(np.abs(gained))


@pytest.mark.parametrize("law", ["none", "energy"])
def test_brake_power_never_positive(runs, law):
    r = runs[law]
    assert np.all(np.diff(r["work_brake"]) <= 0.0)
    assert r["work_brake"][-1] < 0.0


def test_stuck_arm_does_not_drift(runs):
    r = runs["none"]
    still = np.nonzero(r["omega"] != 0.0)[0][-1] + 1
    assert r.time[still] < 5.0  # it sticks well before the end
    assert np.ptp(r["theta"][still:]) == 0.0


@pytest.mark.parametrize("law", ["none", "energy"])
def test_halving_the_step_changes_little(rig, law):
    a = simulate(rig, law=law)
    b = simulate(rig.replace(sim={"dt": rig.sim.dt / 2}), law=law)
    assert np.sqrt(np.mean((a["theta"] - b["theta"]) ** 2)) / DEG < 0.05


def test_runs_are_bit_identical(rig):
    a, b = simulate(rig), simulate(rig)
    assert np.array_equal(a.data, b.data)


def test_seeded_noise_is_reproducible_and_changes_the_run(rig):
    noisy = rig.replace(sensors={"force_noise": 0.5, "angle_noise": 1e-4, "seed": 7})
    a, b = simulate(noisy), simulate(noisy)
    assert np.array_equal(a.data, b.data)
    c = simulate(noisy.replace(sensors={"seed": 8}))
    assert not np.array_equal(a.data, c.data)


def test_encoder_and_difference_velocity_options(rig):
    r = simulate(rig.replace(sensors={"encoder_resolution": 2 * math.pi / 4096, "velocity": "difference"}))
    q = r["angle_measured"] / (2 * math.pi / 4096)
    assert np.allclose(q, np.round(q))
    base = simulate(rig)
    assert abs(r.metrics["final_angle_deg"] - base.metrics["final_angle_deg"]) < 0.5


def test_work_counts_are_capped(runs, rig):
    r = runs["energy"]
    assert r.stats["steps"] == int(round(rig.sim.duration / rig.sim.dt))
    assert len(r) == int(round(rig.sim.duration / rig.controller.sample_period)) + 1


def test_failure_is_a_status_not_garbage(rig):
    bad = rig.replace(sim={"dt": 1e-3}, pneumatics={"sonic_conductance": 1e-5, "dead_volume": 0.0})
    r = simulate(bad, throw=False)
    assert r.status != "ok" or np.all(np.isfinite(r.data))
    if r.status != "ok":
        assert np.all(np.isfinite(r.data))
        with pytest.raises(Exception, match="simulation stopped"):
            simulate(bad)


def test_uncompiled_kernel_gives_the_same_run(rig):
    code = (
        "import numpy as np, sys; from pamarm.io.config import load_rig; from pamarm.sim.engine import simulate;"
        "r = simulate(load_rig(None, ['sim.duration=0.5'])); np.save(sys.argv[1], r.data)"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "plain.npy")
        env = dict(os.environ, PAMARM_NOJIT="1")
        subprocess.run([sys.executable, "-c", code, path], check=True, env=env)
        plain = np.load(path)
    jitted = simulate(rig.replace(sim={"duration": 0.5})).data
    np.testing.assert_allclose(plain, jitted, rtol=1e-9, atol=1e-9)


def test_the_dead_time_used_is_recorded(rig):
    r = simulate(rig.replace(controller={"sample_period": 0.002}, sim={"duration": 0.1}, pneumatics={"valve_dead_time": 0.005}))
    assert r.provenance["valve_dead_time_effective_s"] == pytest.approx(0.004)  # 2.5 samples: rounds to 2


def test_the_muscle_table_is_cached_on_disk_and_a_bad_cache_is_rebuilt(rig, tmp_path, monkeypatch):
    from pamarm.sim import setup

    monkeypatch.setenv("PAMARM_CACHE_DIR", str(tmp_path))
    params = rig.muscle.__class__(**dict(rig.muscle.to_dict(), table_points=321))
    built = setup.build_table(params)
    setup.muscle_table.cache_clear()
    first = setup.muscle_table(params)
    (stored,) = (tmp_path / "muscle-tables").glob("*.npz")
    setup.muscle_table.cache_clear()
    again = setup.muscle_table(params)  # from the file
    for table in (first, again):
        for name in ("area", "resistance", "area_slope", "resistance_slope", "volume"):
            np.testing.assert_array_equal(getattr(table, name), getattr(built, name))
        assert (table.eps_min, table.eps_max, table.total_length) == (built.eps_min, built.eps_max, built.total_length)
    stored.write_bytes(b"not a table")
    setup.muscle_table.cache_clear()
    rebuilt = setup.muscle_table(params)
    np.testing.assert_array_equal(rebuilt.area, built.area)
    setup.muscle_table.cache_clear()


def test_rotating_sin_and_cos_by_a_step_is_sin_and_cos_of_the_sum():
    """The midpoint stage gets sin and cos of its mid angle by rotating the sample's by the half
    step (:func:`pamarm.models.arm.rotate`); within 2 ulp of the library's, and exact fallback
    for a turn beyond the series' range."""
    from pamarm.models.arm import rotate

    rng = np.random.default_rng(5)
    for a in rng.uniform(-0.5, 2.5, 300):
        for delta in (0.0, 1e-7, -3e-4, 2.5e-3, -1e-2, 1e-2, 0.3):
            s, c = rotate(math.sin(a), math.cos(a), a, delta)
            assert abs(s - math.sin(a + delta)) <= 4.5e-16 and abs(c - math.cos(a + delta)) <= 4.5e-16, (a, delta)



def test_turning_sin_and_cos_to_a_new_angle():
    """:func:`pamarm.models.arm.turned_to`: within 4.5e-16 of the library's by the series for a turn
    up to 0.01 rad, the library's own values of the new angle beyond that, and from nothing (NaN)."""
    from pamarm.models.arm import turned_to

    rng = np.random.default_rng(6)
    for a in rng.uniform(-0.5, 2.5, 300):
        for delta in (0.0, 1e-7, -3e-4, 2.5e-3, -1e-2, 1e-2):
            s, c = turned_to(math.sin(a), math.cos(a), a, a + delta)
            assert abs(s - math.sin(a + delta)) <= 4.5e-16 and abs(c - math.cos(a + delta)) <= 4.5e-16, (a, delta)
        b = a + 0.3
        assert turned_to(math.sin(a), math.cos(a), a, b) == (math.sin(b), math.cos(b))
        assert turned_to(0.0, 1.0, math.nan, a) == (math.sin(a), math.cos(a))

@pytest.mark.parametrize("scheme,dt", [("midpoint", 1e-3), ("euler", 2e-4)])
def test_the_carried_sin_and_cos_stay_those_of_the_angle(rig, scheme, dt):
    """Each step turns the state's sin θ and cos θ by its change of angle, with no call of the
    library at a control sample; the gravity torque and potential energy recorded, which use them,
    stay those of the recorded angle: over two minutes of a lightly damped swing that then sticks,
    and through impacts on an end stop (the angle set to the stop)."""
    swing = rig.replace(controller={"law": "none"}, sim={"scheme": scheme, "dt": dt, "duration": 120.0},
                        arm={"joint_damping": 0.0}, brake={"off_torque": 0.0, "viscous_coefficient": 0.0})
    stop = rig.replace(controller={"law": "none"}, sim={"scheme": scheme, "dt": dt, "duration": 1.0},
                       arm={"angle_max": 65.0 * DEG})
    for case, moving in ((swing, 20000), (stop, 50)):
        r = simulate(case)
        gm, theta = case.gravity_moment, r["theta"]
        assert np.count_nonzero(r["omega"]) > moving
        assert np.max(np.abs(r["tau_gravity"] + gm * np.sin(theta))) < 1e-12 * gm
        assert np.max(np.abs(r["potential_energy"] - gm * (1.0 - np.cos(theta)))) < 1e-12 * gm
    assert r["work_stop"][-1] < -1e-3  # the stop took the impacts' energy


def test_the_status_check_finds_any_non_finite_value_and_no_false_one(rig):
    # one test of a sum of x - x stands for seven tests of x: each field's NaN or infinity must still
    # be found, and finite values however large must not add up to a false alarm
    from pamarm.sim.model import initial_state
    from pamarm.sim.setup import Setup
    from pamarm.sim.status import STATUS_NONFINITE, STATUS_OK
    from pamarm.sim.tick import check_status

    s = Setup(rig)
    state = initial_state(s.plant, *s.p_initial)
    assert check_status(s.plant, state) == STATUS_OK
    fields = ("theta", "omega", "p_flexor", "p_extensor", "p_valve_flexor", "p_valve_extensor", "yield_torque")
    for name in fields:
        for bad in (math.nan, math.inf, -math.inf):
            assert check_status(s.plant, state._replace(**{name: bad})) == STATUS_NONFINITE, (name, bad)
    huge = state._replace(**{name: 1e308 for name in fields[1:]})  # the plain sum of these overflows
    assert check_status(s.plant, huge) == STATUS_OK


@pytest.mark.parametrize("driver", ["voltage", "current"])
def test_a_period_drives_the_coil_by_its_driver_steps(rig, driver):
    # the midpoint step's drive (a fast path for the voltage drive's one step a half step, loops for
    # the current driver's sub-steps) must be 2 x drive_substeps driver steps from the state's
    from pamarm.models.brake import interp_map
    from pamarm.models.driver import driver_step
    from pamarm.runtime.plant import advance
    from pamarm.sim.model import initial_state
    from pamarm.sim.setup import Setup

    s = Setup(rig.replace(brake={"driver": driver}))
    assert (s.drive_substeps == 1) == (driver == "voltage")
    state = initial_state(s.plant, *s.p_initial)
    for voltage in (0.0, 0.4 * s.map_voltage[-1], s.map_voltage[-1], 0.1 * s.map_voltage[-1]):
        new, _ = advance(s.scheme, s.plant, s.driver, s.drive_substeps, s.packed_table, state, s.ring(), 0,
                         s.delay_periods, *s.p_target, voltage, s.map_voltage, s.map_yield, 1)
        command = interp_map(voltage, s.map_voltage, s.map_yield)
        y, ds = state.yield_torque, state.driver
        for _ in range(2 * s.drive_substeps):
            y, ds = driver_step(s.driver, ds, y, command)
        # (to a rounding: driver_step compiled on its own may fuse a multiply-add the kernel does not)
        assert new.yield_torque == pytest.approx(y, rel=1e-13, abs=1e-15)
        assert tuple(new.driver) == pytest.approx(tuple(ds), rel=1e-13, abs=1e-15)
        state = new
