"""Small compiled helpers shared by the layers above."""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import register_jitable

__all__ = ["SINCOS_RANGE_RAD", "sincos", "stable_argsort_jit"]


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
