"""Set up and run a simulation of a rig; return one :class:`SimulationResult`."""

from __future__ import annotations

import functools
import time as _time
from enum import IntEnum

import numpy as np

import pamarm
from pamarm import metrics as M
from pamarm.control.laws import CS_SIZE, LAW_IDS, law_parameters
from pamarm.control.pressure import PressureController
from pamarm.models.driver import DS_SIZE, driver_vector
from pamarm.models.muscle import MuscleTable
from pamarm.models.muscles import build_table
from pamarm.models.sensors import NOISE_COLUMNS
from pamarm.params import MuscleParams, PamarmError, Rig
from pamarm.sim import kernel as K
from pamarm.sim import signals as S
from pamarm.sim.result import SimulationResult


class Status(IntEnum):
    """Outcome of a run; ``Status.X.message`` is the human explanation."""

    OK = K.STATUS_OK
    NONFINITE = K.STATUS_NONFINITE
    PRESSURE = K.STATUS_PRESSURE
    ANGLE = K.STATUS_ANGLE

    @property
    def message(self) -> str:
        return {
            0: "ok",
            1: "the state became non-finite (NaN or infinity); reduce sim.dt",
            2: "a chamber pressure fell to zero absolute or below; reduce sim.dt or check the pneumatics",
            3: "the angle left the movable range despite the end stops",
        }[int(self)]


class SimulationError(PamarmError, RuntimeError):
    """A run stopped on a non-finite state or a violated bound (``.result`` holds what was computed)."""

    def __init__(self, message: str, result: "SimulationResult"):
        super().__init__(message)
        self.result = result


@functools.lru_cache(maxsize=32)
def muscle_table(params: MuscleParams) -> MuscleTable:
    """The static muscle table for a muscle parameter set, of its model (cached: it depends on nothing else)."""
    return build_table(params)


def plant_vector(rig: Rig, table: MuscleTable) -> np.ndarray:
    """Pack the rig's plant parameters into the kernel's flat vector (SI)."""
    m, a, pn, b, s = rig.muscle, rig.arm, rig.pneumatics, rig.brake, rig.sensors
    values = {
        "dt": rig.sim.dt,
        "sample_period": rig.controller.sample_period,
        "inertia": rig.inertia,
        "gravity_moment": rig.gravity_moment,
        "joint_damping": a.joint_damping,
        "pulley_radius": a.pulley_radius,
        "neutral_contraction": a.neutral_contraction,
        "neutral_angle": a.neutral_angle,
        "total_length": m.total_length,
        "muscles_per_side": float(m.muscles_per_side),
        "fibre_stiffness": m.fibre_stiffness,
        "eps_min": table.eps_min,
        "eps_max": table.eps_max,
        "inv_step": (table.n - 1) / (table.eps_max - table.eps_min),
        "angle_min": a.angle_min,
        "angle_max": a.angle_max,
        "conductance": pn.sonic_conductance,
        "critical_ratio": pn.critical_pressure_ratio,
        "laminar_ratio": pn.laminar_ratio,
        "ref_density": pn.reference_density,
        "ref_temperature": pn.reference_temperature,
        "temperature": pn.gas_temperature,
        "gas_constant": pn.gas_constant,
        "polytropic_index": pn.polytropic_index,
        "atmospheric_pressure": pn.atmospheric_pressure,
        "valve_time_constant": pn.valve_time_constant,
        "dead_volume": pn.dead_volume,
        "max_pressure": pn.max_pressure,
        "off_torque": b.off_torque,
        "coil_time_constant": b.coil_time_constant,
        "viscous_coefficient": b.viscous_coefficient,
        "initial_angle": rig.task.initial_angle,
        "encoder_resolution": s.encoder_resolution,
        "velocity_mode": 0.0 if s.velocity == "true" else 1.0,
        "angle_noise": s.angle_noise,
        "force_noise": s.force_noise,
        "pressure_noise": s.pressure_noise,
    }
    pp = np.empty(K.PLANT_SIZE)
    for name, i in K.PP.items():
        pp[i] = values[name]
    return pp


