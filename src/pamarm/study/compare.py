"""Fair comparison of brake laws over a scenario set (model_spec §10, "fair comparison").

Every law runs on the same plant, with the same sample period, sensors and brake limits. Each
metric is normalised by the brake-off run of the same scenario (law ``none``: the brake fitted and
off), as the semi-active structural-control benchmarks do, so that a ratio below 1 is an
improvement over doing nothing and scenarios of different size weigh the same. Each law's free
parameter is swept over a grid that always contains the rig's own value, so that every law is
compared at its best setting as well as at its default.

The scenario set is :mod:`pamarm.study.scenarios` (the rig's own case plus a grid); a scenario the
pressure controller cannot realise (a muscle would be slack or over-pressurised) is skipped and
reported. The laws, their free parameters and sweep grids come from the brake-law registry
(:mod:`pamarm.control.registry`). This module runs and aggregates; the prose findings are in
:mod:`pamarm.study.findings`, the tables in :mod:`pamarm.study.tables`, the figures in
:mod:`pamarm.study.comparison_figures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pamarm.control.pressure import InfeasibleError
from pamarm.control.registry import LAWS, FreeParameter, get_law
from pamarm.params import ParameterError, Rig
from pamarm.study.scenarios import Scenario, default_scenarios, scenario_rig, with_setting

#: The paper's law, the reference every other law is measured against.
PAPER_LAW = "energy"

RAW_KEYS = ("speed_integral_rad", "difference_area_rad_s", "settling_time_s", "overshoot_deg", "final_error_deg",
            "peak_brake_torque_nm", "peak_brake_command_nm", "brake_energy_j", "rms_brake_cmd_v")
NORMALISED_KEYS = ("jv_ratio", "je_ratio", "settling_ratio")


def free_parameters(law: str) -> tuple[FreeParameter, ...]:
    """The free parameters of ``law`` (its registry entry); the first is the one ``compare`` sweeps
    and ``tune`` tunes by default."""
    return get_law(law).free


def run_case(rig: Rig, law: str, keep: bool = False) -> dict:
    """Run one case; returns the raw metrics, ``status`` and (with ``keep``) the data array."""
    from pamarm.sim.engine import Status, run

    status, rows, _steps, data, metrics = run(rig, law)
    data = data[:rows]
    out: dict = {"status": Status(status).name.lower()}
    if status == 0 and rows > 1:
        out.update({k: metrics[k] for k in RAW_KEYS})
    else:
        out.update({k: math.nan for k in RAW_KEYS})
    if keep:
        out["data"] = data
    return out


def normalise(raw: dict, off: dict, duration: float) -> dict:
    """Ratios to the brake-off run; a run that never settles counts as settling at the horizon."""
    def settle(m):
        s = m["settling_time_s"]
        return duration if (s is None or not math.isfinite(s)) else s

    if raw["status"] != "ok" or off["status"] != "ok":
        return {k: math.nan for k in NORMALISED_KEYS}
    return {
        "jv_ratio": raw["speed_integral_rad"] / off["speed_integral_rad"],
        "je_ratio": raw["difference_area_rad_s"] / off["difference_area_rad_s"],
        "settling_ratio": settle(raw) / max(settle(off), 1e-12),
    }


@dataclass
class Baselines:
    """Scenario rigs and their brake-off runs; scenarios the controller cannot realise are skipped."""

    rigs: dict[str, Rig] = field(default_factory=dict)
    off: dict[str, dict] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    scenarios: list[Scenario] = field(default_factory=list)


def baselines(rig: Rig, scenarios: list[Scenario]) -> Baselines:
    b = Baselines()
    for sc in scenarios:
        try:
            r = scenario_rig(rig, sc)
            off = run_case(r, "none")
        except (InfeasibleError, ParameterError) as exc:  # not realisable on this rig: reported, not fatal
            b.skipped[sc.name] = str(exc)
            continue
        if off["status"] != "ok":
            b.skipped[sc.name] = f"the brake-off run failed ({off['status']})"
            continue
        b.rigs[sc.name] = r
        b.off[sc.name] = off
        b.scenarios.append(sc)
    if not b.scenarios:
        raise ParameterError("no scenario of the set can be realised by the pressure controller: "
                             + "; ".join(f"{k}: {v}" for k, v in b.skipped.items()))
    return b


def law_settings(rig: Rig, law: str, sweep: bool = True) -> list[dict[str, float]]:
    """Settings of a law to run: its first free parameter over the grid plus the rig's own value."""
    params = free_parameters(law)
    if not params:
        return [{}]
    fp = params[0]
    own = getattr(rig.controller, fp.key)
    if not sweep:
        return [{fp.key: own}]
    values = [v for v in fp.grid if not math.isclose(v, own, rel_tol=1e-9, abs_tol=1e-12)]
    values = sorted([*values, own])
    return [{fp.key: v} for v in values]


