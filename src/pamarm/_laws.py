"""The brake laws as the command line, the Python API and the explorer see them: names,
one-line descriptions, free parameters and which laws read the dissipation section, all read from
the law registry (:mod:`pamarm.control.registry`), with the messages for a law that is unknown or
an option a law ignores."""

from __future__ import annotations

from pamarm.control.registry import LAW_NAMES, LAWS, get_law
from pamarm.errors import ParameterError


def law_names() -> tuple[str, ...]:
    """Every brake law's name, ``"none"`` first."""
    return tuple(LAW_NAMES)


def law_description(law: str) -> str:
    return get_law(law).description


def free_parameters(law: str) -> tuple:
    """The law's tunable parameters (``FreeParameter``: key, symbol, unit, bounds, grid), the first
    the one ``compare`` sweeps and ``tune`` tunes by default."""
    return get_law(law).free


def uses_section(law: str, rig) -> bool:
    """Whether ``law`` on ``rig`` reads ``controller.dissipation_section``."""
    return get_law(law).uses_section(rig)


def check_law(law: str, label: str) -> str:
    if law not in LAWS:
        raise ParameterError(f"{label} {law!r}: unknown brake law; known: {', '.join(LAW_NAMES)}")
    return law


def check_section_option(law: str, rig, label: str) -> None:
    """An option that sets the dissipation section (``--theta-alpha``, ``theta_alpha_deg``) given
    with a law that does not read it is an error, not silence."""
    if not uses_section(law, rig):
        readers = ", ".join(name + ("" if entry.section is True else " (in some settings)")
                            for name, entry in LAWS.items() if entry.section)
        raise ParameterError(f"{label}: the {law} law has no dissipation section, so theta_alpha would be ignored; "
                             f"the laws that use it: {readers}")
