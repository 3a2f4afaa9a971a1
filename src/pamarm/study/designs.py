"""Space-filling designs of the studies (sweeps, the identification's starting points)."""

from __future__ import annotations

import numpy as np


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points of a Latin hypercube in [0, 1)^d (McKay, Beckman and Conover 1979): on every
    axis one point in each of the ``n`` strata [i/n, (i + 1)/n), at a uniform place inside it, the
    axes' strata paired by independent random permutations drawn from ``rng``.

    numpy alone: scipy.stats (whose ``qmc.LatinHypercube`` makes the same design) takes about a
    second to import, as long as the rest of a sweep process's start."""
    return (np.argsort(rng.random((n, d)), axis=0) + rng.random((n, d))) / n
