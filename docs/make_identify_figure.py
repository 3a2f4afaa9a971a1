"""Regenerate docs/identify_overlay.png (the figure of docs/identify.md and the README): the
report's overlay figure of a round trip, two synthetic logs fitted from the built-in rig and a
third held out (the logs of ``benchmarks/identify_fit.py``, 2 s each)."""

import math
import tempfile
from pathlib import Path

import pamarm
from pamarm.plotting import save_figure
from pamarm.study import identify as I
from pamarm.study.identify_report import overlay_figure

TRUE = {"pneumatics.sonic_conductance": 4e-9 * 1.3, "pneumatics.valve_time_constant": 0.02 * 0.8,
        "pneumatics.valve_dead_time": 0.036, "arm.joint_damping": 0.01 * 1.35, "brake.coil_time_constant": 0.015}
TASKS = [("energy", 60.0, 0.0), ("constant", 45.0, 5.0), ("energy", 75.0, 9.6)]

with tempfile.TemporaryDirectory() as tmp:
    logs = []
    for i, (law, target, load) in enumerate(TASKS):
        rig = I.with_values(pamarm.load_rig(duration_s=2.0), TRUE)
        rig = rig.replace(task={"target": math.radians(target), "load": load},
                          controller={"law": law, "constant_torque": 0.3})
        I.synthetic_log(rig, Path(tmp) / f"step{i + 1}", seed=i)
        logs.append(Path(tmp) / f"step{i + 1}")
    result = pamarm.identify(logs[:2], validate=logs[2:], rig="tomori2013")
    save_figure(overlay_figure(result.raw), Path(__file__).with_name("identify_overlay.png"), dpi=90)
    print(result)
