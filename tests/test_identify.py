"""Replay of logged inputs and identification (docs/identify.md): the replay reproduces a run, the
round trip recovers parameters moved away from the rig's, a single step's blind spots are marked,
bad logs are one line, the bench sub-fits recover what made their data."""

import json
import math

import numpy as np
import pytest

import pamarm
from pamarm.cli import main
from pamarm.study import identify as I

#: each of the five default parameters moved by 15-40 % (the dead time to a whole sample)
TRUE = {"pneumatics.sonic_conductance": 4e-9 * 1.3, "pneumatics.valve_time_constant": 0.02 * 0.8,
        "pneumatics.valve_dead_time": 0.036, "arm.joint_damping": 0.01 * 1.35, "brake.coil_time_constant": 0.015}
DURATION = 1.5
TASKS = [("energy", 60.0, 0.0), ("constant", 45.0, 5.0), ("energy", 75.0, 2.0)]


def _log(tmp, name, law, target_deg, load, seed, values=TRUE, **noise):
    rig = I.with_values(pamarm.load_rig(duration_s=DURATION), values)
    rig = rig.replace(task={"target": math.radians(target_deg), "load": load},
                      controller={"law": law, "constant_torque": 0.3})
    I.synthetic_log(rig, tmp / name, seed=seed, **noise)
    return tmp / name


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("logs")
    return [_log(tmp, f"step{i}", law, target, load, seed=i) for i, (law, target, load) in enumerate(TASKS)]


@pytest.fixture(scope="module")
def fitted(logs, tmp_path_factory):
    """The round trip through the command line: two logs fitted from the default rig, one held out."""
    out = tmp_path_factory.mktemp("fit") / "identify"
    code = main(["identify", str(logs[0]), str(logs[1]), "--validate", str(logs[2]), "--rig", "tomori2013",
                 "--out", str(out), "--starts", "2", "--max-nfev", "40", "--quiet", "--json"])
    assert code == 0
    return out, json.loads((out / "identify.json").read_text())


# replay ------------------------------------------------------------------------------------------


def test_replaying_a_simulate_folder_reproduces_its_angle(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "1", "--no-plot", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["simulate", "--inputs", str(out), "--json", "--quiet"]) == 0
    replay = json.loads(capsys.readouterr().out)["replay"]
    assert replay["samples"] == 1001 and replay["max_angle_deg"] < 1e-9
    # the Python face, against the run itself: the same tick with the recorded commands
    original = pamarm.simulate(duration_s=1.0)
    again = pamarm.simulate(inputs=out)
    assert again.law == "replay" and len(again) == len(original)
    assert np.max(np.abs(np.degrees(again["theta"] - original["theta"]))) < 1e-9
    # replay ignores the controllers: another law in the rig changes nothing
    other = pamarm.simulate(inputs=out, law="none")
    assert np.array_equal(other["theta"], again["theta"])
    # and it is not a copy of the log: other parameters give another angle
    slow = pamarm.simulate(inputs=out, overrides={"pneumatics.sonic_conductance": 2e-9})
    assert np.max(np.abs(slow["theta"] - again["theta"])) > 1e-3


def test_a_run_log_replays_the_same_way(tmp_path, capsys):
    out = tmp_path / "log"
    relaxed = ["--set", "safety.frame_timeout=0.5", "--set", "safety.max_deadline_misses=100000",
               "--set", "safety.command_timeout=5"]
    assert main(["run", "--backend", "sim:lockstep", "--duration", "0.3", "--out", str(out), "--quiet", *relaxed]) == 0
    capsys.readouterr()
    assert main(["simulate", "--inputs", str(out), "--json", "--quiet"]) == 0
    replay = json.loads(capsys.readouterr().out)["replay"]
    # run.csv holds 8 significant digits, and the rig's commands travel as float32
    assert replay["samples"] == 301 and replay["max_angle_deg"] < 1e-4


# the round trip ------------------------------------------------------------------------------------


