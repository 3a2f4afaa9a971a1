"""Reference solver: the same rig integrated by ``scipy.integrate.solve_ivp`` at tight tolerances.

It is a second, independent integration path for checking the fixed-step engine
(:mod:`pamarm.sim.kernel`). Everything that is *model* is shared: the muscle table and
``muscle_state``, the kinematics, gravity, the ISO 6358 valve flow, the chamber pressure law, and
the whole control tick (:mod:`pamarm.sim.tick`: status checks, sensors, brake law, dead-time ring,
clip, drive map and row recorder) are the very functions the kernel runs (their plain-Python
versions, so the right-hand side here is ordinary Python). What differs is the *integration*:

* the plant is a continuous ODE in (θ, ω, P1, P2, Pv1, Pv2, T_y) plus the work integrals of the
  muscle, brake and damping torques, solved by an adaptive implicit method (Radau by default);
* the controller samples and holds at its period exactly as on the rig: ``solve_ivp`` is
  restarted at every controller tick with the held valve inputs and coil command; the valve dead
  time is the same ring of control samples as in the kernel;
* the MR brake is an event-located stick-slip (Coulomb) element without smoothing: in *slip* the
  torque is −T_cap sgn ω − c_v ω; the zero crossing of ω is an event, after which the arm *sticks*
  (ω ≡ 0, the brake carries the rest of the torque) if |τ_ext| ≤ T_cap, or slips the other way;
  while stuck, |τ_ext| reaching T_cap is an event that releases it. The end stops are events too:
  the arm hitting a stop loses its kinetic energy to the stop (a perfectly plastic impact) and
  rests there while the net torque presses it into the stop.

The result has the same signals (:mod:`pamarm.sim.signals`), sampled at the control ticks, and the
same metrics (:func:`pamarm.sim.kernel.rows_metrics`) as :func:`pamarm.sim.engine.simulate`.
"""

from __future__ import annotations

import math
import time as _time
from collections import namedtuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.sparse import csc_matrix

from pamarm import metrics as M
from pamarm._jit import python_function as _py
from pamarm.control.laws import INITIAL_STATE
from pamarm.control.registry import get_law
from pamarm.control.laws import brake_law_command as _brake_law_command
from pamarm.control.laws import with_voltage as _with_voltage
from pamarm.errors import ParameterError, PamarmError
from pamarm.models.arm import gravity_torque_sin as _gravity_torque_sin
from pamarm.models.arm import potential_energy as _potential_energy
from pamarm.params import Rig
from pamarm.sim import tick as T
from pamarm.units import DEG_PER_RAD
from pamarm.sim.kernel import rows_metrics
from pamarm.models.driver import DRIVER_AT_REST
from pamarm.models.sensors import noise_draws as _noise_draws
from pamarm.sim.model import Held, PlantState, Torques, Work
from pamarm.sim.model import chamber_rate as _chamber_rate
from pamarm.sim.model import initial_state as _initial_state
from pamarm.sim.model import muscle_sample as _muscle_sample
from pamarm.sim.model import valve_flow as _valve_flow
from pamarm.sim.result import SimulationResult, finish_run
from pamarm.sim.setup import Setup
from pamarm.sim.status import STATUS_NONFINITE, STATUS_OK

METHODS = ("Radau", "LSODA", "BDF")


potential_energy = _py(_potential_energy)
chamber_rate = _py(_chamber_rate)
valve_flow = _py(_valve_flow)
muscle_sample = _py(_muscle_sample)
noise_draws = _py(_noise_draws)
gravity_torque_sin = _py(_gravity_torque_sin)
initial_state = _py(_initial_state)
# the control tick, as the kernel runs it
check_status = _py(T.check_status)
sense = _py(T.sense)
apply_commands = _py(T.apply_commands)
record_row = _py(T.record_row)
row_energy = _py(T.row_energy)
brake_law_command = _py(_brake_law_command)
with_voltage = _py(_with_voltage)


def brake_law_step(law_id, law_fn, p, s, frame, map_voltage, map_yield):
    """:func:`pamarm.control.laws.brake_law_step` in plain Python, as its two parts."""
    yield_cmd, out, state = brake_law_command(law_id, law_fn, p, s, frame)
    return with_voltage(yield_cmd, out, map_voltage, map_yield), state


