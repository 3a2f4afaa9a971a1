"""Arm kinematics and gravity (model_spec §2, §6). θ is measured from hanging, positive lifting."""

import math

from pamarm._jit import jit


@jit
def contractions(theta, neutral_contraction, pulley_radius, neutral_angle, total_length):
    """ε_flexor, ε_extensor: x₁,₂ = x_n ± r(θ − θ_n), ε = x / l_tot (model_spec §2)."""
    shift = pulley_radius * (theta - neutral_angle) / total_length
    return neutral_contraction + shift, neutral_contraction - shift


@jit
def gravity_torque(theta, gravity_moment):
    """Gravity torque applied to the arm, −(M2 g l'G + m_L g l) sinθ (negative: it lowers the arm)."""
    return gravity_torque_sin(math.sin(theta), gravity_moment)


@jit
def gravity_torque_sin(sin_theta, gravity_moment):
    """:func:`gravity_torque` from sin θ."""
    return -gravity_moment * sin_theta


@jit
def rotate(sin_a, cos_a, a, delta):
    """(sin(a + δ), cos(a + δ)) from sin a and cos a: for |δ| ≤ 0.01 rad by the angle-sum formulas
    with the series of sin δ and cos δ to δ⁹ (truncation below 1e-22), else by sin and cos of the sum.
    A step of the arm turns its angle by a few milliradians: a few multiplications instead of a call
    of the library (the midpoint stage's angle, and :func:`turned_to`)."""
    if abs(delta) <= 1e-2:
        d2 = delta * delta
        c = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
        s = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 * (1.0 / 362880.0)))))
        return sin_a * c + cos_a * s, cos_a * c - sin_a * s
    return math.sin(a + delta), math.cos(a + delta)


@jit
def turned_to(sin_a, cos_a, a, b):
    """(sin b, cos b) from sin a and cos a: :func:`rotate` by b − a for a turn of at most 0.01 rad,
    else the library's sin and cos of b itself (also when ``a`` is NaN: nothing to turn from). How
    the plant state's and the brake law's carried sin and cos follow a new angle."""
    delta = b - a
    if abs(delta) <= 1e-2:  # false for NaN
        return rotate(sin_a, cos_a, a, delta)
    return math.sin(b), math.cos(b)


@jit
def potential_energy(theta, gravity_moment):
    """Gravitational potential energy (M2 g l'G + m_L g l)(1 − cosθ), zero hanging."""
    return potential_energy_cos(math.cos(theta), gravity_moment)


@jit
def potential_energy_cos(cos_theta, gravity_moment):
    """:func:`potential_energy` from cos θ."""
    return gravity_moment * (1.0 - cos_theta)