def test_the_round_trip_recovers_every_parameter_within_its_interval(fitted):
    _, obj = fitted
    assert obj["status"] == "ok"
    for key, true in TRUE.items():
        e = obj["estimates"][key]
        assert e["identifiable"], (key, e["reason"])
        assert abs(e["value"] / true - 1.0) < 0.05, (key, e["value"], true)
        low, high = e["ci95"]
        assert low <= true * (1 + 1e-9) and true * (1 - 1e-9) <= high, (key, low, high, true)
        assert e["initial"] != pytest.approx(true, rel=0.1)  # fitted from the default rig, not from the truth
    assert obj["validation"]["step2"]["rms_angle_deg"] < 0.25
    assert set(obj["fit"]) == {"step0", "step1"}
    assert obj["correlation"]["keys"] == list(I.DEFAULT_KEYS)
    corr = np.array(obj["correlation"]["matrix"], dtype=float)
    assert np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T, equal_nan=True)


def test_the_fitted_rig_file_loads_says_what_was_fitted_and_reproduces_the_logs(fitted, logs, capsys):
    out, obj = fitted
    text = (out / "rig.toml").read_text()
    assert text.count("# fitted by pamarm identify from step0, step1") == len(TRUE)
    rig = pamarm.load_rig(out / "rig.toml")
    assert rig.pneumatics.sonic_conductance == pytest.approx(obj["estimates"]["pneumatics.sonic_conductance"]["value"])
    for log in logs:
        capsys.readouterr()
        assert main(["simulate", "--rig", str(out / "rig.toml"), "--inputs", str(log), "--json", "--quiet"]) == 0
        replay = json.loads(capsys.readouterr().out)["replay"]
        assert replay["rms_angle_deg"] < 0.02  # the log's own noise: 0.01 deg and an encoder's quantum
    for name in ("report.md", "report.html", "overlay.png", "residuals.png"):
        assert (out / name).stat().st_size > 1000, name
    report = (out / "report.md").read_text()
    assert "What the data could not determine" in report and "Every fitted parameter is identifiable" in report


def test_a_single_no_brake_step_cannot_determine_the_coil_lag_and_says_so(tmp_path):
    log = _log(tmp_path, "nobrake", "none", 60.0, 0.0, seed=7)
    result = pamarm.identify([log], rig="tomori2013", starts=1, max_nfev=25)
    blind = result.not_identifiable
    # the brake is never commanded: nothing in the log depends on the coil's lag
    assert set(blind) == {"brake.coil_time_constant"}
    assert "do not depend" in blind["brake.coil_time_constant"]
    e = result.estimates["brake.coil_time_constant"]
    assert e["value"] == pytest.approx(0.02) and e["ci95"] == [1e-5, 1.0]  # the start, and the whole range
    assert result.status == "partly_identified"
    # the rest of the default set is pinned by one step with pressures
    for key in ("pneumatics.sonic_conductance", "pneumatics.valve_time_constant", "arm.joint_damping"):
        assert abs(result.values[key] / TRUE[key] - 1) < 0.05, key


def test_valve_lag_and_dead_time_trade_off_on_a_noisy_step_of_the_angle_alone(tmp_path):
    # a step without the brake, the angle alone (no pressures), 0.5 deg of noise: a longer lag and
    # a shorter dead time look alike; the other keys are the truth, so only that trade-off is left
    folder = _log(tmp_path, "coarse", "none", 60.0, 9.6, seed=8, angle_noise_deg=0.5, encoder_deg=0.1)  # the rig's task
    lines = (folder / "timeseries.csv").read_text().splitlines()
    head = lines[0].split(",")
    keep = [head.index(c) for c in ("time_s", "theta_deg", "p_cmd_flexor_kpa", "p_cmd_extensor_kpa", "brake_cmd_v")]
    angle_only = tmp_path / "angle.csv"
    angle_only.write_text("\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n")
    start = I.with_values(pamarm.load_rig(duration_s=DURATION), {**TRUE, "pneumatics.valve_time_constant": 0.02,
                                                                 "pneumatics.valve_dead_time": 0.03})
    keys = ["pneumatics.valve_time_constant", "pneumatics.valve_dead_time"]
    result = pamarm.identify([angle_only], rig=start, params=keys, starts=1, max_nfev=25)
    assert set(result.not_identifiable) == set(keys), result.estimates
    assert all("correlated with" in reason or "wider than" in reason for reason in result.not_identifiable.values())
    dead = result.estimates["pneumatics.valve_dead_time"]
    assert dead["ci95"][1] - dead["ci95"][0] >= 0.001 - 1e-12  # at least two whole samples in the profile's interval
    for key in keys:
        low, high = result.estimates[key]["ci95"]
        assert low <= TRUE[key] <= high, key
    assert abs(result.correlation.loc[keys[0], keys[1]]) > 0.9  # the two move together


