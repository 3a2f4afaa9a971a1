"""Redraw docs/control_frequency.png and print the table of docs/control.md (python-control needed).

    python docs/make_control_figures.py
"""

from pathlib import Path

from pamarm.interop.control import frequency_figure, frequency_table
from pamarm.plotting import save_figure

HERE = Path(__file__).resolve().parent


def main() -> None:
    table = frequency_table()
    save_figure(frequency_figure(table), HERE / "control_frequency.png")
    print("| load [N] | stiffness [N m/deg] | f_n [Hz] | damping ratio | period [s] | f_n, chambers held [Hz] |")
    print("|---|---|---|---|---|---|")
    for _, r in table.iterrows():
        if r.status != "ok":
            print(f"| {r.load_n:g} | {r.stiffness_nm_per_deg:g} | infeasible | | | |")
            continue
        print(f"| {r.load_n:g} | {r.stiffness_nm_per_deg:g} | {r.natural_frequency_hz:.3f} | {r.damping_ratio:.4f} | "
              f"{r.damped_period_s:.3f} | {r.mechanical_frequency_hz:.3f} |")


if __name__ == "__main__":
    main()
