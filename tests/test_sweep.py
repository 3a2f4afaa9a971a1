"""pamarm sweep: designs, failed cases, identical tables whatever the workers, resume after SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from pamarm.cli import main
from pamarm.io.config import load_rig
from pamarm.metrics import METRIC_KEYS
from pamarm.params import ParameterError
from pamarm.study import sweep as W
from pamarm.sim.engine import simulate

SHORT = ["--duration", "0.3"]


def _table(path):
    """The table of a sweep's --out folder."""
    return pq.read_table(path / "sweep.parquet" if path.is_dir() else path)


def _nan_safe(v):
    if isinstance(v, float) and np.isnan(v):
        return "nan"
    if isinstance(v, list):
        return [_nan_safe(x) for x in v]
    return v


def same_table(a, b) -> bool:
    """Same schema and the very same values (bit for bit; NaN equals NaN)."""
    rows = lambda t: [{k: _nan_safe(v) for k, v in r.items()} for r in t.to_pylist()]  # noqa: E731
    return a.schema.equals(b.schema) and rows(a) == rows(b)


def test_grid_parsing_includes_stop_and_coerces_types():
    a = W.parse_param("brake.coil_time_constant=0.005:0.02:0.005")
    assert a.values == pytest.approx((0.005, 0.01, 0.015, 0.02))
    assert W.parse_param("muscle.table_points=500,1000").values == (500, 1000)
    assert W.parse_param("controller.law=none,energy").values == ("none", "energy")
    for bad in ("brake.nope=1,2", "brake.coil_time_constant=0.1:0.0:0.01", "controller.law=fast",
                "brake.coil_time_constant=1:2", "nosection=1"):
        with pytest.raises(ParameterError):
            W.parse_param(bad)
    with pytest.raises(ParameterError, match="cannot be sampled"):
        W.parse_sample("controller.law=0:1")
    with pytest.raises(ParameterError, match="below"):
        W.parse_sample("task.load=5:5")


@pytest.mark.parametrize("design", ["lhs", "sobol"])
def test_random_designs_fill_the_box_and_are_seeded(design):
    ranges = [W.parse_sample("task.load=4:12"), W.parse_sample("brake.coil_time_constant=0.01:0.03")]
    pts = np.array(W.sample_points(ranges, 64, 7, design))
    assert pts.shape == (64, 2)
    assert np.all((pts[:, 0] >= 4) & (pts[:, 0] <= 12)) and np.all((pts[:, 1] >= 0.01) & (pts[:, 1] <= 0.03))
    if design == "lhs":  # one point in each of the 64 strata of every axis
        assert sorted(np.floor((pts[:, 0] - 4) / 8 * 64).astype(int)) == list(range(64))
    assert np.array_equal(pts, np.array(W.sample_points(ranges, 64, 7, design)))
    assert not np.array_equal(pts, np.array(W.sample_points(ranges, 64, 8, design)))


def test_sampled_values_are_the_design_scaled_with_integer_keys_rounded():
    from pamarm.study.designs import latin_hypercube

    load, seed = W.parse_sample("task.load=4:12"), W.parse_sample("sensors.seed=0:1000")
    pts = W.sample_points([load, seed], 50, 3, "lhs")
    u = latin_hypercube(50, 2, np.random.default_rng(3))
    assert all(type(p[0]) is float and type(p[1]) is int for p in pts)
    assert [p[0] for p in pts] == [load.lo + float(x) * (load.hi - load.lo) for x in u[:, 0]]
    assert [p[1] for p in pts] == [int(round(seed.lo + float(x) * (seed.hi - seed.lo))) for x in u[:, 1]]


