"""A muscle given by a measured or digitised force map (model ``table``, docs/muscles.md).

The map is a set of points (gauge pressure P_i, contraction ε, force F) grouped into one curve
per pressure (:func:`pamarm.models.force_map_data.force_map_curves` validates it). The simulation needs the
muscle in the form every model shares, F = max(0, a(ε) P − b(ε)) with a = dV/dx, so:

1. each curve's points with positive force are interpolated in ε by a shape-preserving piecewise
   cubic (PCHIP, Fritsch–Carlson): continuous slope, no overshoot between points, so a curve that
   falls monotonically with contraction has a stiffness of one sign everywhere;
2. at every contraction of the uniform table, a(ε) and b(ε) are the weighted least-squares fit of
   F_i(ε) ≈ a P_i − b over the curves that cover ε (a curve ending inside the table fades out over
   :data:`pamarm.models.force_map_data.MAP_TAPER`, so a and b stay continuous); a map whose curves are not affine
   in pressure is fitted as well as an affine law can, and the largest misfit to the map's points
   is reported (``MuscleTable.fit_residual``) and bounded by ``muscle.map_tolerance``;
3. Ka = −da/dx and kb = −db/dx are second-order differences of a and b on the table's grid;
4. the volume is the one virtual work requires, V(ε) = π r0² l_tot + l_tot ∫_0^ε a dε (trapezoid
   rule on the grid; a held at a(eps_min) below the table), so the chamber dynamics see exactly
   the pressure area the force uses.
"""

from __future__ import annotations

import math

import numpy as np

from pamarm.models.muscle import MuscleTable
from pamarm.errors import ParameterError
from pamarm.models.force_map_data import force_map_curves, force_map_weights


def _pchip(x, y):
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(np.asarray(x, dtype=float), np.asarray(y, dtype=float), extrapolate=False)


def fit_force_map(pressure, contraction, force, *, eps_min: float, eps_max: float, n: int):
    """(eps, a, b, residual, worst) of the per-contraction weighted least-squares fit of
    F ≈ a(ε) P − b(ε) on ``n`` uniform points in [eps_min, eps_max]. ``residual`` [N] is the largest
    |F − (a P − b)| over the map's points with positive force inside the range, and ``worst`` the
    (pressure, contraction, force) of that point."""
    curves = force_map_curves(pressure, contraction, force)
    eps = np.linspace(eps_min, eps_max, n)
    weights = np.array([force_map_weights(curves, float(e), eps_min, eps_max) for e in eps])  # (n, curves)
    values = np.zeros_like(weights)
    for i, c in enumerate(curves):
        inside = weights[:, i] > 0.0
        values[inside, i] = _pchip(c.contraction, c.force)(eps[inside])
    pressures = np.array([c.pressure for c in curves])
    total = weights.sum(axis=1)
    if np.any((weights > 0.0).sum(axis=1) < 2):
        e = eps[np.argmax((weights > 0.0).sum(axis=1) < 2)]
        raise ParameterError(f"muscle.map_force: the map is too sparse: at contraction {e:.4g} fewer than 2 pressure "
                             f"curves pull")
    p_mean = weights @ pressures / total
    f_mean = (weights * values).sum(axis=1) / total
    dp = pressures[None, :] - p_mean[:, None]
    a = (weights * dp * (values - f_mean[:, None])).sum(axis=1) / (weights * dp * dp).sum(axis=1)
    b = a * p_mean - f_mean
    residual, worst = 0.0, None
    for c in curves:
        e = np.asarray(c.contraction)
        f = np.asarray(c.force)
        keep = (e >= eps_min) & (e <= eps_max)
        miss = np.abs(f[keep] - (np.interp(e[keep], eps, a) * c.pressure - np.interp(e[keep], eps, b)))
        if miss.size and miss.max() > residual:
            j = int(np.argmax(miss))
            residual, worst = float(miss[j]), (c.pressure, float(e[keep][j]), float(f[keep][j]))
    return eps, a, b, residual, worst


def build_force_map_table(pressure, contraction, force, *, rest_length: float, rest_radius: float,
                          tolerance: float, eps_min: float, eps_max: float, n: int) -> MuscleTable:
    """The kernel's table of a muscle given by a force map (see the module's docstring)."""
    eps, a, b, residual, worst = fit_force_map(pressure, contraction, force, eps_min=eps_min, eps_max=eps_max, n=n)
    peak = max(force)
    if residual > tolerance * peak:
        p, e, f = worst
        raise ParameterError(
            f"muscle.map_force is not affine in pressure within muscle.map_tolerance = {tolerance:g}: the fit "
            f"F = a(eps) P - b(eps) misses the point ({p / 1e3:g} kPa, contraction {e:g}, {f:.4g} N) by "
            f"{residual:.4g} N, {residual / peak:.3g} of the map's largest force {peak:.4g} N")
    if np.any(a <= 0.0):
        e = eps[np.argmax(a <= 0.0)]
        raise ParameterError(f"muscle.map_force: the map's force does not rise with pressure at contraction {e:.4g} "
                             f"(fitted pressure area {a[np.argmax(a <= 0.0)]:.3g} m^2); a muscle's pressure area is positive")
    step = (eps_max - eps_min) / (n - 1)
    ka = -np.gradient(a, step, edge_order=2) / rest_length
    kb = -np.gradient(b, step, edge_order=2) / rest_length
    rest_volume = math.pi * rest_radius**2 * rest_length
    first = rest_volume + rest_length * eps_min * a[0]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * step)])
    return MuscleTable(
        eps_min=float(eps_min),
        eps_max=float(eps_max),
        area=a,
        resistance=b,
        area_slope=ka,
        resistance_slope=kb,
        volume=first + rest_length * integral,
        total_length=float(rest_length),
        operating_range=(float(eps_min), float(eps_max)),
        fit_residual=residual,
    )


def force_map_of(force, pressures, contractions) -> tuple[list[float], list[float], list[float]]:
    """The force map of any muscle: (pressure, contraction, force) columns, one row for each
    pressure and contraction (the points a datasheet or a test stand would give). ``force(P, eps)``
    is the muscle's force [N] at gauge pressure P [Pa] and an array of contractions, e.g.
    ``MuscleTable.force`` (which holds the force at eps_min below its range) or a model in closed
    form; a slack muscle gives zero."""
    rows_p, rows_e, rows_f = [], [], []
    for p in pressures:
        f = np.asarray(force(float(p), np.asarray(contractions, dtype=float)), dtype=float)
        rows_p += [float(p)] * len(contractions)
        rows_e += [float(e) for e in contractions]
        rows_f += [float(v) for v in f]
    return rows_p, rows_e, rows_f