#: The plant's fields that are not the ODE's: the current driver's state (the reference does not
#: model it) and the sin and cos that the fixed-step paths carry with the angle.
NOT_INTEGRATED = ("driver", "sin_theta", "cos_theta")
#: The ODE's state: the plant's integrated fields and the work integrals of the muscle, brake and
#: damping torques.
OdeState = namedtuple("OdeState", tuple(f for f in PlantState._fields if f not in NOT_INTEGRATED)
                      + ("work_muscle", "work_brake", "work_damping"))


Y = {name: i for i, name in enumerate(OdeState._fields)}
Y_SIZE = len(OdeState._fields)
#: typical magnitude of each state, for the default absolute tolerance (atol = rtol * scale)
Y_SCALE = np.array(OdeState(1.0, 1.0, 1e5, 1e5, 1e5, 1e5, 1.0, 1.0, 1.0, 1.0))

# modes of the hybrid brake / end-stop element
SLIP_UP, SLIP_DOWN, HELD = 1, -1, 0

#: mode switches allowed within one control period before the run is declared ill-posed (Zeno)
MAX_SWITCHES_PER_PERIOD = 200


def _sparsity() -> csc_matrix:
    """Which state each derivative depends on (lets Radau/BDF estimate the Jacobian cheaply)."""
    s = np.zeros((Y_SIZE, Y_SIZE), dtype=bool)

    def depends(of: str, *on: str) -> None:
        s[Y[of], [Y[n] for n in on]] = True

    mech = ("theta", "omega", "p_flexor", "p_extensor")
    depends("theta", "omega")
    depends("omega", *mech, "yield_torque")
    depends("p_flexor", "theta", "omega", "p_flexor", "p_valve_flexor")
    depends("p_extensor", "theta", "omega", "p_extensor", "p_valve_extensor")
    for lag in ("p_valve_flexor", "p_valve_extensor", "yield_torque"):
        depends(lag, lag)
    for w in ("work_muscle", "work_brake", "work_damping"):
        depends(w, *mech, "yield_torque")
    return csc_matrix(s)


def plant_state(y) -> PlantState:
    """The plant's part of the ODE state, as the control tick reads it."""
    theta = float(y[Y["theta"]])
    return PlantState(*(float(y[Y[f]]) for f in PlantState._fields if f not in NOT_INTEGRATED), DRIVER_AT_REST,
                      math.sin(theta), math.cos(theta))


