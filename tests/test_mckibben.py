"""The McKibben muscle model (Chou–Hannaford with the Tondu–Lopez factor and a bladder term)
against its closed form, the braided cylinder's geometry and virtual work; and the rig keys that
choose it."""

import math

import numpy as np
import pytest

from pamarm.io.config import load_rig
from pamarm.models import mckibben as MK
from pamarm.models.muscle import muscle_state
from pamarm.models.muscles import mckibben_muscle
from pamarm.params import ParameterError, rig_from_dict
from pamarm.sim.engine import muscle_table

DEG = math.pi / 180.0
MUSCLE = MK.McKibbenMuscle(rest_length=0.25, rest_radius=0.006, braid_angle=20 * DEG, end_factor=1.25,
                           bladder_force=15.0, bladder_stiffness=300.0)
#: (gauge pressure [Pa], contraction) points across the range
POINTS = [(p, e) for p in (5e4, 2e5, 4e5, 6e5) for e in (0.0, 0.03, 0.1, 0.17, 0.25, 0.3)]


def chou_hannaford_tondu_lopez(p, eps, r0, alpha0, k, fb, kb, l0):
    """F = π r0² P [a (1 − k ε)² − b] − (F_b + k_b ε l0), a = 3/tan²α0, b = 1/sin²α0 (written out here)."""
    a = 3.0 / math.tan(alpha0) ** 2
    b = 1.0 / math.sin(alpha0) ** 2
    return max(0.0, math.pi * r0 * r0 * p * (a * (1.0 - k * eps) ** 2 - b) - (fb + kb * eps * l0))


@pytest.mark.parametrize("p,eps", POINTS)
def test_force_is_the_closed_form(p, eps):
    expected = chou_hannaford_tondu_lopez(p, eps, 0.006, 20 * DEG, 1.25, 15.0, 300.0, 0.25)
    got = float(MK.force(p, eps, MUSCLE))
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert expected > 0.0 or eps >= 0.25  # the points test a pulling muscle, except near the end


def test_k_one_is_chou_hannaford_with_braid_angle():
    # Chou & Hannaford 1996: F = (pi D0^2 P / 4)(3 cos^2 theta - 1)/sin^2 theta0 with cos theta = (1 - eps) cos theta0
    m = MK.McKibbenMuscle(rest_length=0.2, rest_radius=0.007, braid_angle=25 * DEG, end_factor=1.0,
                          bladder_force=0.0, bladder_stiffness=0.0)
    for eps in (0.0, 0.05, 0.15, 0.25):
        cos_t = (1 - eps) * math.cos(25 * DEG)
        f = math.pi * (0.014**2) / 4 * 3e5 * (3 * cos_t**2 - 1) / math.sin(25 * DEG) ** 2
        assert float(MK.force(3e5, eps, m)) == pytest.approx(f, rel=1e-12)


def test_k_one_volume_is_the_braided_cylinder():
    # inextensible braid threads: L = b cos(theta), r = b sin(theta)/(2 pi n), so with the rest state
    # (l0, r0, alpha0): L = l0 cos(theta)/cos(alpha0), r = r0 sin(theta)/sin(alpha0), V = pi r^2 L
    m = MK.McKibbenMuscle(rest_length=0.2, rest_radius=0.007, braid_angle=22 * DEG, end_factor=1.0,
                          bladder_force=3.0, bladder_stiffness=100.0)
    for eps in (0.0, 0.1, 0.2, 0.3):
        theta = math.acos((1 - eps) * math.cos(22 * DEG))
        length = 0.2 * math.cos(theta) / math.cos(22 * DEG)
        radius = 0.007 * math.sin(theta) / math.sin(22 * DEG)
        assert length == pytest.approx(0.2 * (1 - eps), rel=1e-12)
        assert float(MK.volume(eps, m)) == pytest.approx(math.pi * radius**2 * length, rel=1e-12)


@pytest.mark.parametrize("p,eps", [pt for pt in POINTS if pt[1] < 0.28])
def test_virtual_work_force_is_pressure_times_dvdx_minus_bladder(p, eps):
    """F = P dV/dx − dW_bladder/dx, the derivatives by central differences of V(ε) and W(ε)."""
    h = 1e-6
    l0 = MUSCLE.rest_length
    dvdx = (MK.volume(eps + h, MUSCLE) - MK.volume(eps - h, MUSCLE)) / (2 * h * l0)
    dwdx = (MK.bladder_energy(eps + h, MUSCLE) - MK.bladder_energy(eps - h, MUSCLE)) / (2 * h * l0)
    pull = p * dvdx - dwdx
    assert float(MK.force(p, eps, MUSCLE)) == pytest.approx(max(pull, 0.0), rel=1e-7, abs=1e-6)
    # and the stiffness is minus the force's slope
    if pull > 0:
        slope = (MK.force(p, eps + h, MUSCLE) - MK.force(p, eps - h, MUSCLE)) / (2 * h * l0)
        stiffness = MK.area_slope(eps, MUSCLE) * p + MUSCLE.bladder_stiffness
        assert -slope == pytest.approx(stiffness, rel=1e-6)


