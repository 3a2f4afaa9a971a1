"""The one result type of a simulation: named, time-major signals with status and provenance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from matplotlib.figure import Figure


@dataclass(frozen=True, eq=False, repr=False)
class SimulationResult:
    """A run: ``data`` is (samples × signals), time-major; ``result["theta"]`` is one signal (SI).

    ``status`` is ``"ok"`` or the name of what stopped the run (``message`` says it in words);
    ``metrics`` maps `pamarm.metrics.METRIC_KEYS` to floats (NaN when undefined, e.g. a run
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
