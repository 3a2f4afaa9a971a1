"""The data of a measured force map (muscle model ``table``, docs/muscles.md): its pressure
curves, checked for what makes a map unusable, their coverage and their weights in the
per-contraction fit of :mod:`pamarm.models.force_map`. Pure functions of the map's three columns
(SI); :mod:`pamarm.params` validates a rig's map with them."""

from __future__ import annotations

from dataclasses import dataclass

from pamarm.errors import ParameterError

#: A force map's limits (model ``table``, docs/muscles.md): each pressure curve needs this many
#: points with positive force, no two neighbours further apart in contraction than the gap, and
#: every contraction of the table must be covered by at least two pressure curves.
MAP_MIN_POINTS = 4
MAP_MAX_GAP = 0.05
MAP_MIN_CURVES = 2
#: Contraction over which a pressure curve that ends inside the table fades out of the fit, so
#: that a(eps) and b(eps) stay continuous where the set of curves changes.
MAP_TAPER = 0.02


@dataclass(frozen=True)
class ForceMapCurve:
    """One pressure curve of a force map: gauge ``pressure`` [Pa], the ``contraction`` and
    ``force`` [N] of its points with positive force (contraction increasing), and ``slack``: the
    contraction of its first zero-force point beyond them (None if it never goes slack)."""

    pressure: float
    contraction: tuple[float, ...]
    force: tuple[float, ...]
    slack: float | None

    @property
    def lo(self) -> float:
        return self.contraction[0]

    @property
    def hi(self) -> float:
        return self.contraction[-1]


def _lerp(xs, ys, x):
    for i in range(len(xs) - 1):
        if xs[i] <= x <= xs[i + 1]:
            w = (x - xs[i]) / (xs[i + 1] - xs[i])
            return ys[i] + w * (ys[i + 1] - ys[i])
    return ys[0] if x <= xs[0] else ys[-1]


def force_map_curves(pressure, contraction, force) -> list[ForceMapCurve]:
    """The pressure curves of a force map given as three equal-length columns (one row a point),
    sorted by pressure; a :class:`ParameterError` names what makes the map unusable: columns of
    different lengths, a repeated point, a curve too sparse (fewer than :data:`MAP_MIN_POINTS`
    points with positive force, or a gap above :data:`MAP_MAX_GAP`), a curve that is slack in the
    middle, fewer than :data:`MAP_MIN_CURVES` pulling curves, or a force that falls where the
    pressure rises at the same contraction."""
    n = len(pressure)
    if not n == len(contraction) == len(force):
        raise ParameterError(f"muscle.map_pressure, muscle.map_contraction and muscle.map_force must have equal lengths "
                             f"(got {n}, {len(contraction)} and {len(force)})")
    rows: dict[float, list[tuple[float, float]]] = {}
    for p, e, f in zip(pressure, contraction, force):
        rows.setdefault(p, []).append((e, f))
    curves, every = [], []
    for p in sorted(rows):
        pts = sorted(rows[p])
        kpa = f"{p / 1e3:g} kPa"
        for (e0, _), (e1, _) in zip(pts, pts[1:]):
            if e1 == e0:
                raise ParameterError(f"muscle.map_contraction: the curve at {kpa} has two points at contraction {e0:g}")
        positive = [(e, f) for e, f in pts if f > 0.0]
        every.append((p, [e for e, _ in pts], [f for _, f in pts]))
        if not positive:
            continue  # below the threshold pressure: the muscle is slack everywhere
        last = positive[-1][0]
        inner_zero = [e for e, f in pts if f <= 0.0 and e < last]
        if inner_zero:
            raise ParameterError(
                f"muscle.map_force: the curve at {kpa} is zero at contraction {inner_zero[0]:g} but pulls at a larger "
                f"contraction; a muscle goes slack only at its largest contractions")
        if len(positive) < MAP_MIN_POINTS:
            raise ParameterError(
                f"muscle.map_force: the map is too sparse: the curve at {kpa} has {len(positive)} point(s) with positive "
                f"force, at least {MAP_MIN_POINTS} are needed for its slope (add points or remove the curve)")
        for (e0, _), (e1, _) in zip(positive, positive[1:]):
            if e1 - e0 > MAP_MAX_GAP + 1e-12:
                raise ParameterError(
                    f"muscle.map_contraction: the map is too sparse: the curve at {kpa} has no point between contraction "
                    f"{e0:g} and {e1:g}; allowed gap at most {MAP_MAX_GAP:g}")
        zeros = [e for e, f in pts if f <= 0.0]
        curves.append(ForceMapCurve(p, tuple(e for e, _ in positive), tuple(f for _, f in positive),
                                    zeros[0] if zeros else None))
    if len(curves) < MAP_MIN_CURVES:
        raise ParameterError(
            f"muscle.map_pressure: the map is too sparse: {len(curves)} pressure curve(s) with positive force, at least "
            f"{MAP_MIN_CURVES} are needed to separate the pressure area from the rubber's resistance")
    for (p0, e0, f0), (p1, e1, f1) in zip(every, every[1:]):
        lo, hi = max(e0[0], e1[0]), min(e0[-1], e1[-1])
        for e in sorted(set(e0) | set(e1)):
            if lo <= e <= hi:
                low, high = _lerp(e0, f0, e), _lerp(e1, f1, e)
                if high < low:
                    raise ParameterError(
                        f"muscle.map_force is not monotone in pressure: at contraction {e:g} the force is {low:.4g} N at "
                        f"{p0 / 1e3:g} kPa but {high:.4g} N at {p1 / 1e3:g} kPa (a higher pressure must pull at least "
                        f"as hard)")
    return curves


def force_map_coverage(curves: list[ForceMapCurve]) -> tuple[float, float]:
    """(lo, hi): the contraction range covered by at least :data:`MAP_MIN_CURVES` pulling curves
    (the second-lowest start and the second-highest end)."""
    los = sorted(c.lo for c in curves)
    his = sorted((c.hi for c in curves), reverse=True)
    return los[MAP_MIN_CURVES - 1], his[MAP_MIN_CURVES - 1]


def force_map_weights(curves: list[ForceMapCurve], eps: float, eps_min: float, eps_max: float) -> list[float]:
    """Weight of each curve in the per-contraction fit at ``eps``: 1 inside its data, fading
    linearly to 0 over :data:`MAP_TAPER` towards an end that lies inside [eps_min, eps_max], and 0
    outside its data."""
    out = []
    for c in curves:
        if eps < c.lo or eps > c.hi:
            out.append(0.0)
            continue
        w = 1.0
        if c.hi < eps_max:
            w = min(w, (c.hi - eps) / MAP_TAPER)
        if c.lo > eps_min:
            w = min(w, (eps - c.lo) / MAP_TAPER)
        out.append(max(0.0, w))
    return out
