import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pamarm import figures as F
from pamarm.cli import main
from pamarm.io.measured import load_measured_run
from pamarm.io.output import write_result
from pamarm.sim.engine import simulate

DEG = math.pi / 180.0
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(rig):
    short = rig.replace(sim={"duration": 1.5})
    return {0.0: simulate(short, law="none"),
            20.0: simulate(short.replace(controller={"dissipation_section": 20 * DEG})),
            30.0: simulate(short.replace(controller={"dissipation_section": 30 * DEG}))}


def png_size(data: bytes):
    assert data.startswith(PNG)
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_plot_command_draws_the_panels_of_a_simulate_result(runs, tmp_path, capsys):
    write_result(runs[30.0], tmp_path / "run")
    assert main(["plot", str(tmp_path / "run")]) == 0
    out = tmp_path / "run" / "panels.png"
    assert capsys.readouterr().out.strip() == str(out)
    w, h = png_size(out.read_bytes())
    assert w > 600 and h > 1000  # five stacked panels
    assert main(["plot", str(tmp_path / "run")]) == 2  # the figure is there: replaced only when asked
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "run"), "--overwrite"]) == 0
    assert main(["plot", str(tmp_path / "run"), "--out", str(tmp_path / "p")]) == 0
    assert (tmp_path / "p" / "panels.png").read_bytes().startswith(PNG)


def test_panels_hold_the_run_signals_with_units(runs, tmp_path):
    r = runs[30.0]
    write_result(r, tmp_path)
    m = load_measured_run(tmp_path / "timeseries.csv")
    fig = F.panels_figure(m, target_rad=r.rig.task.target, section_rad=r.rig.controller.dissipation_section)
    axes = fig.axes
    assert [a.get_title(loc="left") for a in axes] == ["angle", "pressures", "muscle forces", "brake", "energies"]
    for a in axes:
        assert "[" in a.get_ylabel() and "]" in a.get_ylabel()
    assert axes[-1].get_xlabel() == "time [s]"
    angle = axes[0].get_lines()[0]
    np.testing.assert_allclose(angle.get_ydata(), r["theta"] / DEG, rtol=1e-8)
    pressures = {ln.get_label(): ln.get_ydata() for ln in axes[1].get_lines()}
    np.testing.assert_allclose(pressures["flexor"], r["p_flexor"] * 1e-3, rtol=1e-8)
    energies = {ln.get_label(): ln.get_ydata() for ln in axes[4].get_lines()}
    np.testing.assert_allclose(energies["dissipated by the brake"], -r["work_brake"], rtol=1e-7, atol=1e-12)
    F._plt().close(fig)


