"""Fair comparison of brake laws over a scenario set (model_spec §10, "fair comparison").

Every law runs on the same plant, with the same sample period, sensors and brake limits. Each
metric is normalised by the brake-off run of the same scenario (law ``none``: the brake fitted and
off), as the semi-active structural-control benchmarks do, so that a ratio below 1 is an
improvement over doing nothing and scenarios of different size weigh the same. Each law's free
parameter is swept over a grid that always contains the rig's own value, so that every law is
compared at its best setting as well as at its default.

Scenario set (default): the rig's own case (the paper's) plus the grid of loads
``GRID_LOADS_N``, targets ``GRID_TARGETS_DEG`` and stiffnesses ``GRID_STIFFNESS_NM_PER_DEG``. A
scenario the pressure controller cannot realise (a muscle would be slack or over-pressurised) is
skipped and reported. The dissipation section of a scenario is clipped to its span θd − θ0.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from pamarm.control.laws import LAW_IDS
from pamarm.control.pressure import InfeasibleError
from pamarm.params import ParameterError, Rig

DEG = math.pi / 180.0

GRID_LOADS_N = (0.0, 5.0, 10.0, 15.0)
GRID_TARGETS_DEG = (30.0, 60.0, 90.0)
GRID_STIFFNESS_NM_PER_DEG = (0.05, 0.1, 0.2)

#: The paper's law, the reference every other law is measured against.
PAPER_LAW = "energy"


@dataclass(frozen=True)
class Scenario:
    """One task: load weight [N], target angle [rad], joint stiffness [N m/rad]."""

    name: str
    load: float
    target: float
    stiffness: float

    def describe(self) -> dict:
        return {"scenario": self.name, "load_n": self.load, "target_deg": self.target / DEG,
                "stiffness_nm_per_deg": self.stiffness * DEG}


@dataclass(frozen=True)
class FreeParameter:
    """A law's tunable parameter: rig key, bounds and sweep grid in SI, display unit and scale."""

    key: str
    symbol: str
    unit: str
    scale: float
    lower: float
    upper: float
    grid: tuple[float, ...]
    log: bool = False

    def display(self, value: float) -> float:
        return value * self.scale


_SECTION = FreeParameter("dissipation_section", "theta_alpha", "deg", 1 / DEG, 2 * DEG, 60 * DEG,
                         tuple(d * DEG for d in (2, 5, 10, 15, 20, 25, 30, 40, 50)))

#: Free parameters per law; the first is the one swept by ``compare`` and tuned by default.
FREE_PARAMETERS: dict[str, tuple[FreeParameter, ...]] = {
    "none": (),
    "energy": (_SECTION,),
    "remaining": (_SECTION,),
    "onoff": (_SECTION,),
    "constant": (FreeParameter("constant_torque", "T_c", "N m", 1.0, 0.05, 5.6, (0.25, 0.5, 1.0, 2.0, 3.0, 4.0)),),
    "skyhook": (FreeParameter("skyhook_damping", "c_sky", "N m s/rad", 1.0, 0.05, 20.0,
                              (0.1, 0.2, 0.4, 0.88, 1.5, 3.0, 6.0), log=True),),
    "bangbang": (FreeParameter("bangbang_torque", "T_bb", "N m", 1.0, 0.1, 5.6, (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 5.6)),),
    "clipped": (FreeParameter("lqr_angle_weight", "q_theta", "N^2 m^2/rad^2", 1.0, 0.1, 1e7,
                              (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6), log=True),
                FreeParameter("lqr_speed_weight", "q_omega", "N^2 m^2 s^2/rad^2", 1.0, 0.0, 100.0,
                              (0.0, 1.0, 3.0, 10.0, 30.0))),
    "gaussian": (FreeParameter("gaussian_width", "sigma", "deg", 1 / DEG, 0.5 * DEG, 30 * DEG,
                               tuple(d * DEG for d in (0.5, 1, 2, 5, 10, 20)), log=True),
                 FreeParameter("gaussian_torque", "T_g", "N m", 1.0, 0.1, 5.6, (0.5, 1.0, 2.0, 4.0, 5.6))),
}

RAW_KEYS = ("speed_integral_rad", "difference_area_rad_s", "settling_time_s", "overshoot_deg", "final_error_deg",
            "peak_brake_torque_nm", "peak_brake_command_nm", "brake_energy_j", "rms_brake_cmd_v")
NORMALISED_KEYS = ("jv_ratio", "je_ratio", "settling_ratio")


