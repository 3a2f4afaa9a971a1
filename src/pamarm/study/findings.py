"""Plain statements of a brake-law comparison: who wins, at what cost, and where the paper's law
stands (the ``findings`` of ``pamarm compare``)."""

from __future__ import annotations

import math

from pamarm.study.compare import PAPER_LAW, Comparison, _key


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