def test_a_minimal_measured_run_gets_only_the_angle_panel(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("time_s,theta_deg\n0,0\n0.1,20\n0.2,50\n0.3,61\n0.4,60\n")
    fig = F.panels_figure(load_measured_run(p))
    assert len(fig.axes) == 1 and fig.axes[0].get_ylabel() == "angle [deg]"
    F._plt().close(fig)
    assert main(["plot", str(p)]) == 0
    assert (tmp_path / "log.png").read_bytes().startswith(PNG)


def test_plot_errors_are_one_line(tmp_path):
    (tmp_path / "empty").mkdir()
    for args, needle in (([str(tmp_path / "empty")], "no timeseries.csv"),
                         ([str(tmp_path / "missing.csv")], "no such file")):
        p = subprocess.run([sys.executable, "-m", "pamarm.cli", "plot", *args], capture_output=True, text=True)
        assert p.returncode == 2
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr


def test_fig8_has_one_curve_per_case_and_the_target(runs):
    fig = F.fig8_angle_cases(runs, runs[0.0].rig.task.target, 1.5)
    ax = fig.axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels == ["no brake", "theta_alpha = 20 deg", "theta_alpha = 30 deg", "desired angle"]
    np.testing.assert_allclose(ax.get_lines()[2].get_ydata(), runs[30.0]["theta"] / DEG)
    assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "joint angle [deg]"
    assert ax.get_ylim()[1] >= 70
    F._plt().close(fig)


def test_fig9_twin_axes_marks_and_selection():
    a = np.arange(0, 51, dtype=float)
    jv = 1.0 + (a - 30) ** 2 / 1000
    je = 0.2 + a / 500
    jv[0], je[0] = 2.1, 0.33
    fig = F.fig9_sweep(a, jv, je, selected_deg=27, weights_text="0.75,0.25")
    ax1, ax2 = fig.axes[0], fig.axes[1]
    assert "[rad]" in ax1.get_ylabel() and "[rad s]" in ax2.get_ylabel() and "[deg]" in ax1.get_xlabel()
    curve = ax1.get_lines()[0]
    np.testing.assert_allclose(curve.get_xdata(), a[1:])  # no-brake point drawn on its own
    np.testing.assert_allclose(curve.get_ydata(), jv[1:])
    marks = ax1.get_lines()[1]
    np.testing.assert_allclose(marks.get_xdata(), [10, 20, 30, 40])
    np.testing.assert_allclose(marks.get_ydata(), jv[[10, 20, 30, 40]])
    vlines = [ln for ln in ax1.get_lines() if "selected" in ln.get_label()]
    assert len(vlines) == 1 and vlines[0].get_xdata()[0] == 27
    legend = [t.get_text() for t in ax1.get_legend().get_texts()]
    assert "selected: 27 deg (weights 0.75,0.25)" in legend and "the paper's four cases" in legend
    F._plt().close(fig)


def test_fig10_and_fig11_show_what_they_say(runs, tmp_path):
    none, thirty = runs[0.0], runs[30.0]
    write_result(thirty, tmp_path)
    measured = load_measured_run(tmp_path / "timeseries.csv")
    fig = F.fig10_comparison(none, thirty, target_rad=none.rig.task.target, theta_alpha_deg=30, duration=1.5,
                             measured=measured, measured_label="measured: timeseries.csv")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "measured: timeseries.csv" in labels and "no brake (simulation)" in labels
    F._plt().close(fig)
    fig = F.fig11_energy(none, thirty, theta_alpha_deg=30, duration=1.5)
    lines = {ln.get_label(): ln.get_ydata() for ln in fig.axes[0].get_lines()}
    np.testing.assert_allclose(lines["W_k + W_e, theta_alpha = 30 deg"], thirty["vibration_energy"])
    np.testing.assert_allclose(lines["dissipated by the brake, theta_alpha = 30 deg"], -thirty["work_brake"])
    assert fig.axes[0].get_ylabel() == "energy [J]"
    w, h = png_size(F.figure_png(fig))
    assert w > 600 and h > 300


def test_plot_overlays_several_runs_in_one_colour_each(runs, tmp_path, capsys):
    write_result(runs[30.0], tmp_path / "energy")
    write_result(runs[0.0], tmp_path / "none")
    assert main(["plot", str(tmp_path / "energy"), str(tmp_path / "none")]) == 2  # where would it go?
    assert "--out: needed to overlay 2 runs" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "energy"), str(tmp_path / "none"), "--out", str(tmp_path / "energy")]) == 2
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "energy"), str(tmp_path / "none" / "timeseries.csv"), "--out",
                 str(tmp_path / "both"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["figure"] == str(tmp_path / "both" / "panels.png") and len(doc["runs"]) == 2
    assert png_size((tmp_path / "both" / "panels.png").read_bytes())[1] > 1000
    # the figure itself: each run's angle in its own colour, the same data as the runs
    fig = F.overlay_figure([("energy", runs[30.0]), ("none", runs[0.0])], target_rad=runs[30.0].rig.task.target)
    angle = [ln for ln in fig.axes[0].get_lines() if ln.get_label().endswith("joint angle")]
    assert len(angle) == 2 and angle[0].get_color() != angle[1].get_color()
    np.testing.assert_allclose(angle[1].get_ydata(), runs[0.0]["theta"] / DEG, rtol=1e-12)
    F._plt().close(fig)
