"""MR brake: drive map, coil lag and exact Coulomb stick-slip (model_spec §6.1, §7)."""

from pamarm._jit import jit


@jit
def interp_map(x, xs, ys):
    """Piecewise-linear map through (xs, ys), clamped at the ends (xs increasing)."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = 0
    while xs[i + 1] < x:
        i += 1
    w = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + w * (ys[i + 1] - ys[i])


@jit
def voltage_for_yield_torque(torque, map_voltage, map_yield):
    """Inverse drive map: the lowest command voltage giving yield torque ``torque`` (clamped)."""
    n = map_yield.shape[0]
    if torque <= map_yield[0]:
        return map_voltage[0]
    if torque >= map_yield[n - 1]:
        return map_voltage[n - 1]
    i = 0
    while map_yield[i + 1] < torque:
        i += 1
    dy = map_yield[i + 1] - map_yield[i]
    if dy <= 0.0:
        return map_voltage[i]
    return map_voltage[i] + (torque - map_yield[i]) / dy * (map_voltage[i + 1] - map_voltage[i])


@jit
def coulomb_projection(omega_free, capacity, viscous, inertia, dt):
    """Implicit Coulomb + viscous brake over one step (model_spec §6.1, Moreau time-stepping).

    Solves ω⁺ = ω_free − (dt/I)(τ_c + c_v ω⁺) with τ_c ∈ capacity·Sign(ω⁺): if the torque needed to
    stop the arm within the step, I ω_free/dt, fits in the capacity the arm sticks (ω⁺ = 0 exactly);
    otherwise it slides with τ_c = capacity·sgn(ω_free). Returns (ω⁺, torque applied to the arm),
    whose product is never positive: the brake never adds energy.
    """
    stop_torque = inertia * omega_free / dt
    if stop_torque <= capacity and stop_torque >= -capacity:
        return 0.0, -stop_torque
    coulomb = capacity if omega_free > 0.0 else -capacity
    omega_new = (omega_free - dt * coulomb / inertia) / (1.0 + dt * viscous / inertia)
    # sliding never reverses the motion; at |I ω_free/dt| = capacity to rounding it could, by 1 ulp
    if omega_new * omega_free < 0.0:
        omega_new = 0.0
    return omega_new, -coulomb - viscous * omega_new
