import dataclasses

import numpy as np
import pytest

from pamarm.models import muscle as M
from pamarm.sim.engine import muscle_table

GEOM = M.MuscleGeometry(segment_length=0.0623, n_segments=3, rest_radius=0.00615, wall_thickness=0.23e-3,
                        elastic_modulus=0.8e6)

# model_spec §3.3 reference table: eps, a [cm²], b [N], Ka [m], V [cm³], F@0.1 MPa, F@0.2 MPa
REFERENCE = [
    (0.02, 54.54, 70.5, 0.526, 56.1, 475, 1020),
    (0.05, 38.74, 66.8, 0.167, 81.4, 321, 708),
    (0.10, 28.10, 60.7, 0.083, 112.1, 220, 501),
    (0.15, 21.56, 54.6, 0.060, 135.1, 161, 377),
    (0.20, 16.52, 48.6, 0.049, 152.8, 117, 282),
    (0.25, 12.30, 42.6, 0.042, 166.2, 80, 203.5),
    (0.30, 8.64, 36.6, 0.037, 176.0, 50, 136),
]


@pytest.fixture(scope="module")
def table():
    return M.build_muscle_table(GEOM)


@pytest.mark.parametrize("row", REFERENCE, ids=lambda r: f"eps={r[0]}")
def test_reference_table_within_half_percent(table, row):
    eps, a, b, ka, v, f1, f2 = row
    ta, tb, tka, _, tv = table.interpolate(eps)
    # the reference is printed to 3-4 significant figures: compare within 0.5 % or the print rounding
    def close(x, ref, digits_abs):
        assert abs(x - ref) <= max(0.005 * abs(ref), digits_abs), (x, ref)

    close(ta * 1e4, a, 0.005)
    close(tb, b, 0.05)
    close(tka, ka, 0.0005)
    close(tv * 1e6, v, 0.05)
    close(float(table.force(1e5, eps)), f1, 0.5)
    close(float(table.force(2e5, eps)), f2, 0.5)


def test_small_contraction_limits(table):
    # b -> pi E t l0^2 / (5 r0) and the volume -> 3 pi r0^2 l0 as eps -> 0 (spec §3.3)
    b_limit = np.pi * 0.8e6 * 0.23e-3 * 0.0623**2 / (5 * 0.00615)
    assert table.resistance[0] == pytest.approx(b_limit, rel=1e-3)
    tiny = M.build_muscle_table(GEOM, eps_min=1e-9, eps_max=0.1, n=50)
    assert tiny.volume[0] == pytest.approx(3 * np.pi * 0.00615**2 * 0.0623, rel=1e-3)


def test_quadrature_equals_closed_form_for_linear_rubber():
    alpha = np.linspace(0.05, 1.5, 30)
    w_quad = M._arc_segment(alpha, GEOM)[2]
    np.testing.assert_allclose(w_quad, M.arc_rubber_energy_closed_form(alpha, GEOM), rtol=1e-10)


def test_stiffness_is_minus_force_slope(table):
    # K = -dF/dx: compare the tabulated Ka, kb with finite differences of a and b along x
    x = table.eps * table.total_length
    ka_fd = -np.gradient(table.area, x)
    kb_fd = -np.gradient(table.resistance, x)
    mid = slice(200, 1800)
    np.testing.assert_allclose(table.area_slope[mid], ka_fd[mid], rtol=1e-3)
    np.testing.assert_allclose(table.resistance_slope[mid], kb_fd[mid], rtol=1e-2)


@pytest.mark.parametrize("law", M.RUBBER_LAWS)
@pytest.mark.parametrize("profile", M.PROFILES)
def test_force_rises_with_pressure_and_falls_with_contraction(law, profile):
    t = M.build_muscle_table(dataclasses.replace(GEOM, rubber_law=law, profile=profile), n=400,
                             eps_max=0.3 if profile == "sine" else 0.36)
    eps = np.linspace(0.02, 0.28, 50)
    f_low, f_high = t.force(1.5e5, eps), t.force(2.5e5, eps)
    assert np.all(f_high > f_low)
    assert np.all(np.diff(f_high) < 0)
    assert np.all(np.diff(t.volume) > 0)  # contraction inflates the muscle


def test_rubber_laws_differ_as_specified():
    base = M.build_muscle_table(GEOM, n=300)
    plane = M.build_muscle_table(dataclasses.replace(GEOM, rubber_law="plane_strain"), n=300)
    np.testing.assert_allclose(plane.resistance, 4.0 / 3.0 * base.resistance, rtol=1e-10)
    np.testing.assert_allclose(plane.area, base.area, rtol=1e-12)  # geometry is the same


def test_unknown_choice_is_an_error():
    with pytest.raises(ValueError, match="rubber_law"):
        M.build_muscle_table(dataclasses.replace(GEOM, rubber_law="steel"), n=50)


def test_compiled_lookup_matches_numpy_interpolation(rig, table):
    t = muscle_table(rig.muscle)
    packed = t.packed()
    inv = (t.n - 1) / (t.eps_max - t.eps_min)
    for eps in (0.013, 0.0937, 0.2061, 0.31):
        got = M.table_row(packed, t.eps_min, inv, eps)
        np.testing.assert_allclose(got, [float(v) for v in t.interpolate(eps)], rtol=1e-12)


def test_fibre_spring_below_table(rig):
    t = muscle_table(rig.muscle)
    packed = t.packed()
    inv = (t.n - 1) / (t.eps_max - t.eps_min)
    f_at, *_ = M.muscle_state(packed, t.eps_min, t.eps_max, inv, 1e6, 0.1869, 1.0, 1e5, t.eps_min)
    f_below, _, dvdx, _ = M.muscle_state(packed, t.eps_min, t.eps_max, inv, 1e6, 0.1869, 1.0, 1e5, t.eps_min - 1e-3)
    assert f_below - f_at == pytest.approx(1e6 * 1e-3 * 0.1869, rel=1e-9)
    assert dvdx == 0.0