# scenarios ---------------------------------------------------------------------------------------
def default_scenarios(rig: Rig) -> list[Scenario]:
    """The rig's own case (named ``paper``) plus the documented grid."""
    out = [Scenario("paper", rig.task.load, rig.task.target, rig.task.stiffness)]
    for load in GRID_LOADS_N:
        for target in GRID_TARGETS_DEG:
            for stiffness in GRID_STIFFNESS_NM_PER_DEG:
                out.append(Scenario(f"L{load:g}N_T{target:g}deg_S{stiffness:g}", load, target * DEG, stiffness / DEG))
    return out


_SCENARIO_KEYS = {"name": str, "load_n": float, "target_deg": float, "stiffness_nm_per_deg": float}
_SCENARIO_NAME = re.compile(r"[\w .+=()-]{1,64}")


def load_scenarios(path: str | Path) -> list[Scenario]:
    """Read a scenario file: TOML with ``[[scenario]]`` tables of ``name``, ``load_n``,
    ``target_deg`` and ``stiffness_nm_per_deg`` (units at the boundary, as in the CLI options)."""
    from pamarm._files import read_text_file
    from pamarm._text import excerpt, printable

    p = Path(path)
    label = f"--scenarios {printable(str(p), 200)}"
    text = read_text_file(p, label, "TOML file of [[scenario]] tables", ParameterError, encoding="utf-8-sig")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{label}: not valid TOML ({exc})") from None
    entries = data.get("scenario")
    extra = sorted(set(data) - {"scenario"})
    if extra:
        raise ParameterError(f"{label}: unknown key {excerpt(extra[0])}; expected [[scenario]] tables")
    if not isinstance(entries, list) or not entries:
        raise ParameterError(f"{label}: expected at least one [[scenario]] table")
    out, names = [], set()
    for i, e in enumerate(entries):
        where = f"{label}: scenario {i + 1}"
        if not isinstance(e, dict):
            raise ParameterError(f"{where}: expected a table")
        unknown = sorted(set(e) - set(_SCENARIO_KEYS))
        if unknown:
            raise ParameterError(f"{where}: unknown key {excerpt(unknown[0])}; allowed: {', '.join(_SCENARIO_KEYS)}")
        missing = [k for k in _SCENARIO_KEYS if k not in e]
        if missing:
            raise ParameterError(f"{where}: missing key {missing[0]!r}")
        for k, typ in _SCENARIO_KEYS.items():
            v = e[k]
            if typ is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise ParameterError(f"{where}: {k} = {excerpt(v)} must be a finite number")
            # the name goes into tables, figures and Markdown: plain words, no markup or terminal codes
            if typ is str and (not isinstance(v, str) or not _SCENARIO_NAME.fullmatch(v)):
                raise ParameterError(f"{where}: name = {excerpt(v)} must be 1 to 64 letters, digits, spaces or "
                                     f"._+-=()")
        if e["name"] in names:
            raise ParameterError(f"{where}: name {e['name']!r} is used twice")
        names.add(e["name"])
        out.append(Scenario(e["name"], float(e["load_n"]), float(e["target_deg"]) * DEG,
                            float(e["stiffness_nm_per_deg"]) / DEG))
    return out


def scenario_rig(rig: Rig, scenario: Scenario) -> Rig:
    """The rig with the scenario's task; the dissipation section is clipped to the span θd − θ0."""
    span = scenario.target - rig.task.initial_angle
    if span <= 0:
        raise ParameterError(f"scenario {scenario.name}: target {scenario.target / DEG:g} deg must lie above the initial angle")
    section = min(rig.controller.dissipation_section, span)
    return rig.replace(task={"load": scenario.load, "target": scenario.target, "stiffness": scenario.stiffness},
                       controller={"dissipation_section": section})


def with_setting(rig: Rig, law: str, settings: dict[str, float]) -> Rig:
    """``rig`` with the law selected and its free parameters set (the section clipped to the span)."""
    changes = dict(settings)
    if "dissipation_section" in changes:
        changes["dissipation_section"] = min(changes["dissipation_section"], rig.task.target - rig.task.initial_angle)
    changes["law"] = law
    return rig.replace(controller=changes)


# running -----------------------------------------------------------------------------------------
def run_case(rig: Rig, law: str, keep: bool = False) -> dict:
    """Run one case; returns the raw metrics, ``status`` and (with ``keep``) the data array."""
    from pamarm.sim.engine import Status, result_metrics, run_data

    status, rows, _steps, data = run_data(rig, law)
    data = data[:rows]
    out: dict = {"status": Status(status).name.lower()}
    if status == 0 and rows > 1:
        m = result_metrics(rig, data)
        out.update({k: m[k] for k in RAW_KEYS})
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
    params = FREE_PARAMETERS.get(law, ())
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
    for fp in FREE_PARAMETERS[law]:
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

    def findings(self) -> list[str]:
        return findings(self)


