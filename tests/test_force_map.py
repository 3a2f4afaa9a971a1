"""The ``table`` muscle model: a force map fitted per contraction as F = a(ε) P − b(ε), its
interpolation error against a map made from the McKibben model, the map's validation, and the CSV
format and its loading from a rig file."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pamarm.cli import main
from pamarm.io.config import load_rig, rig_from_toml, rig_to_toml
from pamarm.io.force_map import ForceMapError, read_force_map, write_force_map
from pamarm.models import mckibben as MK
from pamarm.models.force_map import fit_force_map, force_map_of
from pamarm.models.muscles import mckibben_muscle
from pamarm.params import ParameterError, rig_from_dict

DEG = math.pi / 180.0
PRESSURES = np.arange(50e3, 500e3 + 1, 50e3)

#: The interpolation error stated in docs/muscles.md for a map of the mckibben_lab muscle with
#: curves every 50 kPa and points every 0.02 in contraction (a datasheet-like digitisation), over
#: the table's range 1e-4 to 0.26: force within 1e-5 of the map's largest force, the pressure
#: area within 1e-4, the stiffness slope Ka within 0.5 %, the volume within 1e-5 (relative).
FORCE_ERROR, AREA_ERROR, SLOPE_ERROR, VOLUME_ERROR = 1e-5, 1e-4, 5e-3, 1e-5


@pytest.fixture(scope="module")
def lab():
    return load_rig("mckibben_lab")


def mckibben_map(rig, spacing, pressures=PRESSURES, top=0.30):
    m = mckibben_muscle(rig.muscle)
    contractions = np.round(np.arange(0.0, top + 1e-9, spacing), 9)
    return force_map_of(lambda p, e: MK.force(p, e, m), pressures, contractions)


def table_rig(rig, columns, eps_max=0.26, tolerance=0.01):
    d = rig.to_dict()
    keep = ("rest_radius", "rest_length", "fibre_stiffness", "muscles_per_side", "eps_min", "table_points")
    muscle = {k: d["muscle"][k] for k in keep}
    p, e, f = columns
    muscle.update(model="table", map_pressure=p, map_contraction=e, map_force=f, map_tolerance=tolerance,
                  eps_max=eps_max)
    d["muscle"] = muscle
    return rig_from_dict(d)


def _errors(lab, spacing):
    from pamarm.sim.engine import muscle_table

    columns = mckibben_map(lab, spacing)
    t = muscle_table(table_rig(lab, columns).muscle)
    m = mckibben_muscle(lab.muscle)
    e = t.eps
    force = max(np.max(np.abs(t.force(p, e) - MK.force(p, e, m))) for p in np.linspace(0, 5e5, 11)) / max(columns[2])
    area = np.max(np.abs(t.area - MK.pressure_area(e, m)) / MK.pressure_area(e, m))
    slope = np.max(np.abs(t.area_slope - MK.area_slope(e, m)) / MK.area_slope(e, m))
    volume = np.max(np.abs(t.volume - MK.volume(e, m)) / MK.volume(e, m))
    return t, force, area, slope, volume


def test_table_reproduces_a_map_made_from_the_mckibben_model(lab):
    t, force, area, slope, volume = _errors(lab, 0.02)
    assert force < FORCE_ERROR and area < AREA_ERROR and slope < SLOPE_ERROR and volume < VOLUME_ERROR, \
        (force, area, slope, volume)
    # the map is affine in pressure (the McKibben force is), so the fit misses its points by rounding
    # and the linear interpolation of a, b between the table's nodes only
    assert t.fit_residual < 1e-4
    # the bladder's stiffness comes back as kb = -k_b (the McKibben table's)
    inner = slice(100, 1800)
    assert np.allclose(t.resistance_slope[inner], -300.0, atol=0.05 * 300.0)


def test_interpolation_error_falls_with_the_maps_spacing(lab):
    """PCHIP interpolation: error of order h^3 in the force and h^2 or better in its slope."""
    coarse, fine = _errors(lab, 0.02), _errors(lab, 0.01)
    assert fine[1] < coarse[1] / 4
    assert fine[3] < coarse[3] / 3


def test_the_virtual_work_volume_grows_with_the_pressure_area(lab):
    t, *_ = _errors(lab, 0.02)
    step = (t.eps_max - t.eps_min) / (t.n - 1)
    dvdx = np.diff(t.volume) / (step * t.total_length)
    np.testing.assert_allclose(dvdx, 0.5 * (t.area[1:] + t.area[:-1]), rtol=1e-10)  # rounding of the sums
    # the rest cylinder, plus the pressure area held over [0, eps_min]
    assert t.volume[0] == pytest.approx(math.pi * 0.006**2 * 0.25 + 0.25 * t.eps_min * t.area[0], rel=1e-12)


def test_a_map_not_affine_in_pressure_is_fitted_with_its_residual_bounded(lab):
    """F = g(ε) P² / P_ref is not affine in P: the least-squares fit's misfit is reported, and a
    tolerance below it is a clear error."""
    contractions = np.round(np.arange(0.0, 0.301, 0.02), 9)
    g = lambda e: 900.0 * (1 - e / 0.35)  # noqa: E731
    p, e, f = [], [], []
    for pressure in PRESSURES:
        for c in contractions:
            p.append(float(pressure)), e.append(float(c)), f.append(float(g(c) * (pressure / 5e5) ** 2))
    _, _, _, residual, worst = fit_force_map(p, e, f, eps_min=1e-4, eps_max=0.3, n=2000)
    # the least-squares misfit at one contraction, computed directly
    # (largest at the lowest contraction in the table's range, 0.02, where g is largest)
    x = np.array(PRESSURES)
    y = g(0.02) * (x / 5e5) ** 2
    a, b = np.polyfit(x, y, 1)
    direct = np.max(np.abs(y - (a * x + b)))
    assert residual == pytest.approx(direct, rel=1e-3)
    assert worst[1] == pytest.approx(0.02)
    peak = max(f)
    ok = table_rig(lab, (p, e, f), eps_max=0.3, tolerance=2 * residual / peak)
    from pamarm.sim.engine import muscle_table

    assert muscle_table(ok.muscle).fit_residual == pytest.approx(residual)
    with pytest.raises(ParameterError, match=r"muscle.map_force is not affine in pressure within "
                                             r"muscle.map_tolerance = 0.01: the fit .* misses the point"):
        muscle_table(table_rig(lab, (p, e, f), eps_max=0.3, tolerance=0.01).muscle)


def _curve_map(curves):
    p, e, f = [], [], []
    for pressure, points in curves.items():
        for c, force in points:
            p.append(pressure), e.append(c), f.append(force)
    return p, e, f


GOOD = {1e5: [(0.0, 100.0), (0.04, 80.0), (0.08, 60.0), (0.12, 40.0), (0.16, 20.0)],
        2e5: [(0.0, 220.0), (0.04, 180.0), (0.08, 140.0), (0.12, 100.0), (0.16, 60.0)]}


@pytest.mark.parametrize("change,pattern", [
    ({1e5: GOOD[1e5][:3]}, r"too sparse: the curve at 100 kPa has 3 point\(s\) with positive force, at least 4"),
    ({3e5: None}, r"too sparse: 1 pressure curve\(s\) with positive force, at least 2"),
    ({1e5: GOOD[1e5][:2] + GOOD[1e5][3:] + [(0.2, 10.0)]}, r"too sparse: the curve at 100 kPa has no point between "
                                                         r"contraction 0.04 and 0.12; allowed gap at most 0.05"),
    ({2e5: [(0.0, 220.0), (0.04, 180.0), (0.08, 50.0), (0.12, 100.0), (0.16, 60.0)]},
     r"not monotone in pressure: at contraction 0.08 the force is 60 N at 100 kPa but 50 N at 200 kPa"),
    ({1e5: [(0.0, 100.0), (0.04, 0.0), (0.08, 60.0), (0.12, 40.0), (0.16, 20.0), (0.2, 10.0)]},
     r"the curve at 100 kPa is zero at contraction 0.04 but pulls at a larger contraction"),
    ({1e5: GOOD[1e5] + [(0.16, 21.0)]}, r"the curve at 100 kPa has two points at contraction 0.16"),
])
def test_unusable_maps_are_clear_errors(lab, change, pattern):
    curves = dict(GOOD)
    for k, v in change.items():
        if v is None:
            curves.pop(2e5)
        else:
            curves[k] = v
    with pytest.raises(ParameterError, match=pattern):
        table_rig(lab, _curve_map(curves), eps_max=0.15)


def test_the_table_range_must_be_covered_by_two_curves(lab):
    curves = dict(GOOD)
    curves[1e5] = [(0.0, 100.0), (0.03, 85.0), (0.06, 70.0), (0.09, 55.0), (0.12, 0.0)]
    with pytest.raises(ParameterError, match=r"must lie inside the contraction range the force map covers with at "
                                             r"least 2 pulling pressure curves, \[0, 0.09\]"):
        table_rig(lab, _curve_map(curves), eps_max=0.15)
    with pytest.raises(ParameterError, match=r"equal lengths"):
        table_rig(lab, ([1e5, 2e5], [0.0], [1.0, 2.0]))
    # a third curve fading out inside the range keeps a and b continuous
    curves[3e5] = [(0.0, 340.0), (0.04, 280.0), (0.08, 220.0), (0.12, 160.0), (0.16, 100.0)]
    curves[1e5] = [(0.0, 100.0), (0.04, 80.0), (0.08, 60.0), (0.1, 0.0)]
    from pamarm.sim.engine import muscle_table

    with pytest.raises(ParameterError, match="too sparse"):  # 3 positive points
        table_rig(lab, _curve_map(curves), eps_max=0.15)
    curves[1e5] = [(0.0, 100.0), (0.02, 90.0), (0.04, 80.0), (0.06, 70.0), (0.08, 60.0), (0.1, 0.0)]
    t = muscle_table(table_rig(lab, _curve_map(curves), eps_max=0.15, tolerance=0.05).muscle)
    assert np.max(np.abs(np.diff(t.area))) < 20 * np.median(np.abs(np.diff(t.area)))


def test_csv_round_trip_and_units(tmp_path, lab):
    p, e, f = mckibben_map(lab, 0.05)
    path = tmp_path / "map.csv"
    write_force_map(path, p, e, f, comment="made from the mckibben_lab muscle")
    back = read_force_map(path)
    assert back["map_contraction"] == e and back["map_force"] == f
    np.testing.assert_allclose(back["map_pressure"], p, rtol=1e-15)
    alt = tmp_path / "bar.csv"
    alt.write_text("# a comment\n\nforce_n,contraction_pct,pressure_bar\n150.5,2.5,1.5\n")
    back = read_force_map(alt)
    assert back["map_pressure"] == [150000.0] and back["map_force"] == [150.5]
    assert back["map_contraction"] == [pytest.approx(0.025, rel=1e-15)]


@pytest.mark.parametrize("text,pattern", [
    ("pressure_kpa,strain,force_n\n", r"unknown column 'strain'; known columns: pressure_pa"),
    ("pressure_kpa,pressure_bar,force_n\n", r"columns 'pressure_kpa' and 'pressure_bar' both give the pressure"),
    ("pressure_kpa,force_n\n1,2\n", r"the header has no contraction column"),
    ("pressure_kpa,contraction,force_n\n100,0.1\n", r":2: expected 3 values"),
    ("pressure_kpa,contraction,force_n\n100,0.1,lots\n", r":2: column force_n: 'lots' is not a number"),
    ("pressure_kpa,contraction,force_n\n100,nan,1\n", r":2: column contraction: 'nan' is not finite"),
    ("pressure_kpa,contraction,force_n\n", r"not followed by any point"),
    ("# only a comment\n", r"no header line"),
])
def test_bad_csv_is_one_clear_line(tmp_path, text, pattern):
    path = tmp_path / "map.csv"
    path.write_text(text)
    with pytest.raises(ForceMapError, match=pattern):
        read_force_map(path)


def table_rig_folder(tmp_path, lab, map_text=None):
    """A rig folder whose rig.toml names force_map = "map.csv" beside it."""
    columns = mckibben_map(lab, 0.02)
    rig = table_rig(lab, columns)
    d = rig.to_dict()
    for k in ("map_pressure", "map_contraction", "map_force"):
        del d["muscle"][k]
    import tomli_w

    text = tomli_w.dumps(d).replace("[muscle]\n", '[muscle]\nforce_map = "map.csv"\n', 1)
    folder = tmp_path / "table_rig"
    folder.mkdir(parents=True)
    (folder / "rig.toml").write_text(text)
    if map_text is None:
        write_force_map(folder / "map.csv", *columns)
    else:
        (folder / "map.csv").write_text(map_text)
    return folder, rig


def test_rig_file_reads_its_map_and_the_resolved_rig_carries_it(tmp_path, lab):
    folder, rig = table_rig_folder(tmp_path, lab)
    loaded = load_rig(folder / "rig.toml")
    assert loaded.muscle.model == "table" and len(loaded.muscle.map_force) == len(rig.muscle.map_force)
    np.testing.assert_allclose(loaded.muscle.map_pressure, rig.muscle.map_pressure, rtol=1e-15)
    # the resolved rig (a run's config.toml) holds the map itself and loads anywhere
    again = rig_from_toml(rig_to_toml(loaded))
    assert again == loaded
    assert load_rig(folder) == loaded  # --rig takes the folder too
    both = (folder / "rig.toml").read_text().replace('force_map = "map.csv"\n', 'force_map = "map.csv"\nmap_force = [1.0]\n')
    (folder / "both.toml").write_text(both)
    with pytest.raises(ParameterError, match=r"muscle.force_map and muscle.map_force are both given"):
        load_rig(folder / "both.toml")


def test_cli_runs_a_table_rig_and_rejects_a_bad_map_in_one_line(tmp_path, lab, capsys):
    folder, _ = table_rig_folder(tmp_path, lab)
    assert main(["simulate", "--rig", str(folder), "--duration", "0.3", "--json"]) == 0
    capsys.readouterr()
    bad, _ = table_rig_folder(tmp_path / "bad", lab, map_text="pressure_kpa,contraction,force_n\n100,0,10\n200,0,20\n")
    assert main(["simulate", "--rig", str(bad), "--duration", "0.3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too sparse" in err[0] and "Traceback" not in err[0]
    missing, _ = table_rig_folder(tmp_path / "missing", lab)
    (missing / "map.csv").unlink()
    assert main(["simulate", "--rig", str(missing), "--duration", "0.3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "muscle.force_map" in err[0] and "no such file" in err[0]


@st.composite
def _maps(draw):
    """Maps near a real one (curves of a muscle that weakens with contraction, with noise, gaps and
    slack ends) and plain junk points."""
    if draw(st.integers(0, 4)) == 0:
        points = draw(st.lists(st.tuples(st.sampled_from([0.0, 5e4, 1e5, 2e5, 3e5, 6e5]), st.floats(0.0, 0.4),
                                         st.floats(0.0, 2000.0)), max_size=40))
        return tuple(list(c) for c in zip(*points)) if points else ([], [], [])
    clean = draw(st.booleans())  # a usable map (mostly), or one with the defects of real data
    p, e, f = [], [], []
    area, resistance = draw(st.floats(1e-3, 3e-3)), draw(st.floats(0.0, 30.0))
    levels = [2e5, 3e5, 4e5, 6e5] if clean else [5e4, 1e5, 2e5, 3e5, 4e5, 6e5]
    for pressure in draw(st.lists(st.sampled_from(levels), min_size=2 if clean else 1, max_size=4, unique=True)):
        step = draw(st.sampled_from([0.01, 0.02, 0.04] if clean else [0.01, 0.02, 0.04, 0.06]))  # 0.06: too sparse
        full = int(round(0.32 / step)) + 1
        for k in range(full if clean or draw(st.integers(0, 5)) else draw(st.integers(2, full))):  # some cut short
            c = k * step
            noise = draw(st.floats(-0.01, 0.01) if clean else st.floats(-0.05, 0.05))
            p.append(pressure), e.append(c)
            f.append(max(0.0, area * pressure * (1 - c / 0.3) * (1 + noise) - resistance))
    return p, e, f


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(columns=_maps(), top=st.floats(0.1, 0.25))
def test_any_map_is_a_table_or_one_clear_error(lab, columns, top):
    """Random maps (any pressures, contractions and forces): the rig is refused with a ParameterError,
    or it gives a table with a positive pressure area, a finite stiffness and a rising volume."""
    from pamarm.sim.engine import muscle_table

    try:
        t = muscle_table(table_rig(lab, columns, eps_max=top, tolerance=0.5).muscle)
    except ParameterError as exc:
        assert "muscle." in str(exc) and "\n" not in str(exc)
        event("refused: " + str(exc)[:60])
        return
    event("a table")
    assert np.all(t.area > 0) and np.all(np.isfinite(t.area_slope)) and np.all(np.isfinite(t.resistance_slope))
    assert np.all(np.diff(t.volume) > 0)


@settings(max_examples=200, deadline=None)
@given(text=st.text(alphabet="pressure_kpacontrif,0123456789.-e\n# ", max_size=200))
def test_csv_reader_raises_only_its_own_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "map.csv"
    path.write_text(text)
    try:
        out = read_force_map(path)
    except ForceMapError as exc:
        assert "\n" not in str(exc)
        return
    assert len(out["map_pressure"]) == len(out["map_contraction"]) == len(out["map_force"]) > 0
