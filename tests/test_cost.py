"""pamarm.cost: the steps and memory of a run, computed before it starts, match what the run does;
every combination of step, period and horizon is refused in one line or stays within the limits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pamarm import cost as C
from pamarm.cli import main
from pamarm.io.config import load_rig
from pamarm.params import MAX_STEPS_PER_SAMPLE, ParameterError
from pamarm.sim.engine import Setup, simulate
from pamarm.sim import signals as S
from pamarm.study import sweep as W


@pytest.mark.parametrize("overrides", [
    [],
    ["sim.dt=1e-4", "sim.duration=0.3"],
    ["sim.dt=0.001", "sim.duration=0.25"],
    ["controller.sample_period=0.002", "sim.dt=5e-4", "sim.duration=0.5"],
    ["sensors.angle_noise=0.001", "sim.duration=0.2"],
])
def test_the_counted_steps_and_samples_are_those_of_the_run(overrides):
    rig = load_rig(overrides=overrides)
    cost = C.run_cost(rig)
    result = simulate(rig)
    assert cost.steps == result.stats["steps"]
    assert cost.samples == len(result) == result.data.shape[0]
    assert result.data.nbytes * C.WORKING_FACTOR <= cost.memory_bytes  # the recorded signals, with headroom
    from pamarm.io.output import timeseries_csv

    assert len(timeseries_csv(result.data).encode()) <= cost.csv_bytes


def test_the_reference_solver_counts_by_control_samples():
    rig = load_rig(overrides=["sim.integrator=reference", "sim.duration=2"])
    assert C.run_cost(rig).steps == 2000 * C.REFERENCE_STEPS_PER_SAMPLE


def test_above_the_limits_a_run_is_refused_unless_confirmed(monkeypatch):
    rig = load_rig(overrides=["sim.dt=1e-9"])  # 6 s: 6e9 steps
    with pytest.raises(C.CostError, match=r"6e\+09 integration steps, more than the limit of 1e\+09.*--allow-large"):
        C.check_rig(rig)
    assert C.check_rig(rig, allow_large=True).steps == 6_000_000_000
    monkeypatch.setattr(C, "physical_memory", lambda: 64 * 2**30)
    long = load_rig(overrides=["sim.duration=3600", "controller.sample_period=1e-4", "sim.dt=1e-4"])
    with pytest.raises(C.CostError, match=r"GiB of memory for 36,000,001 recorded samples, more than the limit of 4 GiB"):
        C.check_rig(long)
    C.check_rig(long, allow_large=True)
    monkeypatch.setattr(C, "physical_memory", lambda: 8 * 2**30)
    with pytest.raises(C.CostError, match=r"more than this machine's 8 GiB"):  # never, even when confirmed
        C.check_rig(long, allow_large=True)
    hour = load_rig(overrides=["sim.duration=3600"])  # 1.7 GB: fits once, not three times
    C.check_rig(hour)
    with pytest.raises(C.CostError, match="3 runs at once"):  # a sweep's workers each hold a run
        C.check_rig(hour, at_once=3)


def test_the_memory_limit_follows_a_small_machine(monkeypatch):
    monkeypatch.setattr(C, "physical_memory", lambda: 2 * 2**30)
    assert C.memory_limit() == 2**30
    monkeypatch.setattr(C, "physical_memory", lambda: None)
    assert C.memory_limit() == C.MAX_MEMORY_BYTES


_log = lambda lo, hi: st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)  # noqa: E731


def test_no_accepted_combination_is_beyond_the_limits_or_the_kernels_integers(rig):
    """Steps, period and horizon drawn over their whole ranges: the rig refuses the combination, the
    cost check refuses it in one line, or it is within the limits and its counts are the kernel's."""
    accepted = []

    @settings(max_examples=300, derandomize=True)
    @given(dt=st.one_of(_log(5e-324, 1e-2), st.sampled_from([5e-324, 1e-300, 1e-25, 1e-15, 1e-9])),
           periods=st.integers(1, 10**7), per_sample=st.integers(1, 10**7),
           period=st.sampled_from([1e-5, 2e-5, 1e-4, 5e-4, 1e-3, 0.01, 0.1]), reference=st.booleans(),
           exact=st.booleans())
    def check(dt, periods, per_sample, period, reference, exact):
        changes = {"sim": {"dt": dt, "duration": min(periods * period, 3600.0),
                           "integrator": "reference" if reference else "fixed"},
                   "controller": {"sample_period": period}}
        if exact:  # a step that divides the period (up to 1e7 steps a sample, beyond the allowed 1e6)
            changes["sim"]["dt"] = period / per_sample
        try:
            r = rig.replace(**changes)
        except ParameterError as exc:
            assert "\n" not in str(exc) and len(str(exc)) < 400
            return
        assert r.sim.dt * MAX_STEPS_PER_SAMPLE >= r.controller.sample_period * (1 - 1e-12)
        accepted.append(r)
        try:
            cost = C.check_rig(r)
        except C.CostError as exc:
            assert "\n" not in str(exc) and ("--allow-large" in str(exc) or "this machine" in str(exc))
            return
        assert cost.steps <= C.MAX_STEPS and cost.memory_bytes <= C.memory_limit()
        if not reference:
            setup = Setup(r)
            assert setup.n_periods * setup.steps_per_period == cost.steps < np.iinfo(np.int64).max
            assert setup.n_periods + 1 == cost.samples

    check()
    assert len(accepted) >= 50  # the property held on valid rigs, not only on refusals


def test_a_sweep_is_checked_over_its_costliest_case_before_it_starts(rig, tmp_path, monkeypatch):
    monkeypatch.setattr(C, "physical_memory", lambda: 64 * 2**30)
    spec = W.build_spec(rig.replace(sim={"duration": 6.0}), [W.parse_param("sim.dt=2e-4,1e-9,1e-300")])
    with pytest.raises(C.CostError, match=r"case 1 of the sweep \(sim.dt = 1e-09\)"):
        W.check_sweep_cost(spec)
    W.check_sweep_cost(spec, allow_large=True)  # 1e-300 is not counted: that case is recorded as invalid
    long = W.build_spec(rig.replace(sim={"duration": 3600.0}), [W.parse_param("task.load=1,2,3")])
    C.check_cost(C.run_cost(long.rig))  # one at a time it fits ...
    with pytest.raises(C.CostError, match="each case of the sweep .* 3 runs at once"):
        W.check_sweep_cost(long, at_once=3)  # ... three workers do not
    out = tmp_path / "x.parquet"
    assert main(["sweep", "--duration", "6", "--param", "sim.dt=2e-4,1e-9", "--out", str(out), "--quiet"]) == 2
    assert not out.exists() and not W.parts_dir(out).exists()


def test_series_kept_by_a_sweep_count_towards_its_memory(rig):
    base = W.build_spec(rig, [W.parse_param("task.load=1,2")])
    kept = W.build_spec(rig, [W.parse_param("task.load=1,2")], series=S.NAMES[:10], series_every=1, chunk_size=100)
    assert W.check_sweep_cost(kept).memory_bytes > W.check_sweep_cost(base).memory_bytes