def compare(rig: Rig, scenarios: list[Scenario] | None = None, laws: list[str] | None = None, *, sweep: bool = True,
            progress: Callable[[int, int], None] | None = None, workers: int | None = None,
            executor: str = "processes") -> Comparison:
    """Run every law (every setting of its sweep) on every scenario; aggregate the normalised metrics.

    The runs go to ``workers`` local workers (default: all usable cores) of ``executor``
    (:func:`pamarm.study.parallel.map_runs`); the result does not depend on either."""
    scenarios = default_scenarios(rig) if scenarios is None else scenarios
    laws = [law for law in LAW_IDS if law != "none"] if laws is None else [law for law in laws if law != "none"]
    for law in laws:
        if law not in LAW_IDS:
            raise ParameterError(f"unknown brake law {law!r}; known: {', '.join(LAW_IDS)}")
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
    reference_setting = {fp.key: getattr(rig.controller, fp.key) for fp in FREE_PARAMETERS[PAPER_LAW][:1]}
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


def findings(c: Comparison) -> list[str]:
    """Plain statements of who wins, at what cost, and where the paper's law stands."""
    best = [s for s in c.best.values() if math.isfinite(s["score"])]
    out = []
    for key, what in (("jv_ratio", "J_v"), ("je_ratio", "J_e"), ("settling_ratio", "settling time")):
        w = min(best, key=lambda s: s[key])
        out.append(f"Lowest mean {what} ratio among the laws' best settings: {w['law']} ({w['setting_label']}) at {w[key]:.3f}, with peak brake "
                   f"torque {w['peak_brake_torque_nm']:.2f} N m and brake energy {w['brake_energy_j']:.2f} J on average.")
    ref = c.reference
    on_front = "is" if ref["pareto"] else "is not"
    out.append(f"The paper's law ({ref['setting_label']}) {on_front} on the Pareto front of mean J_v against mean J_e "
               f"(J_v ratio {ref['jv_ratio']:.3f}, J_e ratio {ref['je_ratio']:.3f}).")
    useful = [s for s in c.summary if s["pareto"] and s["jv_ratio"] < 1.0 and s["je_ratio"] < 1.0]
    stalls = [s for s in c.summary if s["pareto"] and s["je_ratio"] >= 1.0]
    out.append("Pareto front where both mean ratios are below 1 (better than brake off on both): "
               + ("; ".join(f"{s['law']} ({s['setting_label']}: {s['jv_ratio']:.3f}, {s['je_ratio']:.3f})"
                            for s in sorted(useful, key=lambda s: s["jv_ratio"])) or "none")
               + f". The other {len(stalls)} front points buy a low J_v with a J_e above brake off "
               "(the brake holds the arm short of the target).")
    for sc in c.scenarios[:1]:
        pts = [r for r in c.runs if r["scenario"] == sc.name and r["status"] == "ok" and r["law"] != "none"]
        ref_row = next((r for r in pts if _key(r) == _key(ref)), None)
        if ref_row is not None:
            dominated_by = [r for r in pts if r["speed_integral_rad"] <= ref_row["speed_integral_rad"]
                            and r["difference_area_rad_s"] <= ref_row["difference_area_rad_s"]
                            and (r["speed_integral_rad"] < ref_row["speed_integral_rad"]
                                 or r["difference_area_rad_s"] < ref_row["difference_area_rad_s"])]
            if dominated_by:
                out.append(f"In scenario {sc.name} alone the paper's law is dominated by: "
                           + "; ".join(f"{r['law']} ({r['setting_label']})" for r in dominated_by) + ".")
            else:
                out.append(f"In scenario {sc.name} alone the paper's law is on the Pareto front of J_v against J_e "
                           f"(J_v {ref_row['speed_integral_rad']:.3f} rad, J_e {ref_row['difference_area_rad_s']:.3f} rad s).")
    everywhere = [s for s in c.summary if s["law"] != PAPER_LAW and s["compared"] and s["beats_paper_both"] == s["compared"]]
    if everywhere:
        out.append("Beating the paper's law on both J_v and J_e in every scenario: "
                   + "; ".join(f"{s['law']} ({s['setting_label']})" for s in everywhere) + ".")
    else:
        most = max((s for s in c.summary if s["law"] != PAPER_LAW), key=lambda s: s["beats_paper_both"])
        out.append(f"No law beats the paper's law on both J_v and J_e in every scenario; the closest is "
                   f"{most['law']} ({most['setting_label']}) in {most['beats_paper_both']} of {most['compared']}.")
    means = [s for s in c.summary if s["law"] != PAPER_LAW and s["beats_paper_means"]]
    if means:
        out.append("Beating it on both mean ratios over the set: "
                   + "; ".join(f"{s['law']} ({s['setting_label']})" for s in means) + ".")
    else:
        out.append("No law beats it on both mean ratios over the set.")
    unsettled = [r["scenario"] for r in c.runs if _key(r) == _key(ref) and r["status"] == "ok" and not r["settled"]]
    if unsettled:
        worst = max((r for r in c.runs if _key(r) == _key(ref) and r["status"] == "ok"), key=lambda r: r["je_ratio"])
        out.append(f"The paper's law does not settle within the horizon in {', '.join(unsettled)}; its worst J_e ratio "
                   f"is {worst['je_ratio']:.2f} in {worst['scenario']} (final error {worst['final_error_deg']:.1f} deg).")
    if c.skipped:
        out.append(f"Skipped (not realisable on this rig: the pressure controller or the rig's limits): {', '.join(c.skipped)}.")
    return out


