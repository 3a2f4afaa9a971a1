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


def _interrupted_before_init(original):
    """A worker initializer to which a Ctrl-C comes between the fork and its own set-up."""

    def init(*args):
        import signal

        os.kill(os.getpid(), signal.SIGINT)  # as a terminal's Ctrl-C reaches the whole process group
        original(*args)

    return init


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the workers are forked")
def test_a_ctrl_c_that_reaches_a_worker_before_it_ignores_ctrl_c_leaves_it_alive(monkeypatch, ctrl_c_raises):
    # a worker's first instructions after the fork had the sweep process's Ctrl-C handler: a Ctrl-C
    # just then raised KeyboardInterrupt in the worker (a traceback, a broken pool and a SweepError
    # instead of the sweep's clean stop). The workers are forked with the stops deferred, so they
    # start with a handler that only records them, until they ignore Ctrl-C
    from pamarm.study import sweep as W

    monkeypatch.setattr(W, "_worker_init", _interrupted_before_init(W._worker_init))
    with W.executor_pool(2) as pool:
        pids = set(pool.map(_pid_after, [0.05] * 8))
    assert len(pids) == 2


def test_a_ctrl_c_during_the_pools_fork_leaves_no_worker_behind(signal_after_fork, ctrl_c_raises):
    # a Ctrl-C that came while the pool forked was raised in the fork's own callbacks, which print
    # "Exception ignored" and go on (the sweep ran to its end); or, handed by the system to another
    # thread (a process has some: pyarrow's, a pool's), in the main thread between the forks, and
    # the pool did not know the worker it had just forked, which waited for work for ever (and
    # the process for it at its exit). Deferred over the fork, it is raised as the pool starts,
    # and the whole pool is shut down
    import multiprocessing
    import signal
    import threading

    from pamarm.study.sweep import executor_pool

    done = threading.Event()
    other = threading.Thread(target=done.wait, daemon=True)  # a thread the signal may be handed to
    other.start()
    signal_after_fork(signal.SIGINT)
    ran = False
    try:
        with pytest.raises(KeyboardInterrupt):
            with executor_pool(2) as pool:
                pool.submit(int).result()  # (the old pool forked at its first task)
                ran = True
    finally:
        done.set()
    assert not ran and not multiprocessing.active_children()


def test_a_deferred_stop_is_raised_where_it_is_checked_and_at_the_blocks_end(ctrl_c_raises):
    import signal

    from pamarm._interrupt import StopsDeferred

    before = signal.getsignal(signal.SIGINT)
    with StopsDeferred() as stops:
        os.kill(os.getpid(), signal.SIGINT)
        reached = True  # no KeyboardInterrupt in the middle of the block
        assert stops.signum == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            stops.check()
        assert signal.getsignal(signal.SIGINT) is before  # put back once taken
    with pytest.raises(KeyboardInterrupt):
        with StopsDeferred():
            os.kill(os.getpid(), signal.SIGINT)
            reached_end = True
    assert reached and reached_end and signal.getsignal(signal.SIGINT) is before
    with StopsDeferred() as stops:  # nothing came: nothing is raised
        stops.check()
    # a signal with the system's own action is left alone
    if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) is signal.SIG_DFL:
        with StopsDeferred():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL


def _ctrl_c_to_the_parent(item):
    import signal
    import time

    parent, once = item
    if os.getpid() != parent:  # in a worker (map_runs runs the first item in this process)
        try:
            os.close(os.open(once, os.O_CREAT | os.O_EXCL))  # one Ctrl-C, from the first worker item
            os.kill(parent, signal.SIGINT)
        except FileExistsError:
            pass
        time.sleep(0.5)
    return parent


def test_a_ctrl_c_while_map_runs_waits_stops_it_with_its_pool(tmp_path, ctrl_c_raises):
    # the Ctrl-C is recorded while the process is in the pool's calls, and raised between them
    import multiprocessing
    import time

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt) as info:
        map_runs(_ctrl_c_to_the_parent, [(os.getpid(), str(tmp_path / "once"))] * 40, workers=2)
    assert time.monotonic() - t0 < 30  # not the 40 x 0.5 s of all the items on two workers
    assert "_take" in [entry.name for entry in info.traceback]  # raised by the deferral, not where it came
    assert not multiprocessing.active_children()


def _fail_at_the_first_chunk(done, total, resumed=0):
    if done:
        raise RuntimeError("the caller failed")


def test_a_sweep_whose_caller_fails_leaves_the_signal_handlers_as_they_were(rig, tmp_path):
    # the deferral spanned the results' generator: a caller that failed while holding a result left
    # the generator, and with it the recording handler, alive as long as the error's traceback
    # was (in a notebook, for ever): every later Ctrl-C was recorded and lost; and so did the pool,
    # with its workers and its frozen heap
    import gc
    import multiprocessing
    import signal

    from pamarm.study import sweep as W

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    spec = W.build_spec(rig.replace(sim={"duration": 0.05}), [W.parse_param("task.load=1,2,3,4,5,6")], chunk_size=1)
    with pytest.raises(RuntimeError, match="the caller failed") as info:
        W.run_sweep(spec, tmp_path / "s.parquet", workers=2, progress=_fail_at_the_first_chunk)
    assert info.traceback  # the failed call's frames, and what they hold, are alive here
    assert {s: signal.getsignal(s) for s in before} == before
    assert not multiprocessing.active_children() and gc.get_freeze_count() == 0  # and the pool is gone


def _pid_after(seconds):
    import signal
    import time

    time.sleep(seconds)
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    return os.getpid()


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
