"""Small compiled helpers shared by the layers above."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

__all__ = ["PURE", "SINCOS_RANGE_RAD", "ThreadGovernor", "named", "sincos", "stable_argsort_jit"]


PURE = dict(cache=True, error_model="numpy", _nrt=False)
"""``numba.njit`` options of a compiled function that allocates nothing (it reads and writes the arrays it is
given): without numba's runtime (``_nrt=False``) no atomic reference count is taken on an array, a view of one or
a tuple of them when it is passed, sliced or read from a tuple.  In the whole aircraft's step those counts were a
fifth of the time on one thread, and with two threads both count on the same shared tables (docs/performance.md).
``error_model="numpy"``: a division by zero gives inf or NaN (which the kernels flag) instead of a branch to a
Python exception."""


def named(fn: Callable, name: str) -> Callable:
    """Give a closure its own qualified name: numba's on-disk cache is keyed by it, and the serial and
    parallel kernels share one source (without this one of them was recompiled, ~7 s, in every process)."""
    fn.__qualname__ = fn.__name__ = name
    return fn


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


# Cody–Waite reduction by π/2 and fdlibm's minimax kernels (__kernel_sin, __kernel_cos) on |r| ≤ π/4.
_PIO2_HI = 1.57079632673412561417e+00  # π/2 to 33 bits: n·_PIO2_HI is exact for |n| < 2**20
_PIO2_LO = 6.07710050650619224932e-11  # π/2 − _PIO2_HI
_TWO_OVER_PI = 6.36619772367581382433e-01
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
SINCOS_RANGE_RAD = 1.0e5
"""|x| up to which :func:`sincos` is within 1 ulp of libm (tested); the plant's angles stay within ±π."""


@register_jitable(inline="always")
def sincos(x):
    """``(sin x, cos x)`` in arithmetic only (elementwise on arrays too), within 1 ulp for |x| ≤ 1e5.

    Why not ``math.sin``: a libm call cannot be vectorised (llvmlite ships no vector maths
    library here), and the four sin/cos of each RK4 stage would then keep the batch's RK4 loop
    scalar; with this one the loop runs 4 aircraft per instruction (docs/performance.md).
    Branch-free: the quadrant picks the sign and the swap arithmetically (0·x = 0 for finite x).
    """
    n = np.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - n * _PIO2_HI) - n * _PIO2_LO
    z = r * r
    s = r + r * z * (_SIN[0] + z * (_SIN[1] + z * (_SIN[2] + z * (_SIN[3] + z * (_SIN[4] + z * _SIN[5])))))
    c = 1.0 - 0.5 * z + z * z * (_COS[0] + z * (_COS[1] + z * (_COS[2] + z * (_COS[3] + z * (_COS[4] + z * _COS[5])))))
    half = np.floor(0.5 * n)
    odd = n - 2.0 * half  # 1 in quadrants 1 and 3 (n mod 4): sin and cos swap
    sin_sign = 1.0 - 2.0 * (half - 2.0 * np.floor(0.5 * half))  # −1 in quadrants 2 and 3
    half1 = np.floor(0.5 * (n + 1.0))
    cos_sign = 1.0 - 2.0 * (half1 - 2.0 * np.floor(0.5 * half1))  # −1 in quadrants 1 and 2
    return sin_sign * ((1.0 - odd) * s + odd * c), cos_sign * ((1.0 - odd) * c + odd * s)


class ThreadGovernor:
    """Runs a parallel kernel on numba's threads or on the calling thread alone, whichever is faster now.

    Why: numba's OpenMP workers spin-wait, and a parallel loop ends at a barrier where every thread
    waits for the slowest.  When another process holds one of the cores, a worker is descheduled
    while the others spin at that barrier: measured on 2 cores with one other busy process, a step
    of 4096 aircraft took 5-23 ms on two threads against 2.2 ms on one (and 1.0 ms on two, idle).
    A kernel whose results do not depend on how its loop is shared out (each iteration computes
    its own aircraft) may run on either, so the governor picks by measuring: every call is timed,
    and every ``interval`` calls the other choice is tried once; if that call took less than
    :attr:`SWITCH` times the median of the last calls, the governor switches.  Each confirmation
    of the current choice doubles the interval (up to :attr:`MAX_INTERVAL`), so on an idle machine
    the tries cost about one slow call in a thousand; a switch brings it back to
    :attr:`BASE_INTERVAL`.  With one thread allowed (``NUMBA_NUM_THREADS=1`` or
    ``numba.set_num_threads(1)``) it just calls.

    ``clock`` is the timer (a test passes a fake one).
    """

    BASE_INTERVAL = 16
    MAX_INTERVAL = 1024
    SWITCH = 0.8
    RECENT = 5

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.single = False
        """Whether the kernel runs on the calling thread alone (else on numba's threads)."""
        self.switches = 0
        self._clock = clock
        self._recent: list[float] = []
        self._interval = self.BASE_INTERVAL
        self._calls = 0
        self._next_try = self.BASE_INTERVAL

    def call(self, kernel: Callable[..., Any], *args: Any) -> Any:
        """``kernel(*args)`` on the threads the governor picks for this call."""
        threads = numba.get_num_threads()
        if threads == 1:
            return kernel(*args)
        self._calls += 1
        trial = self._calls >= self._next_try
        single = self.single != trial  # a trial runs the other choice
        if single:
            numba.set_num_threads(1)
        t0 = self._clock()
        try:
            out = kernel(*args)
        finally:
            if single:
                numba.set_num_threads(threads)
        self.record(self._clock() - t0, trial)
        return out

    def record(self, seconds: float, trial: bool) -> None:
        """Take the time of a call: of the current choice, or of a trial of the other one."""
        if not trial:
            self._recent.append(seconds)
            del self._recent[:-self.RECENT]
            return
        if self._recent and seconds < self.SWITCH * float(np.median(self._recent)):
            self.single = not self.single
            self.switches += 1
            self._recent = [seconds]
            self._interval = self.BASE_INTERVAL
        else:
            self._interval = min(2 * self._interval, self.MAX_INTERVAL)
        self._next_try = self._calls + self._interval
