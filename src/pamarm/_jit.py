"""The one place that decides whether kernels are compiled.

``PAMARM_NOJIT=1`` runs every kernel as plain Python (for debugging with pdb or coverage); the
code is the same either way.
"""

import os

NOJIT = os.environ.get("PAMARM_NOJIT", "") not in ("", "0")

if NOJIT:

    def jit(fn=None, **_kw):
        if fn is None:
            return lambda f: f
        return fn

else:
    import numba

    def jit(fn=None, **kw):
        opts = {"cache": True, "nogil": True, "error_model": "numpy"}
        opts.update(kw)
        if fn is None:
            return numba.njit(**opts)
        return numba.njit(**opts)(fn)
