"""The muscle models a rig can choose (``[muscle] model = ...``), all fed to the simulation through
the one table the kernel interpolates (:class:`pamarm.models.muscle.MuscleTable`):

* ``straight_fibre``: the paper's muscle, reconstructed (:mod:`pamarm.models.muscle`);
* ``mckibben``: a braided muscle, Chou–Hannaford with the Tondu–Lopez factor and a bladder term
  (:mod:`pamarm.models.mckibben`);
* ``table``: a measured or digitised force map (:mod:`pamarm.models.force_map`).

Each gives F(P, ε) = n_p max(0, a(ε) P_g − b(ε)), its stiffness −∂F/∂x = Ka P − kb, and the
chamber volume V(ε) with dV/dx = a(ε) (virtual work), which is what the pressure controller, the
pneumatics and the brake laws use.
"""

from __future__ import annotations

from pamarm.models.force_map import build_force_map_table
from pamarm.models.mckibben import McKibbenMuscle, build_mckibben_table
from pamarm.models.muscle import MuscleGeometry, MuscleTable, build_muscle_table
from pamarm.params import MuscleParams


def mckibben_muscle(params: MuscleParams) -> McKibbenMuscle:
    """The McKibben muscle of a parameter set with ``model = "mckibben"``."""
    return McKibbenMuscle(rest_length=params.rest_length, rest_radius=params.rest_radius,
                          braid_angle=params.braid_angle, end_factor=params.end_factor,
                          bladder_force=params.bladder_force, bladder_stiffness=params.bladder_stiffness)


def build_table(params: MuscleParams) -> MuscleTable:
    """The kernel's static table (a, b, Ka, kb, V on a uniform contraction grid) of any muscle model."""
    if params.model == "straight_fibre":
        geometry = MuscleGeometry(
            segment_length=params.segment_length,
            n_segments=params.n_segments,
            rest_radius=params.rest_radius,
            wall_thickness=params.wall_thickness,
            elastic_modulus=params.elastic_modulus,
            rubber_law=params.rubber_law,
            profile=params.profile,
        )
        return build_muscle_table(geometry, eps_min=params.eps_min, eps_max=params.eps_max, n=params.table_points)
    if params.model == "mckibben":
        return build_mckibben_table(mckibben_muscle(params), eps_min=params.eps_min, eps_max=params.eps_max,
                                    n=params.table_points)
    if params.model == "table":
        return build_force_map_table(params.map_pressure, params.map_contraction, params.map_force,
                                     rest_length=params.rest_length, rest_radius=params.rest_radius,
                                     tolerance=params.map_tolerance, eps_min=params.eps_min, eps_max=params.eps_max,
                                     n=params.table_points)
    raise ValueError(f"muscle.model = {params.model!r} is not a known muscle model")
