import numpy as np
import pytest

from pamarm.models.pneumatics import chamber_pressure_rate, first_order_update, iso6358_flow_function, iso6358_mass_flow

ARGS = (4e-9, 0.3, 0.999, 1.185, 293.15, 293.0)


def test_choked_flow_does_not_depend_on_downstream_pressure():
    up = 6e5
    assert iso6358_mass_flow(up, 0.1 * up, *ARGS) == iso6358_mass_flow(up, 0.29 * up, *ARGS)
    # and equals C rho0 P_u sqrt(T0/T)
    assert iso6358_mass_flow(up, 0.1 * up, *ARGS) == pytest.approx(4e-9 * 1.185 * up * np.sqrt(293.15 / 293.0))


def test_flow_is_bidirectional_and_zero_at_equal_pressure():
    assert iso6358_mass_flow(3e5, 3e5, *ARGS) == 0.0
    assert iso6358_mass_flow(3e5, 2e5, *ARGS) == pytest.approx(-iso6358_mass_flow(2e5, 3e5, *ARGS))
    assert iso6358_mass_flow(3e5, 2e5, *ARGS) > 0


def test_flow_function_is_continuous_and_monotone():
    pr = np.linspace(0.0, 1.0, 200001)
    phi = np.array([iso6358_flow_function(x, 0.3, 0.999) for x in pr])
    assert np.all(np.diff(phi) <= 1e-15)
    assert np.max(np.abs(np.diff(phi))) < 2e-3  # no jump at b or at the laminar branch
    assert phi[-1] == 0.0 and phi[0] == 1.0


def test_closed_chamber_follows_isothermal_boyle_law():
    # no flow, volume change only: P V^n is constant
    n, p, v = 1.2, 2e5, 1e-4
    dt, dvdx, xdot = 1e-6, 2e-3, 0.01
    pv0 = p * v**n
    for _ in range(1000):
        p += dt * chamber_pressure_rate(p, v, dvdx, xdot, 0.0, n, 287.0, 293.0)
        v += dt * dvdx * xdot
    assert p * v**n == pytest.approx(pv0, rel=1e-4)


def test_first_order_update_is_exact():
    y, u, tau, dt = 1.0, 3.0, 0.02, 1e-3
    for _ in range(20):
        y = first_order_update(y, u, np.exp(-dt / tau))
    assert y == pytest.approx(u + (1.0 - u) * np.exp(-20 * dt / tau), rel=1e-13)