def test_the_noise_level_is_estimated_from_the_log():
    rng = np.random.default_rng(0)
    t = np.arange(3000) * 1e-3
    smooth = 1.0 - np.exp(-t / 0.2)
    sigma, how = I.estimate_noise(smooth + 0.01 * rng.standard_normal(t.size), t, 1e-6)
    assert sigma == pytest.approx(0.01, rel=0.1) and "second differences" in how
    t2 = np.arange(-500, 3000) * 1e-3
    sigma, how = I.estimate_noise(np.where(t2 < 0, 0.0, 1.0) + 0.02 * rng.standard_normal(t2.size), t2, 1e-6)
    assert sigma == pytest.approx(0.02, rel=0.1) and how == "pre-step samples"
    assert I.estimate_noise(smooth, t, 0.5)[0] == 0.5  # a noise-free channel gets the floor


# bad input -----------------------------------------------------------------------------------------


def _csv(path, rows, header="time_s,theta_deg,p_cmd_flexor_kpa,p_cmd_extensor_kpa,brake_cmd_v"):
    path.write_text(header + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows))
    return path


def _rows(n=200, dt=0.001):
    return [[round(k * dt, 6), 0.1 * k, 150.0, 90.0, 0.0] for k in range(n)]


@pytest.mark.parametrize("make, expect", [
    (lambda p: _csv(p, [r[:2] + r[3:] for r in _rows()], "time_s,theta_deg,p_cmd_extensor_kpa,brake_cmd_v"),
     r"bad\.csv:1: the required column 'p_cmd_flexor_kpa' is missing"),
    (lambda p: _csv(p, _rows()[:50] + [_rows()[48]] + _rows()[51:]), r"bad\.csv:52: column time_s: .* does not increase"),
    (lambda p: _csv(p, _rows()[:100] + _rows()[110:]), r"bad\.csv:102: column time_s: a gap of 11 control periods"),
    (lambda p: _csv(p, _rows(dt=0.002)), r"bad\.csv:3: column time_s: the samples are 0\.002 s apart .* 0\.001 s"),
    (lambda p: _csv(p, _rows()[:20] + [[0.02, "nan", 150.0, 90.0, 0.0]] + _rows()[21:]),
     r"bad\.csv:22: column theta_deg: 'nan' is not finite"),
    (lambda p: _csv(p, _rows(20)), r"bad\.csv: 20 samples; at least 50 are needed"),
    (lambda p: _csv(p, [[0.0005 + r[0]] + r[1:] for r in _rows()][:1] + _rows()[1:100]
                    + [[0.1004, 1, 150, 90, 0]] + _rows()[101:]), r"bad\.csv:\d+: column time_s: .* off the control grid"),
])
def test_a_bad_log_is_one_line_naming_file_line_column_and_problem(tmp_path, capsys, make, expect):
    import re

    bad = make(tmp_path / "bad.csv")
    code = main(["identify", str(bad), "--rig", "tomori2013", "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert re.search(expect, err[0]), err[0]
    assert not (tmp_path / "out" / "rig.toml").exists()


@pytest.mark.parametrize("params, expect", [
    ("pneumatics.no_such_key", "--params pneumatics.no_such_key: not a rig key"),
    ("brake.driver", "--params brake.driver: is a choice, not a real number"),
    ("muscle.n_segments", "--params muscle.n_segments: is an integer"),
    ("arm.joint_damping,arm.joint_damping", "a key is named twice"),
])
def test_a_parameter_that_cannot_be_fitted_is_refused(tmp_path, capsys, logs, params, expect):
    code = main(["identify", str(logs[0]), "--params", params, "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and expect in err[0], err


def test_a_csv_log_needs_a_rig_and_a_folder_needs_a_log_file(tmp_path, capsys):
    log = _csv(tmp_path / "log.csv", _rows())
    assert main(["identify", str(log), "--out", str(tmp_path / "o1"), "--quiet"]) == 2
    assert "give the rig it was recorded on (--rig)" in capsys.readouterr().err
    assert main(["simulate", "--inputs", str(log), "--rig", "tomori2013", "--duration", "1", "--quiet"]) == 2
    assert "--duration 1: a replay lasts as long as its log" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["simulate", "--inputs", str(tmp_path / "empty"), "--quiet"]) == 2
    assert "no run.csv or timeseries.csv in this folder" in capsys.readouterr().err
    with pytest.raises(pamarm.ParameterError, match="give the rig it was recorded on \\(rig=\\)"):
        pamarm.identify([log])
    with pytest.raises(pamarm.ParameterError, match="logs = "):
        pamarm.identify(str(log))


# bench sub-fits ------------------------------------------------------------------------------------


def test_the_brake_bench_gives_a_torque_map_with_intervals(tmp_path):
    rng = np.random.default_rng(1)
    volts = np.repeat(np.linspace(0, 5, 11), 6)
    speed = np.tile([0, 0.5, 1, 2, 3, 4], 11)
    truth = lambda v: 0.05 + 5.5 * (v / 5) ** 1.3  # noqa: E731
    torque = truth(volts) + 0.08 * speed + 0.02 * rng.standard_normal(volts.size)
    bench = tmp_path / "brake.csv"
    bench.write_text("# an MR brake on a dynamometer\nvoltage_v,torque_nm,speed_rad_s\n"
                     + "".join(f"{v:.4f},{t:.5f},{w:.3f}\n" for v, t, w in zip(volts, torque, speed)))
    result = pamarm.identify(brake_bench=bench, out=tmp_path / "out")
    fit = result.bench[0]
    assert fit.viscous == pytest.approx(0.08, rel=0.05)
    assert fit.viscous_ci[0] <= 0.08 <= fit.viscous_ci[1]
    inside = [(lo <= truth(v) + 0.03 and truth(v) - 0.03 <= hi) for v, (lo, hi) in zip(fit.knots, fit.torque_ci)]
    assert all(inside)  # the map between knots is linear: the truth is within its interval and that error
    assert np.all(np.diff(fit.torque) >= 0)
    rig = pamarm.load_rig(tmp_path / "out" / "rig.toml")
    assert rig.brake.torque_map == "table" and rig.brake.map_voltage[-1] == rig.brake.max_voltage
    assert (tmp_path / "out" / "brake_map.png").stat().st_size > 1000


def test_the_muscle_bench_fits_the_static_model(tmp_path):
    import dataclasses

    from pamarm.study.bench_fit import muscle_forces

    base = pamarm.load_rig().muscle
    truth = dataclasses.replace(base, elastic_modulus=base.elastic_modulus * 1.25, rest_radius=base.rest_radius * 1.06)
    rng = np.random.default_rng(2)
    p = np.repeat([100e3, 200e3, 300e3, 400e3], 10)
    e = np.tile(np.linspace(0.02, 0.3, 10), 4)
    f = muscle_forces(truth, p, e) + 0.5 * rng.standard_normal(p.size)
    keep = f > 1.0
    bench = tmp_path / "muscle.csv"
    bench.write_text("pressure_kpa,contraction,force_n\n"
                     + "".join(f"{a / 1e3:g},{b:.5f},{c:.4f}\n" for a, b, c in zip(p[keep], e[keep], f[keep])))
    fit = pamarm.identify(muscle_bench=bench).bench[0]
    for key in ("elastic_modulus", "rest_radius"):
        true = getattr(truth, key)
        assert fit.values_[key] == pytest.approx(true, rel=0.03), key
        assert fit.ci[key][0] <= true <= fit.ci[key][1], key
    bad = tmp_path / "bad.csv"
    bad.write_text("pressure_kpa,force_n\n100,10\n")
    with pytest.raises(pamarm.ParameterError, match="the required column contraction or contraction_pct"):
        pamarm.identify(muscle_bench=bad)


def test_intervals_widen_for_residuals_correlated_in_time():
    rng = np.random.default_rng(3)
    n = 4000
    t = np.linspace(0, 1, n)
    jac = np.column_stack([np.ones(n), t])
    white = rng.standard_normal(n)
    slow = np.convolve(rng.standard_normal(n + 49), np.ones(50) / np.sqrt(50), mode="valid")  # unit variance, correlated
    plain = np.linalg.inv(jac.T @ jac)
    cov_white = I.robust_covariance(jac, white, [n], 1.0)
    cov_slow = I.robust_covariance(jac, slow, [n], 1.0)
    assert np.allclose(np.diag(cov_white), np.diag(plain), rtol=0.3)
    assert np.all(np.diag(cov_slow) > 3.0 * np.diag(plain))  # about 50 times fewer independent samples
