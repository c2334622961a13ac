"""Small compiled helpers shared by the layers above."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["stable_argsort_jit"]


@numba.njit(cache=True)
def stable_argsort_jit(keys):
    """``np.argsort(keys, kind="stable")`` for the few entries of an episode's tables (at most 8
    reference steps or 4 faults), by insertion.  Why not ``np.argsort``: its merge sort's
    workspace, allocated on every call, made a reset of a compound episode 0.7 µs (20 %) slower."""
    n = keys.size
    order = np.arange(n)
    for a in range(1, n):
        b = a
        while b > 0 and keys[order[b - 1]] > keys[order[b]]:
            order[b - 1], order[b] = order[b], order[b - 1]
            b -= 1
    return order
