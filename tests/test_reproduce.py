import csv
import html as htmllib
import math
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from pamarm.io.measured import load_measured_run
from pamarm.io.output import write_result
from pamarm.metrics import METRIC_KEYS
from pamarm.params import ParameterError
from pamarm.sim.engine import simulate
from pamarm.study.reproduce import FILES, claims_summary, reproduce
from pamarm.study.selection import SelectionError, Weights, parse_weights, select
from pamarm.study.sensitivity import Variant, elasticity
from pamarm.study.section import run_sweep

DEG = math.pi / 180.0
PNG = b"\x89PNG\r\n\x1a\n"


# the selection rule on constructed sweeps -----------------------------------------------------
ANGLES = [0, 10, 20, 30, 40]
JV = [2.0, 1.2, 1.0, 1.1, 1.5]  # lowest at 20
JE = [0.4, 0.2, 0.36, 0.3, 0.1]  # lowest at 40


def test_selection_follows_the_weights_on_a_constructed_sweep():
    assert select(ANGLES, JV, JE, Weights(1, 0)).theta_alpha_deg == 20
    assert select(ANGLES, JV, JE, Weights(0, 1)).theta_alpha_deg == 40
    # equal weights: scores (0.5*jv/2 + 0.5*je/0.4) = 1, 0.55, 0.7, 0.65, 0.5
    s = select(ANGLES, JV, JE, Weights(1, 1))
    np.testing.assert_allclose(s.score, [1.0, 0.55, 0.7, 0.65, 0.5])
    assert s.theta_alpha_deg == 40 and s.index == 4
    # weight on J_v (the default 0.75, 0.25): 1, 0.575, 0.6, 0.6, 0.625
    d = select(ANGLES, JV, JE, parse_weights(None))
    np.testing.assert_allclose(d.score, [1.0, 0.575, 0.6, 0.6, 0.625])
    assert d.theta_alpha_deg == 10
    np.testing.assert_allclose(d.speed_ratio, np.array(JV) / 2.0)
    np.testing.assert_allclose(d.area_ratio, np.array(JE) / 0.4)


def test_selection_skips_failed_cases_and_breaks_ties_towards_smaller_angles():
    ok = [True, True, False, True, True]
    assert select(ANGLES, JV, JE, Weights(1, 0), ok=ok).theta_alpha_deg == 30
    assert select([0, 10, 20], [2, 1, 1], [1, 1, 1], Weights(1, 0)).theta_alpha_deg == 10
    nan_jv = [2.0, 1.2, math.nan, 1.1, 1.5]
    assert select(ANGLES, nan_jv, JE, Weights(1, 0)).theta_alpha_deg == 30


def test_selection_needs_a_working_no_brake_case():
    with pytest.raises(SelectionError, match="no theta_alpha = 0"):
        select([10, 20], [1, 2], [1, 2], Weights(1, 0))
    with pytest.raises(SelectionError, match="no-brake case"):
        select(ANGLES, JV, JE, Weights(1, 0), ok=[False, True, True, True, True])


@pytest.mark.parametrize("text,needle", [
    ("1", "expected two numbers"), ("a,b", "expected two numbers"), ("1,2,3", "expected two numbers"),
    ("-1,1", "W_V = -1"), ("1,nan", "W_E = nan"), ("0,0", "at least one"),
])
def test_bad_weights(text, needle):
    with pytest.raises(ParameterError, match=needle):
        parse_weights(text)


def test_elasticity_of_a_power_law():
    lo = Variant("k", 0.5, 1.0, {"q": 3.0 * 1.0 ** 2})
    hi = Variant("k", 2.0, 4.0, {"q": 3.0 * 4.0 ** 2})
    assert elasticity(lo, hi, "q") == pytest.approx(2.0)
    assert math.isnan(elasticity(lo, Variant("k", 2.0, 4.0, {"q": -1.0}), "q"))


# the whole study -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def study(rig, tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    messages = []
    rep = reproduce(rig, out, weights=Weights(0.75, 0.25), command=["pamarm", "reproduce", "--out", "X"],
                    progress=messages.append)
    return rep, out, messages