def setting_label(law: str, setting: dict[str, float]) -> str:
    if not setting:
        return "-"
    parts = []
    for fp in free_parameters(law):
        if fp.key in setting:
            parts.append(f"{fp.symbol} = {fp.display(setting[fp.key]):.4g} {fp.unit}")
    return ", ".join(parts)


# the comparison ----------------------------------------------------------------------------------
@dataclass
class Comparison:
    """Every run (``runs``) and the per-(law, setting) aggregate over the scenarios (``summary``)."""

    runs: list[dict]
    summary: list[dict]
    best: dict[str, dict]
    reference: dict
    skipped: dict[str, str]
    scenarios: list[Scenario]
    laws: list[str]
    duration: float


def compare(rig: Rig, scenarios: list[Scenario] | None = None, laws: list[str] | None = None, *, sweep: bool = True,
            progress: Callable[[int, int], None] | None = None, workers: int | None = None,
            executor: str = "processes") -> Comparison:
    """Run every law (every setting of its sweep) on every scenario; aggregate the normalised metrics.

    The runs go to ``workers`` local workers (default: all usable cores) of ``executor``
    (:func:`pamarm.study.parallel.map_runs`); the result does not depend on either."""
    scenarios = default_scenarios(rig) if scenarios is None else scenarios
    laws = [law for law in LAWS if law != "none"] if laws is None else [law for law in laws if law != "none"]
    for law in laws:
        get_law(law)  # a ParameterError naming the known laws
    if PAPER_LAW not in laws:
        laws = [PAPER_LAW, *laws]
    base = baselines(rig, scenarios)
    duration = rig.sim.duration
    plan = [(law, s) for law in laws for s in law_settings(rig, law, sweep)]
    runs = []
    for sc in base.scenarios:
        off = base.off[sc.name]
        runs.append(_row(sc, "none", {}, off, off, duration))
    from pamarm.study.parallel import map_runs

    cases = [(sc, law, setting) for law, setting in plan for sc in base.scenarios]
    raws = map_runs(_run_task, [(with_setting(base.rigs[sc.name], law, setting), law) for sc, law, setting in cases],
                    workers=workers, executor=executor, progress=progress)
    for (sc, law, setting), raw in zip(cases, raws):
        runs.append(_row(sc, law, setting, raw, base.off[sc.name], duration))
    summary = aggregate(runs, base.scenarios)
    reference_setting = {fp.key: getattr(rig.controller, fp.key) for fp in free_parameters(PAPER_LAW)[:1]}
    reference = next(s for s in summary if s["law"] == PAPER_LAW and s["setting"] == reference_setting)
    _dominance(runs, summary, reference)
    _pareto(summary)
    best = {}
    for s in summary:
        if s["law"] == "none":
            continue
        cur = best.get(s["law"])
        if cur is None or s["score"] < cur["score"]:
            best[s["law"]] = s
    return Comparison(runs, summary, best, reference, base.skipped, base.scenarios, laws, duration)