# tables ------------------------------------------------------------------------------------------
TABLE_COLUMNS = (
    ("law", "law"), ("setting_label", "setting"), ("jv_ratio", "J_v / off"), ("je_ratio", "J_e / off"),
    ("settling_ratio", "t_s / off"), ("jv_ratio_worst", "worst J_v / off"), ("je_ratio_worst", "worst J_e / off"),
    ("unsettled", "unsettled"), ("peak_brake_torque_nm", "peak torque [N m]"), ("brake_energy_j", "brake energy [J]"),
    ("rms_brake_cmd_v", "RMS command [V]"), ("beats_paper_both", "beats paper on J_v and J_e"), ("pareto", "Pareto"),
)


def markdown_table(c: Comparison, rows: list[dict] | None = None) -> str:
    """The best setting of each law (plus the paper's reference setting), best score first."""
    if rows is None:
        rows = sorted(c.best.values(), key=lambda s: s["score"])
        if c.reference not in rows:
            rows.append(c.reference)
    head = "| " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in TABLE_COLUMNS) + "|"
    lines = [head, sep]
    for s in rows:
        cells = []
        for k, _ in TABLE_COLUMNS:
            v = s[k]
            if k == "beats_paper_both":
                cells.append(f"{v}/{s['compared']}")
            elif k == "pareto":
                cells.append("yes" if v else "no")
            elif isinstance(v, float):
                cells.append(f"{v:.3f}" if math.isfinite(v) else "n/a")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def runs_table(c: Comparison) -> tuple[list[str], list[list]]:
    """(header, rows) of every run, for CSV and Parquet."""
    header = ["scenario", "load_n", "target_deg", "stiffness_nm_per_deg", "law", "setting", "status", *RAW_KEYS,
              *NORMALISED_KEYS]
    rows = [[r["scenario"], r["load_n"], r["target_deg"], r["stiffness_nm_per_deg"], r["law"], r["setting_label"],
             r["status"], *[r[k] for k in RAW_KEYS], *[r[k] for k in NORMALISED_KEYS]] for r in c.runs]
    return header, rows


def summary_table(c: Comparison) -> tuple[list[str], list[list]]:
    keys = ["law", "setting_label", "scenarios", "failed", "unsettled", "jv_ratio", "je_ratio", "settling_ratio",
            "jv_ratio_worst", "je_ratio_worst", "peak_brake_torque_nm", "brake_energy_j", "rms_brake_cmd_v",
            "beats_paper_both", "compared", "beats_paper_means", "pareto"]
    return keys, [[s[k] for k in keys] for s in c.summary]


def csv_text(header: list[str], rows: list[list]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if (isinstance(v, float) and not math.isfinite(v)) else (f"{v:.10g}" if isinstance(v, float) else v)
                    for v in row])
    return buf.getvalue()


