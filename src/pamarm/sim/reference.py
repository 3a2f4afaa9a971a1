"""Reference solver: the same rig integrated by ``scipy.integrate.solve_ivp`` at tight tolerances.

It is a second, independent integration path for checking the fixed-step engine
(:mod:`pamarm.sim.kernel`). Everything that is *model* is shared: the muscle table and
``muscle_state``, the kinematics, gravity, the ISO 6358 valve flow, the chamber pressure law, the
sensor model and the brake law are the very functions the kernel runs (their plain-Python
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
same metrics (:func:`pamarm.sim.engine.result_metrics`) as :func:`pamarm.sim.engine.simulate`.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.sparse import csc_matrix

from pamarm import metrics as M
from pamarm.control.laws import CS_SIZE, LAW_IDS, OUT_ACTIVE, OUT_ELASTIC, OUT_KINETIC, OUT_SIZE, OUT_TORQUE
from pamarm.control.laws import OUT_VOLTAGE
from pamarm.control.laws import brake_law_step as _brake_law_step
from pamarm.models.arm import contractions as _contractions
from pamarm.models.arm import gravity_torque as _gravity_torque
from pamarm.models.arm import potential_energy as _potential_energy
from pamarm.models.brake import interp_map as _interp_map
from pamarm.models.muscle import muscle_state as _muscle_state
from pamarm.models.pneumatics import chamber_pressure_rate as _chamber_pressure_rate
from pamarm.models.pneumatics import iso6358_mass_flow as _iso6358_mass_flow
from pamarm.models.sensors import FRAME_SIZE
from pamarm.models.sensors import measure as _measure
from pamarm.params import ParameterError, PamarmError, Rig
from pamarm.sim import kernel as K
from pamarm.sim import signals as S
from pamarm.sim.result import SimulationResult

METHODS = ("Radau", "LSODA", "BDF")


def _py(fn):
    """The plain-Python version of a model function (numba's ``py_func``; itself without numba)."""
    return getattr(fn, "py_func", fn)


contractions = _py(_contractions)
gravity_torque = _py(_gravity_torque)
potential_energy = _py(_potential_energy)
interp_map = _py(_interp_map)
muscle_state = _py(_muscle_state)
chamber_pressure_rate = _py(_chamber_pressure_rate)
iso6358_mass_flow = _py(_iso6358_mass_flow)
measure = _py(_measure)
brake_law_step = _py(_brake_law_step)

# state vector of the ODE
Y_THETA, Y_OMEGA, Y_P1, Y_P2, Y_PV1, Y_PV2, Y_YIELD, Y_WM, Y_WB, Y_WD = range(10)
Y_SIZE = 10
#: typical magnitude of each state, for the default absolute tolerance (atol = rtol * scale)
Y_SCALE = np.array([1.0, 1.0, 1e5, 1e5, 1e5, 1e5, 1.0, 1.0, 1.0, 1.0])

# modes of the hybrid brake / end-stop element
SLIP_UP, SLIP_DOWN, HELD = 1, -1, 0

#: mode switches allowed within one control period before the run is declared ill-posed (Zeno)
MAX_SWITCHES_PER_PERIOD = 200


def _sparsity() -> csc_matrix:
    """Which state each derivative depends on (lets Radau/BDF estimate the Jacobian cheaply)."""
    s = np.zeros((Y_SIZE, Y_SIZE), dtype=bool)
    mech = [Y_THETA, Y_OMEGA, Y_P1, Y_P2]
    s[Y_THETA, Y_OMEGA] = True
    s[Y_OMEGA, mech + [Y_YIELD]] = True
    s[Y_P1, [Y_THETA, Y_OMEGA, Y_P1, Y_PV1]] = True
    s[Y_P2, [Y_THETA, Y_OMEGA, Y_P2, Y_PV2]] = True
    s[Y_PV1, Y_PV1] = s[Y_PV2, Y_PV2] = s[Y_YIELD, Y_YIELD] = True
    for w in (Y_WM, Y_WB, Y_WD):
        s[w, mech + [Y_YIELD]] = True
    return csc_matrix(s)


class _Plant:
    """The rig's continuous plant with held inputs, in plain Python over the shared model functions."""

    def __init__(self, pp: np.ndarray, table: np.ndarray):
        self.table = table
        self.pp = pp
        (self.inertia, self.gm, self.damping, self.radius, self.xn, self.theta_n, self.ltot, self.n_p, self.kf,
         self.eps_min, self.eps_max, self.inv_step, self.angle_min, self.angle_max, self.c, self.b, self.beta,
         self.rho0, self.t0, self.temp, self.r_gas, self.n_poly, self.patm, self.tau_v, self.vdead, self.toff,
         self.tau_c, self.cv) = (
            float(pp[i]) for i in (
                K.PP_INERTIA, K.PP_GRAVITY_MOMENT, K.PP_DAMPING, K.PP_RADIUS, K.PP_XN, K.PP_THETA_N, K.PP_LTOT,
                K.PP_NP, K.PP_KF, K.PP_EPS_MIN, K.PP_EPS_MAX, K.PP_INV_STEP, K.PP_ANGLE_MIN, K.PP_ANGLE_MAX,
                K.PP_C, K.PP_B, K.PP_BETA, K.PP_RHO0, K.PP_T0, K.PP_T, K.PP_R, K.PP_N, K.PP_PATM, K.PP_TAU_V,
                K.PP_VDEAD, K.PP_TOFF, K.PP_TAU_C, K.PP_CV))
        # held inputs (set at every controller tick)
        self.valve_in1 = self.valve_in2 = self.patm
        self.yield_cmd = 0.0
        self.mode = HELD
        self.evaluations = 0

    # --- the model, shared with the kernel ---------------------------------------------------
    def muscles(self, theta, p1, p2):
        """(F1, F2, V1, V2, dV1/dx, dV2/dx) at angle θ and absolute pressures (as ``kernel.muscle_pair``)."""
        e1, e2 = contractions(theta, self.xn, self.radius, self.theta_n, self.ltot)
        f1, v1, a1, _ = muscle_state(self.table, self.eps_min, self.eps_max, self.inv_step, self.kf, self.ltot,
                                     self.n_p, p1 - self.patm, e1)
        f2, v2, a2, _ = muscle_state(self.table, self.eps_min, self.eps_max, self.inv_step, self.kf, self.ltot,
                                     self.n_p, p2 - self.patm, e2)
        return f1, f2, v1 + self.vdead, v2 + self.vdead, a1, a2

    def external(self, theta, omega, p1, p2):
        """Muscle, gravity and damping torques and the muscle state."""
        f1, f2, v1, v2, a1, a2 = self.muscles(theta, p1, p2)
        tau_m = self.radius * (f1 - f2)
        tau_g = gravity_torque(theta, self.gm)
        tau_d = -self.damping * omega
        return tau_m, tau_g, tau_d, f1, f2, v1, v2, a1, a2

    def at_upper(self, theta) -> bool:
        return theta >= self.angle_max - 1e-12

    def at_lower(self, theta) -> bool:
        return theta <= self.angle_min + 1e-12

    def contact_torques(self, mode, theta, omega, net, capacity):
        """(brake torque, end-stop torque) on the arm in ``mode``; ``net`` is τ_m + τ_g + τ_d."""
        if mode == SLIP_UP:
            return -capacity - self.cv * omega, 0.0
        if mode == SLIP_DOWN:
            return capacity - self.cv * omega, 0.0
        brake = -min(max(net, -capacity), capacity)
        rest = net + brake
        stop = -rest if (rest > 0.0 and self.at_upper(theta)) or (rest < 0.0 and self.at_lower(theta)) else 0.0
        return brake, stop

    def classify(self, theta, y) -> int:
        """The mode the element enters at rest (ω = 0) in state ``y``."""
        tau_m, tau_g, tau_d, *_ = self.external(theta, 0.0, y[Y_P1], y[Y_P2])
        net = tau_m + tau_g + tau_d
        capacity = self.toff + y[Y_YIELD]
        if -capacity <= net <= capacity:
            return HELD
        if net > 0.0:
            return HELD if self.at_upper(theta) else SLIP_UP
        return HELD if self.at_lower(theta) else SLIP_DOWN

    # --- ODE right-hand side -----------------------------------------------------------------
    def rhs(self, t, y):
        self.evaluations += 1
        theta, omega, p1, p2, pv1, pv2, yield_torque = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
        mode = self.mode
        if mode == HELD:
            omega = 0.0
        tau_m, tau_g, tau_d, f1, f2, v1, v2, a1, a2 = self.external(theta, omega, p1, p2)
        capacity = self.toff + yield_torque
        if mode == SLIP_UP:
            tau_b = -capacity - self.cv * omega
            domega = (tau_m + tau_g + tau_d + tau_b) / self.inertia
        elif mode == SLIP_DOWN:
            tau_b = capacity - self.cv * omega
            domega = (tau_m + tau_g + tau_d + tau_b) / self.inertia
        else:
            tau_b = 0.0  # no power while held
            domega = 0.0
        mdot1 = iso6358_mass_flow(pv1, p1, self.c, self.b, self.beta, self.rho0, self.t0, self.temp)
        mdot2 = iso6358_mass_flow(pv2, p2, self.c, self.b, self.beta, self.rho0, self.t0, self.temp)
        xdot = self.radius * omega
        dy = np.empty(Y_SIZE)
        dy[Y_THETA] = omega
        dy[Y_OMEGA] = domega
        dy[Y_P1] = chamber_pressure_rate(p1, v1, a1, xdot, mdot1, self.n_poly, self.r_gas, self.temp)
        dy[Y_P2] = chamber_pressure_rate(p2, v2, a2, -xdot, mdot2, self.n_poly, self.r_gas, self.temp)
        dy[Y_PV1] = (self.valve_in1 - pv1) / self.tau_v
        dy[Y_PV2] = (self.valve_in2 - pv2) / self.tau_v
        dy[Y_YIELD] = (self.yield_cmd - yield_torque) / self.tau_c
        dy[Y_WM] = tau_m * omega
        dy[Y_WB] = tau_b * omega
        dy[Y_WD] = tau_d * omega
        return dy

    # --- events (rebuilt for every mode) -------------------------------------------------------
    def events(self):
        """Terminal events of the current mode."""
        evs = []
        if self.mode == SLIP_UP:
            def stop_sliding(t, y):
                return y[Y_OMEGA]
            stop_sliding.direction = -1.0

            def hit_upper(t, y):
                return y[Y_THETA] - self.angle_max
            hit_upper.direction = 1.0
            evs = [stop_sliding, hit_upper]
        elif self.mode == SLIP_DOWN:
            def stop_sliding(t, y):
                return y[Y_OMEGA]
            stop_sliding.direction = 1.0

            def hit_lower(t, y):
                return y[Y_THETA] - self.angle_min
            hit_lower.direction = -1.0
            evs = [stop_sliding, hit_lower]
        else:
            def excess(t, y):
                tau_m, tau_g, tau_d, *_ = self.external(y[Y_THETA], 0.0, y[Y_P1], y[Y_P2])
                return tau_m + tau_g + tau_d, self.toff + y[Y_YIELD]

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
    metrics as :func:`pamarm.sim.engine.simulate`; raises :class:`~pamarm.sim.engine.SimulationError`
    on a failed run unless ``throw=False``.
    """
    if rig.brake.driver != "voltage":
        raise ParameterError(
            f"brake.driver = {rig.brake.driver!r} is not modelled by the reference solver; allowed with "
            f"sim.integrator = reference: voltage"
        )
    from pamarm.sim.engine import Setup, finish_run

    if method not in METHODS:
        raise PamarmError(f"reference method = {method!r} is not one of {', '.join(METHODS)}")
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and 1e-13 <= rtol <= 1e-2):
        raise PamarmError(f"reference rtol = {rtol!r} is outside the allowed range [1e-13, 0.01]")
    setup = Setup(rig, law)
    pp = setup.plant
    plant = _Plant(pp, setup.packed_table)
    atol_v = rtol * Y_SCALE if atol is None else np.broadcast_to(np.asarray(atol, dtype=float), (Y_SIZE,)).copy()
    if not (np.all(np.isfinite(atol_v)) and np.all(atol_v > 0.0)):
        raise PamarmError(f"reference atol = {atol!r}: expected positive finite tolerance(s)")
    options = {"rtol": rtol, "atol": atol_v}
    if method in ("Radau", "BDF"):
        options["jac_sparsity"] = _sparsity()

    period = rig.controller.sample_period
    n_periods, delay = setup.n_periods, setup.delay_periods
    patm, pmax = plant.patm, float(pp[K.PP_PMAX])
    noise = setup.noise()
    cp = setup.law_params
    cs = np.zeros(CS_SIZE)
    law_id = LAW_IDS[setup.law]
    frame = np.zeros(FRAME_SIZE)
    law_out = np.zeros(OUT_SIZE)
    ring = np.empty((delay + 1, 2))
    ring[:, 0], ring[:, 1] = setup.p_initial[0], setup.p_initial[1]
    p_target = setup.p_target

    y = np.zeros(Y_SIZE)
    y[Y_THETA] = pp[K.PP_THETA0]
    y[Y_P1] = y[Y_PV1] = patm + setup.p_initial[0]
    y[Y_P2] = y[Y_PV2] = patm + setup.p_initial[1]
    work_stop = 0.0
    energy0 = potential_energy(y[Y_THETA], plant.gm)
    plant.enter(plant.classify(y[Y_THETA], y), y[Y_THETA])

    out = np.zeros((n_periods + 1, S.N_SIGNALS))
    status, message = K.STATUS_OK, None
    rows = solver_steps = restarts = switches = impacts = 0
    previous_angle = math.nan
    first_step = None
    start = _time.perf_counter()
    for k in range(n_periods + 1):
        theta, omega, p1, p2 = y[Y_THETA], y[Y_OMEGA], y[Y_P1], y[Y_P2]
        if not np.all(np.isfinite(y)):
            status = K.STATUS_NONFINITE
            break
        if p1 <= 0.0 or p2 <= 0.0:
            status = K.STATUS_PRESSURE
            break
        if theta < plant.angle_min - 1e-9 or theta > plant.angle_max + 1e-9:
            status = K.STATUS_ANGLE
            break
        # --- control sample: sensors, controller, held outputs (as in the kernel) ---
        tau_m, tau_g, tau_d, f1, f2, *_ = plant.external(theta, omega, p1, p2)
        previous_angle = measure(frame, theta, omega, f1, f2, p1 - patm, p2 - patm, pp[K.PP_RES],
                                 int(pp[K.PP_VEL_MODE]), previous_angle, period, noise, k, pp[K.PP_ANGLE_NOISE],
                                 pp[K.PP_FORCE_NOISE], pp[K.PP_PRESSURE_NOISE])
        brake_law_step(law_id, cp, cs, frame, setup.map_voltage, setup.map_yield, law_out)
        slot = k % (delay + 1)
        ring[slot, 0], ring[slot, 1] = p_target[0], p_target[1]
        late = (k - delay) % (delay + 1)
        plant.valve_in1 = patm + min(max(ring[late, 0], 0.0), pmax)
        plant.valve_in2 = patm + min(max(ring[late, 1], 0.0), pmax)
        plant.yield_cmd = interp_map(law_out[OUT_VOLTAGE], setup.map_voltage, setup.map_yield)

        capacity = plant.toff + y[Y_YIELD]
        tau_b, tau_s = plant.contact_torques(plant.mode, theta, omega, tau_m + tau_g + tau_d, capacity)
        kinetic = 0.5 * plant.inertia * omega * omega
        potential = potential_energy(theta, plant.gm)
        row = out[k]
        row[S.SIG_TIME] = k * period
        row[S.SIG_THETA] = theta
        row[S.SIG_OMEGA] = omega
        row[S.SIG_P_FLEXOR] = p1 - patm
        row[S.SIG_P_EXTENSOR] = p2 - patm
        row[S.SIG_PV_FLEXOR] = y[Y_PV1] - patm
        row[S.SIG_PV_EXTENSOR] = y[Y_PV2] - patm
        row[S.SIG_PCMD_FLEXOR] = p_target[0]
        row[S.SIG_PCMD_EXTENSOR] = p_target[1]
        row[S.SIG_F_FLEXOR] = f1
        row[S.SIG_F_EXTENSOR] = f2
        row[S.SIG_BRAKE_CMD] = law_out[OUT_VOLTAGE]
        row[S.SIG_BRAKE_TORQUE_CMD] = law_out[OUT_TORQUE]
        row[S.SIG_BRAKE_CAPACITY] = capacity
        row[S.SIG_TAU_MUSCLE] = tau_m
        row[S.SIG_TAU_BRAKE] = tau_b
        row[S.SIG_TAU_DAMPING] = tau_d
        row[S.SIG_TAU_GRAVITY] = tau_g
        row[S.SIG_TAU_STOP] = tau_s
        row[S.SIG_KINETIC] = kinetic
        row[S.SIG_POTENTIAL] = potential
        row[S.SIG_ELASTIC] = law_out[OUT_ELASTIC]
        row[S.SIG_VIBRATION] = law_out[OUT_KINETIC] + law_out[OUT_ELASTIC]
        row[S.SIG_WORK_MUSCLE] = y[Y_WM]
        row[S.SIG_WORK_BRAKE] = y[Y_WB]
        row[S.SIG_WORK_DAMPING] = y[Y_WD]
        row[S.SIG_WORK_STOP] = work_stop
        row[S.SIG_RESIDUAL] = kinetic + potential - energy0 - (y[Y_WM] + y[Y_WB] + y[Y_WD] + work_stop)
        row[S.SIG_BRAKE_ACTIVE] = law_out[OUT_ACTIVE]
        row[S.SIG_ANGLE_MEASURED] = previous_angle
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
                status, message = K.STATUS_NONFINITE, f"the reference solver failed at t = {t:.6f} s: {sol.message}"
                break
            if len(sol.t) > 2:
                first_step = min(float(sol.t[-1] - sol.t[-2]), period) or None
            y = sol.y[:, -1].copy()
            t = float(sol.t[-1])
            if plant.mode == HELD:
                y[Y_OMEGA] = 0.0
            if sol.status == 1:  # an event ended the segment: switch mode
                n_switch += 1
                if n_switch > MAX_SWITCHES_PER_PERIOD:
                    status = K.STATUS_NONFINITE
                    message = (f"the brake switched between stick and slip more than {MAX_SWITCHES_PER_PERIOD} "
                               f"times within one control period at t = {t:.6f} s")
                    break
                switches += 1
                fired = [i for i, te in enumerate(sol.t_events) if len(te)]
                name = plant.events()[fired[0]].__name__ if fired else ""
                if name in ("hit_upper", "hit_lower"):
                    y[Y_THETA] = plant.angle_max if name == "hit_upper" else plant.angle_min
                    work_stop -= 0.5 * plant.inertia * y[Y_OMEGA] ** 2
                    impacts += 1
                    y[Y_OMEGA] = 0.0
                elif name == "stop_sliding":
                    y[Y_OMEGA] = 0.0
                if name in ("breaks_up", "breaks_down"):
                    plant.enter(SLIP_UP if name == "breaks_up" else SLIP_DOWN, y[Y_THETA])
                else:
                    plant.enter(plant.classify(y[Y_THETA], y), y[Y_THETA])
        if status != K.STATUS_OK:
            break
    elapsed = _time.perf_counter() - start

    return finish_run(
        rig, setup, status, out[:rows], message=message, throw=throw,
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
    diff = (fixed["theta"][:n] - reference["theta"][:n]) * (180.0 / math.pi)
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
