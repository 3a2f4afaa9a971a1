"""The brake laws as the command line and the Python API see them: names, one-line descriptions,
free parameters and which laws read the dissipation section.

Everything here is read from where it lives (``pamarm.control.laws`` for the names and
descriptions, ``pamarm.study.compare`` for the free parameters), through these few functions, so
that a single law registry can take their place by changing one line each.
"""

from __future__ import annotations

from pamarm.params import ParameterError

#: Laws whose torque is latched on once theta >= theta_d - theta_alpha: they read
#: ``controller.dissipation_section`` (``constant`` too, with ``controller.constant_window = "section"``).
SECTION_LAWS = ("energy", "remaining", "onoff", "gaussian")


def law_names() -> tuple[str, ...]:
    """Every brake law's name, ``"none"`` first."""
    from pamarm.control.laws import LAW_IDS

    return tuple(LAW_IDS)


def law_description(law: str) -> str:
    from pamarm.control.laws import LAW_DESCRIPTIONS

    return LAW_DESCRIPTIONS[law]


def free_parameters(law: str) -> tuple:
    """The law's tunable parameters (``FreeParameter``: key, symbol, unit, bounds, grid), the first
    the one ``compare`` sweeps and ``tune`` tunes by default."""
    from pamarm.study.compare import FREE_PARAMETERS

    return FREE_PARAMETERS.get(law, ())


def uses_section(law: str, rig) -> bool:
    """Whether ``law`` on ``rig`` reads ``controller.dissipation_section``."""
    return law in SECTION_LAWS or (law == "constant" and rig.controller.constant_window == "section")


def check_law(law: str, label: str) -> str:
    names = law_names()
    if law not in names:
        raise ParameterError(f"{label} {law!r}: unknown brake law; known: {', '.join(names)}")
    return law


def check_section_option(law: str, rig, label: str) -> None:
    """An option that sets the dissipation section (``--theta-alpha``, ``theta_alpha_deg``) given
    with a law that does not read it is an error, not silence."""
    if not uses_section(law, rig):
        readers = ", ".join(SECTION_LAWS) + ", constant (with controller.constant_window = section)"
        raise ParameterError(f"{label}: the {law} law has no dissipation section, so theta_alpha would be ignored; "
                             f"the laws that use it: {readers}")