class _Plant:
    """The rig's continuous plant with held inputs, in plain Python over the shared model functions."""

    def __init__(self, plant, table: np.ndarray, coil_time_constant: float):
        self.p = plant
        self.table = table
        self.coil_time_constant = coil_time_constant
        # held inputs (set at every controller tick)
        self.held = Held(plant.atmospheric_pressure, plant.atmospheric_pressure, 0.0)
        self.mode = HELD
        self.evaluations = 0

    # --- the model, shared with the kernel ---------------------------------------------------
    def external(self, theta, omega, p1, p2):
        """Muscle, gravity and damping torques and the muscle sample."""
        m = muscle_sample(self.p, self.table, theta, p1, p2)
        tau_m = self.p.pulley_radius * (m.force_flexor - m.force_extensor)
        return tau_m, gravity_torque_sin(m.sin_theta, self.p.gravity_moment), -self.p.joint_damping * omega, m

    def at_upper(self, theta) -> bool:
        return theta >= self.p.angle_max - 1e-12

    def at_lower(self, theta) -> bool:
        return theta <= self.p.angle_min + 1e-12

    def contact_torques(self, mode, theta, omega, net, capacity):
        """(brake torque, end-stop torque) on the arm in ``mode``; ``net`` is τ_m + τ_g + τ_d."""
        if mode == SLIP_UP:
            return -capacity - self.p.viscous_coefficient * omega, 0.0
        if mode == SLIP_DOWN:
            return capacity - self.p.viscous_coefficient * omega, 0.0
        brake = -min(max(net, -capacity), capacity)
        rest = net + brake
        stop = -rest if (rest > 0.0 and self.at_upper(theta)) or (rest < 0.0 and self.at_lower(theta)) else 0.0
        return brake, stop

    def classify(self, y) -> int:
        """The mode the element enters at rest (ω = 0) in state ``y``."""
        theta = y[Y["theta"]]
        tau_m, tau_g, tau_d, _ = self.external(theta, 0.0, y[Y["p_flexor"]], y[Y["p_extensor"]])
        net = tau_m + tau_g + tau_d
        capacity = self.p.off_torque + y[Y["yield_torque"]]
        if -capacity <= net <= capacity:
            return HELD
        if net > 0.0:
            return HELD if self.at_upper(theta) else SLIP_UP
        return HELD if self.at_lower(theta) else SLIP_DOWN

    # --- ODE right-hand side -----------------------------------------------------------------
    def rhs(self, t, y):
        self.evaluations += 1
        s = OdeState(*y)
        p = self.p
        mode = self.mode
        omega = 0.0 if mode == HELD else s.omega
        tau_m, tau_g, tau_d, m = self.external(s.theta, omega, s.p_flexor, s.p_extensor)
        capacity = p.off_torque + s.yield_torque
        if mode == SLIP_UP:
            tau_b = -capacity - p.viscous_coefficient * omega
            domega = (tau_m + tau_g + tau_d + tau_b) / p.inertia
        elif mode == SLIP_DOWN:
            tau_b = capacity - p.viscous_coefficient * omega
            domega = (tau_m + tau_g + tau_d + tau_b) / p.inertia
        else:
            tau_b = 0.0  # no power while held
            domega = 0.0
        mdot1 = valve_flow(p, s.p_valve_flexor, s.p_flexor)
        mdot2 = valve_flow(p, s.p_valve_extensor, s.p_extensor)
        xdot = p.pulley_radius * omega
        held = self.held
        return np.array(OdeState(
            theta=omega,
            omega=domega,
            p_flexor=chamber_rate(p, s.p_flexor, m.volume_flexor, m.slope_flexor, xdot, mdot1),
            p_extensor=chamber_rate(p, s.p_extensor, m.volume_extensor, m.slope_extensor, -xdot, mdot2),
            p_valve_flexor=(held.valve_flexor - s.p_valve_flexor) / p.valve_time_constant,
            p_valve_extensor=(held.valve_extensor - s.p_valve_extensor) / p.valve_time_constant,
            yield_torque=(held.yield_command - s.yield_torque) / self.coil_time_constant,
            work_muscle=tau_m * omega,
            work_brake=tau_b * omega,
            work_damping=tau_d * omega,
        ))

    # --- events (rebuilt for every mode) -------------------------------------------------------
    def events(self):
        """Terminal events of the current mode."""
        theta, omega = Y["theta"], Y["omega"]
        evs = []
        if self.mode == SLIP_UP:
            def stop_sliding(t, y):
                return y[omega]
            stop_sliding.direction = -1.0

            def hit_upper(t, y):
                return y[theta] - self.p.angle_max
            hit_upper.direction = 1.0
            evs = [stop_sliding, hit_upper]
        elif self.mode == SLIP_DOWN:
            def stop_sliding(t, y):
                return y[omega]
            stop_sliding.direction = 1.0

            def hit_lower(t, y):
                return y[theta] - self.p.angle_min
            hit_lower.direction = -1.0
            evs = [stop_sliding, hit_lower]
        else:
            def excess(t, y):
                tau_m, tau_g, tau_d, _ = self.external(y[theta], 0.0, y[Y["p_flexor"]], y[Y["p_extensor"]])
                return tau_m + tau_g + tau_d, self.p.off_torque + y[Y["yield_torque"]]

            def breaks_up(t, y):
                net, cap = excess(t, y)
                return net - cap
            breaks_up.direction = 1.0

            def breaks_down(t, y):
                net, cap = excess(t, y)
                return net + cap
            breaks_down.direction = -1.0
            evs = []
            if not self._held_at_upper:
                evs.append(breaks_up)
            if not self._held_at_lower:
                evs.append(breaks_down)
        for e in evs:
            e.terminal = True
        return evs

    def enter(self, mode, theta):
        self.mode = mode
        self._held_at_upper = mode == HELD and self.at_upper(theta)
        self._held_at_lower = mode == HELD and self.at_lower(theta)


