"""The one place that decides whether kernels are compiled, and how.

``PAMARM_NOJIT=1`` runs every kernel as plain Python (for debugging with pdb or coverage); the
code is the same either way.

Compiled functions are cached on disk, release the GIL and are marked ``forceinline``: LLVM inlines
every helper into its caller, so the simulation's hot loop makes no calls, and parameters passed
as named tuples cost nothing. (numba's own ``inline="always"`` inlines before type inference
instead; it gives the same speed here but more than doubles the compile time of the kernel, so it
is not used.) Two fast-math flags are allowed, each changing a result by at most one rounding of
an operation: ``contract``, a multiply and an add may fuse into one rounding (an FMA instruction),
which shortens the step's chain of dependent operations by about a tenth; and ``arcp``, a division
may become a multiplication by the divisor's reciprocal, which LLVM then computes once for a
divisor that the loop does not change (the inertia, the step, the pulley radius, the task's span):
another tenth of the kernel. The flags that would let LLVM assume no NaN or infinity (the status
checks look for them) or reorder sums (the batch kernel and ``simulate()`` would then round
differently, and their results are compared bit for bit) are not used.

A compiled function is compiled twice over at most, for two kinds of caller. Compiled code calls
it as a *callee*: numba builds it without the two wrappers it otherwise adds to every function (a
CPython wrapper, which unboxes each field of each named-tuple argument and boxes the result, and a
C wrapper), because nothing but compiled code calls it. Building those wrappers, once for each of
the kernel's sixty helpers, was about a third of a first run's compile (docs/performance.md). A call from Python (a
test, the runtime, :func:`call`) goes to its *entry*, the same function built with its wrappers,
on first use. Both are cached on disk under their own keys, and a callee build that is not there
yet is taken from its entry's where the disk cache holds that. A function that both kinds of
caller use on every run (the kernel that the batch kernel inlines, the brake law's dispatch that the
runtime calls) is marked ``entry=True``: one build with the wrappers serves both, as before.
"""

import inspect
import os

NOJIT = os.environ.get("PAMARM_NOJIT", "") not in ("", "0")


def python_function(fn):
    """The plain-Python version of a compiled function (numba's ``py_func``; ``fn`` itself without
    numba): what the reference solver and other Python callers run, without a compiled entry."""
    return getattr(fn, "py_func", fn)


if NOJIT:

    def jit(fn=None, **_kw):
        if fn is None:
            return lambda f: f
        return fn

    def literal_unroll(container):
        """numba's loop over a heterogeneous tuple; in plain Python, the tuple itself."""
        return container

