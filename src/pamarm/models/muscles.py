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

from typing import TYPE_CHECKING

import numpy as np

from pamarm.models.force_map import build_force_map_table
from pamarm.models.mckibben import McKibbenMuscle, build_mckibben_table
from pamarm.models.muscle import MuscleGeometry, MuscleTable, build_muscle_table

if TYPE_CHECKING:  # the parameter set is read by attribute: the models sit below it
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


def describe(params: MuscleParams, table: MuscleTable, max_pressure: float) -> dict:
    """A muscle's static characteristics in SI (for ``pamarm muscle``): model, length, tabulated and
    trusted contraction ranges; at the start of the trusted range the force at ``max_pressure`` and
    the threshold pressure b/a; the contraction where the muscle goes slack at ``max_pressure``; the
    chamber volume over the table; and a force map's largest misfit."""
    start = max(table.operating_range[0], table.eps_min)
    a, b, ka, _, _ = (float(v) for v in table.interpolate(start))
    force = table.force(max_pressure, table.eps, params.muscles_per_side)
    slack = table.eps[(force <= 0.0) & (table.eps > start)]
    return {
        "model": params.model,
        "length_m": table.total_length,
        "muscles_per_side": params.muscles_per_side,
        "eps_min": table.eps_min,
        "eps_max": table.eps_max,
        "operating_range": list(table.operating_range),
        "max_pressure_pa": max_pressure,
        "reference_contraction": start,
        "force_at_max_pressure_n": params.muscles_per_side * max(0.0, a * max_pressure - b),
        "threshold_pressure_pa": b / a,
        "stiffness_slope_m": params.muscles_per_side * ka,
        "slack_contraction_at_max_pressure": float(slack[0]) if slack.size else None,
        "volume_min_m3": float(np.min(table.volume)),
        "volume_max_m3": float(np.max(table.volume)),
        "fit_residual_n": table.fit_residual,
    }
