"""Names, units and boundary conversions of the recorded signals (shared by results, CSV, plots).

Inside pamarm every signal is SI; the CSV boundary converts angles to degrees and pressures to kPa
once, here. Every torque is signed as applied to the arm, positive lifting.
"""

from __future__ import annotations

from collections import namedtuple

from pamarm.units import DEG_PER_RAD

# (internal name, SI unit, CSV column, factor from SI to the CSV unit, description)
SIGNALS: tuple[tuple[str, str, str, float, str], ...] = (
    ("time", "s", "time_s", 1.0, "time since the step command"),
    ("theta", "rad", "theta_deg", DEG_PER_RAD, "joint angle from hanging"),
    ("omega", "rad/s", "omega_rad_s", 1.0, "joint angular velocity"),
    ("p_flexor", "Pa", "p_flexor_kpa", 1e-3, "flexor (muscle 1) gauge pressure"),
    ("p_extensor", "Pa", "p_extensor_kpa", 1e-3, "extensor (muscle 2) gauge pressure"),
    ("p_valve_flexor", "Pa", "p_valve_flexor_kpa", 1e-3, "flexor valve outlet gauge pressure"),
    ("p_valve_extensor", "Pa", "p_valve_extensor_kpa", 1e-3, "extensor valve outlet gauge pressure"),
    ("p_cmd_flexor", "Pa", "p_cmd_flexor_kpa", 1e-3, "flexor pressure command issued"),
    ("p_cmd_extensor", "Pa", "p_cmd_extensor_kpa", 1e-3, "extensor pressure command issued"),
    ("f_flexor", "N", "f_flexor_n", 1.0, "flexor tension (load cell 1)"),
    ("f_extensor", "N", "f_extensor_n", 1.0, "extensor tension (load cell 2)"),
    ("brake_cmd", "V", "brake_cmd_v", 1.0, "brake command voltage"),
    ("brake_torque_cmd", "N m", "brake_torque_cmd_nm", 1.0, "torque commanded by the brake law (tau_m)"),
    ("brake_capacity", "N m", "brake_capacity_nm", 1.0, "brake torque capacity T_off + T_y"),
    ("tau_muscle", "N m", "tau_muscle_nm", 1.0, "muscle torque r (F1 - F2)"),
    ("tau_brake", "N m", "tau_brake_nm", 1.0, "brake torque on the arm"),
    ("tau_damping", "N m", "tau_damping_nm", 1.0, "joint damping torque"),
    ("tau_gravity", "N m", "tau_gravity_nm", 1.0, "gravity torque of link and load"),
    ("tau_stop", "N m", "tau_stop_nm", 1.0, "end-stop torque"),
    ("kinetic_energy", "J", "kinetic_energy_j", 1.0, "kinetic energy of the arm"),
    ("potential_energy", "J", "potential_energy_j", 1.0, "gravitational potential energy (zero hanging)"),
    ("elastic_energy", "J", "elastic_energy_j", 1.0, "elastic energy W_e of eqs 3-10, from sensors"),
    ("vibration_energy", "J", "vibration_energy_j", 1.0, "W_k + W_e of eqs 1-10, from sensors"),
    ("work_muscle", "J", "work_muscle_j", 1.0, "work done on the arm by the muscles"),
    ("work_brake", "J", "work_brake_j", 1.0, "work done on the arm by the brake (never positive)"),
    ("work_damping", "J", "work_damping_j", 1.0, "work done on the arm by joint damping"),
    ("work_stop", "J", "work_stop_j", 1.0, "work done on the arm by the end stops"),
    ("energy_residual", "J", "energy_residual_j", 1.0, "kinetic + potential - initial - work of all torques"),
    ("brake_active", "", "brake_active", 1.0, "1 once the brake law is latched on"),
    ("angle_measured", "rad", "angle_measured_deg", DEG_PER_RAD, "encoder reading seen by the controller"),
)

NAMES = tuple(s[0] for s in SIGNALS)
INDEX = {name: i for i, name in enumerate(NAMES)}
UNITS = {s[0]: s[1] for s in SIGNALS}
N_SIGNALS = len(SIGNALS)


#: Signals by name, in column order (a named tuple type)
Row = namedtuple("Row", NAMES)
#: The column of each signal by name: ``COL.theta`` (a constant the compiled recorder indexes with)
COL = Row(*range(N_SIGNALS))


def column(data, name: str):
    """The column of signal ``name`` in a (samples × signals) array."""
    return data[:, INDEX[name]]
