"""The brake-law registry: one record per law, from which every list of laws is derived.

A :class:`BrakeLaw` holds everything pamarm needs to know about a law: its name (the rig's
``controller.law``), its id (its position in the registry), a one-line description (help texts,
reports), its compiled step function, how its settings are packed from the rig (``gains``) and its
free parameters with their ranges and sweep grids (``pamarm compare`` and ``pamarm tune``). The
rig's choices for ``controller.law``, ``--controller``, ``--laws``, the comparison's sweeps and
the figures' legends all read the registry, so adding a law is one step function and one
:func:`register_law` call (the rig file keeps explicit keys for any new setting, and its README
documents them).

The step function's contract (see :mod:`pamarm.control.laws` for the built-in ones)::

    step(params: LawParams, state: LawState, frame: Frame, kinetic, elastic) -> (torque, active)

``params`` carries the shared context (target, section, inertia, limits, ...) and the law's own
``gains`` (up to :data:`MAX_GAINS` numbers, packed by :attr:`BrakeLaw.pack`); ``state`` is the latch
and the estimated brake capacity before this sample; ``frame`` is what the sensors read;
``kinetic`` and ``elastic`` are W_k and W_e of the paper's eqs 1-10 from the same frame. It returns
the torque capacity the law asks for (any value: it is clipped to [0, T_max] afterwards) and the
new latch (1.0 once the law is on). It is compiled by the caller, so a registered function should
be plain Python that numba can compile (``pamarm._jit.jit`` leaves it plain with
``PAMARM_NOJIT=1``).
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from dataclasses import dataclass, field
from collections.abc import Mapping, Sequence
from typing import Any, Callable

from pamarm.errors import ParameterError

#: The law's own numbers in ``LawParams.gains`` (unused slots are 0).
MAX_GAINS = 4


@dataclass(frozen=True)
class FreeParameter:
    """A law's tunable setting: the ``[controller]`` key, its bounds and sweep grid (SI), and how
    it is shown (symbol, display unit and the factor from SI to it)."""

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


@dataclass(frozen=True)
class BrakeLaw:
    """One brake law (see the module docstring for the step function's contract).

    ``gains``: the ``[controller]`` keys whose values are packed, in order, into
    ``LawParams.gains``; ``pack(rig)``, if given, computes those numbers instead (for settings
    derived from the rig, or choices turned into numbers). ``free``: the parameters that
    ``pamarm compare`` sweeps (the first one) and ``pamarm tune`` tunes; ``section``: whether it
    reads the dissipation section (so that ``--theta-alpha`` given to a law that ignores it is an
    error).
    """

    name: str
    step: Callable
    description: str
    gains: tuple[str, ...] = ()
    pack: Callable[[Any], tuple[float, ...]] | None = None
    free: tuple[FreeParameter, ...] = ()
    #: whether the law reads ``controller.dissipation_section``: a bool, or a function of the rig
    #: for a law that reads it only in some settings
    section: bool | Callable[[Any], bool] = False
    law_id: int = field(default=-1, compare=False)

    def uses_section(self, rig) -> bool:
        """Whether the law, as ``rig`` sets it, reads ``controller.dissipation_section``."""
        return bool(self.section(rig)) if callable(self.section) else bool(self.section)

    def packed_gains(self, rig) -> tuple[float, ...]:
        """The law's gains for ``rig``, padded with zeros to :data:`MAX_GAINS`."""
        values = self.pack(rig) if self.pack is not None else tuple(getattr(rig.controller, k) for k in self.gains)
        values = tuple(float(v) for v in values)
        if len(values) > MAX_GAINS:
            raise ParameterError(f"brake law {self.name!r} packs {len(values)} gains; at most {MAX_GAINS} are allowed")
        return values + (0.0,) * (MAX_GAINS - len(values))


_REGISTERED: dict[str, BrakeLaw] = {}


def _builtins() -> dict[str, BrakeLaw]:
    """The registry with the built-in laws in it: they are registered when :mod:`pamarm.control.laws`
    is first imported, which loads numba, so ``import pamarm`` (parameters, the rig file) does not
    pay for it; every reader of the registry goes through here."""
    if "pamarm.control.laws" not in sys.modules:
        importlib.import_module("pamarm.control.laws")
    return _REGISTERED


class _Registry(Mapping):
    """A read-only view of the registered laws by name, in id order, with the built-in ones loaded
    on first read."""

    def __getitem__(self, name: str) -> BrakeLaw:
        return _builtins()[name]

    def __iter__(self):
        return iter(list(_builtins()))

    def __len__(self) -> int:
        return len(_builtins())

    def __repr__(self) -> str:
        return f"LAWS({', '.join(self)})"


#: Every registered law by name, in id order (read-only; :func:`register_law` adds one).
LAWS = _Registry()


class _Live(Sequence):
    """A live, ordered view of the registry (a law registered later appears in it)."""

    def __init__(self, item):
        self._item = item

    def __getitem__(self, i):
        return self._item(list(_builtins().values())[i])

    def __len__(self) -> int:
        return len(_builtins())

    def __iter__(self):
        return (self._item(law) for law in list(_builtins().values()))

    def __contains__(self, value) -> bool:
        return any(self._item(law) == value for law in _builtins().values())

    def __repr__(self) -> str:
        return repr(list(self))


#: The registered names, in id order (live).
LAW_NAMES = _Live(lambda law: law.name)
#: The registered laws by id (live): ``LAWS_BY_ID[law_id]``.
LAWS_BY_ID = _Live(lambda law: law)


def register_law(law: BrakeLaw) -> BrakeLaw:
    """Add ``law`` to the registry with the next id; returns the registered record."""
    _builtins()  # the built-in laws keep the first ids
    if not law.name.isidentifier():
        raise ParameterError(f"brake law name {law.name!r}: expected an identifier (letters, digits, underscores)")
    if law.name in _REGISTERED:
        raise ParameterError(f"brake law {law.name!r} is registered already")
    if len(law.gains) > MAX_GAINS:
        raise ParameterError(f"brake law {law.name!r}: at most {MAX_GAINS} gains, got {len(law.gains)}")
    registered = dataclasses.replace(law, gains=tuple(law.gains), free=tuple(law.free), law_id=len(_REGISTERED))
    _REGISTERED[law.name] = registered
    return registered


def unregister_law(name: str) -> None:
    """Remove the most recently registered law ``name`` (for tests of registered laws); the ids of
    the others must stay as they are, so only the last one can go."""
    if name not in _builtins():
        raise ParameterError(f"unknown brake law {name!r}; known: {', '.join(_REGISTERED)}")
    if next(reversed(_REGISTERED)) != name:
        raise ParameterError(f"brake law {name!r} is not the last one registered; only that one can be removed")
    del _REGISTERED[name]


def get_law(name: str) -> BrakeLaw:
    """The registered law ``name``; a :class:`ParameterError` naming the known ones if there is none."""
    try:
        return _builtins()[name]
    except KeyError:
        raise ParameterError(f"unknown brake law {name!r}; known: {', '.join(LAWS)}") from None


def law_ids() -> dict[str, int]:
    """{name: id} of every registered law."""
    return {name: law.law_id for name, law in _builtins().items()}


def describe_laws(exclude: tuple[str, ...] = ()) -> str:
    """``name: description`` of every law (for help texts), separated by semicolons."""
    return "; ".join(f"{name}: {law.description}" for name, law in _builtins().items() if name not in exclude)
