"""pamarm: pneumatic artificial-muscle arm with an MR brake (Tomori, Midorikawa, Nakamura 2013).

The Python API (:mod:`pamarm.api`)::

    import pamarm
    result = pamarm.simulate(theta_alpha_deg=20)    # the paper's case with the energy law
    result.to_pandas(), result.plot(), result.metrics["speed_integral_rad"]

Everything else stays importable where it lives (``pamarm.sim.engine``, ``pamarm.study``, ...).
"""

from pamarm._version import __version__  # noqa: E402
from pamarm.api import compare, identify, load_rig, reproduce, simulate, sweep, tune  # noqa: E402
from pamarm.params import PamarmError, ParameterError, Rig  # noqa: E402

__all__ = ["__version__", "load_rig", "simulate", "sweep", "compare", "tune", "reproduce", "identify", "Rig", "PamarmError",
           "ParameterError", "SimulationResult", "SimulationError", "SweepResult", "CompareResult", "TuneResult",
           "ReproduceResult", "IdentifyResult"]

_LAZY = {
    "SimulationResult": "pamarm.sim.result", "SimulationError": "pamarm.sim.engine", "SweepResult": "pamarm.results",
    "CompareResult": "pamarm.results", "TuneResult": "pamarm.results", "ReproduceResult": "pamarm.results",
    "IdentifyResult": "pamarm.results",
}


def __getattr__(name: str):
    # the result types without importing the engine (numba) at ``import pamarm``
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pamarm' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
