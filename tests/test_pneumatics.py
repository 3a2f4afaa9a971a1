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


def test_the_kernels_flow_with_precomputed_constants_is_the_specs_to_rounding():
    """The fixed-step kernel's flow (constants folded once per run, divisions and square roots only
    where the branch needs them) against the specification's form, on every branch and both ways."""
    from pamarm.models.pneumatics import flow_constants, iso6358_mass_flow_fast

    coefficient, inverse_span, laminar_slope = flow_constants(*ARGS)
    b, beta = ARGS[1], ARGS[2]
    up = 6e5
    ratios = np.concatenate([np.linspace(0.0, 1.0, 2001), [b, beta, 1.0 - 1e-9], np.linspace(0.998, 1.0, 501)])
    for r in ratios:
        for source, chamber in ((up, r * up), (r * up, up)):
            fast = iso6358_mass_flow_fast(source, chamber, coefficient, b, beta, inverse_span, laminar_slope)
            spec = iso6358_mass_flow(source, chamber, *ARGS)
            assert fast == pytest.approx(spec, rel=1e-12, abs=1e-22 * up), (r, source, chamber)
    assert iso6358_mass_flow_fast(0.0, 0.0, coefficient, b, beta, inverse_span, laminar_slope) == 0.0


def test_the_kernels_chamber_rate_with_one_division_is_the_specs_to_rounding():
    from pamarm.models.pneumatics import chamber_pressure_rate_fast

    rng = np.random.default_rng(3)
    for _ in range(200):
        p, v, a, xdot, mdot = rng.uniform(1e5, 7e5), rng.uniform(1e-6, 1e-4), rng.uniform(0, 2e-3), rng.normal(0, 0.1), \
            rng.normal(0, 1e-3)
        spec = chamber_pressure_rate(p, v, a, xdot, mdot, 1.2, 287.0, 293.0)
        fast = chamber_pressure_rate_fast(p, v, a, xdot, mdot, 1.2, 287.0 * 293.0)
        assert fast == pytest.approx(spec, rel=1e-11, abs=1e-9)