def simulate_reference(rig: Rig, *, law: str | None = None, method: str = "Radau", rtol: float = 1e-8,
                       atol=None, throw: bool = True) -> SimulationResult:
    """Simulate the step task of ``rig`` with ``solve_ivp`` restarted at every controller tick.

    ``method``: ``"Radau"`` (default), ``"LSODA"`` or ``"BDF"``; ``rtol``: relative tolerance;
    ``atol``: absolute tolerance (a number or one per state, SI; default ``rtol`` times a typical
    magnitude of each state: 1 rad, 1 rad/s, 1e5 Pa, 1 N m, 1 J). Returns the same signals and
    metrics as :func:`pamarm.sim.engine.simulate`; raises :class:`~pamarm.sim.result.SimulationError`
    on a failed run unless ``throw=False``.
    """
    if rig.brake.driver != "voltage":
        raise ParameterError(
            f"brake.driver = {rig.brake.driver!r} is not modelled by the reference solver; allowed with "
            f"sim.integrator = reference: voltage"
        )
    if method not in METHODS:
        raise PamarmError(f"reference method = {method!r} is not one of {', '.join(METHODS)}")
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and 1e-13 <= rtol <= 1e-2):
        raise PamarmError(f"reference rtol = {rtol!r} is outside the allowed range [1e-13, 0.01]")
    setup = Setup(rig, law)
    pp = setup.plant
    plant = _Plant(pp, setup.packed_table, setup.driver.coil_time_constant)
    atol_v = rtol * Y_SCALE if atol is None else np.broadcast_to(np.asarray(atol, dtype=float), (Y_SIZE,)).copy()
    if not (np.all(np.isfinite(atol_v)) and np.all(atol_v > 0.0)):
        raise PamarmError(f"reference atol = {atol!r}: expected positive finite tolerance(s)")
    options = {"rtol": rtol, "atol": atol_v}
    if method in ("Radau", "BDF"):
        options["jac_sparsity"] = _sparsity()

    period = rig.controller.sample_period
    n_periods, delay = setup.n_periods, setup.delay_periods
    noise = setup.noise()
    law_state = INITIAL_STATE
    ring = setup.ring()
    p_target = setup.p_target
    velocity_mode = int(pp.velocity_mode)
    law_step = get_law(setup.law).step  # the law itself (here in Python), not its compiled pointer

    y = np.zeros(Y_SIZE)
    start = initial_state(pp, *setup.p_initial)
    for f in PlantState._fields:
        if f not in NOT_INTEGRATED:
            y[Y[f]] = getattr(start, f)
    work_stop = 0.0
    energy0 = potential_energy(y[Y["theta"]], pp.gravity_moment)
    plant.enter(plant.classify(y), y[Y["theta"]])

    out = setup.output()
    status, message = STATUS_OK, None
    rows = solver_steps = restarts = switches = impacts = 0
    slot = 0
    previous_angle = math.nan
    first_step = None
    start = _time.perf_counter()
    for k in range(n_periods + 1):
        state = plant_state(y)
        status = check_status(pp, state) if np.all(np.isfinite(y)) else STATUS_NONFINITE
        if status != STATUS_OK:
            break
        # --- control sample: the kernel's tick ---
        tau_m, tau_g, tau_d, sample = plant.external(state.theta, state.omega, state.p_flexor, state.p_extensor)
        frame = sense(pp, state, sample, noise_draws(noise, k), previous_angle, velocity_mode)
        previous_angle = frame.angle
        law_out, law_state = brake_law_step(setup.law_id, law_step, setup.law_params, law_state, frame,
                                            setup.map_voltage, setup.map_yield)
        plant.held, slot = apply_commands(pp, ring, slot, delay, p_target[0], p_target[1], law_out.voltage,
                                          setup.map_voltage, setup.map_yield)
        tau_b, tau_s = plant.contact_torques(plant.mode, state.theta, state.omega, tau_m + tau_g + tau_d,
                                             pp.off_torque + state.yield_torque)
        work = Work(y[Y["work_muscle"]], y[Y["work_brake"]], y[Y["work_damping"]], work_stop)
        record_row(out, k, pp, state, sample, law_out, p_target[0], p_target[1], Torques(tau_m, tau_b, tau_d, tau_g, tau_s),
                   work, row_energy(pp, state, sample, work, energy0), frame.angle)
        rows = k + 1
        if k == n_periods:
            break

        # --- integrate the plant over the period, restarting at every mode switch ---
        t, t_end = k * period, (k + 1) * period
        n_switch = 0
        while t < t_end - 1e-15 * max(t_end, 1.0):
            sol = solve_ivp(plant.rhs, (t, t_end), y, method=method, events=plant.events(),
                            first_step=min(first_step, t_end - t) if first_step else None,
                            **options)
            restarts += 1
            solver_steps += max(len(sol.t) - 1, 0)
            if sol.status == -1:
                status, message = STATUS_NONFINITE, f"the reference solver failed at t = {t:.6f} s: {sol.message}"
                break
            if len(sol.t) > 2:
                first_step = min(float(sol.t[-1] - sol.t[-2]), period) or None
            y = sol.y[:, -1].copy()
            t = float(sol.t[-1])
            if plant.mode == HELD:
                y[Y["omega"]] = 0.0
            if sol.status == 1:  # an event ended the segment: switch mode
                n_switch += 1
                if n_switch > MAX_SWITCHES_PER_PERIOD:
                    status = STATUS_NONFINITE
                    message = (f"the brake switched between stick and slip more than {MAX_SWITCHES_PER_PERIOD} "
                               f"times within one control period at t = {t:.6f} s")
                    break
                switches += 1
                fired = [i for i, te in enumerate(sol.t_events) if len(te)]
                name = plant.events()[fired[0]].__name__ if fired else ""
                if name in ("hit_upper", "hit_lower"):
                    y[Y["theta"]] = pp.angle_max if name == "hit_upper" else pp.angle_min
                    work_stop -= 0.5 * pp.inertia * y[Y["omega"]] ** 2
                    impacts += 1
                    y[Y["omega"]] = 0.0
                elif name == "stop_sliding":
                    y[Y["omega"]] = 0.0
                if name in ("breaks_up", "breaks_down"):
                    plant.enter(SLIP_UP if name == "breaks_up" else SLIP_DOWN, y[Y["theta"]])
                else:
                    plant.enter(plant.classify(y), y[Y["theta"]])
        if status != STATUS_OK:
            break
    elapsed = _time.perf_counter() - start

    return finish_run(
        rig, setup, status, out[:rows], rows_metrics(out, rows, *setup.task), message=message, throw=throw,
        stats={"steps": solver_steps, "control_samples": rows, "solver_steps": solver_steps, "restarts": restarts,
               "mode_switches": switches, "impacts": impacts, "rhs_evaluations": plant.evaluations,
               "kernel_seconds": elapsed},
        provenance={"integrator": "reference", "method": method, "rtol": rtol, "atol": atol_v.tolist()},
    )