else:
    # numba colours its error messages with colorama when that is installed (pamarm's docs extra
    # brings it), and builds such a message for each overload it tries and rejects while typing:
    # some 8,000 times on a first run, each wrapping the standard streams anew. The messages it
    # shows are the same without colour.
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

    def _import_numba():
        """Import numba and its array functions without their import-time check for a BLAS.

        ``numba.np.arraymath`` sets ``_HAVE_BLAS`` at import by importing
        ``scipy.linalg.cython_blas``, which imports all of ``scipy.linalg`` (0.1-0.2 s, a tenth of
        every process's start); the flag only picks how ``np.convolve`` and ``np.correlate`` take
        their inner products, and ``np.dot`` checks for a BLAS itself when it is compiled. The
        check is skipped, and the flag set to what it finds when SciPy is installed (a pamarm
        dependency), so numba behaves as before. If numba was imported before pamarm, or its
        internals differ, numba is imported as it is."""
        import importlib.util
        import sys

        if "numba" in sys.modules or importlib.util.find_spec("scipy") is None:
            importlib.import_module("numba")
            return
        blas = "scipy.linalg.cython_blas"
        blocked = blas not in sys.modules
        if blocked:
            sys.modules[blas] = None  # an import of it raises ImportError: the check finds no BLAS
        arraymath = None
        try:
            importlib.import_module("numba")
            try:
                arraymath = importlib.import_module("numba.np.arraymath")
            except Exception:  # other internals: numba imports it itself later, with the check
                pass
        finally:
            if blocked and sys.modules.get(blas, "") is None:
                del sys.modules[blas]
        if arraymath is not None and getattr(arraymath, "_HAVE_BLAS", None) is False:
            arraymath._HAVE_BLAS = True

    _import_numba()
    import numba
    from numba import literal_unroll  # noqa: F401 (re-exported)
    from numba.core.caching import FunctionCache

    class _SourceKeyedCache(FunctionCache):
        """numba's disk cache, keyed also on the source of every compiled module of pamarm.

        numba checks only the file that defines a function: a kernel whose helpers changed in
        another file would load stale machine code. pamarm's kernels inline helpers from many
        files, so their cache entries carry a fingerprint of all of them."""

        def _index_key(self, sig, codegen):
            return (*super()._index_key(sig, codegen), source_fingerprint())

    import threading

    from numba.core.registry import CPUDispatcher

    #: the last field of a cache key: which of the two builds it holds (see the module docstring)
    CALLEE, ENTRY = "callee", "entry"
    _WRAPPERS = ("no_cpython_wrapper", "no_cfunc_wrapper")

    class _RoleKeyedCache(_SourceKeyedCache):
        def __init__(self, py_func, role):
            super().__init__(py_func)
            self._role = role

        def _index_key(self, sig, codegen):
            return (*super()._index_key(sig, codegen), self._role)

    class _CalleeCache(_RoleKeyedCache):
        """The callee build's cache; where it has none, the entry's build on disk serves (it has
        the wrappers, which a compiled caller does not use). An entry built in this process is on
        disk already: it is saved when built."""

        def __init__(self, py_func):
            super().__init__(py_func, CALLEE)
            self._entry_cache = _RoleKeyedCache(py_func, ENTRY)

        def load_overload(self, sig, target_context):
            cres = super().load_overload(sig, target_context)
            return self._entry_cache.load_overload(sig, target_context) if cres is None else cres

    class Compiled(CPUDispatcher):
        """A function compiled for compiled callers, without wrappers; called from Python it runs
        its :attr:`entry`, the same function with them."""

        _entry = None
        _entry_lock = threading.Lock()

        def __call__(self, *args, **kwargs):
            return (self._entry or self.entry)(*args, **kwargs)

        @property
        def entry(self) -> CPUDispatcher:
            """The function as Python calls it (built, or loaded from the disk cache, on first use)."""
            with self._entry_lock:
                if self._entry is None:
                    options = {k: v for k, v in self.targetoptions.items() if k not in _WRAPPERS}
                    entry = CPUDispatcher(py_func=self.py_func, locals=self.locals, targetoptions=options)
                    entry._cache = _RoleKeyedCache(self.py_func, ENTRY)
                    self._entry = entry
            return self._entry

    class CompiledEntry(CPUDispatcher):
        """A function that Python calls and compiled code calls too (a kernel that another kernel
        inlines, the brake law's dispatch): one build, with the wrappers, serves both."""

        @property
        def entry(self) -> CPUDispatcher:
            return self

    def jit(fn=None, *, entry=False, **kw):
        """numba's ``njit`` with pamarm's options (see the module docstring); ``entry=True`` for a
        function called both from Python and from compiled code."""
        opts = {"nopython": True, "boundscheck": None, "nogil": True, "error_model": "numpy", "forceinline": True,
                "fastmath": {"contract", "arcp"}}
        opts.update(kw)
        if not entry:
            opts.update(dict.fromkeys(_WRAPPERS, True))

        def compiled(f):
            if not inspect.isfunction(f):
                raise TypeError(f"jit: expected a Python function, got {type(f).__name__}")
            if entry:
                d = CompiledEntry(py_func=f, locals={}, targetoptions=opts)
                d._cache = _RoleKeyedCache(f, ENTRY)
            else:
                d = Compiled(py_func=f, locals={}, targetoptions=opts)
                d._cache = _CalleeCache(f)
            return d

        return compiled if fn is None else compiled(fn)


_FINGERPRINT: list = []


def source_fingerprint() -> str:
    """SHA-256 of the source of every pamarm module that holds compiled code (computed once)."""
    if not _FINGERPRINT:
        import hashlib
        from pathlib import Path

        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for path in sorted(root.rglob("*.py")):
            text = path.read_bytes()
            if b"pamarm._jit import" in text or path.name == "_jit.py":
                h.update(path.relative_to(root).as_posix().encode() + b"\0" + text)
        _FINGERPRINT.append(h.hexdigest())
    return _FINGERPRINT[0]


def _type_key(args) -> tuple:
    key = []
    for a in args:
        flags = getattr(a, "flags", None)
        if flags is not None:  # an array: its dtype, rank, layout and mutability make its type
            key.append((a.dtype.num, a.ndim, flags.c_contiguous, flags.writeable))
        elif type(a) is tuple:
            key.append(tuple(type(v) for v in a))
        else:
            key.append(type(a))
    return tuple(key)


_ENTRIES: dict = {}


def call(fn, *args):
    """``fn(*args)`` for a compiled ``fn``, without numba's per-call type resolution after the first
    call with arguments of these types: that resolution walks every field of every named tuple
    and costs tens of microseconds a call, as much as a short run. (Plain ``fn(*args)`` with
    ``PAMARM_NOJIT=1``.)"""
    if NOJIT:
        return fn(*args)
    key = (fn, _type_key(args))
    entry = _ENTRIES.get(key)
    if entry is None:
        entry = _ENTRIES[key] = entry_point(fn, args)
    return entry(*args)


def entry_point(fn, args):
    """The machine code of the compiled ``fn`` for arguments of the types of ``args``, as a Python
    callable that skips numba's type resolution (built, or loaded from the disk cache, here); ``fn``
    itself with ``PAMARM_NOJIT=1``."""
    if NOJIT:
        return fn
    dispatcher = fn.entry
    return dispatcher.compile(tuple(dispatcher.typeof_pyval(a) for a in args))


def is_cached(fn) -> bool:
    """Whether the disk cache holds machine code of ``fn`` for pamarm's current source (always
    true with ``PAMARM_NOJIT=1``)."""
    if NOJIT:
        return True
    try:
        index = fn.entry._cache._cache_file._load_index()  # empty when the file's source changed
        return any(key[-2:] == (source_fingerprint(), ENTRY) for key in index)
    except Exception:  # another numba's internals: assume it is
        return True
