"""Static model of the straight-fibre pneumatic muscle (model_spec §3).

The paper's part 1 ("mechanical equilibrium model", Nakamura & Shinohara 2007) is not public; this
is the reconstruction of model_spec §3: each of the ``n_segments`` segments between cap and rings
has inextensible axial fibres of length ``l0`` clamped at radius ``r0``. Under pressure the meridian
bulges into an assumed shape (a circular arc by default, a half sine as an option) and the rubber
is stretched circumferentially only. Quasi-static virtual work gives

    F(P, eps) = n_p * max(0, a(eps) * P_g - b(eps)),   a = dV/dx,  b = dW_el/dx,

with x the total contraction (x = n_seg * (l0 - L_s)) and eps = x / (n_seg * l0).

The functions here are vectorised NumPy and run once per rig, to build a table on a uniform
contraction grid (spec §16.8); the simulation kernel only interpolates that table. Derivatives with
respect to the shape parameter are taken by the complex-step method (exact to rounding), second
derivatives by central differences of those.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Gauss-Legendre nodes used for the surface integrals of the rubber energy.  64 nodes integrate
#: the smooth integrands here to better than 1e-12 relative (checked against the closed form).
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(64)

#: Complex-step size for first derivatives (any value far below sqrt(eps) works).
_COMPLEX_STEP = 1e-30

RUBBER_LAWS = ("linear", "plane_strain", "neo_hookean")
PROFILES = ("arc", "sine")

#: Contraction range in which the straight-fibre model is trusted for the pressure controller
#: (model_spec §4); the other muscle models give their own (their table's range).
STRAIGHT_FIBRE_RANGE = (0.01, 0.32)


def rubber_energy_density(hoop_stretch, elastic_modulus, law):
    """Strain energy per unit undeformed volume of the membrane [J/m³] (model_spec §3.4).

    ``linear``: ½ E (λ − 1)²; ``plane_strain``: (2/3) E (λ − 1)² (the incompressible small-strain
    limit, factor 4/3); ``neo_hookean``: (E/6)(λ² + λ⁻² − 2). λ = ρ / r0 is the hoop stretch.
    Works on complex arguments (for complex-step derivatives).
    """
    lam = hoop_stretch
    if law == "linear":
        return 0.5 * elastic_modulus * (lam - 1.0) ** 2
    if law == "plane_strain":
        return (2.0 / 3.0) * elastic_modulus * (lam - 1.0) ** 2
    if law == "neo_hookean":
        return elastic_modulus / 6.0 * (lam**2 + lam**-2 - 2.0)
    raise ValueError(f"muscle.rubber_law = {law!r} is not one of {RUBBER_LAWS}")


@dataclass(frozen=True, kw_only=True)
class MuscleGeometry:
    """Geometry and material of one straight-fibre muscle (SI units)."""

    segment_length: float  # l0 [m], fibre length between cap and ring
    n_segments: int  # segments in series (rings + 1)
    rest_radius: float  # r0 [m]
    wall_thickness: float  # t [m]
    elastic_modulus: float  # E [Pa]
    rubber_law: str = "linear"
    profile: str = "arc"

    @property
    def total_length(self) -> float:
        """Natural length l_tot = n_seg · l0 (spec §16.1)."""
        return self.n_segments * self.segment_length


def _arc_segment(alpha, g: MuscleGeometry):
    """Circular-arc segment (spec §3.2): length, volume and rubber energy for half-angle α.

    R = l0/(2α), L_s = l0 sinα/α, A = r0 − R cosα, meridian ρ(φ) = A + R cosφ, φ ∈ [−α, α].
    V_s = π[2(A²+R²)R sinα + 2AR²(α + sinα cosα) − (2/3)R³ sin³α].
    W_s = ∫ w(ρ/r0) t 2π r0 R dφ over the undeformed membrane volume (Gauss-Legendre; equals the
    closed form of §3.2 for linear rubber).
    """
    l0, r0 = g.segment_length, g.rest_radius
    R = l0 / (2.0 * alpha)
    sa, ca = np.sin(alpha), np.cos(alpha)
    length = l0 * sa / alpha
    A = r0 - R * ca
    volume = np.pi * (
        2.0 * (A**2 + R**2) * R * sa + 2.0 * A * R**2 * (alpha + sa * ca) - (2.0 / 3.0) * R**3 * sa**3
    )
    phi = np.multiply.outer(alpha, _GAUSS_NODES)  # maps [-1, 1] to [-α, α]
    rho = A[..., None] + R[..., None] * np.cos(phi)
    w = rubber_energy_density(rho / r0, g.elastic_modulus, g.rubber_law)
    integrand = w * g.wall_thickness * 2.0 * np.pi * r0 * R[..., None]
    energy = alpha * (integrand @ _GAUSS_WEIGHTS)
    return length, volume, energy


def _sine_integral(k):
    """G(k) = ∫_0^π sqrt(1 + k² cos²u) du by Gauss-Legendre (complex-safe)."""
    u = 0.5 * np.pi * (1.0 + _GAUSS_NODES)
    return 0.5 * np.pi * (np.sqrt(1.0 + np.multiply.outer(k**2, np.cos(u) ** 2)) @ _GAUSS_WEIGHTS)


def _sine_segment(k, g: MuscleGeometry):
    """Half-sine bulge ρ(z) = r0 + h sin(πz/L_s), shape parameter k = πh/L_s (model_spec §3.4).

    Fibre length fixes L_s = π l0 / G(k) with G(k) = ∫_0^π sqrt(1 + k² cos²u) du;
    V_s = π L_s (r0² + 4 r0 h/π + h²/2); W_s = ∫ w(ρ/r0) t 2π r0 ds (undeformed volume element,
    the fibres keep the meridian length).
    """
    l0, r0 = g.segment_length, g.rest_radius
    length = np.pi * l0 / _sine_integral(k)
    h = k * length / np.pi
    volume = np.pi * length * (r0**2 + 4.0 * r0 * h / np.pi + 0.5 * h**2)
    u = 0.5 * np.pi * (1.0 + _GAUSS_NODES)
    rho = r0 + np.multiply.outer(h, np.sin(u))
    ds_du = np.sqrt(1.0 + np.multiply.outer(k**2, np.cos(u) ** 2)) * (length / np.pi)[..., None]
    w = rubber_energy_density(rho / r0, g.elastic_modulus, g.rubber_law)
    integrand = w * g.wall_thickness * 2.0 * np.pi * r0 * ds_du
    energy = 0.5 * np.pi * (integrand @ _GAUSS_WEIGHTS)
    return length, volume, energy


def _segment(q, g: MuscleGeometry):
    if g.profile == "arc":
        return _arc_segment(q, g)
    if g.profile == "sine":
        return _sine_segment(q, g)
    raise ValueError(f"muscle.profile = {g.profile!r} is not one of {PROFILES}")


def _shape_parameter(eps, g: MuscleGeometry):
    """Invert ε(q) = 1 − L_s(q)/l0 for the shape parameter q by bisection (ε is monotone in q)."""
    if g.profile == "arc":
        lo, hi = np.full_like(eps, 1e-9), np.full_like(eps, 0.5 * np.pi)
    else:
        lo, hi = np.full_like(eps, 1e-9), np.full_like(eps, 50.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        length = _segment(mid, g)[0]
        too_short = 1.0 - length / g.segment_length < eps
        lo = np.where(too_short, mid, lo)
        hi = np.where(too_short, hi, mid)
    return 0.5 * (lo + hi)


def _first_derivatives(q, g: MuscleGeometry):
    """(L_s, V_s, W_s) and their q-derivatives by complex step."""
    zq = q + 1j * _COMPLEX_STEP
    length, volume, energy = _segment(zq, g)
    d = lambda z: np.imag(z) / _COMPLEX_STEP  # noqa: E731
    return np.real(length), np.real(volume), d(length), d(volume), d(energy)


def _area_and_resistance(q, g: MuscleGeometry):
    """a = dV/dx and b = dW/dx at shape q (per muscle; x = n_seg (l0 − L_s), so the n_seg cancels)."""
    _, _, dl, dv, dw = _first_derivatives(q, g)
    return dv / (-dl), dw / (-dl), dl


@dataclass(frozen=True)
class MuscleTable:
    """Static characteristics of one muscle on a uniform contraction grid (spec §3.3, §16.8).

    Arrays (all of length ``n``): ``area`` a(ε) [m²], ``resistance`` b(ε) [N], ``area_slope``
    Ka(ε) = −da/dx [m], ``resistance_slope`` kb(ε) = −db/dx [N/m], ``volume`` V(ε) of all segments
    [m³] (without dead volume). Per single muscle (n_p = 1). Every muscle model (straight fibre,
    McKibben, a measured force map) is fed to the simulation through this one table.
    ``operating_range`` is the open contraction interval in which the pressure controller trusts
    the model; ``fit_residual`` [N] is the largest misfit of a measured map's affine fit (None for
    a model in closed form).
    """

    eps_min: float
    eps_max: float
    area: np.ndarray
    resistance: np.ndarray
    area_slope: np.ndarray
    resistance_slope: np.ndarray
    volume: np.ndarray
    total_length: float
    operating_range: tuple[float, float] = STRAIGHT_FIBRE_RANGE
    fit_residual: float | None = None

    @property
    def n(self) -> int:
        return self.area.size

    @property
    def eps(self) -> np.ndarray:
        return np.linspace(self.eps_min, self.eps_max, self.n)

    def packed(self) -> np.ndarray:
        """The table as an (n, 5) float array for the kernel: a, b, Ka, kb, V of each grid point in
        one row (an interpolation reads two neighbouring rows: one or two cache lines)."""
        return np.ascontiguousarray(
            np.column_stack([self.area, self.resistance, self.area_slope, self.resistance_slope, self.volume])
        )

    def interpolate(self, eps):
        """(a, b, Ka, kb, V) at ``eps`` by linear interpolation (ε clamped to the grid)."""
        e = np.clip(np.asarray(eps, dtype=float), self.eps_min, self.eps_max)
        grid = self.eps
        return tuple(
            np.interp(e, grid, col)
            for col in (self.area, self.resistance, self.area_slope, self.resistance_slope, self.volume)
        )

    def force(self, gauge_pressure, eps, muscles_per_side=1):
        """F(P, ε) = n_p · max(0, a(ε) P_g − b(ε)) [N] (spec §3.3) inside the tabulated range."""
        a, b, *_ = self.interpolate(eps)
        return muscles_per_side * np.maximum(0.0, a * np.asarray(gauge_pressure) - b)

    def stiffness(self, gauge_pressure, eps, muscles_per_side=1):
        """K(P, ε) = −∂F/∂x = n_p (Ka(ε) P_g − kb(ε)) [N/m] (spec §3.3)."""
        _, _, ka, kb, _ = self.interpolate(eps)
        return muscles_per_side * (ka * np.asarray(gauge_pressure) - kb)


def build_muscle_table(geometry: MuscleGeometry, *, eps_min=1e-4, eps_max=0.36, n=2000) -> MuscleTable:
    """Tabulate a, b, Ka, kb and V on ``n`` uniform contraction points in [eps_min, eps_max].

    Ka and kb are central differences (in the shape parameter) of the exact complex-step a and b.
    """
    if geometry.profile == "arc" and eps_max >= 1.0 - 2.0 / np.pi:
        raise ValueError(
            f"muscle.eps_max = {eps_max} must be below the arc profile's geometric limit "
            f"1 - 2/pi = {1.0 - 2.0 / np.pi:.4f}"
        )
    eps = np.linspace(eps_min, eps_max, n)
    q = _shape_parameter(eps, geometry)
    length, volume, _, _, _ = _first_derivatives(q, geometry)
    a, b, dl = _area_and_resistance(q, geometry)
    h = 1e-6 * np.maximum(q, 1e-3)
    a_plus, b_plus, _ = _area_and_resistance(q + h, geometry)
    a_minus, b_minus, _ = _area_and_resistance(q - h, geometry)
    dxdq = -geometry.n_segments * dl
    ka = -(a_plus - a_minus) / (2.0 * h) / dxdq
    kb = -(b_plus - b_minus) / (2.0 * h) / dxdq
    return MuscleTable(
        eps_min=float(eps_min),
        eps_max=float(eps_max),
        area=a,
        resistance=b,
        area_slope=ka,
        resistance_slope=kb,
        volume=geometry.n_segments * volume,
        total_length=geometry.total_length,
    )


def arc_rubber_energy_closed_form(alpha, g: MuscleGeometry):
    """W_s = (π E t R³ / r0)[α(1 + 2cos²α) − 3 sinα cosα] for linear rubber (spec §3.2)."""
    R = g.segment_length / (2.0 * alpha)
    return (np.pi * g.elastic_modulus * g.wall_thickness * R**3 / g.rest_radius) * (
        alpha * (1.0 + 2.0 * np.cos(alpha) ** 2) - 3.0 * np.sin(alpha) * np.cos(alpha)
    )


# --- compiled evaluation (used by the simulation kernel) -------------------------------------

from pamarm._jit import jit  # noqa: E402

TABLE_AREA, TABLE_RESISTANCE, TABLE_AREA_SLOPE, TABLE_RESISTANCE_SLOPE, TABLE_VOLUME = range(5)


@jit
def table_row(table, eps_min, inv_step, eps):
    """Linear interpolation of the packed (n, 5) table at ``eps`` (uniform grid, no search)."""
    n = table.shape[0]
    s = (eps - eps_min) * inv_step
    if s <= 0.0:
        i, w = 0, 0.0
    elif s >= n - 1:
        i, w = n - 2, 1.0
    else:
        i = int(s)
        w = s - i
    i = max(i, 0)  # a no-op for a table of two rows or more; it tells the compiler i >= 0 (no wraparound)
    a = table[i, 0] + w * (table[i + 1, 0] - table[i, 0])
    b = table[i, 1] + w * (table[i + 1, 1] - table[i, 1])
    ka = table[i, 2] + w * (table[i + 1, 2] - table[i, 2])
    kb = table[i, 3] + w * (table[i + 1, 3] - table[i, 3])
    v = table[i, 4] + w * (table[i + 1, 4] - table[i, 4])
    return a, b, ka, kb, v


@jit
def muscle_state(table, eps_min, eps_max, inv_step, fibre_stiffness, total_length, n_p, gauge_pressure, eps):
    """Force [N], volume [m³], dV/dx [m²] and stiffness [N/m] of one side (n_p muscles).

    F = n_p max(0, a(ε) P_g − b(ε)) (spec §3.3); below the table, the fibres act as a stiff spring,
    F = F(P, ε_min) + k_f (ε_min − ε) l_tot with dV/dx = 0; above it, ε is clamped (spec §16.7).
    """
    if eps < eps_min:
        a, b, ka, kb, v = table_row(table, eps_min, inv_step, eps_min)
        pull = a * gauge_pressure - b
        force = (pull if pull > 0.0 else 0.0) + fibre_stiffness * (eps_min - eps) * total_length
        stiff = (ka * gauge_pressure - kb if pull > 0.0 else 0.0) + fibre_stiffness
        dvdx = 0.0
    else:
        e = eps if eps < eps_max else eps_max
        a, b, ka, kb, v = table_row(table, eps_min, inv_step, e)
        pull = a * gauge_pressure - b
        force = pull if pull > 0.0 else 0.0
        stiff = ka * gauge_pressure - kb if pull > 0.0 else 0.0
        dvdx = a if eps < eps_max else 0.0
    return n_p * force, n_p * v, n_p * dvdx, n_p * stiff
