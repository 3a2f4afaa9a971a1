"""Pneumatics of one side: valve lag, ISO 6358 flow, polytropic chamber (model_spec §5).

All functions are pure and compiled, but for :func:`flow_constants` (called once per run); pressures
are absolute unless named ``gauge``.
"""

import math

from pamarm._jit import jit


@jit
def iso6358_flow_function(pressure_ratio, critical_ratio, laminar_ratio):
    """φ(pr) of ISO 6358 with the laminar branch of model_spec §16.5.

    φ = 1 for pr ≤ b (choked); φ = sqrt(1 − ((pr − b)/(1 − b))²) for b < pr ≤ β_lam (subsonic);
    φ = φ(β_lam)(1 − pr)/(1 − β_lam) above β_lam (laminar: linear, zero at pr = 1).
    """
    if pressure_ratio <= critical_ratio:
        return 1.0
    if pressure_ratio <= laminar_ratio:
        z = (pressure_ratio - critical_ratio) / (1.0 - critical_ratio)
        return math.sqrt(1.0 - z * z)
    z = (laminar_ratio - critical_ratio) / (1.0 - critical_ratio)
    phi_lam = math.sqrt(1.0 - z * z)
    return phi_lam * (1.0 - pressure_ratio) / (1.0 - laminar_ratio)


@jit
def iso6358_mass_flow(p_source, p_chamber, conductance, critical_ratio, laminar_ratio, ref_density, ref_temperature, temperature):
    """Mass flow [kg/s] from the valve outlet ``p_source`` into the chamber (negative: out).

    ṁ = C ρ0 P_u sqrt(T0/T_u) φ(P_d/P_u), bidirectional: the upstream side is the higher pressure
    (model_spec §5, ISO 6358-1). The specification's form: every path runs
    :func:`iso6358_mass_flow_fast` (through :func:`pamarm.sim.model.valve_flow`), which the tests
    hold to this one.
    """
    if p_source >= p_chamber:
        up, down, sign = p_source, p_chamber, 1.0
    else:
        up, down, sign = p_chamber, p_source, -1.0
    if up <= 0.0:
        return 0.0
    phi = iso6358_flow_function(down / up, critical_ratio, laminar_ratio)
    return sign * conductance * ref_density * up * math.sqrt(ref_temperature / temperature) * phi


def flow_constants(conductance, critical_ratio, laminar_ratio, ref_density, ref_temperature, temperature):
    """(C ρ0 sqrt(T0/T), 1/(1 − b), φ(β_lam)/(1 − β_lam)): the numbers of :func:`iso6358_mass_flow` that
    depend only on the valve and the gas, computed once per run (in Python: not compiled) for
    :func:`iso6358_mass_flow_fast`."""
    z = (laminar_ratio - critical_ratio) / (1.0 - critical_ratio)
    return (conductance * ref_density * math.sqrt(ref_temperature / temperature), 1.0 / (1.0 - critical_ratio),
            math.sqrt(1.0 - z * z) / (1.0 - laminar_ratio))


@jit
def iso6358_mass_flow_fast(p_source, p_chamber, coefficient, critical_ratio, laminar_ratio, inverse_span,
                           laminar_slope):
    """:func:`iso6358_mass_flow` with its constants precomputed (:func:`flow_constants`): the same
    flow to rounding, and no division or square root but on the subsonic branch (the laminar one,
    on which a chamber near its command spends most of a run, is ṁ = C ρ0 sqrt(T0/T) φ(β_lam)
    (P_u − P_d)/(1 − β_lam))."""
    if p_source >= p_chamber:
        up, down, sign = p_source, p_chamber, coefficient
    else:
        up, down, sign = p_chamber, p_source, -coefficient
    if up <= 0.0:
        return 0.0
    if down <= critical_ratio * up:
        return sign * up
    if down <= laminar_ratio * up:
        z = (down / up - critical_ratio) * inverse_span
        return sign * up * math.sqrt(1.0 - z * z)
    return sign * (up - down) * laminar_slope


@jit
def chamber_pressure_rate_fast(pressure, volume, volume_slope, contraction_rate, mass_flow, polytropic_index,
                               gas_rt):
    """:func:`chamber_pressure_rate` with R T precomputed and one division: n (R T ṁ − P (dV/dx) ẋ)/V."""
    return polytropic_index * (gas_rt * mass_flow - pressure * volume_slope * contraction_rate) / volume


@jit
def chamber_pressure_rate(pressure, volume, volume_slope, contraction_rate, mass_flow, polytropic_index, gas_constant, temperature):
    """dP/dt = (n R T / V) ṁ − (n P / V)(dV/dx) ẋ  (polytropic chamber, model_spec §5); the
    specification's form of :func:`chamber_pressure_rate_fast`, which every path runs."""
    return (polytropic_index * gas_constant * temperature / volume) * mass_flow - (
        polytropic_index * pressure / volume
    ) * volume_slope * contraction_rate


@jit
def first_order_update(value, held_input, decay):
    """Exact update of y' = (u − y)/τ over one step with u held: y ← u + (y − u)·exp(−dt/τ)."""
    return held_input + (value - held_input) * decay
