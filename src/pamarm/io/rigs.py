"""A rig from what a library caller has at hand: a rig, a rig file or folder, a shipped rig's name."""

from __future__ import annotations

from pamarm.errors import ParameterError


def resolve_rig(rig=None, overrides=None):
    """A :class:`~pamarm.params.Rig` from a rig, the path of a rig file (or of a folder holding
    ``rig.toml``), a shipped rig's name or None (the paper's), with ``overrides`` (SI values by
    ``section.key``)."""
    from pamarm.io.config import load_rig, overrides_from_mapping
    from pamarm.params import Rig

    if isinstance(rig, Rig):
        return rig.replace(**overrides_from_mapping(overrides)) if overrides else rig
    if rig is not None and not isinstance(rig, str) and not hasattr(rig, "__fspath__"):
        raise ParameterError(f"rig = {rig!r}: expected a Rig, the path of a rig file or a shipped rig's name")
    return load_rig(rig, dict(overrides) if overrides else None)