def _run_task(task: tuple) -> dict:
    rig, law = task
    return run_case(rig, law)


def _row(sc: Scenario, law: str, setting: dict, raw: dict, off: dict, duration: float) -> dict:
    row = sc.describe()
    row.update({"law": law, "setting": dict(setting), "setting_label": setting_label(law, setting), "status": raw["status"]})
    row.update({k: raw[k] for k in RAW_KEYS})
    row.update(normalise(raw, off, duration))
    settle = raw["settling_time_s"]
    row["settled"] = bool(raw["status"] == "ok" and settle is not None and math.isfinite(settle))
    return row


def _key(row) -> tuple:
    return (row["law"], tuple(sorted(row["setting"].items())))


def aggregate(runs: list[dict], scenarios: list[Scenario]) -> list[dict]:
    """Mean and worst normalised metrics and mean control cost per (law, setting)."""
    groups: dict[tuple, list[dict]] = {}
    for row in runs:
        groups.setdefault(_key(row), []).append(row)
    out = []
    for (law, _), rows in groups.items():
        ok = [r for r in rows if r["status"] == "ok"]
        def mean(k):
            v = [r[k] for r in ok if r[k] is not None and math.isfinite(r[k])]
            return float(np.mean(v)) if v else math.nan
        def worst(k):
            v = [r[k] for r in ok if r[k] is not None and math.isfinite(r[k])]
            return float(np.max(v)) if v else math.nan
        s = {
            "law": law, "setting": rows[0]["setting"], "setting_label": rows[0]["setting_label"],
            "scenarios": len(rows), "failed": len(rows) - len(ok),
            "unsettled": sum(1 for r in ok if not r["settled"]),
            "jv_ratio": mean("jv_ratio"), "je_ratio": mean("je_ratio"), "settling_ratio": mean("settling_ratio"),
            "jv_ratio_worst": worst("jv_ratio"), "je_ratio_worst": worst("je_ratio"),
            "peak_brake_torque_nm": mean("peak_brake_torque_nm"), "brake_energy_j": mean("brake_energy_j"),
            "rms_brake_cmd_v": mean("rms_brake_cmd_v"),
        }
        # a failed run counts as the worst case: it cannot be best
        s["score"] = s["jv_ratio"] + s["je_ratio"] if not s["failed"] else math.inf
        out.append(s)
    return out


def _dominance(runs: list[dict], summary: list[dict], reference: dict) -> None:
    """Per (law, setting): in how many scenarios it beats the paper's law on both J_v and J_e."""
    ref = {r["scenario"]: r for r in runs if _key(r) == _key(reference)}
    counts: dict[tuple, list[int]] = {}
    for r in runs:
        c = counts.setdefault(_key(r), [0, 0])
        p = ref.get(r["scenario"])
        if p is None or r["status"] != "ok" or p["status"] != "ok":
            continue
        c[1] += 1
        if r["speed_integral_rad"] < p["speed_integral_rad"] and r["difference_area_rad_s"] < p["difference_area_rad_s"]:
            c[0] += 1
    for s in summary:
        c = counts[_key(s)]
        s["beats_paper_both"] = c[0]
        s["compared"] = c[1]
        s["beats_paper_means"] = bool(s["jv_ratio"] < reference["jv_ratio"] and s["je_ratio"] < reference["je_ratio"])


def _pareto(summary: list[dict]) -> None:
    """Mark the points not dominated in (mean J_v ratio, mean J_e ratio)."""
    pts = [(s["jv_ratio"], s["je_ratio"]) for s in summary]
    for s, (a, b) in zip(summary, pts):
        if not (math.isfinite(a) and math.isfinite(b)) or s["failed"]:
            s["pareto"] = False
            continue
        s["pareto"] = not any((x <= a and y <= b and (x < a or y < b)) for (x, y), o in zip(pts, summary)
                              if math.isfinite(x) and math.isfinite(y) and not o["failed"])


