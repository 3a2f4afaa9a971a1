"""pamarm tune: bounded derivative-free search, landscape, robustness across scenarios."""

import json
import math

import numpy as np
import pytest

from pamarm.study import compare as C
from pamarm.study import tune as T
from pamarm.cli import main
from pamarm.params import ParameterError
from pamarm.sim.engine import simulate

DEG = math.pi / 180


def test_refinement_finds_the_minimum_of_a_known_function():
    fp = C.FreeParameter("x", "x", "", 1.0, 0.0, 1.0, ())
    grid = np.linspace(0, 1, 6)
    f = lambda x: (x - 0.37) ** 2 + 1.0  # noqa: E731
    x, fx = T._refine(f, grid, np.array([f(g) for g in grid]), fp, 1e-6)
    assert x == pytest.approx(0.37, abs=1e-4) and fx == pytest.approx(1.0, abs=1e-8)
    logp = C.FreeParameter("y", "y", "", 1.0, 1e-2, 1e2, (), log=True)
    grid = np.geomspace(1e-2, 1e2, 9)
    g = lambda y: (math.log10(y) - 0.5) ** 2  # noqa: E731
    y, _ = T._refine(g, grid, np.array([g(v) for v in grid]), logp, 1e-6)
    assert y == pytest.approx(10**0.5, rel=1e-3)


@pytest.fixture(scope="module")
def paper_tune(rig):
    return T.tune(rig, C.default_scenarios(rig)[:1], "energy", points=5, lower=10 * DEG, upper=40 * DEG)


def test_tuning_the_paper_case_beats_every_grid_point_and_scores_like_simulate(rig, paper_tune):
    t = paper_tune
    assert 10 * DEG <= t.optimum <= 40 * DEG
    assert t.optimum_objective <= np.min(t.set_objective) + 1e-12
    off = simulate(rig, law="none").metrics
    on = simulate(rig.replace(controller={"dissipation_section": float(t.grid[2])})).metrics
    expected = on["speed_integral_rad"] / off["speed_integral_rad"] + on["difference_area_rad_s"] / off["difference_area_rad_s"]
    assert t.landscape[0, 2] == pytest.approx(expected, rel=1e-12)
    # one scenario: its own optimum is the set optimum, no regret
    assert t.scenario_optima[0] == pytest.approx(t.optimum)
    assert t.regret[0] == pytest.approx(0.0, abs=1e-12)


def test_spread_and_regret_over_two_scenarios(rig):
    sc = [C.Scenario("paper", 9.6, 60 * DEG, 0.1 / DEG), C.Scenario("light", 0.0, 90 * DEG, 0.2 / DEG)]
    t = T.tune(rig, sc, "skyhook", points=4, lower=0.2, upper=3.0)
    assert np.all(t.regret >= -1e-12)  # no scenario does better at the set optimum than at its own
    s = t.spread()
    assert s["min"] <= s["mean"] <= s["max"]
    assert t.set_objective == pytest.approx(t.landscape.mean(axis=0))


def test_tune_rejects_bad_requests(rig):
    with pytest.raises(ParameterError, match="not a free parameter of the energy law"):
        T.tune(rig, None, "energy", "skyhook_damping")
    with pytest.raises(ParameterError, match="no free parameter to tune"):
        T.tune(rig, None, "none")
    with pytest.raises(ParameterError, match="--weights"):
        T.tune(rig, None, "energy", weights=(0.0, 0.0, 0.0))


def test_cli_tune_writes_result_landscape_and_plot(tmp_path, capsys):
    out = tmp_path / "t"
    code = main(["tune", "--paper", "--points", "4", "--param", "theta_alpha_deg=15:35", "--out", str(out)])
    assert code == 0
    doc = json.loads((out / "tune.json").read_text())
    assert doc["law"] == "energy" and doc["unit"] == "deg" and 15 - 1e-9 <= doc["optimum"] <= 35 + 1e-9
    assert (out / "landscape.png").stat().st_size > 0
    assert len((out / "landscape.csv").read_text().splitlines()) == 5
    assert "optimum theta_alpha" in capsys.readouterr().out
    assert main(["tune", "--controller", "energy", "--param", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--param nope" in err[0]
    # the same bounds in SI, under the key's own name: the same landscape
    again = tmp_path / "t2"
    assert main(["tune", "--paper", "--points", "4", "--param", f"controller.dissipation_section={15 * DEG!r}:"
                 f"{35 * DEG!r}", "--out", str(again), "--quiet"]) == 0
    assert (again / "landscape.csv").read_text() == (out / "landscape.csv").read_text()
    assert capsys.readouterr().err == ""
    assert main(["tune", "--paper", "--points", "4", "--out", str(out)]) == 2  # an earlier result is kept
    assert "pass --overwrite" in capsys.readouterr().err