#: Metrics compared between the two integrators. ``energy_residual_ratio`` is left out: it measures
#: each integrator's own discretisation error (about 1e-11 for the reference), not the physics.
COMPARED_METRICS = tuple(k for k in M.METRIC_KEYS if k != "energy_residual_ratio")


def agreement(fixed: SimulationResult, reference: SimulationResult) -> dict:
    """How far a fixed-step run is from a reference run of the same rig.

    Returns ``rms_deg`` and ``max_deg`` (angle difference over the common control samples) and
    ``metrics``: for each of :data:`COMPARED_METRICS`, ``(fixed, reference, relative difference)``
    with the relative difference |a − b| / |b| (0 when both are equal, including both NaN;
    infinite when only one is NaN or b = 0 ≠ a).
    """
    n = min(len(fixed), len(reference))
    diff = (fixed["theta"][:n] - reference["theta"][:n]) * DEG_PER_RAD
    out = {"rms_deg": float(np.sqrt(np.mean(diff**2))), "max_deg": float(np.max(np.abs(diff))), "metrics": {}}
    for key in COMPARED_METRICS:
        a, b = fixed.metrics[key], reference.metrics[key]
        if (math.isnan(a) and math.isnan(b)) or a == b:
            rel = 0.0
        elif math.isnan(a) or math.isnan(b) or b == 0.0:
            rel = math.inf
        else:
            rel = abs(a - b) / abs(b)
        out["metrics"][key] = (a, b, rel)
    return out
