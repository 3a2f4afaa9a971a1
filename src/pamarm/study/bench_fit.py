"""Static sub-fits of bench data (docs/identify.md): the MR brake's torque against its command (and
speed), like the paper's Fig 3, written as the ``table`` torque map; one muscle's force against
pressure and contraction, fitting the keys of the rig's static muscle model.

Both read their CSV through the shared numeric-CSV reader (:mod:`pamarm.io.csvtable`), fit by least
squares with intervals from the Jacobian scaled by the residual variance (the bench's scatter is
the noise), and give what they fitted as rig keys, a figure and a report section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pamarm.params import ParameterError, Rig

#: the brake bench CSV's columns (name -> factor to SI); voltage_v and torque_nm are required
BRAKE_COLUMNS = {"voltage_v": 1.0, "torque_nm": 1.0, "speed_rad_s": 1.0, "speed_deg_s": math.pi / 180.0}
#: the muscle bench CSV's columns
MUSCLE_COLUMNS = {"pressure_kpa": 1e3, "pressure_pa": 1.0, "pressure_bar": 1e5, "contraction": 1.0,
                  "contraction_pct": 1e-2, "force_n": 1.0}
#: most knots of a fitted torque map
MAX_KNOTS = 8
#: the muscle keys fitted for each model, and the table points used while fitting
MUSCLE_KEYS = {"straight_fibre": ("rest_radius", "elastic_modulus"),
               "mckibben": ("braid_angle", "end_factor", "bladder_force")}
FIT_TABLE_POINTS = 200


class BenchError(ParameterError):
    """Bench data that cannot be read or fitted (one line: file, line, column, problem)."""


def _read(path, columns: dict, required_groups, limit: int, what: str):
    from pamarm._files import read_text_file
    from pamarm._text import printable
    from pamarm.io.csvtable import read_numeric_table

    where = printable(str(path), 200)
    text = read_text_file(path, where, "CSV file", BenchError, encoding="utf-8-sig", limit=limit)

    def check(header, lineno):
        for group in required_groups:
            found = [c for c in group if c in header]
            if not found:
                raise BenchError(f"{where}:{lineno}: the required column {' or '.join(group)} is missing")
            if len(found) > 1:
                raise BenchError(f"{where}:{lineno}: columns {' and '.join(found)} both give the same quantity")

    table = read_numeric_table(text, where, BenchError, columns, check_header=check,
                               header_hint=f"expected columns such as {', '.join(g[0] for g in required_groups)}",
                               max_rows=1_000_000, what=what)
    return table, where


def _col(table, names, columns):
    for n in names:
        if n in table.header:
            return table.column(n) * columns[n]
    return None


def _intervals(jac: np.ndarray, resid: np.ndarray):
    """(standard errors, covariance) from the Jacobian and the residual variance."""
    m, n = jac.shape
    s2 = float(resid @ resid) / max(m - n, 1)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    return np.sqrt(np.clip(np.diag(cov), 0.0, None)), cov


# ------------------------------------------------------------------------------------------------
# the brake


@dataclass
class BrakeFit:
    """The brake's torque map fitted to bench data: total torque at each knot voltage (the
    ``table`` map), the viscous coefficient (with speeds), intervals, and the data."""

    source: str
    rig: Rig
    knots: np.ndarray
    torque: np.ndarray
    torque_ci: np.ndarray
    viscous: float | None
    viscous_ci: tuple[float, float] | None
    voltage: np.ndarray
    measured: np.ndarray
    speed: np.ndarray | None
    rms: float
    kind: str = "brake"
    figure_name: str = "brake_map.png"

    def values(self) -> dict:
        t = [float(v) for v in self.torque]
        out = {"brake.torque_map": "table", "brake.map_voltage": [float(v) for v in self.knots],
               "brake.map_torque": t, "brake.off_torque": t[0],
               "brake.max_torque": max(t[-1], t[0] + 1e-6)}
        if self.viscous is not None:
            out["brake.viscous_coefficient"] = self.viscous
        return out

    def apply(self, rig: Rig) -> Rig:
        changes: dict = {}
        for key, v in self.values().items():
            section, name = key.split(".", 1)
            changes.setdefault(section, {})[name] = v
        return rig.replace(**changes)

    def notes(self, when: str) -> dict:
        iv = "; ".join(f"{v:g} V: [{lo:.4g}, {hi:.4g}]" for v, (lo, hi) in zip(self.knots, self.torque_ci))
        out = {"brake.map_torque": f"# fitted by pamarm identify from {self.source} on {when}: 95 % intervals "
                                   f"(N m) {iv}; RMS misfit {self.rms:.3g} N m",
               "brake.torque_map": f"# set by pamarm identify from the bench data {self.source}"}
        if self.viscous is not None:
            out["brake.viscous_coefficient"] = (f"# fitted by pamarm identify from {self.source} on {when}: 95 % "
                                                f"interval [{self.viscous_ci[0]:.4g}, {self.viscous_ci[1]:.4g}] "
                                                f"N m s/rad")
        return out

    @property
    def summary(self) -> str:
        visc = f", viscous {self.viscous:.4g} N m s/rad" if self.viscous is not None else ""
        return (f"torque map of {len(self.knots)} knots, {self.torque[0]:.4g} to {self.torque[-1]:.4g} N m{visc}, "
                f"RMS misfit {self.rms:.3g} N m over {len(self.voltage)} points")

    def to_json(self) -> dict:
        return {"source": self.source, "map_voltage_v": self.knots.tolist(), "map_torque_nm": self.torque.tolist(),
                "map_torque_ci95_nm": self.torque_ci.tolist(), "viscous_coefficient": self.viscous,
                "viscous_ci95": list(self.viscous_ci) if self.viscous_ci else None, "rms_nm": self.rms,
                "points": int(len(self.voltage)), "summary": self.summary}

    def figure(self):
        from pamarm.plotting import _plt

        fig, ax = _plt().subplots(figsize=(6.4, 4.0))
        if self.speed is not None:
            sc = ax.scatter(self.voltage, self.measured, c=np.abs(self.speed), s=10, cmap="viridis", label="bench")
            fig.colorbar(sc, ax=ax, label="|speed| [rad/s]")
        else:
            ax.scatter(self.voltage, self.measured, s=10, color="C0", label="bench")
        ax.plot(self.knots, self.torque, "-o", color="C3", label="fitted map (at rest)")
        ax.fill_between(self.knots, self.torque_ci[:, 0], self.torque_ci[:, 1], color="C3", alpha=0.2,
                        label="95 % interval")
        ax.set_xlabel("command voltage [V]")
        ax.set_ylabel("torque [N m]")
        ax.set_title("brake torque against command (cf. the paper's Fig 3)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig

    def report(self, doc, figures) -> None:
        from pamarm.study.document import Literal

        doc.heading("Brake bench: torque map")
        doc.para(["From ", Literal(self.source), f": {self.summary}. Written into rig.toml as `brake.torque_map = "
                  f"\"table\"` with `map_voltage`, `map_torque` (and `off_torque`, `max_torque` from its ends)."])
        doc.table(["voltage [V]", "torque [N m]", "95 % interval [N m]"],
                  [[f"{v:g}", f"{t:.4g}", f"[{lo:.4g}, {hi:.4g}]"]
                   for v, t, (lo, hi) in zip(self.knots, self.torque, self.torque_ci)], "Fitted torque map")
        if self.figure_name in figures:
            doc.figure(self.figure_name, figures[self.figure_name], "Brake torque against command: bench points "
                       "and the fitted map")


def fit_brake_bench(path, rig: Rig, *, limit: int) -> BrakeFit:
    """Fit the torque map T(V) (non-decreasing, piecewise linear over at most :data:`MAX_KNOTS`
    knots from 0 to ``brake.max_voltage``) plus ``c_v |speed|`` when speeds are given, by bounded
    linear least squares; intervals from the residual variance."""
    from scipy.optimize import lsq_linear

    table, where = _read(path, BRAKE_COLUMNS, [("voltage_v",), ("torque_nm",)], limit, "bench points")
    v = table.column("voltage_v")
    tq = table.column("torque_nm")
    speed = _col(table, ("speed_rad_s", "speed_deg_s"), BRAKE_COLUMNS)
    if table.header.count("speed_rad_s") + table.header.count("speed_deg_s") > 1:
        raise BenchError(f"{where}:{table.header_line}: columns speed_rad_s and speed_deg_s both give the speed")
    vmax = rig.brake.max_voltage
    for name, values, lo, hi in (("voltage_v", v, 0.0, vmax), ("torque_nm", tq, 0.0, 100.0)):
        bad = np.flatnonzero((values < lo) | (values > hi))
        if bad.size:
            i = int(bad[0])
            raise BenchError(f"{where}:{int(table.lines[i])}: column {name}: {values[i]:g} is outside [{lo:g}, {hi:g}]"
                             + (" (brake.max_voltage)" if name == "voltage_v" else ""))
    levels = np.unique(np.round(v, 9))
    n_knots = int(min(MAX_KNOTS, max(2, levels.size)))
    if levels.size < 2 or len(v) < n_knots + 2:
        raise BenchError(f"{where}: {len(v)} points at {levels.size} voltages; a torque map needs points at two "
                         f"voltages or more, and more points than knots")
    knots = np.linspace(0.0, vmax, n_knots)
    # hat functions of the knots; T = T0 + sum_k d_k H_k(V) with H_k the cumulative ramps, d >= 0
    hats = np.stack([np.interp(v, knots, np.eye(n_knots)[k]) for k in range(n_knots)], axis=1)
    cumulative = np.cumsum(hats[:, ::-1], axis=1)[:, ::-1]  # column k: weight of the increments up to k
    design = [cumulative]
    if speed is not None:
        design.append(np.abs(speed)[:, None])
    a = np.hstack(design)
    sol = lsq_linear(a, tq, bounds=(0.0, np.inf))
    x = sol.x
    resid = a @ x - tq
    rms = float(np.sqrt(np.mean(resid ** 2)))
    se, cov = _intervals(a, resid)
    lower_tri = np.tril(np.ones((n_knots, n_knots)))  # knot torques = cumulative sums of the increments
    torque = lower_tri @ x[:n_knots]
    cov_t = lower_tri @ cov[:n_knots, :n_knots] @ lower_tri.T
    se_t = np.sqrt(np.clip(np.diag(cov_t), 0.0, None))
    ci = np.column_stack([np.maximum(torque - 1.96 * se_t, 0.0), torque + 1.96 * se_t])
    viscous = viscous_ci = None
    if speed is not None:
        viscous = float(x[-1])
        viscous_ci = (max(viscous - 1.96 * se[-1], 0.0), viscous + 1.96 * se[-1])
    return BrakeFit(str(path), rig, knots, torque, ci, viscous, viscous_ci, v, tq, speed, rms)


# ------------------------------------------------------------------------------------------------
# the muscle


@dataclass
class MuscleFit:
    """The static muscle model's keys fitted to bench data of one muscle."""

    source: str
    rig: Rig
    keys: tuple[str, ...]
    values_: dict
    initial: dict
    ci: dict
    pressure: np.ndarray
    contraction: np.ndarray
    force: np.ndarray
    model_force: np.ndarray
    rms: float
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    kind: str = "muscle"
    figure_name: str = "muscle_fit.png"

    def values(self) -> dict:
        return {f"muscle.{k}": v for k, v in self.values_.items()}

    def apply(self, rig: Rig) -> Rig:
        return rig.replace(muscle=dict(self.values_))

    def notes(self, when: str) -> dict:
        return {f"muscle.{k}": f"# fitted by pamarm identify from {self.source} on {when}: 95 % interval "
                               f"[{self.ci[k][0]:.6g}, {self.ci[k][1]:.6g}] (start {self.initial[k]:.6g})"
                for k in self.keys}

    @property
    def summary(self) -> str:
        vals = ", ".join(f"{k} {v:.5g}" for k, v in self.values_.items())
        return f"{self.rig.muscle.model} muscle: {vals}; RMS misfit {self.rms:.3g} N over {len(self.force)} points"

    def to_json(self) -> dict:
        return {"source": self.source, "model": self.rig.muscle.model,
                "estimates": {f"muscle.{k}": {"value": self.values_[k], "initial": self.initial[k],
                                              "ci95": list(self.ci[k])} for k in self.keys},
                "rms_n": self.rms, "points": int(len(self.force)), "summary": self.summary}

    def figure(self):
        from pamarm.plotting import _plt

        fig, ax = _plt().subplots(figsize=(6.4, 4.0))
        for i, p in enumerate(np.unique(np.round(self.pressure, 3))):
            sel = np.isclose(self.pressure, p, rtol=1e-6, atol=1e-3)
            order = np.argsort(self.contraction[sel])
            ax.scatter(100 * self.contraction[sel], self.force[sel], s=10, color=f"C{i % 10}",
                       label=f"{p / 1e3:.0f} kPa")
            ax.plot(100 * self.contraction[sel][order], self.model_force[sel][order], color=f"C{i % 10}", lw=1)
        ax.set_xlabel("contraction [%]")
        ax.set_ylabel("force [N]")
        ax.set_title(f"muscle force: bench points and the fitted {self.rig.muscle.model} model (lines)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        return fig

    def report(self, doc, figures) -> None:
        from pamarm.study.document import Literal

        doc.heading("Muscle bench: static force")
        doc.para(["From ", Literal(self.source), f": {self.summary}."])
        doc.table(["key", "start", "fitted", "95 % interval"],
                  [[f"`muscle.{k}`", f"{self.initial[k]:.6g}", f"{self.values_[k]:.6g}",
                    f"[{self.ci[k][0]:.6g}, {self.ci[k][1]:.6g}]"] for k in self.keys], "Fitted muscle keys (SI)")
        if self.figure_name in figures:
            doc.figure(self.figure_name, figures[self.figure_name], "Muscle force against contraction at each "
                       "pressure: bench points and the fitted model")


def muscle_forces(params, pressure: np.ndarray, contraction: np.ndarray) -> np.ndarray:
    """Force of one muscle [N] of parameter set ``params`` at gauge pressures and contractions."""
    from pamarm.models.muscles import build_table

    return build_table(params).force(pressure, contraction)


def fit_muscle_bench(path, rig: Rig, *, limit: int, keys: tuple[str, ...] | None = None) -> MuscleFit:
    """Fit the keys of the rig's muscle model (:data:`MUSCLE_KEYS`) to bench data of one muscle
    by bounded least squares in log space (the table is built with :data:`FIT_TABLE_POINTS`
    points while fitting); the fitted keys replace the rig's."""
    import dataclasses

    from scipy.optimize import least_squares

    table, where = _read(path, MUSCLE_COLUMNS, [("pressure_kpa", "pressure_pa", "pressure_bar"),
                                                ("contraction", "contraction_pct"), ("force_n",)], limit,
                         "bench points")
    p = _col(table, ("pressure_kpa", "pressure_pa", "pressure_bar"), MUSCLE_COLUMNS)
    e = _col(table, ("contraction", "contraction_pct"), MUSCLE_COLUMNS)
    f = table.column("force_n")
    m = rig.muscle
    model = m.model
    if model not in MUSCLE_KEYS:
        raise BenchError(f"{where}: the rig's muscle.model = {model} is a measured force map: give the bench data as "
                         f"its muscle.force_map (docs/muscles.md) instead of fitting it")
    keys = tuple(keys or MUSCLE_KEYS[model])
    for name, values, lo, hi in (("contraction", e, m.eps_min, m.eps_max), ("pressure", p, 0.0, 1e7)):
        bad = np.flatnonzero((values < lo) | (values > hi))
        if bad.size:
            i = int(bad[0])
            raise BenchError(f"{where}:{int(table.lines[i])}: {name} {values[i]:g} is outside the model's range "
                             f"[{lo:g}, {hi:g}]" + (" (muscle.eps_min, muscle.eps_max)" if name == "contraction" else ""))
    if len(f) < len(keys) + 3:
        raise BenchError(f"{where}: {len(f)} points; fitting {len(keys)} keys needs at least {len(keys) + 3}")
    meta = {fl.name: fl.metadata for fl in dataclasses.fields(type(m))}
    lo = np.array([max(meta[k]["bounds"][0], 1e-12) for k in keys])
    hi = np.array([meta[k]["bounds"][1] for k in keys])
    x0 = np.array([getattr(m, k) for k in keys], dtype=float)
    scale = max(float(np.max(np.abs(f))), 1.0)
    fitting = dataclasses.replace(m, table_points=FIT_TABLE_POINTS)

    def model_force(z, params=fitting):
        try:
            trial = dataclasses.replace(params, **dict(zip(keys, np.exp(z))))
        except ParameterError:
            return np.full(f.shape, 10.0 * scale)
        return muscle_forces(trial, p, e)

    def res(z):
        return model_force(z) - f

    sol = least_squares(res, np.log(np.clip(x0, lo, hi)), bounds=(np.log(lo), np.log(hi)), method="trf",
                        x_scale=1.0, diff_step=1e-4, max_nfev=200)
    values = dict(zip(keys, (float(v) for v in np.exp(sol.x))))
    final = dataclasses.replace(m, **values)
    resid = muscle_forces(final, p, e) - f
    se, cov = _intervals(sol.jac, sol.fun)
    ci = {k: (float(values[k] * math.exp(-1.96 * s)), float(values[k] * math.exp(1.96 * s))) for k, s in zip(keys, se)}
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    return MuscleFit(str(path), rig, keys, values, {k: float(v) for k, v in zip(keys, x0)}, ci, p, e, f,
                     muscle_forces(final, p, e), float(np.sqrt(np.mean(resid ** 2))), corr)
