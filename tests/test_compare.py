"""pamarm compare: scenario sets, brake-off normalisation, aggregation, Pareto front, CLI."""

import json
import math

import pytest

from pamarm.study import compare as C
from pamarm.study import scenarios as SC
from pamarm.cli import main
from pamarm.params import ParameterError
from pamarm.sim.engine import simulate

DEG = math.pi / 180

SCENARIOS = """
[[scenario]]
name = "paper"
load_n = 9.6
target_deg = 60
stiffness_nm_per_deg = 0.1

[[scenario]]
name = "light"
load_n = 0.0
target_deg = 60
stiffness_nm_per_deg = 0.2
"""


@pytest.fixture(scope="module")
def small(rig):
    scenarios = [C.Scenario("paper", 9.6, 60 * DEG, 0.1 / DEG), C.Scenario("light", 0.0, 60 * DEG, 0.2 / DEG),
                 C.Scenario("slack", 15.0, 90 * DEG, 0.05 / DEG)]
    return C.compare(rig, scenarios, ["skyhook"], sweep=False)


def test_default_scenario_set_is_the_paper_case_plus_the_documented_grid(rig):
    s = C.default_scenarios(rig)
    assert len(s) == 1 + len(SC.GRID_LOADS_N) * len(SC.GRID_TARGETS_DEG) * len(SC.GRID_STIFFNESS_NM_PER_DEG)
    assert s[0].name == "paper" and s[0].load == rig.task.load and s[0].target == rig.task.target
    loads = {x.load for x in s[1:]}
    assert min(loads) == 0.0 and max(loads) == 15.0
    assert {round(x.target / DEG) for x in s[1:]} == {30, 60, 90}
    assert {round(x.stiffness * DEG, 3) for x in s[1:]} == {0.05, 0.1, 0.2}


def test_runs_are_normalised_by_the_brake_off_run_of_the_same_scenario(rig, small):
    assert "slack" in small.skipped  # the pressure controller cannot realise it
    off = simulate(rig, law="none").metrics
    paper = simulate(rig).metrics
    rows = {(r["scenario"], r["law"]): r for r in small.runs}
    assert rows[("paper", "none")]["jv_ratio"] == pytest.approx(1.0)
    assert rows[("paper", "none")]["je_ratio"] == pytest.approx(1.0)
    e = rows[("paper", "energy")]
    assert e["speed_integral_rad"] == pytest.approx(paper["speed_integral_rad"], rel=1e-12)
    assert e["jv_ratio"] == pytest.approx(paper["speed_integral_rad"] / off["speed_integral_rad"], rel=1e-12)
    assert e["je_ratio"] == pytest.approx(paper["difference_area_rad_s"] / off["difference_area_rad_s"], rel=1e-12)
    assert e["settling_ratio"] == pytest.approx(paper["settling_time_s"] / off["settling_time_s"], rel=1e-12)
    summary = {s["law"]: s for s in small.summary}
    light = rows[("light", "skyhook")]
    assert summary["skyhook"]["jv_ratio"] == pytest.approx((rows[("paper", "skyhook")]["jv_ratio"] + light["jv_ratio"]) / 2)
    assert small.reference["law"] == "energy"
    assert summary["energy"]["beats_paper_both"] == 0  # a law never strictly beats itself


def test_pareto_front_marks_only_non_dominated_points():
    pts = [(1.0, 1.0), (0.8, 1.2), (0.9, 0.9), (1.1, 0.95), (0.7, 2.0)]
    summary = [{"jv_ratio": a, "je_ratio": b, "failed": 0} for a, b in pts]
    C._pareto(summary)
    assert [s["pareto"] for s in summary] == [False, True, True, False, True]


def test_scenario_file_errors_name_the_problem(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENARIOS)
    assert [s.name for s in SC.load_scenarios(p)] == ["paper", "light"]
    p.write_text(SCENARIOS.replace("load_n = 0.0", "load_n = 0.0\nmass = 1"))
    with pytest.raises(ParameterError, match="unknown key 'mass'"):
        SC.load_scenarios(p)
    p.write_text(SCENARIOS.replace('target_deg = 60\nstiffness_nm_per_deg = 0.2', 'target_deg = "x"\nstiffness_nm_per_deg = 0.2'))
    with pytest.raises(ParameterError, match="target_deg = 'x' must be a finite number"):
        SC.load_scenarios(p)
    with pytest.raises(ParameterError, match="no such file"):
        SC.load_scenarios(tmp_path / "missing.toml")


def test_cli_compare_writes_tables_and_figures(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(SCENARIOS)
    out = tmp_path / "cmp"
    code = main(["compare", "--scenarios", str(p), "--controller", "skyhook,bangbang", "--no-sweep", "--out", str(out)])
    assert code == 0
    for name in ("runs.csv", "summary.csv", "comparison.md", "comparison.json", "pareto.png", "responses.png", "driver.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "comparison.json").read_text())
    assert {s["law"] for s in doc["summary"]} == {"none", "energy", "skyhook", "bangbang"}
    assert doc["driver"]["voltage"]["rise_63_s"] > doc["driver"]["current"]["rise_63_s"]
    lines = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 4
    assert "| energy |" in (out / "comparison.md").read_text()
    printed = capsys.readouterr()
    assert "Pareto" in printed.out and "run/s" in printed.err


def test_cli_compare_user_errors_are_one_line(tmp_path, capsys):
    assert main(["compare", "--controller", "magic"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown brake law 'magic'" in err[0]
    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]]\nname = 'x'\n")
    assert main(["compare", "--scenarios", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing key 'load_n'" in err[0]
    assert not (tmp_path / "o" / "runs.csv").exists()


def test_cli_compare_writes_parquet(tmp_path):
    import pyarrow.parquet as pq
    p = tmp_path / "s.toml"
    p.write_text(SCENARIOS)
    out = tmp_path / "cmp"
    assert main(["compare", "--scenarios", str(p), "--controller", "skyhook", "--no-sweep", "--no-plot", "--out", str(out)]) == 0
    table = pq.read_table(out / "runs.parquet")
    assert table.num_rows == 2 * 3
    assert set(table.column("law").to_pylist()) == {"none", "energy", "skyhook"}


def test_a_scenario_outside_the_rigs_range_is_skipped_not_fatal(rig):
    narrow = rig.replace(arm={"angle_max": 1.4})  # 80 deg: the 90 deg targets cannot be asked for
    b = C.baselines(narrow, C.default_scenarios(narrow))
    skipped_90 = [name for name in b.skipped if "T90deg" in name]
    assert len(skipped_90) == 12  # every 90 deg scenario: none aborts the study
    assert sum("outside the movable range" in b.skipped[n] for n in skipped_90) >= 9
    assert "paper" in {sc.name for sc in b.scenarios}
