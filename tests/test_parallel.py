"""compare and tune on every core: one parallel map on the sweep's executors, whose results do
not depend on the number of workers or on the executor."""

import math
import os

import numpy as np
import pytest

from pamarm.study import compare as C
from pamarm.study import tune as T
from pamarm.study.parallel import map_runs


def _pid_and_square(x):
    return os.getpid(), x * x


def test_map_runs_keeps_the_order_and_uses_other_processes():
    items = list(range(40))
    for workers, executor in ((1, "processes"), (2, "processes"), (2, "threads")):
        seen = []
        out = map_runs(_pid_and_square, items, workers=workers, executor=executor,
                       progress=lambda done, total: seen.append((done, total)))
        assert [v for _, v in out] == [x * x for x in items]
        assert seen[-1] == (40, 40) and all(b == 40 for _, b in seen)
        pids = {p for p, _ in out}
        if workers == 2 and executor == "processes" and (os.cpu_count() or 1) > 1:
            assert len(pids - {os.getpid()}) >= 1  # the first item runs here, the rest in worker processes
        else:
            assert pids == {os.getpid()}


@pytest.fixture(scope="module")
def short(rig):
    return rig.replace(sim={"duration": 0.5})


def _exit_in_a_worker(parent):
    if os.getpid() != parent:  # the first item runs in this process
        os._exit(3)
    return parent


def test_a_worker_that_dies_is_one_clear_error_after_which_the_pool_is_gone():
    import gc

    from pamarm.study.sweep import SweepError, executor_pool

    with pytest.raises(SweepError, match=r"^a worker process died \(out of memory or killed\?\)$"):
        map_runs(_exit_in_a_worker, [os.getpid()] * 6, workers=2)
    with pytest.raises(SweepError, match=r"^a worker process died \(out of memory or killed\?\); run it again$"):
        with executor_pool(2, hint="run it again") as pool:
            pool.submit(os._exit, 3).result()
    assert gc.get_freeze_count() == 0  # the pool's freeze ended with it


def _gc_state(_):
    import gc

    return gc.get_freeze_count(), gc.get_stats()[2]["collections"]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the freeze is for forked workers")
def test_forked_workers_inherit_a_frozen_heap_and_the_freeze_ends_with_the_pool():
    # the pool's imports started a full collection of the whole process just before the fork, and a
    # forked worker's full collections would walk (and so copy) every object it inherited: the
    # objects are frozen for the pool's life, and only then, unless the caller froze them already
    import gc

    from pamarm.study.sweep import executor_pool

    gc.collect()
    assert gc.get_freeze_count() == 0
    junk = [[i] for i in range(50_000)]  # objects a worker inherits
    with executor_pool(2) as pool:
        assert gc.get_freeze_count() >= len(junk)
        frozen, full = zip(*pool.map(_gc_state, range(8)))
    assert min(frozen) >= len(junk)  # in the workers too
    assert gc.get_freeze_count() == 0  # and no longer here
    gc.freeze()  # the caller's own freeze is left alone
    try:
        before = gc.get_freeze_count()
        with executor_pool(2) as pool:
            list(pool.map(_gc_state, range(2)))
        assert gc.get_freeze_count() > before // 2  # still frozen (freed objects leave the count)
    finally:
        gc.unfreeze()
    del junk


def test_compare_is_the_same_on_one_core_or_two(short):
    scenarios = C.default_scenarios(short)[:3]
    a = C.compare(short, scenarios, ["skyhook", "bangbang"], workers=1)
    b = C.compare(short, scenarios, ["skyhook", "bangbang"], workers=2)
    c = C.compare(short, scenarios, ["skyhook", "bangbang"], workers=2, executor="threads")

    def rows(x):
        return [[(k, "nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()] for r in x.runs]

    assert rows(a) == rows(b) == rows(c) and len(a.runs) > 30


def test_tune_is_the_same_on_one_core_or_two(short):
    scenarios = C.default_scenarios(short)[:3]
    a = T.tune(short, scenarios, "energy", points=5, workers=1)
    b = T.tune(short, scenarios, "energy", points=5, workers=2)
    assert a.optimum == b.optimum and a.optimum_objective == b.optimum_objective
    assert np.array_equal(a.landscape, b.landscape, equal_nan=True)
    assert np.array_equal(a.scenario_optima, b.scenario_optima) and a.evaluations == b.evaluations
