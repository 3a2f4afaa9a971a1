"""The one result type of a simulation: named, time-major signals with status and provenance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from matplotlib.figure import Figure

from pamarm._version import __version__
from pamarm.errors import PamarmError
from pamarm.metrics import METRIC_KEYS
from pamarm.sim import signals as S
from pamarm.sim.status import Status


@dataclass(frozen=True, eq=False, repr=False)
class SimulationResult:
    """A run: ``data`` is (samples × signals), time-major; ``result["theta"]`` is one signal (SI).

    ``status`` is ``"ok"`` or the name of what stopped the run (``message`` says it in words);
    ``metrics`` maps :data:`pamarm.metrics.METRIC_KEYS` to floats (NaN when undefined, e.g. a run
    that never settles); ``rig`` is the full parameter set that produced it, so it can be rerun.
    """

    data: np.ndarray
    names: tuple[str, ...]
    units: dict[str, str]
    status: str
    message: str
    metrics: dict[str, float]
    rig: Any
    law: str
    stats: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no signal {name!r}; signals: {', '.join(self.names)}") from None

    @property
    def time(self) -> np.ndarray:
        return self["time"]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def __len__(self) -> int:
        return self.data.shape[0]

    # views: a table, a figure, a notebook's summary (pamarm._display)
    def to_pandas(self) -> "pandas.DataFrame":
        """The signals as a DataFrame with the columns and units of ``timeseries.csv`` (``time_s``,
        ``theta_deg``, ``p_flexor_kpa``, ...); ``.attrs`` holds the status, law and metrics."""
        from pamarm._display import result_frame

        return result_frame(self)

    def plot(self, title: str | None = None) -> "Figure":
        """The standard panels (angle with the target and the dissipation section, pressures,
        muscle forces, brake, energies) against time; returns the figure."""
        from pamarm._display import result_figure

        return result_figure(self, title)

    def __repr__(self) -> str:
        from pamarm._display import result_repr

        return result_repr(self)

    def _repr_html_(self) -> str:
        from pamarm._display import result_html

        return result_html(self)


class SimulationError(PamarmError, RuntimeError):
    """A run stopped on a non-finite state or a violated bound (``.result`` holds what was computed)."""

    def __init__(self, message: str, result: SimulationResult):
        super().__init__(message)
        self.result = result


def finish_run(rig, setup, status: int, data: np.ndarray, metrics, *, stats: dict, provenance: dict | None = None,
               message: str | None = None, throw: bool = True) -> SimulationResult:
    """The :class:`SimulationResult` of a run of either integrator (``setup``: its
    :class:`~pamarm.sim.setup.Setup`; ``metrics``: a :class:`~pamarm.metrics.Metrics`); raises
    :class:`SimulationError` for a failed run when ``throw``."""
    rows = data.shape[0]
    st = Status(status)
    result = SimulationResult(
        data=data,
        names=S.NAMES,
        units=S.UNITS,
        status=st.name.lower(),
        message=message or st.message,
        metrics={k: float(v) for k, v in zip(METRIC_KEYS, metrics)},
        rig=rig,
        law=setup.law,
        stats=stats,
        provenance={"package": "pamarm", "version": __version__, "law": setup.law,
                    "scheme": rig.sim.scheme if rig.sim.integrator == "fixed" else None,
                    "pressures_initial_pa": list(setup.p_initial), "pressures_target_pa": list(setup.p_target),
                    # the valve dead time acts in whole control samples: what the run used
                    "valve_dead_time_effective_s": setup.delay_periods * rig.controller.sample_period,
                    **(provenance or {})},
    )
    if st is not Status.OK and throw:
        raise SimulationError(f"simulation stopped at t = {data[-1, S.INDEX['time']] if rows else 0.0:.4f} s: "
                              f"{result.message}", result)
    return result
