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
    return -gravity_moment * math.sin(theta)


@jit
def potential_energy(theta, gravity_moment):
    """Gravitational potential energy (M2 g l'G + m_L g l)(1 − cosθ), zero hanging."""
    return gravity_moment * (1.0 - math.cos(theta))