def read_sweep(out):
    with open(out / "sweep.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def num(cell):
    return math.nan if cell in ("", "–") else float(cell)


def test_writes_every_file(study):
    rep, out, messages = study
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in ("fig8.png", "fig9.png", "fig10.png", "fig11.png"):
        assert (out / name).read_bytes().startswith(PNG)
    assert any("sweep: 51/51" in m for m in messages) and any("sensitivity: 6/6" in m for m in messages)


def test_sweep_rows_are_the_simulations_they_claim(study, rig):
    rep, out, _ = study
    rows = read_sweep(out)
    assert [float(r["theta_alpha_deg"]) for r in rows] == list(range(0, 51))
    assert rows[0]["law"] == "none" and all(r["law"] == "energy" for r in rows[1:])
    for key in METRIC_KEYS:
        assert key in rows[0]
    # independent reruns of three cases give the same metrics
    for angle, law in ((0, "none"), (17, "energy"), (30, "energy")):
        r_rig = rig if angle == 0 else rig.replace(controller={"dissipation_section": angle * DEG})
        m = simulate(r_rig, law=law).metrics
        row = rows[angle]
        for key in METRIC_KEYS:
            if math.isfinite(m[key]):
                assert num(row[key]) == pytest.approx(m[key], rel=1e-9, abs=1e-12), (angle, key)
            else:
                assert row[key] == ""
    # J_v is a path length: never below the net displacement
    for r in rows:
        assert num(r["speed_integral_rad"]) >= abs(num(r["final_angle_deg"])) * DEG * (1 - 1e-8)


def test_scores_and_selection_in_the_files_follow_the_rule(study):
    rep, out, _ = study
    rows = read_sweep(out)
    jv = np.array([num(r["speed_integral_rad"]) for r in rows])
    je = np.array([num(r["difference_area_rad_s"]) for r in rows])
    score = 0.75 * jv / jv[0] + 0.25 * je / je[0]
    np.testing.assert_allclose([num(r["score"]) for r in rows], score, rtol=1e-8)
    best = int(np.argmin(score))
    assert rep.selection.theta_alpha_deg == best
    md = (out / "report.md").read_text()
    assert f"Selected: **{best} deg**" in md


def md_tables(text):
    """Every Markdown table of a document as (header, rows)."""
    tables, current = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            current.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
        elif current:
            tables.append((current[0], [r for r in current[2:]]))
            current = []
    return tables


COLUMN_OF = {"J_v [rad]": "speed_integral_rad", "J_e [rad s]": "difference_area_rad_s",
             "overshoot [deg]": "overshoot_deg", "settling ±2° [s]": "settling_time_s", "t90 [s]": "t90_s",
             "final [deg]": "final_angle_deg", "peak brake torque [N m]": "peak_brake_torque_nm",
             "brake energy [J]": "brake_energy_j", "score": "score", "status": "status"}


def test_report_tables_match_sweep_csv(study):
    rep, out, _ = study
    rows = {float(r["theta_alpha_deg"]): r for r in read_sweep(out)}
    case_tables = [t for t in md_tables((out / "report.md").read_text()) if t[0][0] == "theta_alpha [deg]"]
    assert len(case_tables) == 2  # the paper's cases and the appendix with every row
    assert len(case_tables[1][1]) == len(rows)
    assert {float(r[0]) for r in case_tables[0][1]} >= {0.0, 10.0, 20.0, 30.0, 40.0, rep.selection.theta_alpha_deg}
    checked = 0
    for header, body in case_tables:
        for cells in body:
            row = rows[float(cells[0])]
            for name, cell in zip(header, cells):
                key = COLUMN_OF.get(name)
                if key is None:
                    continue
                if key == "status":
                    assert cell == row[key]
                    continue
                decimals = len(cell.split(".")[1]) if "." in cell else 0
                expected = num(row[key])
                if math.isnan(expected):
                    assert cell == "–"
                else:
                    assert abs(float(cell) - expected) <= 0.5 * 10 ** -decimals + 1e-12, (cells[0], name, cell)
                checked += 1
    assert checked > 400


def test_html_is_self_contained_and_says_what_the_markdown_says(study):
    rep, out, _ = study
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 4
    assert not re.search(r'src="(?!data:)', html)  # nothing to fetch: opens offline
    md = (out / "report.md").read_text()
    for header, body in md_tables(md):
        for cells in body[:3]:
            for cell in cells:
                plain = re.sub(r"\\(.)", r"\1", cell.replace("`", "").replace("**", ""))  # Markdown escapes
                plain = htmllib.unescape(plain).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
                assert plain in html.replace("<code>", "").replace("</code>", "").replace("<strong>", "").replace(
                    "</strong>", ""), cell
    for name in ("fig8.png", "fig9.png", "fig10.png", "fig11.png"):
        assert f"]({name})" in md


def test_report_states_claims_provenance_and_sensitivity(study, rig):
    from pamarm.io.config import rig_hash

    rep, out, _ = study
    md = (out / "report.md").read_text()
    assert rig_hash(rig) in md and "pamarm reproduce --out X" in md and "pamarm 0." in md
    assert [c.figure for c in rep.claims] == ["Figs 8, 10", "Fig 9", "Fig 9", "Fig 11", "Fig 10"]
    assert rep.claims[-1].verdict == "not checked"  # no measured run given
    # the suppression claim's verdict is backed by the sweep's own numbers
    rows = read_sweep(out)
    none, thirty = rows[0], rows[30]
    suppressed = num(thirty["overshoot_deg"]) < 2 and num(thirty["settling_time_s"]) < 0.5 * num(none["settling_time_s"])
    assert (rep.claims[0].verdict == "reproduced") == suppressed
    assert f"{num(none['overshoot_deg']):.2f} -> {num(thirty['overshoot_deg']):.2f} deg" in rep.claims[0].evidence
    # sensitivity: every variant ran its own sweep; conductance moves the no-brake overshoot (calibration knob)
    sens = list(csv.DictReader(open(out / "sensitivity.csv")))
    assert [r["parameter"] for r in sens] == ["baseline"] + [k for k in ("pneumatics.sonic_conductance",
                                                                         "brake.coil_time_constant",
                                                                         "arm.joint_damping") for _ in (0, 1)]
    base = float(sens[0]["overshoot_none_deg"])
    assert base == pytest.approx(num(none["overshoot_deg"]), rel=1e-9)
    lo, hi = float(sens[1]["overshoot_none_deg"]), float(sens[2]["overshoot_none_deg"])
    assert lo < base < hi  # faster pneumatics, larger no-brake overshoot
    # the coil lag cannot change a run without brake control
    assert float(sens[3]["overshoot_none_deg"]) == pytest.approx(base, abs=1e-9)
    assert "Sensitivity to the calibrated parameters" in md and "elasticity" in md


def test_measured_run_is_overlaid_and_compared(rig, tmp_path):
    # a "measured" run that is the model itself must agree to rounding; a shifted one must not
    thirty = simulate(rig.replace(controller={"dissipation_section": 30 * DEG}))
    write_result(thirty, tmp_path / "same")
    same = load_measured_run(tmp_path / "same" / "timeseries.csv")
    rep = reproduce(rig, tmp_path / "a", weights=Weights(1, 0), measured=same, sensitivity=False)
    claim = rep.claims[-1]
    assert claim.verdict == "reproduced" and "RMS angle difference is 0.00 deg" in claim.evidence
    md = (tmp_path / "a" / "report.md").read_text()
    assert "## Measured run" in md and "`theta_deg`" in md

    # the CSV's metadata and name are the user's text: shown literally, never as markup or terminal codes
    hostile = {"operator": "<script>alert(1)</script>", "note": "\x1b[31mred\x1b[0m | `x` *y* [l](http://e)"}
    shifted = type(same)(same.time, dict(same.columns, theta=same["theta"] + 8 * DEG), "shift<b>ed.csv", hostile)
    rep = reproduce(rig, tmp_path / "b", weights=Weights(1, 0), measured=shifted, sensitivity=False)
    assert rep.claims[-1].verdict == "not reproduced"
    assert "RMS angle difference is 8.00 deg" in rep.claims[-1].evidence
    md, page = ((tmp_path / "b" / name).read_text() for name in ("report.md", "report.html"))
    for text in (md, page):
        assert "<script>" not in text and "<b>" not in text and "\x1b" not in text
        assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text and "shift&lt;b&gt;ed.csv" in text
    assert r"red \| \`x\` \*y\* \[l\](http://e)" in md  # no table cell, code, emphasis or link
    assert "red | `x` *y* [l](http://e)" in page and "<code>x</code>" not in page


def test_a_short_measured_run_cannot_confirm_fig10(rig, tmp_path):
    # an aborted run (e.g. a rig log that ended in the safe state after 0.2 s) agrees with the model
    # over its span but says nothing about the vibration: "not checked", not "reproduced"
    thirty = simulate(rig.replace(controller={"dissipation_section": 30 * DEG}))
    write_result(thirty, tmp_path / "same")
    full = load_measured_run(tmp_path / "same" / "timeseries.csv")
    keep = full.time <= 0.2
    short = type(full)(full.time[keep], {k: v[keep] for k, v in full.columns.items()}, "short.csv", {})
    claim = reproduce(rig, tmp_path / "s", weights=Weights(1, 0), measured=short, sensitivity=False).claims[-1]
    assert claim.verdict == "not checked"
    assert "covers only 0.20 s of the 6 s horizon" in claim.evidence
    # the model's metrics beside it are over the same 0.2 s, not the whole run
    md = (tmp_path / "s" / "report.md").read_text()
    assert "model, theta_alpha = 30 deg, over 0-0.20 s" in md
    short_jv = float(re.search(r"\| speed_integral_rad \| ([0-9.]+) \| ([0-9.]+) \|", md).group(2))
    assert short_jv < 0.9 * thirty.metrics["speed_integral_rad"]


def test_sweep_records_a_failed_case_instead_of_stopping(rig):
    # pneumatics far too fast for a 1 ms step: the chamber pressure goes negative and the runs stop
    bad = rig.replace(sim={"dt": 1e-3}, pneumatics={"sonic_conductance": 1e-5})
    sweep = run_sweep(bad, angles_deg=(0, 10, 30))
    assert [c.theta_alpha_deg for c in sweep.cases] == [0, 10, 30]
    assert all(c.status == "pressure" and "pressure" in c.message for c in sweep.cases)
    with pytest.raises(SelectionError, match="no-brake case"):
        select([c.theta_alpha_deg for c in sweep.cases], sweep.metric("speed_integral_rad"),
               sweep.metric("difference_area_rad_s"), Weights(1, 0), ok=[c.ok for c in sweep.cases])


# the command line ----------------------------------------------------------------------------
def cli(*args):
    return subprocess.run([sys.executable, "-m", "pamarm.cli", *args], capture_output=True, text=True)


def test_cli_progress_quiet_and_errors(tmp_path):
    p = cli("reproduce", "--no-sensitivity", "--weights", "1,0", "--out", str(tmp_path / "r"))
    assert p.returncode == 0, p.stderr
    assert "reproduce: sweep: " in p.stderr and "51/51 [" in p.stderr and "pamarm reproduce: done in" in p.stderr
    assert p.stdout.startswith("selected theta_alpha = ")
    rows = read_sweep(tmp_path / "r")
    jv = [num(r["speed_integral_rad"]) for r in rows]
    assert f"selected theta_alpha = {int(np.argmin(jv))} deg" in p.stdout
    # the line counts the report's claims by verdict, each figure once
    table = [line.split(" | ") for line in (tmp_path / "r" / "report.md").read_text().splitlines()
             if line.startswith("| Fig")]
    claims = [SimpleNamespace(figure=row[0].lstrip("| "), verdict=row[-1].strip(" |*")) for row in table]
    assert len(claims) >= 4
    assert f"claims: {claims_summary(claims)} (report.md has each); files in " in p.stdout
    counted = re.findall(r"(?:claims: |\), )(\d+) ([a-z ]+) \(", p.stdout)
    assert sorted(v for _, v in counted) == sorted({c.verdict for c in claims})  # each verdict once
    assert sum(int(n) for n, _ in counted) == len(claims)
    q = cli("reproduce", "--no-sensitivity", "--quiet", "--out", str(tmp_path / "q"))
    assert q.returncode == 0 and q.stderr == ""
    for args, needle in ((["--weights", "2"], "--weights 2: expected two numbers"),
                         (["--set", "brake.nope=1"], "unknown key brake.nope"),
                         (["--rig", str(tmp_path / "none.toml")], "no such file")):
        e = cli("reproduce", *args, "--out", str(tmp_path / "e"))
        assert e.returncode == 2
        lines = e.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in e.stderr
        assert not (tmp_path / "e").exists()


def test_a_task_below_the_paper_range_sweeps_what_it_allows(tmp_path, capsys):
    from pamarm.cli import main

    assert main(["reproduce", "--target", "20", "--no-sensitivity", "--quiet", "--out", str(tmp_path)]) == 0
    rows = read_sweep(tmp_path)
    assert [float(r["theta_alpha_deg"]) for r in rows] == list(range(0, 21))
    md = (tmp_path / "report.md").read_text()
    assert "**These conditions differ from the paper's**" in md
    assert "theta_alpha = 30 deg is outside this task's range (at most 20 deg)" in md
    jv = np.array([num(r["speed_integral_rad"]) for r in rows])
    je = np.array([num(r["difference_area_rad_s"]) for r in rows])
    best = int(np.argmin(0.75 * jv / jv[0] + 0.25 * je / je[0]))
    assert f"selected theta_alpha = {best} deg" in capsys.readouterr().out


def test_sensitivity_is_judged_at_the_studys_theta_alpha_when_30_deg_is_not_allowed(rig, tmp_path):
    # a 20 deg target: the study's theta_alpha is the selected one, and every variant is judged there too
    small = rig.replace(task={"target": 20 * DEG}, controller={"dissipation_section": 10 * DEG})
    rep = reproduce(small, tmp_path / "t", weights=Weights(1, 0),
                    variants=(("brake.coil_time_constant", (0.5, 2.0)),), angles_deg=tuple(range(0, 21, 2)))
    rows = list(csv.DictReader((tmp_path / "t" / "sensitivity.csv").open()))
    assert len(rows) == 3
    assert all(r["speed_ratio_choice"] not in ("", "nan") for r in rows), rows
    md = (tmp_path / "t" / "report.md").read_text()
    choice = rep.selection.theta_alpha_deg
    assert f"J_v({choice:g} deg) / J_v(no brake)" in md and "J_v(30 deg)" not in md


def test_the_claims_are_counted_by_verdict_with_each_figure_once():
    claims = [SimpleNamespace(figure=f, verdict=v) for f, v in (
        ("Figs 8, 10", "reproduced"), ("Fig 9", "partly reproduced"), ("Fig 9", "partly reproduced"),
        ("Fig 11", "reproduced"), ("Fig 10", "not checked"))]
    assert claims_summary(claims) == ("2 reproduced (Figs 8, 10; Fig 11), 2 partly reproduced (Fig 9), "
                                      "1 not checked (Fig 10)")
    # the verdicts in their fixed order, whatever the claims' order; an unknown one last
    assert claims_summary(claims[::-1] + [SimpleNamespace(figure="Fig 7", verdict="odd")]) == (
        "2 reproduced (Fig 11; Figs 8, 10), 2 partly reproduced (Fig 9), 1 not checked (Fig 10), 1 odd (Fig 7)")
    assert claims_summary([SimpleNamespace(figure="Fig 9", verdict="not reproduced")]) == "1 not reproduced (Fig 9)"
    assert claims_summary([]) == ""
