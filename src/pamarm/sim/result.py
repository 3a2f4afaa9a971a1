"""The one result type of a simulation: named, time-major signals with status and provenance."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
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
