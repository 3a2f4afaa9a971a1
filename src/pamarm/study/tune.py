"""Robust tuning of a brake law's free parameter over a scenario set.

Objective of one scenario (all metrics normalised by the brake-off run of the same scenario, see
:mod:`pamarm.study.compare`): ``w_v·J_v/J_v,off + w_e·J_e/J_e,off + w_s·t_s/t_s,off``; the set objective
is its mean over the scenarios. The objective is piecewise smooth at best (latches, saturation,
stick-slip), so the search is derivative-free: the landscape is sampled on a grid first, then the
best grid cell is refined by bounded Brent search (``scipy.optimize.minimize_scalar``,
method ``bounded``), in log space for parameters that span decades. The same is done for every
scenario alone, which shows how far the optimum moves across scenarios (robustness) and what using
the set optimum costs in each scenario (regret).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from pamarm.control.registry import LAWS, FreeParameter
from pamarm.params import ParameterError, Rig
from pamarm.study import compare as C
from pamarm.study.scenarios import Scenario, default_scenarios, with_setting


@dataclass
class TuneResult:
    law: str
    parameter: FreeParameter
    weights: tuple[float, float, float]
    grid: np.ndarray                    # SI values of the landscape
    landscape: np.ndarray               # scenarios × grid, scenario objectives (NaN: failed run)
    set_objective: np.ndarray           # mean over scenarios on the grid
    optimum: float                      # SI
    optimum_objective: float
    scenario_optima: np.ndarray         # SI, one per scenario
    scenario_objectives: np.ndarray     # each scenario's objective at its own optimum
    regret: np.ndarray                  # objective at the set optimum minus at the scenario's own
    default: float
    default_objective: float
    scenarios: list[Scenario]
    skipped: dict[str, str]
    evaluations: int

    def spread(self) -> dict[str, float]:
        d = self.parameter.display(self.scenario_optima)
        return {"mean": float(np.mean(d)), "std": float(np.std(d)), "min": float(np.min(d)),
                "max": float(np.max(d)), "median": float(np.median(d))}

    def to_dict(self) -> dict:
        fp = self.parameter
        return {
            "law": self.law, "parameter": fp.key, "symbol": fp.symbol, "unit": fp.unit,
            "weights": {"jv_ratio": self.weights[0], "je_ratio": self.weights[1], "settling_ratio": self.weights[2]},
            "optimum": fp.display(self.optimum), "optimum_objective": self.optimum_objective,
            "default": fp.display(self.default), "default_objective": self.default_objective,
            "spread_of_scenario_optima": self.spread(),
            "scenarios": [dict(s.describe(), optimum=fp.display(x), objective_at_own_optimum=o, regret=r)
                          for s, x, o, r in zip(self.scenarios, self.scenario_optima, self.scenario_objectives,
                                                self.regret)],
            "landscape": {"values": [fp.display(v) for v in self.grid], "set_objective": self.set_objective.tolist()},
            "skipped": self.skipped,
            "evaluations": self.evaluations,
        }


class _Evaluator:
    """Scenario objectives of one law at parameter values (memoised)."""

    def __init__(self, base: C.Baselines, law: str, fp: FreeParameter, weights, duration, progress, total,
                 workers: int | None = 1, executor: str = "processes"):
        self.base, self.law, self.fp, self.w, self.duration = base, law, fp, weights, duration
        self.cache: dict[tuple[str, float], float] = {}
        self.progress, self.total, self.count = progress, total, 0
        self.workers, self.executor = workers, executor

    def scenario(self, sc: Scenario, value: float) -> float:
        key = (sc.name, float(value))
        if key in self.cache:
            return self.cache[key]
        v = _objective(self.task(sc.name, value))
        self.cache[key] = v
        self.count += 1
        if self.progress is not None:
            self.progress(self.count, max(self.total, self.count))
        return v

    def prefetch(self, pairs) -> None:
        """Compute the objectives of the (scenario, value) pairs not yet known, on all cores."""
        from pamarm.study.parallel import map_runs

        todo = list(dict.fromkeys((sc.name, float(v)) for sc, v in pairs if (sc.name, float(v)) not in self.cache))
        if not todo:
            return
        first = self.count

        def report(done, _total):
            if self.progress is not None:
                self.progress(first + done, max(self.total, first + done))

        values = map_runs(_objective, [self.task(name, v) for name, v in todo], workers=self.workers,
                          executor=self.executor, progress=report)
        self.cache.update(zip(todo, values))
        self.count += len(todo)

    def task(self, name: str, value: float) -> tuple:
        return (self.base.rigs[name], self.law, self.fp.key, float(value), self.base.off[name], self.duration, self.w)

    def mean(self, value: float) -> float:
        self.prefetch((sc, value) for sc in self.base.scenarios)
        vals = [self.scenario(sc, value) for sc in self.base.scenarios]
        return float(np.mean(vals)) if all(math.isfinite(v) for v in vals) else math.inf


def _objective(task: tuple) -> float:
    """The scenario objective of one run (a module-level function: it runs in worker processes)."""
    rig, law, key, value, off, duration, w = task
    raw = C.run_case(with_setting(rig, law, {key: value}), law)
    n = C.normalise(raw, off, duration)
    return w[0] * n["jv_ratio"] + w[1] * n["je_ratio"] + w[2] * n["settling_ratio"]


def _refine_scenario(task: tuple) -> tuple:
    """One scenario's own optimum (in a worker): its Brent search, with the objectives already
    known for it; returns (x, f(x), the objectives it computed)."""
    base, law, fp, weights, duration, cache, grid, row, xatol = task
    sc = base.scenarios[0]
    ev = _Evaluator(base, law, fp, weights, duration, None, 0)
    ev.cache.update(cache)
    x, fx = _refine(lambda v: ev.scenario(sc, v), grid, row, fp, xatol)
    return x, fx, {k: v for k, v in ev.cache.items() if k not in cache}


def _refine(f: Callable[[float], float], grid: np.ndarray, values: np.ndarray, fp: FreeParameter,
            xatol: float) -> tuple[float, float]:
    """Bounded Brent search in the grid cell around the best grid point; the better of the two wins."""
    from scipy.optimize import minimize_scalar

    finite = np.where(np.isfinite(values), values, np.inf)
    i = int(np.argmin(finite))
    best_x, best_f = float(grid[i]), float(finite[i])
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    if hi <= lo:
        return best_x, best_f
    if fp.log and lo > 0:
        res = minimize_scalar(lambda u: f(math.exp(u)), bounds=(math.log(lo), math.log(hi)), method="bounded",
                              options={"xatol": xatol})
        x = math.exp(float(res.x))
    else:
        res = minimize_scalar(f, bounds=(float(lo), float(hi)), method="bounded", options={"xatol": xatol})
        x = float(res.x)
    fx = float(res.fun)
    if math.isfinite(fx) and fx < best_f:
        return x, fx
    return best_x, best_f


def tune(rig: Rig, scenarios: list[Scenario] | None = None, law: str = "energy", parameter: str | None = None, *,
         weights: tuple[float, float, float] = (1.0, 1.0, 0.0), points: int = 17, lower: float | None = None,
         upper: float | None = None, per_scenario: bool = True,
         progress: Callable[[int, int], None] | None = None, workers: int | None = None,
         executor: str = "processes") -> TuneResult:
    """Optimise ``parameter`` (default: the law's first free parameter) of ``law`` for the mean
    objective over ``scenarios`` (default: :func:`pamarm.study.scenarios.default_scenarios`).

    The runs go to ``workers`` local workers (default: all usable cores) of ``executor``
    (:func:`pamarm.study.parallel.map_runs`); the result does not depend on either."""
    params = LAWS[law].free if law in LAWS else ()
    if not params:
        tunable = [k for k, v in LAWS.items() if v.free]
        raise ParameterError(f"--law {law}: no free parameter to tune; tunable laws: {', '.join(tunable)}")
    if parameter is None:
        fp = params[0]
    else:
        match = [p for p in params if p.key == parameter]
        if not match:
            raise ParameterError(f"--param {parameter}: not a free parameter of the {law} law; "
                                 f"allowed: {', '.join(p.key for p in params)}")
        fp = match[0]
    if any((not math.isfinite(w)) or w < 0 for w in weights) or sum(weights) <= 0:
        raise ParameterError(f"--weights {','.join(f'{w:g}' for w in weights)}: expected three non-negative numbers "
                             "(J_v, J_e, settling) with a positive sum")
    if points < 3:
        raise ParameterError(f"--points {points}: expected at least 3 grid points")
    lo = fp.lower if lower is None else lower
    hi = fp.upper if upper is None else upper
    if not (lo < hi) or (fp.log and lo <= 0):
        raise ParameterError(f"tuning bounds [{fp.display(lo):g}, {fp.display(hi):g}] {fp.unit} of {fp.key}: "
                             f"expected lower < upper{' and lower > 0 (log scale)' if fp.log else ''}")
    scenarios = default_scenarios(rig) if scenarios is None else scenarios
    base = C.baselines(rig, scenarios)
    grid = np.geomspace(lo, hi, points) if fp.log else np.linspace(lo, hi, points)
    n = len(base.scenarios)
    ev = _Evaluator(base, law, fp, weights, rig.sim.duration, progress, total=points * n + 20 * n * (2 if per_scenario else 1),
                    workers=workers, executor=executor)
    ev.prefetch((sc, x) for sc in base.scenarios for x in grid)
    landscape = np.array([[ev.scenario(sc, x) for x in grid] for sc in base.scenarios])
    set_obj = np.where(np.all(np.isfinite(landscape), axis=0), np.mean(landscape, axis=0), np.inf)
    xatol = 1e-3 if not fp.log else 1e-3  # in the searched coordinate (SI or log SI)
    optimum, optimum_f = _refine(ev.mean, grid, set_obj, fp, xatol)
    opt_s, obj_s, regret = [], [], []
    own = {}
    if per_scenario:  # each scenario's search is independent: one task each, on all cores
        from pamarm.study.parallel import map_runs

        tasks = [(C.Baselines(rigs={sc.name: base.rigs[sc.name]}, off={sc.name: base.off[sc.name]}, scenarios=[sc]),
                  law, fp, weights, rig.sim.duration, {k: v for k, v in ev.cache.items() if k[0] == sc.name}, grid,
                  landscape[k], xatol) for k, sc in enumerate(base.scenarios)]
        before = ev.count

        def report(done, _total):
            if progress is not None:
                progress(before + done, max(ev.total, before + done))

        for sc, (x, fx, found) in zip(base.scenarios, map_runs(_refine_scenario, tasks, workers=workers,
                                                               executor=executor, progress=report)):
            own[sc.name] = (x, fx)
            ev.cache.update(found)
            ev.count += len(found)
    for k, sc in enumerate(base.scenarios):
        if per_scenario:
            x, fx = own[sc.name]
        else:
            i = int(np.nanargmin(landscape[k]))
            x, fx = float(grid[i]), float(landscape[k, i])
        at_set = ev.scenario(sc, optimum)
        if at_set < fx:  # the local search missed a better point: the set optimum is one
            x, fx = optimum, at_set
        opt_s.append(x)
        obj_s.append(fx)
        regret.append(at_set - fx)
    default = getattr(rig.controller, fp.key)
    default_f = ev.mean(default)
    if progress is not None:
        progress(ev.count, ev.count)
    return TuneResult(law=law, parameter=fp, weights=tuple(weights), grid=grid, landscape=landscape,
                      set_objective=set_obj, optimum=optimum, optimum_objective=optimum_f,
                      scenario_optima=np.array(opt_s), scenario_objectives=np.array(obj_s), regret=np.array(regret),
                      default=default, default_objective=default_f, scenarios=base.scenarios,
                      skipped=base.skipped, evaluations=ev.count)


def landscape_figure(t: TuneResult):
    """The set objective over the parameter (bold), every scenario's (thin), the optima marked, and
    a histogram of the per-scenario optima."""
    from pamarm.plotting import _plt

    plt = _plt()
    fp = t.parameter
    x = fp.display(t.grid)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for row in t.landscape:
        ax.plot(x, row, color="0.7", lw=0.6)
    ax.plot(x, t.set_objective, color="C0", lw=2.2, label="mean over scenarios")
    ax.plot([fp.display(t.optimum)], [t.optimum_objective], "r*", ms=14,
            label=f"optimum {fp.symbol} = {fp.display(t.optimum):.4g} {fp.unit}")
    ax.plot([fp.display(t.default)], [t.default_objective], "ko", ms=6,
            label=f"rig value {fp.display(t.default):.4g} {fp.unit}")
    w = t.weights
    ax.set_ylabel(f"{w[0]:g} J_v/off + {w[1]:g} J_e/off + {w[2]:g} t_s/off")
    ax.set_title(f"{t.law} law: objective landscape over {len(t.scenarios)} scenarios (thin: each scenario)", fontsize=9)
    finite = t.landscape[np.isfinite(t.landscape)]
    if finite.size:
        top = np.percentile(finite, 98)
        ax.set_ylim(min(finite.min(), t.optimum_objective) * 0.95, top * 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    opt = fp.display(t.scenario_optima)
    if fp.log:
        ax.set_xscale("log")
        bins = np.geomspace(x.min(), x.max(), 25)
    else:
        bins = np.linspace(x.min(), x.max(), 25)
    ax2.hist(opt, bins=bins, color="C1")
    ax2.set_xlabel(f"{fp.symbol} [{fp.unit}]")
    ax2.set_ylabel("scenario optima")
    ax2.grid(alpha=0.3)
    return fig
