import math
import subprocess
import sys

import numpy as np
import pytest

from pamarm.io.measured import KNOWN_COLUMNS, MeasuredRunError, load_measured_run
from pamarm.io.output import write_result
from pamarm.sim.engine import simulate

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def short_run(rig):
    return simulate(rig.replace(sim={"duration": 0.8}))


def test_round_trip_of_a_simulate_result_is_si_and_exact_to_csv_precision(short_run, tmp_path):
    write_result(short_run, tmp_path)
    m = load_measured_run(tmp_path / "timeseries.csv")
    assert m.source == str(tmp_path / "timeseries.csv")
    assert len(m) == len(short_run)
    np.testing.assert_allclose(m.time, short_run.time, rtol=1e-9, atol=1e-12)
    # degrees and kPa in the file, rad and Pa in memory
    np.testing.assert_allclose(m["theta"], short_run["theta"], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(m["p_flexor"], short_run["p_flexor"], rtol=1e-8)
    np.testing.assert_allclose(m["work_brake"], short_run["work_brake"], rtol=1e-8, atol=1e-12)
    assert set(m.columns) == set(short_run.names)


def test_only_time_and_angle_are_required_and_comments_are_metadata(tmp_path):
    p = tmp_path / "rig_log.csv"
    p.write_text("# rig: bench A\n# operator = someone\n#free comment without a key\n"
                 "time_s, theta_deg , p_flexor_kpa\n"
                 "-0.002,0,90\n\n-0.001,0,90\n# a comment between samples\n0,0,91\n0.001,0.5,92\n0.002,1.5,93\n")
    m = load_measured_run(p)
    assert set(m.columns) == {"time", "theta", "p_flexor"}
    assert m.metadata == {"rig": "bench A", "operator": "someone"}
    np.testing.assert_allclose(m["theta"], np.array([0, 0, 0, 0.5, 1.5]) * DEG)
    np.testing.assert_allclose(m["p_flexor"], [90e3, 90e3, 91e3, 92e3, 93e3])
    after = m.after_step()
    np.testing.assert_allclose(after.time, [0, 0.001, 0.002])
    assert "omega" not in m
    with pytest.raises(KeyError, match="has no signal 'omega'"):
        m["omega"]


GOOD_HEADER = "time_s,theta_deg\n"


@pytest.mark.parametrize(
    "text,needles",
    [
        ("time_s,theta_rad\n0,0\n1,1\n", [":1:", "unknown column 'theta_rad'", "known columns: time_s, theta_deg"]),
        ("time_s,p_flexor_kpa\n0,0\n1,1\n", [":1:", "required column 'theta_deg' is missing"]),
        ("time_s,theta_deg,theta_deg\n0,0,0\n1,1,1\n", [":1:", "'theta_deg' appears twice"]),
        ("time_s,,theta_deg\n0,0,0\n", [":1:", "empty column name"]),
        (GOOD_HEADER + "0,0\n0.1\n", [":3:", "expected 2 values", "got 1"]),
        (GOOD_HEADER + "0,0\n0.1,abc\n", [":3:", "column theta_deg", "'abc' is not a number"]),
        (GOOD_HEADER + "0,0\n0.1,nan\n", [":3:", "column theta_deg", "'nan' is not finite"]),
        (GOOD_HEADER + "0,0\ninf,1\n", [":3:", "column time_s", "'inf' is not finite"]),
        (GOOD_HEADER + "0,0\n0.1,1\n0.1,2\n", [":4:", "0.1 s does not increase", "strictly increasing"]),
        (GOOD_HEADER + "0,0\n0.2,1\n0.1,2\n", [":4:", "0.1 s does not increase (previous sample 0.2 s)"]),
        ("# only comments\n\n", ["no header line"]),
        (GOOD_HEADER, [":1:", "not followed by any data"]),
        (GOOD_HEADER + "-0.2,0\n-0.1,0\n0,0\n", ["fewer than two samples at or after time 0"]),
    ],
)
def test_malformed_runs_fail_with_one_line_naming_line_column_value(tmp_path, text, needles):
    p = tmp_path / "run.csv"
    p.write_text(text)
    with pytest.raises(MeasuredRunError) as info:
        load_measured_run(p)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(p))
    for needle in needles:
        assert needle in msg, msg
    assert isinstance(info.value, ValueError)


def test_unreadable_files(tmp_path):
    with pytest.raises(MeasuredRunError, match="no such file"):
        load_measured_run(tmp_path / "missing.csv")
    with pytest.raises(MeasuredRunError, match="is a directory"):
        load_measured_run(tmp_path)
    (tmp_path / "bin.csv").write_bytes(b"time_s,theta_deg\n\xff\xfe\x00")
    with pytest.raises(MeasuredRunError, match="not valid UTF-8"):
        load_measured_run(tmp_path / "bin.csv")


def test_every_timeseries_column_is_known():
    from pamarm.sim import signals as S

    assert list(KNOWN_COLUMNS) == [s[2] for s in S.SIGNALS]
    assert KNOWN_COLUMNS["theta_deg"] == ("theta", pytest.approx(DEG))
    assert KNOWN_COLUMNS["p_extensor_kpa"] == ("p_extensor", pytest.approx(1e3))


def test_reproduce_rejects_a_bad_experiment_before_writing_anything(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,theta_deg\n0,0\n0.1,oops\n")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "pamarm.cli", "reproduce", "--experiment", str(bad), "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.csv:3: column theta_deg: 'oops' is not a number" in lines[0], p.stderr
    assert not out.exists()
