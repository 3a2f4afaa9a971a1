"""The brake driver's summary for ``pamarm compare``: how fast each drive develops and releases the
yield torque (63 % times), and the step-response figure."""

from __future__ import annotations

from pamarm.params import Rig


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