# figures -----------------------------------------------------------------------------------------
def pareto_figure(c: Comparison):
    """Mean J_v ratio against mean J_e ratio, one curve per law over its sweep; the front marked."""
    from pamarm.plotting import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 6))
    markers = "os^vD<>Ph*"
    for i, law in enumerate(c.laws):
        pts = [s for s in c.summary if s["law"] == law and not s["failed"]]
        fp = FREE_PARAMETERS[law][0] if FREE_PARAMETERS[law] else None
        pts.sort(key=lambda s: s["setting"].get(fp.key, 0.0) if fp else 0.0)
        ax.plot([s["jv_ratio"] for s in pts], [s["je_ratio"] for s in pts], marker=markers[i % len(markers)], ms=5,
                lw=1, color=f"C{i % 10}", label=law)
    front = sorted((s for s in c.summary if s["pareto"]), key=lambda s: s["jv_ratio"])
    if front:
        ax.step([s["jv_ratio"] for s in front], [s["je_ratio"] for s in front], where="post", color="k", lw=0.8,
                ls="--", label="Pareto front")
    ref = c.reference
    ax.plot([ref["jv_ratio"]], [ref["je_ratio"]], marker="*", ms=16, color="gold", mec="k", ls="none",
            label=f"paper: {ref['setting_label']}")
    ax.axvline(1.0, color="0.6", lw=0.6)
    ax.axhline(1.0, color="0.6", lw=0.6)
    ax.set_yscale("log")
    ax.set_xlabel("mean J_v / J_v(brake off)  [speed integral]")
    ax.set_ylabel("mean J_e / J_e(brake off)  [difference area]")
    ax.set_title(f"Brake laws over {len(c.scenarios)} scenarios (each curve: the law's parameter sweep)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return fig


def response_panels(rig: Rig, c: Comparison, n_best: int = 3):
    """One panel per scenario: the angle under brake off, the paper's law and the best laws."""
    from pamarm.plotting import _plt
    from pamarm.sim import signals as S

    plt = _plt()
    ranked = [s for s in sorted(c.best.values(), key=lambda s: s["score"]) if s["law"] != PAPER_LAW][:n_best]
    cases = [("none", {}, "brake off"), (PAPER_LAW, c.reference["setting"], f"paper ({c.reference['setting_label']})")]
    cases += [(s["law"], s["setting"], f"{s['law']} ({s['setting_label']})") for s in ranked]
    n = len(c.scenarios)
    cols = min(6, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.3 * rows), squeeze=False, sharex=True)
    base = {sc.name: scenario_rig(rig, sc) for sc in c.scenarios}
    for idx, sc in enumerate(c.scenarios):
        ax = axes[idx // cols][idx % cols]
        for j, (law, setting, label) in enumerate(cases):
            r = with_setting(base[sc.name], law, setting) if law != "none" else base[sc.name]
            out = run_case(r, law, keep=True)
            d = out["data"]
            ax.plot(d[:, S.SIG_TIME], d[:, S.SIG_THETA] / DEG, lw=0.9, color=f"C{j}", label=label)
        ax.axhline(sc.target / DEG, color="k", lw=0.6, ls="--")
        ax.set_title(f"{sc.name}", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    for idx in range(n, rows * cols):
        axes[idx // cols][idx % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]", fontsize=7)
    for row in axes:
        row[0].set_ylabel("angle [deg]", fontsize=7)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(cases), fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / (2.3 * rows)))
    return fig


def driver_summary(rig: Rig) -> dict:
    """63 % rise and fall times of the yield torque for a full command step, for both drivers."""
    from pamarm.models.driver import nominal_time_constant, response_times

    out = {"active": rig.brake.driver}
    for name in ("voltage", "current"):
        b = rig.replace(brake={"driver": name}).brake
        t = response_times(b, rig.sim.dt)
        out[name] = {"rise_63_s": t["rise_63_s"], "fall_63_s": t["fall_63_s"],
                     "small_signal_time_constant_s": nominal_time_constant(b)}
    return out


def driver_figure(rig: Rig):
    """Yield torque after a full command step and its release, plain voltage drive against the
    current driver."""
    from pamarm.models.driver import step_response
    from pamarm.plotting import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    for i, name in enumerate(("voltage", "current")):
        b = rig.replace(brake={"driver": name}).brake
        t, y, cmd = step_response(b, rig.sim.dt, duration=0.2)
        if i == 0:
            ax.plot(t * 1e3, cmd, color="k", lw=0.8, ls=":", label="command")
        ax.plot(t * 1e3, y, color=f"C{i}", label=f"{name} drive")
    ax.axhline(0.632 * (rig.brake.max_torque - rig.brake.off_torque), color="0.6", lw=0.6, ls="--", label="63 %")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("yield torque T_y [N m]")
    ax.set_title("Brake drive: response of the yield torque to a full command step", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig
