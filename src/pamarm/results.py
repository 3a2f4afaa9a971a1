"""Result objects of the Python API (`pamarm.api`): each wraps what a study computed and
offers ``.to_pandas()``, ``.plot()``, a one-line ``repr`` and an HTML view for notebooks.

The run's own result, [`pamarm.sim.result.SimulationResult`][pamarm.sim.result.SimulationResult], has the same methods.
Figures are returned detached from pyplot (they display once in a notebook, and are saved with
``fig.savefig(...)``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from pamarm._display import detached, html_table

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from matplotlib.figure import Figure



def _pandas():
    try:
        import pandas
    except ImportError:  # pragma: no cover - pandas is a dependency
        raise ImportError("to_pandas() needs pandas: pip install pandas") from None
    return pandas


class SweepResult:
    """A sweep: one row per case (the varied values in their columns' units, status, message,
    every metric, kept series). ``table`` is the pyarrow table, ``report`` the run's figures,
    ``path`` the Parquet file (None when the sweep ran without ``out``)."""

    def __init__(self, table, report, path: Path | None):
        self.table = table
        self.report = report
        self.path = path

    @property
    def cases(self) -> int:
        return self.table.num_rows

    @property
    def status_counts(self) -> dict[str, int]:
        return dict(self.report.status_counts)

    @property
    def ok(self) -> int:
        return self.status_counts.get("ok", 0)

    @property
    def varied(self) -> list[str]:
        """The columns of the varied keys (between ``case`` and ``status``)."""
        names = self.table.column_names
        return names[1:names.index("status")]

    def to_pandas(self) -> "pandas.DataFrame":
        """The table as a DataFrame (undefined metrics, such as a run that never settles, are NaN)."""
        _pandas()
        return self.table.to_pandas()

    def plot(self, y: str = "speed_integral_rad", x: str | None = None) -> "Figure":
        """Metric ``y`` against the varied column ``x`` (default: the first), one series per value
        of a second varied column with few values; failed cases are left out."""
        from pamarm.plotting import _plt

        df = self.to_pandas()
        if y not in df.columns:
            raise ValueError(f"y={y!r}: not a column of the sweep; columns: {', '.join(df.columns)}")
        x = x or (self.varied[0] if self.varied else "case")
        if x not in df.columns:
            raise ValueError(f"x={x!r}: not a column of the sweep; columns: {', '.join(df.columns)}")
        ok = df[df["status"] == "ok"]
        others = [c for c in self.varied if c != x and df[c].nunique() <= 8]
        fig, ax = _plt().subplots(figsize=(7.0, 4.2))
        if others:
            for value, group in ok.groupby(others[0]):
                group = group.sort_values(x)
                ax.plot(group[x], group[y], marker="o", ms=3, lw=1, label=f"{others[0]} = {value}")
            ax.legend(fontsize=8)
        elif ok[x].nunique() < len(ok) or len(ok) > 200:
            ax.scatter(ok[x], ok[y], s=6, alpha=0.6)
        else:
            ok = ok.sort_values(x)
            ax.plot(ok[x], ok[y], marker="o", ms=3)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        ax.set_title(f"sweep: {self.cases} cases, {self.ok} ok", fontsize=9)
        ax.grid(alpha=0.3)
        return detached(fig)

    def __repr__(self) -> str:
        failed = ", ".join(f"{n} {s}" for s, n in sorted(self.status_counts.items()) if s != "ok")
        return (f"SweepResult({self.cases} cases, {self.ok} ok" + (f", {failed}" if failed else "")
                + f"; varied: {', '.join(self.varied)}; {self.report.seconds:.2f} s)")

    def _repr_html_(self) -> str:
        rows = [("cases", self.cases), *((f"status {s}", n) for s, n in sorted(self.status_counts.items())),
                ("varied", ", ".join(self.varied)), ("seconds", self.report.seconds),
                ("table", str(self.path) if self.path else "in memory")]
        head = self.to_pandas().head(10).to_html(max_cols=12)
        return html_table(rows, "pamarm sweep") + head


class CompareResult:
    """A comparison of brake laws (``raw``: `pamarm.study.compare.Comparison`)."""

    def __init__(self, raw, rig):
        self.raw = raw
        self.rig = rig

    @property
    def findings(self) -> list[str]:
        return self.raw.findings()

    @property
    def scenarios(self) -> list:
        return self.raw.scenarios

    @property
    def skipped(self) -> dict[str, str]:
        return self.raw.skipped

    def to_pandas(self) -> "pandas.DataFrame":
        """Every run: scenario, load_n, target_deg, stiffness_nm_per_deg, law, setting, status, the raw
        metrics and the ratios to the brake-off run of the scenario (``runs.csv``)."""
        from pamarm.study.tables import runs_table

        header, rows = runs_table(self.raw)
        return _pandas().DataFrame(rows, columns=header)

    def summary(self) -> "pandas.DataFrame":
        """Per law and setting: mean and worst ratios over the scenarios, cost, Pareto (``summary.csv``)."""
        from pamarm.study.tables import summary_table

        header, rows = summary_table(self.raw)
        return _pandas().DataFrame(rows, columns=header)

    def best(self) -> "pandas.DataFrame":
        """Each law at its best setting (lowest mean J_v/off + J_e/off), best first, and the paper's law
        as published last."""
        df = self.summary()
        best = {(s["law"], s["setting_label"]) for s in self.raw.best.values()}
        ref = (self.raw.reference["law"], self.raw.reference["setting_label"])
        chosen = df[[(a, b) in best for a, b in zip(df["law"], df["setting_label"])]]
        chosen = chosen.assign(score=chosen["jv_ratio"] + chosen["je_ratio"]).sort_values("score")
        reference = df[[(a, b) == ref for a, b in zip(df["law"], df["setting_label"])]].assign(law="energy (paper)")
        return _pandas().concat([chosen.drop(columns="score"), reference], ignore_index=True)

    def markdown(self) -> str:
        from pamarm.study.tables import markdown_table

        return markdown_table(self.raw)

    def plot(self) -> "Figure":
        """Mean J_v ratio against mean J_e ratio per law over its sweep, with the Pareto front."""
        from pamarm.study.comparison_figures import pareto_figure

        return detached(pareto_figure(self.raw))

    def __repr__(self) -> str:
        best = min(self.raw.best.values(), key=lambda s: s["score"])
        return (f"CompareResult({len(self.raw.laws)} laws over {len(self.scenarios)} scenarios, {len(self.raw.runs)} runs; "
                f"best: {best['law']} ({best['setting_label']}), J_v/off {best['jv_ratio']:.3f}, "
                f"J_e/off {best['je_ratio']:.3f})")

    def _repr_html_(self) -> str:
        rows = [("laws", ", ".join(self.raw.laws)), ("scenarios", len(self.scenarios)), ("runs", len(self.raw.runs)),
                ("skipped", ", ".join(self.skipped) or "none")]
        return html_table(rows, "pamarm compare") + self.best().to_html(max_cols=14, index=False)


class TuneResult:
    """A tuning (``raw``: `pamarm.study.tune.TuneResult`); values in the parameter's display
    unit (deg for angles)."""

    def __init__(self, raw):
        self.raw = raw

    @property
    def law(self) -> str:
        return self.raw.law

    @property
    def parameter(self) -> str:
        return f"controller.{self.raw.parameter.key}"

    @property
    def unit(self) -> str:
        return self.raw.parameter.unit

    @property
    def optimum(self) -> float:
        """The set optimum, in `unit`."""
        return float(self.raw.parameter.display(self.raw.optimum))

    @property
    def optimum_objective(self) -> float:
        return float(self.raw.optimum_objective)

    @property
    def default(self) -> float:
        """The rig's own value, in `unit`."""
        return float(self.raw.parameter.display(self.raw.default))

    def spread(self) -> dict[str, float]:
        """Median, mean, std, min and max of the per-scenario optima, in `unit`."""
        return self.raw.spread()

    def to_dict(self) -> dict:
        return self.raw.to_dict()

    def to_pandas(self) -> "pandas.DataFrame":
        """The landscape: one row per grid value (column named with its unit), the set objective and
        each scenario's objective (``landscape.csv``)."""
        from pamarm.study.writers import landscape_table

        header, rows = landscape_table(self.raw)
        return _pandas().DataFrame(rows, columns=header)

    def plot(self) -> "Figure":
        from pamarm.study.tune import landscape_figure

        return detached(landscape_figure(self.raw))

    def __repr__(self) -> str:
        fp = self.raw.parameter
        return (f"TuneResult({self.law} law, {fp.symbol} over {len(self.raw.scenarios)} scenario(s): optimum "
                f"{self.optimum:.4g} {self.unit} (objective {self.optimum_objective:.4f}); rig value {self.default:.4g} "
                f"{self.unit} (objective {self.raw.default_objective:.4f}); {self.raw.evaluations} runs)")

    def _repr_html_(self) -> str:
        s = self.spread()
        rows = [("law", self.law), ("parameter", f"{self.parameter} [{self.unit}]"),
                ("optimum", self.optimum), ("objective at the optimum", self.optimum_objective),
                ("rig value", self.default), ("objective at the rig value", float(self.raw.default_objective)),
                ("scenarios", len(self.raw.scenarios)),
                ("per-scenario optima", f"median {s['median']:.4g}, range [{s['min']:.4g}, {s['max']:.4g}] {self.unit}"),
                ("runs", self.raw.evaluations)]
        return html_table(rows, "pamarm tune")


class ReproduceResult:
    """The paper's study (``raw``: `pamarm.study.reproduce.Reproduction`): the theta_alpha
    sweep, the selection, the paper's claims with verdicts, and the files written (none without
    ``out``)."""

    def __init__(self, raw, out: Path | None):
        self.raw = raw
        self.out = out

    @property
    def selected_deg(self) -> float:
        return float(self.raw.selection.theta_alpha_deg)

    @property
    def claims(self) -> list:
        return list(self.raw.claims)

    @property
    def files(self) -> list[Path]:
        return list(self.raw.files) if self.out is not None else []

    def claims_table(self) -> "pandas.DataFrame":
        """Each of the paper's claims: figure, statement, verdict and this model's numbers."""
        rows = [{k: getattr(c, k) for k in ("figure", "statement", "verdict", "evidence") if hasattr(c, k)}
                for c in self.raw.claims]
        return _pandas().DataFrame(rows)

    def to_pandas(self) -> "pandas.DataFrame":
        """The theta_alpha sweep (``sweep.csv``): theta_alpha_deg, law, status, every metric, the
        ratios to no brake and the selection score."""
        import io

        from pamarm.study.section import sweep_csv

        s = self.raw.selection
        extra = {"speed_integral_ratio": s.speed_ratio, "difference_area_ratio": s.area_ratio, "score": s.score}
        return _pandas().read_csv(io.StringIO(sweep_csv(self.raw.sweep, extra)), comment="#")

    def plot(self) -> "Figure":
        """The paper's Fig 9: J_v and J_e against theta_alpha, the paper's cases and the selection marked."""
        from pamarm.figures import fig9_sweep
        from pamarm.study.section import PAPER_CASES_DEG, PAPER_CHOICE_DEG

        sw, s = self.raw.sweep, self.raw.selection
        return detached(fig9_sweep(sw.angles_deg, sw.metric("speed_integral_rad"), sw.metric("difference_area_rad_s"),
                                   paper_cases_deg=PAPER_CASES_DEG, selected_deg=s.theta_alpha_deg,
                                   weights_text=s.weights.text(), paper_choice_deg=PAPER_CHOICE_DEG))

    def __repr__(self) -> str:
        verdicts = ", ".join(f"{c.figure}: {c.verdict}" for c in self.raw.claims)
        where = f"{len(self.files)} files in {self.out}" if self.out is not None else "no files"
        return (f"ReproduceResult(selected theta_alpha = {self.selected_deg:g} deg; {verdicts}; {where}; "
                f"{self.raw.seconds:.1f} s)")

    def _repr_html_(self) -> str:
        rows = [("selected theta_alpha [deg]", self.selected_deg),
                ("weights (J_v, J_e)", self.raw.selection.weights.text()),
                *((f"{c.figure}", c.verdict) for c in self.raw.claims),
                ("files", f"{len(self.files)} in {self.out}" if self.out is not None else "none (no out)")]
        return html_table(rows, "pamarm reproduce")


class IdentifyResult:
    """An identification (``raw``: `pamarm.study.identify.Identification`): the estimates with
    their intervals, the fitted rig, the fit of every log; ``bench`` holds the static sub-fits.
    ``out`` is the folder written (None without ``out``)."""

    def __init__(self, raw, bench: list | None = None, out: Path | None = None):
        self.raw = raw
        self.bench = list(bench or [])
        self.out = out

    @property
    def rig(self):
        """The fitted rig (the base rig with the fitted values and the bench fits), ready for
        `pamarm.simulate(rig)`, `compare`, `tune`."""
        rig = self.raw.rig if self.raw is not None else self.bench[0].rig
        for b in self.bench:
            rig = b.apply(rig)
        return rig

    @property
    def status(self) -> str:
        return self.raw.status if self.raw is not None else "ok"

    @property
    def estimates(self) -> dict[str, dict]:
        """{key: {value, initial, stderr, ci95, identifiable, unit, reason}} (SI)."""
        return {k: e.to_json() for k, e in self.raw.estimates.items()} if self.raw is not None else {}

    @property
    def values(self) -> dict[str, float]:
        return {k: e.value for k, e in self.raw.estimates.items()} if self.raw is not None else {}

    @property
    def not_identifiable(self) -> dict[str, str]:
        """The keys the logs could not determine, with the reason."""
        return {k: e.reason for k, e in self.raw.estimates.items() if not e.identifiable} if self.raw else {}

    @property
    def fit(self) -> dict[str, dict]:
        return dict(self.raw.fit) if self.raw is not None else {}

    @property
    def validation(self) -> dict[str, dict]:
        return dict(self.raw.validation) if self.raw is not None else {}

    @property
    def correlation(self) -> "pandas.DataFrame":
        pd = _pandas()
        return pd.DataFrame(self.raw.correlation, index=self.raw.keys, columns=self.raw.keys)

    def to_dict(self) -> dict:
        """The ``identify.json`` object."""
        from pamarm.io.output import json_safe
        from pamarm.study.identify_report import result_json

        return json_safe(result_json(self.raw, {c.name: c.log.source for c in (self.raw.cases + self.raw.validation_cases)}
                                     if self.raw is not None else {}, self.bench))

    def to_pandas(self) -> "pandas.DataFrame":
        """The parameter table: one row per fitted key (value, initial, stderr, ci95 ends, identifiable)."""
        pd = _pandas()
        rows = [{"key": k, "value": e["value"], "initial": e["initial"], "stderr": e["stderr"],
                 "ci95_low": e["ci95"][0], "ci95_high": e["ci95"][1], "identifiable": e["identifiable"],
                 "unit": e["unit"], "reason": e["reason"]} for k, e in self.estimates.items()]
        return pd.DataFrame(rows).set_index("key") if rows else pd.DataFrame()

    def plot(self) -> "Figure":
        """The overlays: every log measured against the fitted model's replay."""
        from pamarm.study.identify_report import overlay_figure

        if self.raw is None:
            return detached(self.bench[0].figure())
        return detached(overlay_figure(self.raw))

    def __repr__(self) -> str:
        if self.raw is None:
            return f"IdentifyResult(bench only: {'; '.join(b.summary for b in self.bench)})"
        vals = ", ".join(f"{k}={e.value:.4g}" + ("" if e.identifiable else "?") for k, e in self.raw.estimates.items())
        return (f"IdentifyResult({self.status}: {vals}; {len(self.raw.cases)} logs fitted, "
                f"{self.raw.simulations} simulations, {self.raw.seconds:.1f} s)")

    def _repr_html_(self) -> str:
        rows = [("status", self.status)]
        for k, e in self.estimates.items():
            lo, hi = e["ci95"]
            rows.append((k, f"{e['value']:.5g} {e['unit']} [{lo:.4g}, {hi:.4g}]"
                            + ("" if e["identifiable"] else " (not identifiable)")))
        for role, d in (("fit", self.fit), ("validation", self.validation)):
            for name, m in d.items():
                rows.append((f"{role} {name}", f"RMS angle {m['rms_angle_deg']:.4g} deg"))
        return html_table(rows, "pamarm identify")
