"""The arm's plant as python-control systems: linear at an operating point, and nonlinear.

python-control is an optional dependency (``pip install 'pamarm[control]'``), imported when a
function here is first called.

The plant is the kernel's between control samples, in continuous time (model_spec §2-§6): the
muscles' static model on the rig's muscle table, gravity, joint damping, the chambers' polytropic
law fed by the ISO 6358 valve flow, and the valves' first-order lag. Its functions are those the
simulation kernel runs (:func:`pamarm.sim.model.muscle_sample`, ``valve_flow``, ``chamber_rate``,
:func:`pamarm.models.muscle.muscle_state`, :func:`pamarm.models.arm.gravity_torque_sin`). Left out:
the MR brake's Coulomb torque (a stick-slip element has no linearisation; the brake enters as a
viscous equivalent ``brake_damping`` [N m s/rad], the brake off by default, with its off-state
torque neglected), the end stops, and the valve dead time unless ``dead_time_order`` asks for a
Padé approximant of it.

* states (SI, pressures gauge): ``theta`` [rad], ``omega`` [rad/s], ``p_flexor``, ``p_extensor``
  (chambers) and ``p_valve_flexor``, ``p_valve_extensor`` (valve outlets) [Pa];
* inputs: ``p_cmd_flexor``, ``p_cmd_extensor``, the valves' pressure commands (gauge) [Pa];
* outputs: what the rig's sensors read, ``angle``, ``velocity``, ``force_flexor``,
  ``force_extensor`` [N], ``pressure_flexor``, ``pressure_extensor`` [Pa].

An operating point is an equilibrium: the arm at rest at an angle, holding a load with the
pressures the pressure controller gives for a joint stiffness (or given pressures that balance).
There every flow is zero, so the linearisation is written out from the model's own slopes
(:func:`linearize`, below): the muscle stiffness and area of the muscle table, gravity's slope,
the chambers' volumes, and the valve's conductance on its laminar branch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamarm.errors import PamarmError, ParameterError
from pamarm.units import RAD_PER_DEG

INSTALL_HINT = "pip install 'pamarm[control]'"

STATES = ("theta", "omega", "p_flexor", "p_extensor", "p_valve_flexor", "p_valve_extensor")
INPUTS = ("p_cmd_flexor", "p_cmd_extensor")
OUTPUTS = ("angle", "velocity", "force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor")

#: relative pressure step at which the valve's conductance is read, inside its laminar branch
#: (pressure ratio above ``pneumatics.laminar_ratio``), where the flow is linear in the difference
_FLOW_STEP = 1e-7
#: largest net torque an operating point may leave, relative to the load's gravity moment
_BALANCE_TOLERANCE = 1e-6


class MissingDependency(PamarmError, ImportError):
    """An optional dependency is not installed (the message names the ``pip install``)."""


def _control():
    try:
        import control
    except ImportError:
        raise MissingDependency(f"pamarm.interop.control needs python-control: {INSTALL_HINT}") from None
    return control


@dataclass(frozen=True)
class OperatingPoint:
    """An equilibrium of the plant: the rig (with the point's task), its packed plant and muscle
    table, the angle [rad], the chambers' gauge pressures [Pa], and the state and input vectors of
    the systems here."""

    rig: Any
    plant: Any
    table: np.ndarray
    angle: float
    p_flexor: float
    p_extensor: float
    brake_damping: float

    @property
    def state(self) -> np.ndarray:
        return np.array([self.angle, 0.0, self.p_flexor, self.p_extensor, self.p_flexor, self.p_extensor])

    @property
    def input(self) -> np.ndarray:
        return np.array([self.p_flexor, self.p_extensor])


def _positive(name: str, value, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0 \
            or (value == 0 and not allow_zero):
        raise ParameterError(f"{name} = {value!r}: expected a finite number {'>=' if allow_zero else '>'} 0")
    return float(value)


def operating_point(rig=None, *, angle_deg: float | None = None, load_n: float | None = None,
                    stiffness_nm_per_deg: float | None = None, pressures_kpa: tuple[float, float] | None = None,
                    brake_damping: float = 0.0) -> OperatingPoint:
    """The equilibrium at ``angle_deg`` (default: the rig's target) holding ``load_n`` (default: the
    rig's load), with the pressure controller's pressures for ``stiffness_nm_per_deg`` (default:
    the rig's) or the gauge ``pressures_kpa`` given (which must balance the load there).
    ``brake_damping``: the brake's viscous equivalent [N m s/rad] (0: the brake off)."""
    from pamarm._jit import python_function as _py
    from pamarm.control.pressure import PressureController
    from pamarm.io.rigs import resolve_rig
    from pamarm.sim.model import muscle_sample, plant_record
    from pamarm.sim.setup import muscle_table, packed_table
    from pamarm.study.scenarios import Scenario, scenario_rig

    base = resolve_rig(rig)
    t = base.task
    angle = t.target if angle_deg is None else float(angle_deg) * RAD_PER_DEG
    load = t.load if load_n is None else _positive("load_n", load_n)
    stiffness = t.stiffness if stiffness_nm_per_deg is None else _positive(
        "stiffness_nm_per_deg", stiffness_nm_per_deg, allow_zero=False) / RAD_PER_DEG
    if not math.isfinite(angle) or not base.arm.angle_min < angle < base.arm.angle_max:
        raise ParameterError(f"angle_deg = {angle_deg!r}: expected an angle inside the end stops "
                             f"({base.arm.angle_min / RAD_PER_DEG:g}, {base.arm.angle_max / RAD_PER_DEG:g}) deg")
    rig = scenario_rig(base.replace(task={"initial_angle": base.arm.angle_min}), Scenario("point", load, angle, stiffness))
    table = muscle_table(rig.muscle)
    plant = plant_record(rig, table)
    packed = packed_table(rig.muscle)
    if pressures_kpa is None:
        target = PressureController(rig, table).target
        p1, p2 = float(target.flexor), float(target.extensor)
    else:
        try:
            p1, p2 = (float(v) * 1e3 for v in pressures_kpa)
        except (TypeError, ValueError):
            raise ParameterError(f"pressures_kpa = {pressures_kpa!r}: expected two gauge pressures in kPa") from None
        patm = plant.atmospheric_pressure
        m = _py(muscle_sample)(plant, packed, angle, patm + p1, patm + p2)
        net = plant.pulley_radius * (m.force_flexor - m.force_extensor) - plant.gravity_moment * math.sin(angle)
        if abs(net) > _BALANCE_TOLERANCE * max(plant.gravity_moment, 1.0):
            raise ParameterError(f"pressures_kpa = {pressures_kpa!r}: they leave a net torque of {net:.4g} N m at "
                                 f"{angle / RAD_PER_DEG:g} deg; an operating point must be an equilibrium "
                                 "(leave pressures_kpa out for the pressure controller's)")
    return OperatingPoint(rig, plant, packed, angle, p1, p2, _positive("brake_damping", brake_damping))


def _functions():
    """The model functions as plain Python (numba's ``py_func``), as the reference solver calls them."""
    from pamarm._jit import python_function as _py
    from pamarm.models.arm import contractions, gravity_torque_sin
    from pamarm.models.muscle import muscle_state
    from pamarm.sim.model import chamber_rate, muscle_sample, valve_flow

    return (_py(muscle_sample), _py(valve_flow), _py(chamber_rate), _py(gravity_torque_sin), _py(contractions),
            _py(muscle_state))


def plant_rates(op: OperatingPoint, x, u) -> np.ndarray:
    """dx/dt of the continuous plant (see the module docstring) at state ``x`` and input ``u``."""
    muscle_sample, valve_flow, chamber_rate, gravity_torque_sin, _, _ = _functions()
    p = op.plant
    patm = p.atmospheric_pressure
    theta, omega = float(x[0]), float(x[1])
    p1, p2, pv1, pv2 = (patm + float(v) for v in x[2:6])
    m = muscle_sample(p, op.table, theta, p1, p2)
    torque = (p.pulley_radius * (m.force_flexor - m.force_extensor) + gravity_torque_sin(m.sin_theta, p.gravity_moment)
              - (p.joint_damping + p.viscous_coefficient + op.brake_damping) * omega)
    xdot = p.pulley_radius * omega
    pmax = p.max_pressure
    return np.array([
        omega,
        torque / p.inertia,
        chamber_rate(p, p1, m.volume_flexor, m.slope_flexor, xdot, valve_flow(p, pv1, p1)),
        chamber_rate(p, p2, m.volume_extensor, m.slope_extensor, -xdot, valve_flow(p, pv2, p2)),
        (min(max(float(u[0]), 0.0), pmax) + patm - pv1) / p.valve_time_constant,
        (min(max(float(u[1]), 0.0), pmax) + patm - pv2) / p.valve_time_constant,
    ])


def plant_outputs(op: OperatingPoint, x) -> np.ndarray:
    """The sensors' reading (see the module docstring) at state ``x``."""
    muscle_sample = _functions()[0]
    patm = op.plant.atmospheric_pressure
    m = muscle_sample(op.plant, op.table, float(x[0]), patm + float(x[2]), patm + float(x[3]))
    return np.array([x[0], x[1], m.force_flexor, m.force_extensor, x[2], x[3]], dtype=float)


def jacobians(op: OperatingPoint) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the plant at the equilibrium ``op``, from the model's own slopes.

    With ε_1,2 = ε_n ± r(θ − θ_n)/l and each side's force F_i, area dV/dx = a_i (= ∂F_i/∂P_i) and
    stiffness s_i = −∂F_i/∂x_i from :func:`~pamarm.models.muscle.muscle_state`:

    * ω' : ∂/∂θ = −(r²(s_1 + s_2) + M cos θ)/I, ∂/∂ω = −(c_j + c_v + c_b)/I, ∂/∂P_1,2 = ± r a_1,2/I;
    * P_i' = (nRT/V_i) ṁ_i ∓ (n P_i/V_i) a_i r ω: ∂/∂ω = ∓ n P_i a_i r/V_i, ∂/∂P_i = −(nRT/V_i) G_i,
      ∂/∂P_v,i = (nRT/V_i) G_i, with G_i = ∂ṁ/∂(P_v − P) the valve's laminar conductance at P_i
      (every other term carries ṁ = 0 or ω = 0 and vanishes);
    * P_v,i' = (u_i − P_v,i)/τ_v.
    """
    _, valve_flow, _, _, contractions, muscle_state = _functions()
    p = op.plant
    patm = p.atmospheric_pressure
    r, inertia = p.pulley_radius, p.inertia
    e1, e2 = contractions(op.angle, p.neutral_contraction, r, p.neutral_angle, p.total_length)
    sides = []
    for gauge, eps in ((op.p_flexor, e1), (op.p_extensor, e2)):
        force, volume, area, stiffness = muscle_state(op.table, p.eps_min, p.eps_max, p.inv_step, p.fibre_stiffness,
                                                      p.total_length, p.muscles_per_side, gauge, eps)
        pressure = patm + gauge
        conductance = valve_flow(p, pressure * (1.0 + _FLOW_STEP), pressure) / (pressure * _FLOW_STEP)
        sides.append((volume + p.dead_volume, area, stiffness, pressure, conductance))
    (v1, a1, s1, p1, g1), (v2, a2, s2, p2, g2) = sides
    n, gas = p.polytropic_index, p.gas_rt
    A = np.zeros((6, 6))
    A[0, 1] = 1.0
    A[1, 0] = -(r * r * (s1 + s2) + p.gravity_moment * math.cos(op.angle)) / inertia
    A[1, 1] = -(p.joint_damping + p.viscous_coefficient + op.brake_damping) / inertia
    A[1, 2] = r * a1 / inertia
    A[1, 3] = -r * a2 / inertia
    A[2, 1] = -n * p1 * a1 * r / v1
    A[2, 2] = -n * gas * g1 / v1
    A[2, 4] = n * gas * g1 / v1
    A[3, 1] = n * p2 * a2 * r / v2
    A[3, 3] = -n * gas * g2 / v2
    A[3, 5] = n * gas * g2 / v2
    A[4, 4] = A[5, 5] = -1.0 / p.valve_time_constant
    B = np.zeros((6, 2))
    B[4, 0] = B[5, 1] = 1.0 / p.valve_time_constant
    C = np.zeros((6, 6))
    C[0, 0] = C[1, 1] = 1.0
    C[2, 0], C[2, 2] = -r * s1, a1
    C[3, 0], C[3, 3] = r * s2, a2
    C[4, 2] = C[5, 3] = 1.0
    return A, B, C, np.zeros((6, 2))


def linearize(rig=None, *, angle_deg: float | None = None, load_n: float | None = None,
              stiffness_nm_per_deg: float | None = None, pressures_kpa: tuple[float, float] | None = None,
              brake_damping: float = 0.0, dead_time_order: int = 0):
    """The plant at an operating point (:func:`operating_point`'s arguments) as a linear
    ``control.StateSpace`` in deviations from it, with named states, inputs and outputs (see the
    module docstring). ``dead_time_order`` > 0 puts a Padé approximant of that order of the valves'
    dead time ``pneumatics.valve_dead_time`` before each input (its states named
    ``delay_flexor[i]``, ``delay_extensor[i]``)."""
    ct = _control()
    op = operating_point(rig, angle_deg=angle_deg, load_n=load_n, stiffness_nm_per_deg=stiffness_nm_per_deg,
                         pressures_kpa=pressures_kpa, brake_damping=brake_damping)
    sys = ct.ss(*jacobians(op), states=list(STATES), inputs=list(INPUTS), outputs=list(OUTPUTS), name="pamarm_plant")
    if isinstance(dead_time_order, bool) or not isinstance(dead_time_order, int) or dead_time_order < 0:
        raise ParameterError(f"dead_time_order = {dead_time_order!r}: expected a whole number >= 0")
    if dead_time_order == 0:
        return sys
    delays = []
    for side in ("flexor", "extensor"):
        num, den = ct.pade(op.rig.pneumatics.valve_dead_time, dead_time_order)
        d = ct.tf2ss(ct.tf(num, den))
        delays.append(ct.ss(d.A, d.B, d.C, d.D, inputs=[f"p_cmd_{side}"], outputs=[f"p_cmd_{side}_late"],
                            states=[f"delay_{side}[{i}]" for i in range(d.nstates)], name=f"dead_time_{side}"))
    plant = ct.ss(sys.A, sys.B, sys.C, sys.D, states=list(STATES), inputs=["p_cmd_flexor_late", "p_cmd_extensor_late"],
                  outputs=list(OUTPUTS), name="plant")
    return ct.interconnect([*delays, plant], inputs=list(INPUTS), outputs=list(OUTPUTS), name="pamarm_plant_delayed")


def nonlinear_system(rig=None, *, angle_deg: float | None = None, load_n: float | None = None,
                     stiffness_nm_per_deg: float | None = None, pressures_kpa: tuple[float, float] | None = None,
                     brake_damping: float = 0.0):
    """The plant as a python-control nonlinear system (``control.NonlinearIOSystem``) for its
    simulators (``control.input_output_response``), in absolute states (SI, pressures gauge; see
    the module docstring). The operating point's arguments set the task (load) and give
    ``sys.operating_point``, the equilibrium (state, input) to start from."""
    ct = _control()
    op = operating_point(rig, angle_deg=angle_deg, load_n=load_n, stiffness_nm_per_deg=stiffness_nm_per_deg,
                         pressures_kpa=pressures_kpa, brake_damping=brake_damping)
    sys = ct.nlsys(lambda t, x, u, params: plant_rates(op, x, u), lambda t, x, u, params: plant_outputs(op, x),
                   states=list(STATES), inputs=list(INPUTS), outputs=list(OUTPUTS), name="pamarm_plant_nonlinear")
    sys.operating_point = (op.state, op.input)
    return sys


def arm_mode(sys) -> tuple[float, float]:
    """(natural frequency [Hz], damping ratio) of the least-damped oscillatory pole pair of a linear
    system; (NaN, NaN) if it has none."""
    poles = np.linalg.eigvals(np.asarray(sys.A))
    pairs = [s for s in poles if s.imag > 1e-9]
    if not pairs:
        return math.nan, math.nan
    wn = np.abs(pairs)
    zeta = -np.real(pairs) / wn
    i = int(np.argmin(zeta))
    return float(wn[i] / (2 * math.pi)), float(zeta[i])


#: the grid of :func:`frequency_table` by default: loads [N] and joint stiffnesses [N m/deg]
DEFAULT_LOADS_N = (0.0, 2.5, 5.0, 7.5, 9.6, 12.5, 15.0, 17.5, 20.0)
DEFAULT_STIFFNESS_NM_PER_DEG = (0.05, 0.1, 0.2)


def frequency_table(rig=None, *, loads_n=DEFAULT_LOADS_N, stiffnesses_nm_per_deg=DEFAULT_STIFFNESS_NM_PER_DEG,
                    angle_deg: float | None = None, brake_damping: float = 0.0):
    """Natural frequency and damping of the arm's mode against load and joint stiffness, at
    ``angle_deg`` (default: the rig's target), as a ``pandas.DataFrame``: one row per (load,
    stiffness) with ``natural_frequency_hz``, ``damping_ratio``, ``damped_period_s`` (2π/ω_d, the
    period between peaks of the ringing), ``mechanical_frequency_hz`` (√(k/I)/2π of the muscles'
    and gravity's stiffness alone, the chambers held) and ``status`` ("ok", or why the pressure
    controller cannot hold the point)."""
    import pandas as pd

    from pamarm.control.pressure import InfeasibleError

    rows = []
    for stiffness in stiffnesses_nm_per_deg:
        for load in loads_n:
            row = {"load_n": float(load), "stiffness_nm_per_deg": float(stiffness)}
            try:
                sys = linearize(rig, angle_deg=angle_deg, load_n=load, stiffness_nm_per_deg=stiffness,
                                brake_damping=brake_damping)
            except InfeasibleError as exc:
                rows.append({**row, "natural_frequency_hz": math.nan, "damping_ratio": math.nan,
                             "damped_period_s": math.nan, "mechanical_frequency_hz": math.nan, "status": str(exc)})
                continue
            fn, zeta = arm_mode(sys)
            wd = 2 * math.pi * fn * math.sqrt(max(1.0 - zeta * zeta, 0.0))
            k = -sys.A[1, 0]
            rows.append({**row, "natural_frequency_hz": fn, "damping_ratio": zeta,
                         "damped_period_s": 2 * math.pi / wd if wd > 0 else math.nan,
                         "mechanical_frequency_hz": math.sqrt(max(k, 0.0)) / (2 * math.pi), "status": "ok"})
    return pd.DataFrame(rows)


def frequency_figure(table):
    """The figure of :func:`frequency_table`: natural frequency and damping ratio against load, one
    line per joint stiffness."""
    from pamarm.plotting import _plt

    fig, (ax_f, ax_z) = _plt().subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    for stiffness, rows in table.groupby("stiffness_nm_per_deg"):
        ax_f.plot(rows["load_n"], rows["natural_frequency_hz"], "o-", label=f"{stiffness:g} N m/deg")
        ax_z.plot(rows["load_n"], rows["damping_ratio"], "o-", label=f"{stiffness:g} N m/deg")
    ax_f.set_ylabel("natural frequency [Hz]")
    ax_z.set_ylabel("damping ratio")
    ax_z.set_xlabel("load [N]")
    ax_f.legend(title="joint stiffness")
    ax_f.grid(True, alpha=0.3)
    ax_z.grid(True, alpha=0.3)
    ax_f.set_title("The arm's mode, linearised at the target (brake off)")
    return fig


def peak_period(time, theta, *, skip: int = 0) -> float:
    """The mean time between successive peaks (local maxima) of ``theta`` [s], after the first
    ``skip`` peaks: the ringing period of a step response. NaN with fewer than two peaks."""
    t = np.asarray(time, dtype=float)
    y = np.asarray(theta, dtype=float)
    peaks = np.flatnonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:])) + 1
    peaks = peaks[skip:]
    if len(peaks) < 2:
        return math.nan
    # each peak's time refined by the parabola through it and its neighbours
    refined = []
    for i in peaks:
        y0, y1, y2 = y[i - 1], y[i], y[i + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        refined.append(t[i] + shift * (t[i + 1] - t[i]))
    return float(np.mean(np.diff(refined)))