def test_rows_equal_single_simulations_and_failures_are_recorded(tmp_path, capsys):
    out = tmp_path / "s"
    code = main(["sweep", *SHORT, "--param", "task.load=6,9.6", "--param", "brake.coil_time_constant=0.01,-1",
                 "--param", "pneumatics.sonic_conductance=4e-9,1e-5",
                 "--set", "sim.dt=0.001", "--theta-alpha", "20", "--controller", "energy", "--out", str(out), "--workers", "1", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    t = _table(out).to_pylist()
    assert [r["case"] for r in t] == list(range(8)) and report["cases"] == 8
    rig = load_rig(overrides=["sim.duration=0.3", f"controller.dissipation_section={20.0 * np.pi / 180.0!r}"])
    for r in t:
        if r["brake.coil_time_constant_s"] < 0:
            assert r["status"] == "invalid" and "brake.coil_time_constant" in r["message"]
            assert all(np.isnan(r[k]) for k in METRIC_KEYS)
            continue
        if r["pneumatics.sonic_conductance_m3_per_s_pa"] == 1e-5:  # the explicit pressure update is unstable here
            assert r["status"] != "ok" and "stopped" in r["message"], r
            continue
        ref = simulate(rig.replace(task={"load": r["task.load_n"]}, brake={"coil_time_constant": r["brake.coil_time_constant_s"]},
                                   sim={"dt": 0.001}))
        assert r["status"] == "ok" and r["message"] == ""
        for k in METRIC_KEYS:
            assert r[k] == ref.metrics[k] or (np.isnan(r[k]) and np.isnan(ref.metrics[k])), k
    assert report["ok"] == 2 and report["failed"] == 6


def test_identical_tables_whatever_workers_or_executor(tmp_path):
    args = ["sweep", *SHORT, "--sample", "task.load=4:12", "--sample", "pneumatics.valve_time_constant=0.01:0.04",
            "--n", "12", "--seed", "3", "--chunk-size", "2", "--series", "theta", "--series-every", "50", "--quiet"]
    tables = []
    for extra in (["--workers", "1"], ["--workers", "2"], ["--workers", "2", "--executor", "threads"]):
        out = tmp_path / f"{'_'.join(extra)}"
        assert main([*args, "--out", str(out), *extra]) == 0
        tables.append(_table(out))
    assert tables[0].num_rows == 12
    assert all(same_table(t, tables[0]) for t in tables[1:])
    series = tables[0].column("series_theta_rad").to_pylist()
    assert len(series[0]) == 7  # 301 control samples, every 50th
    assert not (tmp_path / "--workers_1" / "sweep.parquet.parts").exists()  # parts removed once assembled


@pytest.mark.parametrize("kind, values", [
    ("float64", [1.5, float("nan"), None, -0.0, 1e308, float("inf")]),
    ("int64", [0, -3, None, 2**62]),
    ("string", ["ok", "", None, "stopped at t = 1.0000 s: θ beyond the stop", "ünïcode"]),
    ("list", [[0.1, 0.2], [], None, [float("nan")], [1.0] * 5]),
    ("float64", []),
    ("string", [None, None]),
])
def test_arrow_arrays_from_buffers_equal_pyarrows_own(kind, values):
    import pyarrow as pa

    arrow_type = pa.list_(pa.float64()) if kind == "list" else getattr(pa, kind)()
    ours, theirs = W.arrow_array(values, arrow_type), pa.array(values, type=arrow_type)
    ours.validate(full=True)
    assert ours.type == theirs.type and ours.null_count == theirs.null_count
    assert _nan_safe(ours.to_pylist()) == _nan_safe(theirs.to_pylist())  # NaN equal to NaN, -0.0 to -0.0
    assert [str(v) for v in ours.to_pylist()] == [str(v) for v in theirs.to_pylist()]


def test_a_sweep_process_does_not_import_pandas(tmp_path):
    # pyarrow.array imports pandas on its first call (0.2-0.4 s of every sweep process); the chunk
    # tables are built from buffers instead
    code = ("import sys; from pamarm.cli import main; "
            f"code = main(['sweep', '--duration', '0.1', '--n', '3', '--sample', 'task.load=4:12', '--workers', '1', "
            f"'--quiet', '--out', {str(tmp_path / 's')!r}]); print(code, 'pandas' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-2:] == ["0", "False"]
    assert _table(tmp_path / "s").num_rows == 3


def test_the_report_has_the_rate_once_every_worker_is_busy(tmp_path, capsys):
    # the steady rate counts the chunks after each worker's first: 6 chunks on 2 workers leave 4 of them;
    # 2 chunks on 2 workers leave none to time, and the rate is 0
    base = ["sweep", *SHORT, "--sample", "task.load=4:12", "--n", "12", "--seed", "1", "--workers", "2", "--quiet",
            "--json"]
    rates = {}
    for size in (2, 6):
        capsys.readouterr()
        assert main([*base, "--chunk-size", str(size), "--out", str(tmp_path / f"c{size}")]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["chunks"] == 12 // size and report["computed_cases"] == 12
        rates[size] = report["steady_runs_per_s"]
    assert 0.0 < rates[2] < 1e6 and rates[6] == 0.0


def test_the_report_says_how_busy_the_workers_were(tmp_path, capsys, monkeypatch):
    # one worker (the sweep process itself) whose every chunk takes at least 50 ms more: the busy
    # time counts each chunk's, and the share of the sweep's time is at most 1
    slow = W.run_cases

    def run_cases(*args, **kwargs):
        time.sleep(0.05)
        return slow(*args, **kwargs)

    monkeypatch.setattr(W, "run_cases", run_cases)
    base = ["sweep", *SHORT, "--sample", "task.load=4:12", "--n", "8", "--chunk-size", "2", "--workers", "1",
            "--quiet", "--json", "--out", str(tmp_path / "s")]
    assert main(base) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["chunks"] == 4 and report["busy_s"] >= 4 * 0.05
    assert report["busy_s"] <= report["seconds"] and 0.0 < report["utilization"] <= 1.0
    assert report["utilization"] == pytest.approx(report["busy_s"] / report["seconds"], rel=1e-9)
    assert main(base) == 0  # finished before: nothing ran
    again = json.loads(capsys.readouterr().out)
    assert again["busy_s"] == 0.0 and again["utilization"] == 0.0
    assert main([a for a in base if a != "--json"] + ["--overwrite"]) == 0
    human = capsys.readouterr().out
    assert "1 worker process, busy " in human  # the human report says it too


def test_default_chunks_are_long_enough_to_pay_for_their_part_file(rig):
    # a chunk's fixed cost (its call, its part file) is a few ms: the default chunk holds at least
    # MIN_CHUNK_STEPS steps of the design (the paper case: 6,000 steps a case) unless that is more
    # than 100 cases or than the whole design; about 100 chunks for a large design
    steps = round(rig.sim.duration / rig.controller.sample_period) * round(rig.controller.sample_period / rig.sim.dt)
    least = -(-W.MIN_CHUNK_STEPS // steps)
    assert 1 < least < 100
    load = [W.parse_sample("task.load=4:12")]
    for n, expected in ((1000, least), (10_000, 100), (least - 1, least - 1), (3, 3)):
        spec = W.build_spec(rig, samples=load, n=n)
        assert spec.chunk_size == expected, n
        assert spec.chunk_size * steps >= W.MIN_CHUNK_STEPS or spec.chunk_size == n
    # the mean steps of the design: half its cases run ten times longer
    longer = W.build_spec(rig, [W.parse_param("sim.duration=6,60")], load, n=200)
    assert longer.n_cases == 400 and longer.chunk_size == -(-W.MIN_CHUNK_STEPS // (5.5 * steps)) > 4
    # cases of the reference integrator are costly: 1 % of the design a chunk
    reference = W.build_spec(rig.replace(sim={"integrator": "reference"}), samples=load, n=1000)
    assert reference.chunk_size == 10
    assert W.build_spec(rig, samples=load, n=1000, chunk_size=7).chunk_size == 7  # as asked


def test_progress_with_rate_and_eta_on_stderr(tmp_path, capsys):
    assert main(["sweep", *SHORT, "--param", "task.load=5:8:1", "--out", str(tmp_path / "p"),
                 "--workers", "1", "--chunk-size", "1"]) == 0
    err = capsys.readouterr().err
    assert "4/4" in err and "run/s" in err and "<00:00" in err  # tqdm: count, rate and remaining time


def test_user_errors_exit_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "e"
    for argv in (["--param", "brake.nope=1"], ["--sample", "task.load=1:2"], [],
                 ["--param", "task.load=1,2", "--scheduler", "tcp://127.0.0.1:9"]):
        assert main(["sweep", *SHORT, *argv, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pamarm: error:"), err
    assert not (out / "sweep.parquet").exists() and not (out / "sweep.parquet.parts").exists()


def test_rerun_is_a_no_op_and_other_arguments_are_refused(tmp_path, capsys):
    out = tmp_path / "r"
    base = ["sweep", *SHORT, "--param", "task.load=6,7", "--out", str(out), "--workers", "1", "--quiet", "--json"]
    assert main(base) == 0
    first = _table(out)
    capsys.readouterr()
    assert main(base) == 0
    assert json.loads(capsys.readouterr().out)["computed_cases"] == 0
    assert same_table(_table(out), first)
    assert main([*base[:4], "task.load=6,8", *base[5:]]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*base[:4], "task.load=6,8", *base[5:], "--overwrite"]) == 0
    assert _table(out).column("task.load_n").to_pylist() == [6.0, 8.0]


def test_resume_after_sigkill_gives_the_uninterrupted_table(tmp_path):
    args = [sys.executable, "-m", "pamarm.cli", "sweep", "--duration", "1.0", "--sample", "task.load=4:12",
            "--sample", "brake.coil_time_constant=0.005:0.04", "--n", "400", "--seed", "11", "--chunk-size", "2",
            "--workers", "2", "--quiet", "--json"]
    out = tmp_path / "killed"
    parts = W.parts_dir(out / "sweep.parquet")
    proc = subprocess.Popen([*args, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(parts.glob("chunk-*.parquet"))) < 4:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the orphaned workers of the killed sweep
        except ProcessLookupError:
            pass
    done_before = len(list(parts.glob("chunk-*.parquet")))
    assert proc.returncode == -signal.SIGKILL and not (out / "sweep.parquet").exists() and 4 <= done_before < 200
    resumed = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    report = json.loads(resumed.stdout)
    assert report["resumed_cases"] >= 2 * done_before and report["computed_cases"] == 400 - report["resumed_cases"]
    clean = tmp_path / "clean"
    subprocess.run([*args[:-4], "--workers", "1", "--quiet", "--out", str(clean)], check=True, capture_output=True,
                   timeout=300)
    a, b = _table(out), _table(clean)
    assert a.num_rows == 400 and same_table(a, b)
    assert a.schema.metadata == b.schema.metadata
    assert not parts.exists()


def test_case_rig_equals_rig_replace_and_validates(rig):
    changes = {"brake": {"coil_time_constant": 0.03}, "task": {"load": 7.5, "target": 0.9}}
    assert W.case_rig(rig, changes) == rig.replace(**changes)
    assert W.case_rig(rig, changes) != rig
    with pytest.raises(ParameterError, match="brake.coil_time_constant"):
        W.case_rig(rig, {"brake": {"coil_time_constant": -1.0}})
    with pytest.raises(ParameterError, match="dissipation_section"):  # a cross-section check of the rig
        W.case_rig(rig, {"task": {"target": 0.3}})


def test_ctrl_c_stops_cleanly_and_keeps_the_finished_chunks(tmp_path):
    out = tmp_path / "i"
    parts = W.parts_dir(out / "sweep.parquet")
    proc = subprocess.Popen([sys.executable, "-m", "pamarm.cli", "sweep", "--duration", "1.0", "--sample",
                             "task.load=4:12", "--n", "2000", "--chunk-size", "2", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(parts.glob("chunk-*.parquet"))) < 2:
            assert proc.poll() is None
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1].endswith("run the same command again to resume"), err[-2000:]
    assert "Traceback" not in err and "Exception ignored" not in err, err[-2000:]
    assert not (out / "sweep.parquet").exists()
    assert len(list(parts.glob("chunk-*.parquet"))) >= 2


def test_the_rigs_integrator_runs_every_case(tmp_path, capsys):
    """sim.integrator = reference is honoured per case (and its refusal of the current driver is a
    recorded invalid case), not silently replaced by the fixed-step kernel."""
    out = tmp_path / "r"
    code = main(["sweep", "--duration", "0.05", "--set", "sim.integrator=reference", "--set", "sim.reference_rtol=1e-6",
                 "--param", "brake.driver=voltage,current", "--out", str(out), "--workers", "1", "--json"])
    assert code == 0
    rows = _table(out).to_pylist()
    assert rows[1]["status"] == "invalid" and "not modelled by the reference solver" in rows[1]["message"]
    ref = simulate(load_rig(overrides=["sim.duration=0.05", "sim.integrator=reference", "sim.reference_rtol=1e-6"]))
    fixed = simulate(load_rig(overrides=["sim.duration=0.05"]))
    assert rows[0]["status"] == "ok"
    assert rows[0]["difference_area_rad_s"] == ref.metrics["difference_area_rad_s"]
    assert rows[0]["difference_area_rad_s"] != fixed.metrics["difference_area_rad_s"]


@pytest.mark.parametrize("changes", [
    {"task": {"load": 7.0}, "brake": {"coil_time_constant": 0.03}},
    {"controller": {"law": "skyhook", "skyhook_damping": 2.0}, "muscle": {"n_segments": 4}},
    {"task": {"load": -1.0}},  # out of range
    {"controller": {"dissipation_section": 2.0}},  # the rig's cross-check: beyond the span
    {"controller": {"law": "magic"}},  # not a choice
    {"muscle": {"eps_min": 0.04, "eps_max": 0.1}, "arm": {"angle_min": 0.5}},  # section and rig cross-checks
])
def test_a_case_rig_is_the_replaced_rig_or_the_same_error(rig, changes):
    from pamarm.params import ParameterError
    from pamarm.study.sweep import case_rig

    try:
        expected = rig.replace(**changes)
    except ParameterError as exc:
        with pytest.raises(ParameterError) as got:
            case_rig(rig, changes)
        assert str(got.value) == str(exc)
        return
    got = case_rig(rig, changes)
    assert got == expected and got.to_dict() == expected.to_dict()
    assert type(got.muscle.n_segments) is type(expected.muscle.n_segments)
