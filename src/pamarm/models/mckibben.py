"""Static model of the braided (McKibben) pneumatic muscle: Chou–Hannaford with the Tondu–Lopez
end-effect factor and a bladder term (docs/muscles.md).

A braid of inextensible threads of length b wound n times round a rubber bladder: with braid angle
θ (to the axis) the muscle's length is L = b cos θ and its radius r = b sin θ / (2π n). At rest
θ = α0, L = l0, r = r0. Quasi-static virtual work on the air, P dV = F dx + dW_bladder (x = l0 − L
the contraction, ε = x/l0), gives

    F(P, ε) = a(ε) · P_g − b(ε)
    a(ε) = dV/dx = π r0² [A (1 − k ε)² − B],      A = 3 / tan²α0,   B = 1 / sin²α0
    b(ε) = dW_bladder/dx = F_b + k_b x

For k = 1 the first term is exactly the braided cylinder's (Chou & Hannaford, IEEE Trans. Robot.
Autom. 12(1), 1996): V = π r² L = π r0² l0 (1 − ε)(1 − (1 − ε)² cos²α0)/sin²α0. Tondu & Lopez
(IEEE Control Syst. Mag. 20(2), 2000) put k > 1 in place of 1 for the ends, where the braid cannot
keep the cylinder shape; the volume stays the one virtual work requires,

    V(ε) = π r0² l0 [1 + A (1 − (1 − k ε)³)/(3 k) − B ε],

so that the chamber's dV/dx is the force's pressure area by construction. The bladder's elastic
term enters only through b(ε): W_bladder = F_b x + ½ k_b x², a force F_b the air must overcome
before the muscle pulls (a threshold pressure F_b / a(0)) and a spring k_b that the rubber adds to
the stiffness. Both are parameters (``muscle.bladder_force``, ``muscle.bladder_stiffness``), so an
identification can fit them.

The pressure term vanishes at the maximum contraction ε_max = (1 − sqrt(B/A)) / k; beyond it the
formula would push, so the tabulated range ends there.

Everything here is closed form and vectorised NumPy; the simulation uses it through the same
uniform contraction table as the straight-fibre model (:class:`pamarm.models.muscle.MuscleTable`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamarm.models.muscle import MuscleTable


@dataclass(frozen=True, kw_only=True)
class McKibbenMuscle:
    """Geometry and bladder of one McKibben muscle (SI units)."""

    rest_length: float  # l0 [m], active length at rest (zero contraction)
    rest_radius: float  # r0 [m], inner radius at rest
    braid_angle: float  # alpha0 [rad], braid angle to the axis at rest
    end_factor: float  # k [-], Tondu–Lopez end-effect factor (1: Chou–Hannaford)
    bladder_force: float  # F_b [N], bladder resistance at zero contraction
    bladder_stiffness: float  # k_b [N/m], bladder stiffness along the contraction

    @property
    def coefficients(self) -> tuple[float, float]:
        """(A, B) = (3 / tan²α0, 1 / sin²α0)."""
        return braid_coefficients(self.braid_angle)

    @property
    def max_contraction(self) -> float:
        """ε_max = (1 − sqrt(B/A)) / k, where the pressure term a(ε) reaches zero."""
        return max_contraction(self.braid_angle, self.end_factor)

    @property
    def total_length(self) -> float:
        return self.rest_length


def braid_coefficients(braid_angle: float) -> tuple[float, float]:
    """(A, B) = (3 / tan²α0, 1 / sin²α0) of the Chou–Hannaford force."""
    return 3.0 / math.tan(braid_angle) ** 2, 1.0 / math.sin(braid_angle) ** 2


def max_contraction(braid_angle: float, end_factor: float) -> float:
    """ε_max = (1 − sqrt(B/A)) / k = (1 − 1/(√3 cos α0)) / k (zero when α0 ≥ the 54.7° neutral angle)."""
    return max(0.0, 1.0 - 1.0 / (math.sqrt(3.0) * math.cos(braid_angle))) / end_factor


def pressure_area(eps, m: McKibbenMuscle):
    """a(ε) = dV/dx = π r0² [A (1 − k ε)² − B] [m²]."""
    A, B = m.coefficients
    return math.pi * m.rest_radius**2 * (A * (1.0 - m.end_factor * np.asarray(eps)) ** 2 - B)


def area_slope(eps, m: McKibbenMuscle):
    """Ka(ε) = −da/dx = 2 π r0² A k (1 − k ε) / l0 [m]."""
    A, _ = m.coefficients
    k = m.end_factor
    return 2.0 * math.pi * m.rest_radius**2 * A * k * (1.0 - k * np.asarray(eps)) / m.rest_length


def bladder_resistance(eps, m: McKibbenMuscle):
    """b(ε) = dW_bladder/dx = F_b + k_b ε l0 [N]."""
    return m.bladder_force + m.bladder_stiffness * np.asarray(eps) * m.rest_length


def bladder_energy(eps, m: McKibbenMuscle):
    """W_bladder(ε) = F_b x + ½ k_b x², x = ε l0 [J] (zero at rest)."""
    x = np.asarray(eps) * m.rest_length
    return m.bladder_force * x + 0.5 * m.bladder_stiffness * x * x


def volume(eps, m: McKibbenMuscle):
    """V(ε) = π r0² l0 [1 + A (1 − (1 − k ε)³)/(3 k) − B ε] [m³]: V(0) = π r0² l0, dV/dx = a(ε)."""
    A, B = m.coefficients
    k = m.end_factor
    e = np.asarray(eps)
    return math.pi * m.rest_radius**2 * m.rest_length * (1.0 + A * (1.0 - (1.0 - k * e) ** 3) / (3.0 * k) - B * e)


def force(gauge_pressure, eps, m: McKibbenMuscle):
    """F = max(0, π r0² P_g [A (1 − k ε)² − B] − F_b − k_b ε l0) [N] (a slack muscle cannot push)."""
    return np.maximum(0.0, pressure_area(eps, m) * np.asarray(gauge_pressure) - bladder_resistance(eps, m))


def build_mckibben_table(m: McKibbenMuscle, *, eps_min: float, eps_max: float, n: int) -> MuscleTable:
    """The kernel's table of a McKibben muscle: a, b, Ka, kb = −k_b and V on ``n`` uniform
    contraction points in [eps_min, eps_max] (every entry in closed form)."""
    if eps_max > m.max_contraction * (1.0 + 1e-12):
        raise ValueError(f"eps_max = {eps_max} is beyond the maximum contraction {m.max_contraction:.6g}")
    eps = np.linspace(eps_min, eps_max, n)
    return MuscleTable(
        eps_min=float(eps_min),
        eps_max=float(eps_max),
        area=pressure_area(eps, m),
        resistance=bladder_resistance(eps, m),
        area_slope=area_slope(eps, m),
        resistance_slope=np.full(n, -float(m.bladder_stiffness)),
        volume=volume(eps, m),
        total_length=m.rest_length,
        operating_range=(float(eps_min), float(eps_max)),
    )