class Setup:
    """Everything a run needs, computed once from a rig: tables, controller, packed vectors."""

    def __init__(self, rig: Rig, law: str | None = None):
        self.rig = rig
        self.law = law or rig.controller.law
        if self.law not in LAW_IDS:
            raise PamarmError(f"unknown brake law {self.law!r}; known: {', '.join(LAW_IDS)}")
        self.table = muscle_table(rig.muscle)
        self.pressure = PressureController(rig, self.table)
        tgt = self.pressure.target
        self.law_params = law_parameters(rig, tgt.area_slope_flexor, tgt.area_slope_extensor,
                                         tgt.resistance_slope_flexor, tgt.resistance_slope_extensor)
        mv, my = rig.brake.yield_map()
        self.map_voltage = np.asarray(mv, dtype=float)
        self.map_yield = np.asarray(my, dtype=float)
        self.plant = plant_vector(rig, self.table)
        self.driver = driver_vector(rig.brake, rig.sim.dt)
        self.packed_table = self.table.packed()
        period = rig.controller.sample_period
        self.steps_per_period = int(round(period / rig.sim.dt))
        self.n_periods = int(round(rig.sim.duration / period))
        self.delay_periods = int(round(rig.pneumatics.valve_dead_time / period))
        self.p_initial = np.array([self.pressure.initial.flexor, self.pressure.initial.extensor])
        self.p_target = np.array([self.pressure.target.flexor, self.pressure.target.extensor])

    def noise(self) -> np.ndarray:
        s = self.rig.sensors
        if s.angle_noise == 0.0 and s.force_noise == 0.0 and s.pressure_noise == 0.0:
            return np.zeros((0, NOISE_COLUMNS))
        rng = np.random.default_rng(s.seed)
        return rng.standard_normal((self.n_periods + 1, NOISE_COLUMNS))

    def run_kernel(self, out: np.ndarray | None = None):
        """Run the compiled kernel; returns (status, rows, steps, out)."""
        if out is None:
            out = np.zeros((self.n_periods + 1, S.N_SIGNALS))
        cs = np.zeros(CS_SIZE)
        status, rows, steps = K.simulate_kernel(
            K.plant_tuple(self.plant), self.packed_table, self.map_voltage, self.map_yield, LAW_IDS[self.law], self.law_params,
            cs, self.noise(), self.n_periods, self.steps_per_period, self.delay_periods, self.p_initial,
            self.p_target, out, K.plant_tuple(self.driver), np.zeros(DS_SIZE),
        )
        return int(status), int(rows), int(steps), out


def result_metrics(rig: Rig, data: np.ndarray) -> dict[str, float]:
    """All metrics of a recorded run (rows × signals array)."""
    t = rig.task
    out = M.step_metrics(data[:, S.SIG_TIME], data[:, S.SIG_THETA], t.target, t.initial_angle, rig.sim.settle_band)
    out.update(M.brake_metrics(data[:, S.SIG_TIME], data[:, S.SIG_TAU_BRAKE], data[:, S.SIG_BRAKE_TORQUE_CMD],
                               data[:, S.SIG_BRAKE_CMD], data[:, S.SIG_WORK_BRAKE]))
    out["energy_residual_ratio"] = M.energy_residual_ratio(data[:, S.SIG_KINETIC], data[:, S.SIG_POTENTIAL],
                                                           data[:, S.SIG_RESIDUAL])
    return out


def run_data(rig: Rig, law: str | None = None, out: np.ndarray | None = None) -> tuple[int, int, int, np.ndarray]:
    """(status, rows, steps, data) of a run by the rig's integrator, without building a result:
    the fixed-step kernel into ``out`` (reused by sweeps), or the reference solver."""
    if rig.sim.integrator == "reference":
        r = simulate(rig, law=law, throw=False)
        return int(Status[r.status.upper()]), len(r), int(r.stats["steps"]), r.data
    return Setup(rig, law).run_kernel(out)


def simulate(rig: Rig, *, law: str | None = None, throw: bool = True) -> SimulationResult:
    """Simulate the step task of ``rig`` with brake law ``law`` (default: ``rig.controller.law``).

    Raises :class:`SimulationError` on a non-finite state or a violated bound unless
    ``throw=False``, in which case the result carries the status and the rows computed so far.
    With ``sim.integrator = "reference"`` the run goes through :func:`pamarm.sim.reference.simulate_reference`.
    """
    if rig.sim.integrator == "reference":
        from pamarm.sim.reference import simulate_reference

        return simulate_reference(rig, law=law, method=rig.sim.reference_method, rtol=rig.sim.reference_rtol,
                                  throw=throw)
    setup = Setup(rig, law)
    start = _time.perf_counter()
    status, rows, steps, data = setup.run_kernel()
    elapsed = _time.perf_counter() - start
    return finish_run(rig, setup, status, data[:rows], stats={"steps": steps, "control_samples": rows,
                                                               "kernel_seconds": elapsed}, throw=throw)


def finish_run(rig: Rig, setup: Setup, status: int, data: np.ndarray, *, stats: dict, provenance: dict | None = None,
               message: str | None = None, throw: bool = True) -> SimulationResult:
    """The :class:`SimulationResult` of a run of either integrator: metrics, status, provenance;
    raises :class:`SimulationError` for a failed run when ``throw``."""
    rows = data.shape[0]
    st = Status(status)
    metrics = result_metrics(rig, data) if rows > 1 else {k: float("nan") for k in M.METRIC_KEYS}
    result = SimulationResult(
        data=data,
        names=S.NAMES,
        units=S.UNITS,
        status=st.name.lower(),
        message=message or st.message,
        metrics=metrics,
        rig=rig,
        law=setup.law,
        stats=stats,
        provenance={"package": "pamarm", "version": pamarm.__version__, "law": setup.law,
                    "pressures_initial_pa": setup.p_initial.tolist(), "pressures_target_pa": setup.p_target.tolist(),
                    # the valve dead time acts in whole control samples: what the run used
                    "valve_dead_time_effective_s": setup.delay_periods * rig.controller.sample_period,
                    **(provenance or {})},
    )
    if st is not Status.OK and throw:
        raise SimulationError(f"simulation stopped at t = {data[-1, S.SIG_TIME] if rows else 0.0:.4f} s: "
                              f"{result.message}", result)
    return result
