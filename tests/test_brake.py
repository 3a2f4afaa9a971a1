import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from pamarm.models.brake import coulomb_projection, interp_map, voltage_for_yield_torque


@given(st.floats(-50, 50), st.floats(0, 10), st.floats(0, 2), st.floats(1e-3, 1), st.floats(1e-5, 1e-2))
def test_projection_never_adds_energy(omega_free, capacity, viscous, inertia, dt):
    omega, torque = coulomb_projection(omega_free, capacity, viscous, inertia, dt)
    assert torque * omega <= 0.0
    assert abs(omega) <= abs(omega_free) + 1e-12
    assert abs(torque + viscous * omega) <= capacity + 1e-9 or omega == 0.0


def test_stick_is_exact():
    omega, torque = coulomb_projection(1e-3, 1.0, 0.0, 0.07, 2e-4)
    assert omega == 0.0 and torque == pytest.approx(-0.07 * 1e-3 / 2e-4)


def _spring_coulomb(k, inertia, torque, theta0, dt, t_end):
    """Linear spring-inertia with a constant Coulomb brake, stepped by the brake's projection."""
    n = int(t_end / dt)
    theta, omega = theta0, 0.0
    out = np.empty(n)
    for i in range(n):
        omega, _ = coulomb_projection(omega - dt * k * theta / inertia, torque, 0.0, inertia, dt)
        theta += dt * omega
        out[i] = theta
    return out


def test_coulomb_oscillator_loses_4T_over_k_per_cycle_and_sticks_in_band():
    k, inertia, torque, theta0, dt = 5.73, 0.0709, 0.05, 0.3, 1e-5
    th = _spring_coulomb(k, inertia, torque, theta0, dt, 6.0)
    # turning points: sign changes of the increment
    d = np.diff(th)
    turns = np.nonzero((d[:-1] > 0) & (d[1:] <= 0) | (d[:-1] < 0) & (d[1:] >= 0))[0] + 1
    peaks = np.abs(th[turns])
    maxima = th[turns][th[turns] > 0]
    drops = -np.diff(np.concatenate([[theta0], maxima]))
    assert len(maxima) >= 3
    np.testing.assert_allclose(drops[: len(maxima) - 1], 4 * torque / k, rtol=2e-3)
    band = torque / k
    final = th[-1]
    assert abs(final) <= band + 1e-9
    assert np.ptp(th[-1000:]) == 0.0  # stuck: zero drift, no chatter
    assert peaks[-1] > 0


def test_drive_map_round_trip():
    v = np.array([0.0, 1.0, 2.5, 5.0])
    t = np.array([0.0, 0.5, 2.0, 5.55])
    for torque in np.linspace(0, 5.55, 23):
        assert interp_map(voltage_for_yield_torque(torque, v, t), v, t) == pytest.approx(torque, abs=1e-12)
    assert voltage_for_yield_torque(10.0, v, t) == 5.0
    assert math.isclose(interp_map(-1.0, v, t), 0.0)
