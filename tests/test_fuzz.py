"""Fuzzing the loaders (hypothesis): the rig-file loader, ``--set`` overrides and the measured-run
CSV loader either succeed or raise the project's own errors, never anything else."""

import math
import os
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pamarm.io.config import builtin_rig_path, load_rig, parse_overrides, rig_from_toml
from pamarm.io.measured import MeasuredRunError, load_measured_run
from pamarm.params import SECTIONS, PamarmError, Rig, rig_from_dict

RIG_TEXT = builtin_rig_path().read_text()
RIG_BYTES = RIG_TEXT.encode()
#: examples per fuzz test; raise it for a longer campaign, e.g. PAMARM_FUZZ_EXAMPLES=20000
FUZZ = settings(max_examples=int(os.environ.get("PAMARM_FUZZ_EXAMPLES", "300")), suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@st.composite
def mutated(draw, original: bytes):
    """``original`` with a few random byte edits (delete, insert, replace, duplicate a span)."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "delete" and data:
            del data[i:i + draw(st.integers(1, 20))]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8) | st.sampled_from(
                [b"=", b"[", b"]", b"\"", b"\n", b"nan", b"inf", b"-", b"1e999", b"\x00", b"\xff", b"[muscle]\n"]))
        elif op == "replace" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "duplicate" and data:
            j = min(len(data), i + draw(st.integers(1, 200)))
            data[j:j] = data[i:j]
    return bytes(data)


def _load_bytes(tmp_path, payload):
    path = tmp_path / "rig.toml"
    path.write_bytes(payload)
    return load_rig(path)


@FUZZ
@given(payload=mutated(RIG_BYTES))
def test_rig_loader_mutations_raise_only_project_errors(tmp_path, payload):
    try:
        rig = _load_bytes(tmp_path, payload)
    except PamarmError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert isinstance(rig, Rig)


# any TOML-like value
_scalars = (st.none() | st.booleans() | st.integers(-10**20, 10**20) | st.floats(allow_nan=True, allow_infinity=True)
            | st.text(max_size=10))
_values = st.recursive(_scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
                       max_leaves=8)


@st.composite
def rig_dicts(draw):
    """The built-in rig as a dict with random keys replaced, removed or added (any value type)."""
    base = load_rig().to_dict()
    for _ in range(draw(st.integers(1, 5))):
        section = draw(st.sampled_from(list(SECTIONS) + ["extra"]))
        table = base.setdefault(section, {}) if section in base or draw(st.booleans()) else None
        if not isinstance(table, dict):
            continue
        op = draw(st.sampled_from(["replace", "remove", "add", "section"]))
        keys = sorted(table) if isinstance(table, dict) else []
        if op == "replace" and keys:
            table[draw(st.sampled_from(keys))] = draw(_values)
        elif op == "remove" and keys:
            del table[draw(st.sampled_from(keys))]
        elif op == "add":
            table[draw(st.text(string.ascii_lowercase + "_", min_size=1, max_size=8))] = draw(_values)
        elif op == "section":
            base[section] = draw(_values)
    return base


@FUZZ
@given(data=rig_dicts())
def test_rig_from_dict_raises_only_parameter_errors(data):
    try:
        rig = rig_from_dict(data)
    except PamarmError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert isinstance(rig, Rig)


@FUZZ
@given(text=st.text(max_size=400))
@example("[muscle]\nsegment_length = 1e400\n")
@example("a = 1\n" * 3)
def test_arbitrary_text_as_rig_raises_only_project_errors(text):
    try:
        rig_from_toml(text, "fuzz.toml")
    except PamarmError:
        return


@FUZZ
@given(items=st.lists(st.text(string.printable, max_size=40), max_size=4))
@example(["sim.dt=1e-4"])
@example(["=", ".=", "sim.=1", ".dt=1", "sim.dt.x=1"])
@example(["brake.map_voltage=,,,"])
@example(["sensors.seed=1e300"])
@example(["muscle.n_segments=nan"])
def test_set_overrides_raise_only_project_errors(rig, items):
    try:
        changes = parse_overrides(items)
        rig.replace(**changes)
    except PamarmError as exc:
        assert str(exc) and "\n" not in str(exc)


# --- measured-run CSV ------------------------------------------------------------------------
VALID_CSV = ("# rig: tomori2013\n"
             "time_s,theta_deg,omega_rad_s,p_flexor_kpa\n"
             + "".join(f"{t:.3f},{60 * (1 - math.exp(-5 * t)):.6f},{300 * math.exp(-5 * t):.6f},{100 + t:.3f}\n"
                       for t in np.arange(-0.01, 0.05, 0.001)))


def test_valid_csv_loads():
    # the fuzz below starts from a file that loads
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run.csv"
        path.write_text(VALID_CSV)
        run = load_measured_run(path)
    assert len(run) == 60 and run.metadata["rig"] == "tomori2013"
    assert run["theta"][-1] == pytest.approx(math.radians(60 * (1 - math.exp(-5 * 0.049))), rel=1e-6)


@FUZZ
@given(payload=mutated(VALID_CSV.encode()))
@example(b"time_s,theta_deg\n0," + b"1" * 200_000 + b"\n0.1,2\n")
@example(b'time_s,theta_deg\n0,"1\n0.1,2\n')
@example(b"time_s,theta_deg\r\n0,1\r\n0.1,2\r\n")
@example(b"\xef\xbb\xbftime_s,theta_deg\n0,1\n0.1,2\n")
@example(b"time_s,theta_deg\n0,1\n0.1,1e400\n")
@example(b"time_s,theta_deg\n0,1\n0.1,0x10\n")
@example(b"time_s,theta_deg\n0,1\n0.1,1_000\n")
def test_csv_loader_mutations_raise_only_measured_run_errors(tmp_path, payload):
    path = tmp_path / "run.csv"
    path.write_bytes(payload)
    try:
        run = load_measured_run(path)
    except MeasuredRunError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert len(run) >= 2
    for values in run.columns.values():
        assert np.all(np.isfinite(values))
    assert np.all(np.diff(run.time) > 0)


@FUZZ
@given(text=st.text(string.printable + "é\x00", max_size=300))
def test_arbitrary_text_as_csv_raises_only_measured_run_errors(tmp_path, text):
    path = tmp_path / "run.csv"
    path.write_text(text, encoding="utf-8")
    try:
        load_measured_run(path)
    except MeasuredRunError:
        pass