def test_maximum_contraction_is_where_the_pressure_term_vanishes():
    e = MUSCLE.max_contraction
    assert float(MK.pressure_area(e, MUSCLE)) == pytest.approx(0.0, abs=1e-15)
    assert float(MK.pressure_area(e - 1e-3, MUSCLE)) > 0.0
    assert e == pytest.approx((1 - 1 / (math.sqrt(3) * math.cos(20 * DEG))) / 1.25, rel=1e-12)
    # a braid at or above the neutral angle 54.7 deg cannot contract at all
    assert MK.max_contraction(math.atan(math.sqrt(2.0)) + 1e-9, 1.0) == 0.0


@pytest.fixture(scope="module")
def lab():
    return load_rig("mckibben_lab")


def test_the_kernel_table_gives_the_closed_form_at_its_nodes(lab):
    """The compiled muscle_state (what the simulation runs) at the table's nodes, against the closed form."""
    t = muscle_table(lab.muscle)
    m = mckibben_muscle(lab.muscle)
    packed = t.packed()
    inv_step = (t.n - 1) / (t.eps_max - t.eps_min)
    for j in (0, 1, 400, 1234, t.n - 2):
        eps = t.eps[j]
        for p in (1e5, 3e5, 5e5):
            f, v, dvdx, k = muscle_state(packed, t.eps_min, t.eps_max, inv_step, 1e6, t.total_length, 1, p, eps)
            expected = chou_hannaford_tondu_lopez(p, eps, 0.006, 20 * DEG, 1.25, 15.0, 300.0, 0.25)
            assert f == pytest.approx(expected, rel=1e-9)
            assert v == pytest.approx(float(MK.volume(eps, m)), rel=1e-9)
            assert dvdx == pytest.approx(float(MK.pressure_area(eps, m)), rel=1e-9)
            if expected > 0.0:
                assert k == pytest.approx(float(MK.area_slope(eps, m)) * p + 300.0, rel=1e-9)
            else:  # slack near the maximum contraction: no force, no stiffness
                assert k == 0.0 and eps > 0.29


def test_between_nodes_the_table_is_within_the_linear_interpolation_bound(lab):
    """a(ε) is quadratic, so linear interpolation errs by at most h²/8 · |a''| P = h²/8 · 2π r0² A k² P."""
    t = muscle_table(lab.muscle)
    m = mckibben_muscle(lab.muscle)
    h = (t.eps_max - t.eps_min) / (t.n - 1)
    a_coef, _ = m.coefficients
    mid = 0.5 * (t.eps[:-1] + t.eps[1:])
    p = 5e5
    bound = h * h / 8 * 2 * math.pi * 0.006**2 * a_coef * 1.25**2 * p
    err = np.abs(t.force(p, mid) - MK.force(p, mid, m))
    assert err.max() <= bound * (1 + 1e-6)
    assert err.max() > 0.5 * bound  # the bound is the actual error, not a loose one
    assert bound / float(MK.force(p, 0.0, m)) < 1e-7


def test_mckibben_keys_are_checked(lab):
    d = lab.to_dict()
    d["muscle"]["eps_max"] = 0.32
    with pytest.raises(ParameterError, match=r"muscle.eps_max = 0.32 is beyond the McKibben muscle's maximum "
                                             r"contraction .* = 0.308477"):
        rig_from_dict(d)
    d = lab.to_dict()
    del d["muscle"]["braid_angle"]
    with pytest.raises(ParameterError, match=r"missing key muscle.braid_angle of muscle.model = mckibben"):
        rig_from_dict(d)
    d = lab.to_dict()
    d["muscle"]["n_segments"] = 3
    with pytest.raises(ParameterError, match=r"muscle.n_segments is a key of muscle.model = straight_fibre, not of "
                                             r"muscle.model = mckibben"):
        rig_from_dict(d)
    d = lab.to_dict()
    d["muscle"]["braid_angle"] = 60 * DEG
    with pytest.raises(ParameterError, match=r"muscle.braid_angle = 1.0472 rad is outside the allowed range .*"
                                             r"in degrees: 60 outside \[5, 50\]"):
        rig_from_dict(d)


def test_a_rig_file_without_model_is_the_straight_fibre_one(rig):
    d = rig.to_dict()
    assert d["muscle"]["model"] == "straight_fibre"
    del d["muscle"]["model"]
    assert rig_from_dict(d) == rig


def test_every_numeric_muscle_key_moves_the_model(lab):
    """Identification fits numeric keys: each McKibben key must change the static force or volume."""
    base = muscle_table(lab.muscle)
    for key in ("rest_radius", "rest_length", "braid_angle", "end_factor", "bladder_force", "bladder_stiffness"):
        value = getattr(lab.muscle, key)
        other = lab.replace(muscle={key: value * 0.98}).muscle
        t = muscle_table(other)
        moved = max(np.max(np.abs(t.force(3e5, base.eps[:1500]) - base.force(3e5, base.eps[:1500]))),
                    np.max(np.abs(t.volume - base.volume)) * 1e6)
        assert moved > 1e-3, key
