"""The 1976 U.S. Standard Atmosphere to 20 km, as JSBSim's ``FGStandardAtmosphere`` gives it on a standard day.

Temperature falls by 6.5 K/km of geopotential altitude to 11 km and is constant above; the
pressure follows hydrostatically; ``ρ = P/(R T)`` and ``a = √(γ R T)`` for dry air.  Altitudes are
geometric [m] above sea level, turned into geopotential ones with the US 1976 Earth radius.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..units import G0

__all__ = ["MAX_ALTITUDE_M", "MIN_ALTITUDE_M", "isa", "isa_jit"]

R_AIR = 8.31432 / 28.9645e-3  # dry air's gas constant [J/(kg K)] (JSBSim's R*/M_air)
GAMMA = 1.4
T0 = 288.15  # sea-level temperature [K]
P0 = 101325.0  # sea-level pressure [Pa]
LAPSE = -0.0065  # troposphere [K/m of geopotential altitude]
H_TROPOPAUSE = 11000.0  # [m geopotential]
EARTH_RADIUS_M = 6356766.0  # US 1976 (JSBSim's for the geopotential altitude)
T_TROPOPAUSE = T0 + LAPSE * H_TROPOPAUSE
P_TROPOPAUSE = P0 * (T_TROPOPAUSE / T0) ** (-G0 / (R_AIR * LAPSE))
MIN_ALTITUDE_M = -1000.0
MAX_ALTITUDE_M = 20000.0


@numba.njit(cache=True)
def isa_jit(h_m):
    """``(ρ [kg/m³], a [m/s], T [K], P [Pa])`` at the geometric altitude ``h_m`` (no checks)."""
    hg = h_m * EARTH_RADIUS_M / (EARTH_RADIUS_M + h_m)
    if hg <= H_TROPOPAUSE:
        t = T0 + LAPSE * hg
        p = P0 * (t / T0) ** (-G0 / (R_AIR * LAPSE))
    else:
        t = T_TROPOPAUSE
        p = P_TROPOPAUSE * math.exp(-G0 * (hg - H_TROPOPAUSE) / (R_AIR * t))
    return p / (R_AIR * t), math.sqrt(GAMMA * R_AIR * t), t, p


def isa(h_m: float) -> tuple[float, float, float, float]:
    """:func:`isa_jit` with a check of its range.

    Example:
        >>> rho, a, t, p = isa(0.0)
        >>> round(rho, 4), round(a, 2)
        (1.225, 340.29)
    """
    h = float(h_m)
    if not (np.isfinite(h) and MIN_ALTITUDE_M <= h <= MAX_ALTITUDE_M):
        raise ValueError(f"isa: the altitude must be within [{MIN_ALTITUDE_M}, {MAX_ALTITUDE_M}] m, got {h_m}")
    return isa_jit(h)
