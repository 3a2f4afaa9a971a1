"""The batch kernel (pamarm.sim.batch) gives every case exactly what simulate() gives it alone."""

import math

import pytest

from pamarm.metrics import METRIC_KEYS
from pamarm.sim.batch import F_TASK, N_FLOATS, N_INTS, pack, run_setups
from pamarm.sim.engine import simulate
from pamarm.sim.setup import Setup
from pamarm.sim.status import Status
from pamarm.study.sweep import run_cases

SERIES = ("theta", "tau_brake", "p_flexor")
EVERY = 7

#: cases that change what reaches the kernel in every way a sweep can: each law, the pressures and
#: the task, the drive (and its sub-steps), the scheme, the dead-time ring, the run's length, the
#: sensor noise, a muscle parameter (its own table) and a run that stops
CHANGES = [
    {},
    {"task": {"load": 4.0}},
    {"task": {"load": 12.0, "target": 1.4}},
    {"controller": {"dissipation_section": 0.3}},
    *({"controller": {"law": law}} for law in ("none", "onoff", "constant", "skyhook", "bangbang", "clipped",
                                               "gaussian", "remaining")),
    {"brake": {"driver": "current"}},
    {"brake": {"coil_time_constant": 0.04}, "pneumatics": {"valve_time_constant": 0.01}},
    {"sim": {"scheme": "euler", "dt": 0.0002}},
    {"pneumatics": {"valve_dead_time": 0.0}},
    {"pneumatics": {"valve_dead_time": 0.05}},
    {"sim": {"duration": 0.45}},
    {"sensors": {"angle_noise": 2e-4, "force_noise": 0.2, "pressure_noise": 300.0, "seed": 3}},
    {"sensors": {"angle_noise": 2e-4, "seed": 3, "velocity": "difference", "encoder_resolution": 1e-3}},
    {"muscle": {"elastic_modulus": 900000.0}},
    {"pneumatics": {"sonic_conductance": 1e-5, "dead_volume": 0.0}},  # the explicit pressure update blows up
]


@pytest.fixture(scope="module")
def rigs(rig):
    base = rig.replace(sim={"duration": 0.8})
    return [base.replace(**c) if c else base for c in CHANGES]


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_every_case_is_bit_for_bit_its_own_simulate(rigs):
    runs = run_setups([Setup(r) for r in rigs], SERIES, EVERY)
    stopped = 0
    for r, b in zip(rigs, runs):
        alone = simulate(r, throw=False)
        assert Status(b.status).name.lower() == alone.status
        assert b.rows == len(alone) and b.steps == alone.stats["steps"]
        got = b.metrics._asdict()
        assert list(got) == list(METRIC_KEYS)
        assert all(_same(got[k], alone.metrics[k]) for k in METRIC_KEYS), (r, got, alone.metrics)
        for name in SERIES:
            assert b.series[name] == alone[name][::EVERY].tolist(), name
        stopped += not alone.ok
    assert stopped == 1  # the last case stops, and its partial run is the same too
    assert sum(1 for r in rigs if r.sensors.angle_noise) == 2


def test_order_and_grouping_do_not_change_a_case(rigs):
    forward = run_setups([Setup(r) for r in rigs])
    backward = run_setups([Setup(r) for r in reversed(rigs)])[::-1]
    for f, b in zip(forward, backward):
        assert f.status == b.status and f.rows == b.rows and f.steps == b.steps
        assert all(_same(x, y) for x, y in zip(f.metrics, b.metrics))
        assert f.series == {} and b.series == {}


def test_the_packed_row_holds_the_records(rigs):
    setup = Setup(rigs[2])
    floats, ints = pack(setup)
    assert len(floats) == N_FLOATS and len(ints) == N_INTS
    assert floats[:len(setup.plant)] == list(setup.plant)
    assert tuple(floats[F_TASK:]) == setup.task
    assert ints[2] == setup.n_periods and ints[0] == setup.law_id


def test_sweep_cases_through_the_batch_equal_simulate_and_keep_failures(rig):
    base = rig.replace(sim={"duration": 0.4})
    keys = ("task.load", "brake.coil_time_constant", "controller.law")
    cases = [(6.0, 0.02, "energy"), (9.6, -1.0, "energy"), (9.6, 0.03, "skyhook"), (3.0, 0.01, "none")]
    rows = run_cases(base, keys, cases, ("theta",), 5)
    for (load, tau, law), row in zip(cases, rows):
        if tau < 0:
            assert row["status"] == "invalid" and "brake.coil_time_constant" in row["message"]
            assert row["series_theta"] is None and all(math.isnan(row[k]) for k in METRIC_KEYS)
            continue
        alone = simulate(base.replace(task={"load": load}, brake={"coil_time_constant": tau},
                                      controller={"law": law}))
        assert row["status"] == "ok" and row["steps"] == alone.stats["steps"]
        assert all(_same(row[k], alone.metrics[k]) for k in METRIC_KEYS)
        assert row["series_theta"] == alone["theta"][::5].tolist()


def test_an_empty_batch_runs_nothing():
    assert run_setups([]) == []
    with pytest.raises(ValueError, match="every"):
        run_setups([], every=0)


def test_a_batch_kernel_to_compile_is_announced_once(monkeypatch, rig):
    from pamarm.sim import batch, setup

    said = []
    monkeypatch.setattr(setup, "compile_notice", lambda: said.append(1))
    monkeypatch.setattr(batch, "is_cached", lambda fn: False)
    short = Setup(rig.replace(sim={"duration": 0.01}))
    for noticed, expected in ((True, 0), (False, 1)):  # already announced for the single-run kernel, or not
        monkeypatch.setattr(setup, "_noticed", noticed)
        monkeypatch.setattr(batch, "_cache_checked", False)
        said.clear()
        run_setups([short])
        run_setups([short])
        assert len(said) == expected
