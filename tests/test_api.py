"""The Python API (`import pamarm`): thin faces over the library, results that notebooks show,
and errors that name keyword arguments."""

import inspect
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import pamarm
from pamarm.io.config import load_rig as library_load_rig
from pamarm.sim.engine import SimulationError
from pamarm.sim.engine import simulate as library_simulate

DEG = math.pi / 180.0
ROOT = Path(__file__).resolve().parents[1]
SHORT = 0.3


def test_the_public_names_are_listed_and_import_pamarm_is_light():
    for name in ("load_rig", "simulate", "sweep", "compare", "tune", "reproduce", "identify", "SimulationResult",
                 "SweepResult", "IdentifyResult"):
        assert name in pamarm.__all__ and name in dir(pamarm) and getattr(pamarm, name) is not None
    r = subprocess.run([sys.executable, "-c", "import sys, pamarm; print('numba' in sys.modules, 'pandas' in sys.modules)"],
                       capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["False", "False"]  # the engine and pandas load when first used


def test_public_functions_are_typed_and_the_package_says_so():
    assert (Path(pamarm.__file__).parent / "py.typed").is_file()
    for fn in (pamarm.load_rig, pamarm.simulate, pamarm.sweep, pamarm.compare, pamarm.tune, pamarm.reproduce,
               pamarm.identify):
        hints = fn.__annotations__  # strings (from __future__ annotations): every one is written
        sig = inspect.signature(fn)
        assert "return" in hints, fn.__name__
        for name, p in sig.parameters.items():
            if p.kind is not inspect.Parameter.VAR_KEYWORD:
                assert name in hints, f"{fn.__name__}({name}) has no type hint"
        assert fn.__doc__ and len(fn.__doc__) > 200


def test_python_dash_m_pamarm_is_the_command_line():
    r = subprocess.run([sys.executable, "-m", "pamarm", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"pamarm {pamarm.__version__}"


def test_the_license_file_matches_pyproject():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"] == "BSD-3-Clause"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License") and "Neither the name of the copyright holder" in text
    assert "## Unreleased" in (ROOT / "CHANGELOG.md").read_text()
    assert any(d.startswith("pandas>=") for d in meta["dependencies"])


def test_load_rig_takes_si_overrides_as_a_mapping_and_task_options_in_their_units():
    rig = pamarm.load_rig(theta_alpha_deg=20, target_deg=50, load_n=5, stiffness_nm_per_deg=0.12, duration_s=2,
                          overrides={"brake.coil_time_constant": 0.005, "controller.dissipation_section_deg": 99},
                          sim={"dt": 1e-4})
    assert rig.controller.dissipation_section == pytest.approx(20 * DEG)  # the task option is applied last
    assert rig.task.target == pytest.approx(50 * DEG) and rig.task.load == 5 and rig.sim.duration == 2
    assert rig.task.stiffness == pytest.approx(0.12 / DEG) and rig.brake.coil_time_constant == 0.005
    assert rig.sim.dt == 1e-4
    nested = pamarm.load_rig(overrides={"brake": {"coil_time_constant": 0.005}})
    assert nested == library_load_rig(overrides=["brake.coil_time_constant=0.005"])
    assert pamarm.load_rig("festo_dmsp20").muscle.model == "mckibben"


def test_simulate_is_the_engine_on_the_same_rig():
    ours = pamarm.simulate(theta_alpha_deg=20, duration_s=SHORT)
    rig = library_load_rig(overrides=[f"controller.dissipation_section={20 * DEG!r}", f"sim.duration={SHORT}"])
    theirs = library_simulate(rig)
    assert np.array_equal(ours.data, theirs.data)
    np.testing.assert_equal(ours.metrics, theirs.metrics)  # equal, a NaN (no settling) included
    off = pamarm.simulate(law="none", duration_s=SHORT)
    assert off.law == "none" and off.rig.controller.law == "none"  # the rig records the law: it reruns


def test_a_result_is_a_table_a_figure_and_a_short_summary(tmp_path):
    from pamarm.io.output import write_result

    r = pamarm.simulate(duration_s=SHORT)
    df = r.to_pandas()
    write_result(r, tmp_path / "run")  # no figure_png: no response.png
    csv = (tmp_path / "run" / "timeseries.csv").read_text().splitlines()
    assert list(df.columns) == csv[0].split(",")  # the CSV's column names, with their units
    last = [float(v) for v in csv[-1].split(",")]
    np.testing.assert_allclose(df.iloc[-1].to_numpy(), last, rtol=1e-9, atol=1e-12)
    assert df["theta_deg"].iloc[-1] == pytest.approx(r["theta"][-1] / DEG)
    assert df.attrs["status"] == "ok" and df.attrs["metrics"]["overshoot_deg"] == r.metrics["overshoot_deg"]
    fig = r.plot()
    assert [a.get_title(loc="left") for a in fig.axes] == ["angle", "pressures", "muscle forces", "brake", "energies"]
    import matplotlib.pyplot as plt

    assert fig.number not in plt.get_fignums()  # detached: shown once in a notebook
    text = repr(r)
    assert len(text) < 300 and "energy law, ok" in text and "overshoot_deg" in text  # it was 5,255 characters
    html = r._repr_html_()
    assert "<table>" in html and "speed_integral_rad" in html and "ok" in html


def test_sweep_returns_the_table_and_equals_single_runs():
    s = pamarm.sweep(grid={"theta_alpha_deg": [20, 30], "controller.law": ["energy", "onoff"]}, duration_s=SHORT,
                     workers=1)
    df = s.to_pandas()
    assert list(df.columns[:3]) == ["case", "theta_alpha_deg", "controller.law"] and len(df) == 4
    assert sorted(df["theta_alpha_deg"].unique()) == pytest.approx([20, 30])
    row = df[(df["controller.law"] == "onoff") & (np.isclose(df["theta_alpha_deg"], 30))].iloc[0]
    single = pamarm.simulate(law="onoff", theta_alpha_deg=30, duration_s=SHORT)
    assert row["speed_integral_rad"] == single.metrics["speed_integral_rad"]
    assert s.path is None and "4 cases, 4 ok" in repr(s) and "<table>" in s._repr_html_()
    assert s.plot(y="difference_area_rad_s").axes[0].get_xlabel() == "theta_alpha_deg"
    mc = pamarm.sweep(sample={"load_n": (4, 8)}, n=5, seed=2, duration_s=SHORT, workers=1).to_pandas()
    assert mc["load_n"].between(4, 8).all() and len(mc) == 5


def test_a_sweep_can_keep_its_table_and_is_refused_over_another(tmp_path):
    s = pamarm.sweep(grid={"task.load": [5, 6]}, duration_s=SHORT, out=tmp_path / "s", workers=1)
    assert s.path == tmp_path / "s" / "sweep.parquet" and s.path.is_file()
    with pytest.raises(pamarm.PamarmError, match=r"overwrite=True") as exc:
        pamarm.sweep(grid={"task.load": [5, 7]}, duration_s=SHORT, out=tmp_path / "s", workers=1)
    assert "--" not in str(exc.value)
    again = pamarm.sweep(grid={"task.load": [5, 7]}, duration_s=SHORT, out=tmp_path / "s", overwrite=True, workers=1)
    assert again.to_pandas()["task.load_n"].tolist() == [5.0, 7.0]


def test_a_sweep_of_invalid_cases_only_raises_with_the_table():
    with pytest.raises(ValueError, match="every case of the sweep is invalid") as exc:
        pamarm.sweep(grid={"sim.dt": [3e-4, 7e-4]}, duration_s=SHORT, workers=1)
    assert exc.value.result.status_counts == {"invalid": 2}


def test_compare_and_tune_return_tables_and_figures():
    scenarios = [{"name": "paper", "load_n": 9.6, "target_deg": 60, "stiffness_nm_per_deg": 0.1},
                 {"name": "light", "load_n": 3.0, "target_deg": 45, "stiffness_nm_per_deg": 0.1}]
    c = pamarm.compare(laws=["skyhook"], scenarios=scenarios, sweep=False, duration_s=SHORT, workers=1)
    runs = c.to_pandas()
    assert len(runs) == len(c.raw.runs) == 2 * 3  # brake off, skyhook and the paper's law in each scenario
    assert set(runs["law"]) == {"none", "skyhook", "energy"} and "je_ratio" in runs
    assert set(c.best()["law"]) == {"skyhook", "energy", "energy (paper)"}
    assert c.plot().axes and "CompareResult(2 laws over 2 scenarios" in repr(c)
    t = pamarm.tune(scenarios=scenarios[:1], points=3, duration_s=SHORT, workers=1, param="theta_alpha_deg",
                    bounds=(10, 40))
    assert t.unit == "deg" and 10 - 1e-9 <= t.optimum <= 40 + 1e-9 and t.parameter == "controller.dissipation_section"
    land = t.to_pandas()
    assert list(land.columns[:2]) == ["dissipation_section_deg", "set_objective"] and len(land) == 3
    assert land["dissipation_section_deg"].iloc[0] == pytest.approx(10)
    assert t.plot().axes and "TuneResult(energy law" in repr(t)


def test_reproduce_writes_nothing_without_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rep = pamarm.reproduce(sensitivity=False, duration_s=SHORT)
    assert rep.out is None and rep.files == [] and list(tmp_path.iterdir()) == []
    sweep = rep.to_pandas()
    assert len(sweep) == 51 and sweep["theta_alpha_deg"].tolist() == list(range(51))
    assert rep.claims_table()["verdict"].notna().all() and 1 <= rep.selected_deg <= 50
    assert rep.plot().axes and "ReproduceResult(selected theta_alpha" in repr(rep)


BAD_CALLS = [
    (lambda: pamarm.simulate(theta_alpha_deg=float("nan")), "theta_alpha_deg"),
    (lambda: pamarm.simulate(theta_alpha_deg=0), "theta_alpha_deg"),
    (lambda: pamarm.simulate(law="skyhook", theta_alpha_deg=20), "theta_alpha_deg"),
    (lambda: pamarm.simulate(law="magic"), "law"),
    (lambda: pamarm.simulate(target_deg="sixty"), "target_deg"),
    (lambda: pamarm.simulate(overrides={"controller.dissipation_section": 30}), "controller.dissipation_section_deg"),
    (lambda: pamarm.simulate(overrides={"sim.dt": 1e-9}), "allow_large=True"),
    (lambda: pamarm.simulate(overrides={"brake.nope": 1}), "brake.nope"),
    (lambda: pamarm.simulate(rig=3), "rig"),
    (lambda: pamarm.load_rig("no/such/rig.toml"), "rig"),
    (lambda: pamarm.sweep(grid={"task.load": [1, 2]}, n=0), "n = 0"),
    (lambda: pamarm.sweep(sample={"task.load": (1, 2)}), "n, the number of sampled cases"),
    (lambda: pamarm.sweep(grid={"task.load": [1, 2]}, workers=0), "workers"),
    (lambda: pamarm.sweep(grid={"task.load": [1, 2]}, design="grid"), "design"),
    (lambda: pamarm.sweep(grid={"task.load": [1, 2]}, seed=-1), "seed"),
    (lambda: pamarm.sweep(grid={"task.load": "1:2:0"}), "grid"),
    (lambda: pamarm.sweep(grid={"brake.nope": [1]}), "grid"),
    (lambda: pamarm.sweep(), "grid={key: values}"),
    (lambda: pamarm.compare(laws=["magic"]), "laws"),
    (lambda: pamarm.compare(scenarios=[{"name": "x"}]), "scenarios[0]"),
    (lambda: pamarm.tune(law="none"), "law"),
    (lambda: pamarm.tune(param="controller.skyhook_damping"), "param"),
    (lambda: pamarm.tune(weights=(0, 0, 0)), "weights"),
    (lambda: pamarm.tune(points=2), "points"),
    (lambda: pamarm.reproduce(weights=(1,)), "weights"),
]


@pytest.mark.parametrize("call,name", BAD_CALLS, ids=[str(i) for i in range(len(BAD_CALLS))])
def test_errors_name_the_keyword_argument_not_a_command_line_flag(call, name):
    with pytest.raises(ValueError) as exc:
        call()
    message = str(exc.value)
    assert name in message, message
    assert "--" not in message, f"a command-line flag in a library error: {message}"
    assert "\n" not in message


def test_a_failed_run_raises_unless_told_not_to():
    with pytest.raises(SimulationError) as exc:
        pamarm.simulate(duration_s=SHORT, overrides={"pneumatics.sonic_conductance": 1e-5, "sim.dt": 1e-3})
    assert exc.value.result.status != "ok"
    r = pamarm.simulate(duration_s=SHORT, overrides={"pneumatics.sonic_conductance": 1e-5, "sim.dt": 1e-3}, throw=False)
    assert not r.ok and r.status in repr(r)
