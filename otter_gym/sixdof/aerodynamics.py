"""The DHC-6's aerodynamic forces and moments, term by term as JSBSim's model file defines them.

Every coefficient is a sum of the terms of :data:`otter_gym.sixdof.definition.EXPECTED_TERMS`
(JSBSim's names shortened: ``CD0`` is ``aero/coefficient/CD0``), with ``b̂ = b/(2V)`` and
``ĉ = c/(2V)``:

======  ====================================================================================
axis    terms
======  ====================================================================================
drag    CD0(α) + CDi·CL² + CDmach(M) + CDflap·flap_norm + CDβ(|β|) + CDde·|δe|
side    CYb·β + CYdr·δr + CYp·b̂·p + CYr·b̂·r
lift    CLalpha(α) + dCLflap(flap) + CLde·δe + CLq·ĉ·q
roll    Clb(β, α) + Clp·b̂·p + Clr·b̂·r + Clda(M)·δa + Cldr·δr
pitch   Cma(α) + CmDe(α, δe, flap) + CmT(α, flap)·C_T + Cmq·ĉ·q + Cmadot·ĉ·α̇
yaw     Cnb(α, flap)·β + Cnr·b̂·r + Cnp·b̂·p + Cndr·δr + Cnda·δa
======  ====================================================================================

(The speed-brake terms CDsb and dCLsb are read and checked but the DHC-6 has no speed brake: their
input stays 0.)  As in ``FGAerodynamics``: drag, side force and lift act in wind axes
(``F_body = T_w2b · (−D, Y, −L)``), the moments in body axes about the aerodynamic reference point,
moved to the CG with ``r × F``; CL² is the lift coefficient of the same evaluation (JSBSim uses the
previous frame's, equal in a steady state); α̇ and ``C_T`` (the propellers' summed thrust
coefficient) are inputs.

The ailerons: JSBSim's file reads only ``fcs/left-aileron-pos-rad`` (its right aileron mirrors the
left), so ``δa`` here is the antisymmetric part of the two, ``δa = (δa_left − δa_right)/2``: with
``δa_right = −δa_left`` it is JSBSim's input, and a fault on one aileron halves its share.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from ..jit_utils import PURE
from .definition import DHC6Definition, per_definition

__all__ = ["ICING_TERMS", "TAIL_DAMAGE_TERMS", "PackedTables", "aero_forces_moments", "aero_forces_moments_jit",
           "aero_tables", "pack_tables"]


class PackedTables(NamedTuple):
    """Tables and constants as compiled code takes them: three arrays, whatever their number (a call from Python
    unboxes each array it is given, about 0.7 µs apiece: one array per table cost a single step 40 µs)."""

    blob: np.ndarray
    """float64: each table's breakpoints (one axis after another), then its data (C order)."""
    index: np.ndarray
    """int64 (tables, 4): a table's offset in ``blob`` and the lengths of its (up to three) axes, 0 for none."""
    k: np.ndarray
    """float64 constants, by the model's own indices."""


def pack_tables(tables: list[tuple[np.ndarray, ...]], k: np.ndarray) -> PackedTables:
    """:class:`PackedTables` of ``tables`` (each ``(*breakpoints, data)``, in the order of the model's T_* indices)."""
    parts, index, offset = [], np.zeros((len(tables), 4), dtype=np.int64), 0
    for i, (*axes, data) in enumerate(tables):
        data = np.asarray(data, dtype=np.float64)
        if data.shape != tuple(len(a) for a in axes):
            raise ValueError(f"table {i}: data of shape {data.shape} for axes of lengths {[len(a) for a in axes]}")
        for a, axis in enumerate(axes):  # (a block's search counts the breakpoints below x: ascending ones only)
            axis = np.asarray(axis, dtype=np.float64)
            if len(axis) < 2 or not np.all(np.diff(axis) > 0.0):
                raise ValueError(f"table {i}: axis {a} must have at least 2 strictly ascending breakpoints, got "
                                 f"{axis.tolist()}")
        index[i, 0] = offset
        index[i, 1:1 + len(axes)] = [len(a) for a in axes]
        for piece in (*axes, data.ravel()):
            parts.append(np.asarray(piece, dtype=np.float64))
            offset += len(piece)
    return PackedTables(np.concatenate(parts), index, np.ascontiguousarray(k, dtype=np.float64))


# the aerodynamic tables, in PackedTables order
(T_CD0, T_CDMACH, T_CDBETA, T_CLALPHA, T_DCLFLAP, T_CLB, T_CLDA, T_CMA, T_CMDE, T_CMT, T_CNB) = range(11)
# indices into the constants k
(K_S, K_B, K_C, K_RX, K_RY, K_RZ, K_FLAP_MAX, K_CDI, K_CDFLAP, K_CDDE, K_CYB, K_CYDR, K_CYP, K_CYR, K_CLDE, K_CLQ,
 K_CLP, K_CLR, K_CLDR, K_CMQ, K_CMADOT, K_CNR, K_CNP, K_CNDR, K_CNDA) = range(25)  # fmt: skip
# the table terms' own constants (1.0 in the file; multiplied in all the same)
(K_CD0, K_CDMACH, K_CDBETA, K_CLALPHA, K_DCLFLAP, K_CLB, K_CLDA, K_CMA, K_CMDE, K_CMT, K_CNB) = range(25, 36)
# 1.0 where two tables share their α breakpoints (then one search of α serves both; computed by aero_tables)
K_CMDE_ALPHA_IS_CLALPHA, K_CNB_ALPHA_IS_CMA = 36, 37
N_K = 38

TAIL_DAMAGE_TERMS = (K_CYB, K_CNB, K_CYR, K_CNR, K_CYDR, K_CNDR, K_CLDR)
"""The constants that a damaged vertical tail scales down (``otter_gym.sixdof.batch``'s coefficient faults): the fin's
side force and weathercock stiffness with sideslip (CYb, Cnb), its share of the yaw damping (CYr, Cnr) and the rudder
on it (CYdr, Cndr, Cldr).  A fin that loses a fraction d of its area loses about that fraction of each; the wing's
and the fuselage's shares of these terms, which the file does not separate, go with it."""
ICING_TERMS = (K_CLALPHA, K_CMA, K_CMDE, K_CLDA, K_CLP)
"""The constants that icing of the whole aircraft scales down: the pitch env's three (lift slope, pitch stiffness,
elevator power: ``otter_gym.disturbances.ICING_COEFFICIENTS``) and their lateral counterparts on the iced wing,
aileron power and roll damping (Clda, Clp), each scaled as in the icing model of Bragg et al. (AIAA 2000-0360, on
this aircraft), ``C = (1 − s)·C_clean`` with s the severity, the same s for all (docs/MODEL.md §14)."""

_CONSTANT_TERMS = {K_CDI: "CDi", K_CDFLAP: "CDflap", K_CDDE: "CDde", K_CYB: "CYb", K_CYDR: "CYdr", K_CYP: "CYp",
                   K_CYR: "CYr", K_CLDE: "CLde", K_CLQ: "CLq", K_CLP: "Clp", K_CLR: "Clr", K_CLDR: "Cldr",
                   K_CMQ: "Cmq", K_CMADOT: "Cmadot", K_CNR: "Cnr", K_CNP: "Cnp", K_CNDR: "Cndr", K_CNDA: "Cnda",
                   K_CD0: "CD0", K_CDMACH: "CDmach", K_CDBETA: "CDbeta", K_CLALPHA: "CLalpha", K_DCLFLAP: "dCLflap",
                   K_CLB: "Clb", K_CLDA: "Clda", K_CMA: "Cma", K_CMDE: "CmDe", K_CMT: "CmT", K_CNB: "Cnb"}  # fmt: skip


def aero_tables(d: DHC6Definition) -> PackedTables:
    """The tables and constants of ``d`` for :func:`aero_forces_moments_jit`."""

    def tab(short: str) -> tuple[np.ndarray, ...]:
        t = d.table("aero/coefficient/" + short)
        return (*t.breakpoints, t.data)

    k = np.zeros(N_K)
    k[K_S], k[K_B], k[K_C] = d.wing_area_m2, d.span_m, d.chord_m
    k[K_RX:K_RZ + 1] = d.structural_to_body(d.aero_reference_m)
    k[K_FLAP_MAX] = d.flap_max_deg
    for i, short in _CONSTANT_TERMS.items():
        k[i] = d.terms["aero/coefficient/" + short].value
    names = ("CD0", "CDmach", "CDbeta", "CLalpha", "dCLflap", "Clb", "Clda", "Cma", "CmDe", "CmT", "Cnb")
    tables = [tab(n) for n in names]
    k[K_CMDE_ALPHA_IS_CLALPHA] = float(np.array_equal(tables[T_CMDE][0], tables[T_CLALPHA][0]))
    k[K_CNB_ALPHA_IS_CMA] = float(np.array_equal(tables[T_CNB][0], tables[T_CMA][0]))
    return pack_tables(tables, k)


# --- FGTable's interpolation: linear, held at the end values, in FGTable's order of operations ---------------
# The packed blob is read by index, with no slices or reshapes: each view numba builds costs a few nanoseconds,
# and a step of the batch makes about a hundred lookups per aircraft.


@numba.njit(cache=True, inline="always")
def _bracket(x, blob, o, n):
    """(k, f): x lies between the breakpoints ``blob[o + k − 1]`` and ``blob[o + k]`` (of the n at ``blob[o:]``)
    at the fraction f ∈ [0, 1] (held at the ends)."""
    k = 1
    while k < n - 1 and x > blob[o + k]:
        k += 1
    x0 = blob[o + k - 1]
    f = (x - x0) / (blob[o + k] - x0)
    return k, min(max(f, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def _plane(blob, d, stride, r, rf, c, cf, nc):
    """Bilinear interpolation in the (row, column) plane of a C-order table at ``blob[d:]`` whose entry (i, j) is
    ``blob[d + (i·nc + j)·stride]`` (a two-variable table: stride 1; one plane of a three-variable one: its
    number of planes)."""
    a0 = blob[d + ((r - 1) * nc + c - 1) * stride]
    b0 = blob[d + (r * nc + c - 1) * stride]
    a1 = blob[d + ((r - 1) * nc + c) * stride]
    b1 = blob[d + (r * nc + c) * stride]
    col1 = rf * (b0 - a0) + a0
    col2 = rf * (b1 - a1) + a1
    return col1 + cf * (col2 - col1)


@numba.njit(cache=True, inline="always")
def search(t, i, axis, x):
    """(k, f) of ``x`` on axis ``axis`` (0: rows, 1: columns, 2: planes) of table ``i`` of the packed tables ``t``
    (:func:`_bracket`): what :func:`interpolate2` and :func:`interpolate3` take, so that tables on the same
    breakpoints can share one search."""
    o = t.index[i, 0]
    for a in range(axis):
        o += t.index[i, 1 + a]
    return _bracket(x, t.blob, o, t.index[i, 1 + axis])


@numba.njit(cache=True, inline="always")
def interpolate2(t, i, r, rf, c, cf):
    """Table ``i`` of ``t`` (two variables) at the row and column that :func:`search` found."""
    o, nr, nc = t.index[i, 0], t.index[i, 1], t.index[i, 2]
    return _plane(t.blob, o + nr + nc, 1, r, rf, c, cf, nc)


@numba.njit(cache=True, inline="always")
def interpolate3(t, i, r, rf, c, cf, p, pf):
    """Table ``i`` of ``t`` (three variables): its two planes around the plane that :func:`search` found, each
    bilinearly, then linearly between them."""
    o, nr, nc, npl = t.index[i, 0], t.index[i, 1], t.index[i, 2], t.index[i, 3]
    d = o + nr + nc + npl
    lo = _plane(t.blob, d + p - 1, npl, r, rf, c, cf, nc)
    if pf == 0.0:  # on a breakpoint (the flaps up): one plane
        return lo
    hi = _plane(t.blob, d + p, npl, r, rf, c, cf, nc)
    return pf * (hi - lo) + lo


@numba.njit(cache=True, inline="always")
def interpolate1(t, i, k, f):
    """Table ``i`` of ``t`` (one variable) at the breakpoint interval that :func:`search` found."""
    o, n = t.index[i, 0], t.index[i, 1]
    return f * (t.blob[o + n + k] - t.blob[o + n + k - 1]) + t.blob[o + n + k - 1]


@numba.njit(cache=True, inline="always")
def lookup1(t, i, x):
    """Table ``i`` of the packed tables ``t`` (one variable) at ``x``."""
    k, f = search(t, i, 0, x)
    return interpolate1(t, i, k, f)


@numba.njit(cache=True, inline="always")
def lookup2(t, i, row, col):
    """Table ``i`` of the packed tables ``t`` (two variables, ``data[row, col]``) at (``row``, ``col``)."""
    r, rf = search(t, i, 0, row)
    c, cf = search(t, i, 1, col)
    return interpolate2(t, i, r, rf, c, cf)


@numba.njit(cache=True, inline="always")
def lookup3(t, i, row, col, plane):
    """Table ``i`` of the packed tables ``t`` (three variables, ``data[row, col, plane]``) at
    (``row``, ``col``, ``plane``)."""
    r, rf = search(t, i, 0, row)
    c, cf = search(t, i, 1, col)
    p, pf = search(t, i, 2, plane)
    return interpolate3(t, i, r, rf, c, cf, p, pf)


@numba.njit(cache=True)
def aero_forces_moments_jit(u, v, w, p, q, r, alphadot, rho, sound_speed, de, da, dr, flap_deg, ct, t):
    """Body-axis aerodynamic force [N] and moment about the CG [N·m] (module docstring).

    ``u, v, w`` [m/s] the air-relative velocity in body axes, ``p, q, r`` [rad/s] the body rates
    (air-relative), ``alphadot`` [rad/s], ``rho`` [kg/m³], ``sound_speed`` [m/s], the surfaces
    ``de, da, dr`` [rad], ``flap_deg`` [deg], ``ct`` the propellers' summed thrust coefficient, ``t``
    :func:`aero_tables`.  Returns ``(X, Y, Z, L, M, N)``.
    """
    fx, fy, fz, mx, my, mz, my_per_alphadot = aero_without_alphadot_jit(u, v, w, p, q, r, rho, sound_speed, de, da,
                                                                        dr, flap_deg, ct, t)  # fmt: skip
    return fx, fy, fz, mx, my + my_per_alphadot * alphadot, mz


@numba.njit(cache=True, inline="always")
def airspeeds(u, v, w):
    """(√(u² + w²), |V|) of the air-relative velocity in body axes: the first for α's sines and β, the second
    the true airspeed."""
    return math.sqrt(u * u + w * w), math.sqrt(u * u + v * v + w * w)


@numba.njit(**PURE)
def aero_without_alphadot_jit(u, v, w, p, q, r, rho, sound_speed, de, da, dr, flap_deg, ct, t):
    """:func:`aero_forces_moments_jit` at α̇ = 0, and the pitching moment per unit α̇ [N·m·s/rad] (the one term
    with α̇ is linear in it: the equations of motion add it once they know α̇, with no second evaluation)."""
    k = t.k
    vuw, vt = airspeeds(u, v, w)
    alpha = math.atan2(w, u)
    beta = math.atan2(v, vuw)
    mach = vt / sound_speed
    # α's place on the tables' α axes: one search for each distinct axis
    a1, af1 = search(t, T_CLALPHA, 0, alpha)
    a2, af2 = (a1, af1) if k[K_CMDE_ALPHA_IS_CLALPHA] != 0.0 else search(t, T_CMDE, 0, alpha)
    a3, af3 = search(t, T_CMA, 0, alpha)
    a4, af4 = (a3, af3) if k[K_CNB_ALPHA_IS_CMA] != 0.0 else search(t, T_CNB, 0, alpha)
    e, ef = search(t, T_CMDE, 1, de)
    fl, ff = search(t, T_CMDE, 2, flap_deg)
    cmde = interpolate3(t, T_CMDE, a2, af2, e, ef, fl, ff)
    fl, ff = search(t, T_CNB, 1, flap_deg)
    return aero_from_values_jit(
        k, 0, 1, u, v, w, p, q, r, vuw, vt, beta, rho, de, da, dr, flap_deg, ct,
        interpolate1(t, T_CLALPHA, a1, af1), lookup1(t, T_DCLFLAP, flap_deg), lookup1(t, T_CD0, alpha),
        lookup1(t, T_CDMACH, mach), lookup1(t, T_CDBETA, abs(beta)), lookup2(t, T_CLB, beta, alpha),
        lookup1(t, T_CLDA, mach), interpolate1(t, T_CMA, a3, af3), cmde, lookup2(t, T_CMT, alpha, flap_deg),
        interpolate2(t, T_CNB, a4, af4, fl, ff))  # fmt: skip


@numba.njit(cache=True, inline="always")
def aero_from_values_jit(k, o, stride, u, v, w, p, q, r, vuw, vt, beta, rho, de, da, dr, flap_deg, ct, cl_alpha,
                         dcl_flap, cd0, cd_mach, cd_beta, cl_beta, cl_da, cm_alpha, cm_de, cm_t, cn_beta):  # fmt: skip
    """:func:`aero_without_alphadot_jit` from its tables' values (``cl_alpha`` … ``cn_beta``: CLalpha(α), dCLflap(flap),
    CD0(α), CDmach(M), CDbeta(|β|), Clb(β, α), Clda(M), Cma(α), CmDe(α, δe, flap), CmT(α, flap), Cnb(α, flap)) and
    ``vuw, vt`` of :func:`airspeeds`: the arithmetic, one definition for an aircraft and for a block of them
    (:mod:`otter_gym.sixdof.lanes`).  The constant of index K is ``k[o + K·stride]`` (an aircraft's own row:
    ``o`` 0, ``stride`` 1; a block's lane-major rows: the lane and the rows' pitch)."""
    bh = k[o + K_B * stride] / (2.0 * vt)
    ch = k[o + K_C * stride] / (2.0 * vt)
    qbar = 0.5 * rho * vt * vt
    flap_norm = flap_deg / k[o + K_FLAP_MAX * stride]
    cl = (k[o + K_CLALPHA * stride] * cl_alpha + k[o + K_DCLFLAP * stride] * dcl_flap + k[o + K_CLDE * stride] * de
          + k[o + K_CLQ * stride] * q * ch)  # fmt: skip
    cd = (k[o + K_CD0 * stride] * cd0 + k[o + K_CDI * stride] * cl * cl + k[o + K_CDMACH * stride] * cd_mach
          + k[o + K_CDFLAP * stride] * flap_norm + k[o + K_CDBETA * stride] * cd_beta
          + k[o + K_CDDE * stride] * abs(de))  # fmt: skip
    cy = (k[o + K_CYB * stride] * beta + k[o + K_CYDR * stride] * dr + k[o + K_CYP * stride] * bh * p
          + k[o + K_CYR * stride] * bh * r)  # fmt: skip
    c_roll = (k[o + K_CLB * stride] * cl_beta + k[o + K_CLP * stride] * bh * p + k[o + K_CLR * stride] * bh * r
              + k[o + K_CLDA * stride] * cl_da * da + k[o + K_CLDR * stride] * dr)  # fmt: skip
    c_pitch = (k[o + K_CMA * stride] * cm_alpha + k[o + K_CMDE * stride] * cm_de + k[o + K_CMT * stride] * cm_t * ct
               + k[o + K_CMQ * stride] * ch * q)  # fmt: skip
    c_yaw = (k[o + K_CNB * stride] * cn_beta * beta + k[o + K_CNR * stride] * bh * r + k[o + K_CNP * stride] * bh * p
             + k[o + K_CNDR * stride] * dr + k[o + K_CNDA * stride] * da)  # fmt: skip
    qs = qbar * k[o + K_S * stride]
    drag, side, lift = qs * cd, qs * cy, qs * cl
    # wind to body (FGAuxiliary's Tw2b) of (−D, Y, −L); the angles' sines and cosines from the velocity itself
    sa, ca = (w / vuw, u / vuw) if vuw > 0.0 else (0.0, 1.0)
    sb, cb = v / vt, vuw / vt
    fx = -ca * cb * drag - ca * sb * side + sa * lift
    fy = -sb * drag + cb * side
    fz = -sa * cb * drag - sa * sb * side - ca * lift
    rx, ry, rz = k[o + K_RX * stride], k[o + K_RY * stride], k[o + K_RZ * stride]
    mx = qs * k[o + K_B * stride] * c_roll + ry * fz - rz * fy
    my = qs * k[o + K_C * stride] * c_pitch + rz * fx - rx * fz
    mz = qs * k[o + K_B * stride] * c_yaw + rx * fy - ry * fx
    return fx, fy, fz, mx, my, mz, qs * k[o + K_C * stride] * k[o + K_CMADOT * stride] * ch


def aero_forces_moments(d: DHC6Definition, *, u: float, v: float, w: float, p: float = 0.0, q: float = 0.0,
                        r: float = 0.0, alphadot: float = 0.0, rho: float, sound_speed: float, de: float = 0.0,
                        da: float = 0.0, dr: float = 0.0, flap_deg: float = 0.0,
                        ct: float = 0.0) -> np.ndarray:  # fmt: skip
    """:func:`aero_forces_moments_jit` for one state, by keyword (SI units, radians).

    Returns:
        ``[X, Y, Z, L, M, N]``: force [N] and moment about the CG [N·m], body axes.

    Example:
        >>> from otter_gym.sixdof import load_dhc6
        >>> from otter_gym.sixdof.aerodynamics import aero_forces_moments
        >>> f = aero_forces_moments(load_dhc6(), u=60.0, v=0.0, w=3.0, rho=1.225, sound_speed=340.3)
        >>> bool(f[2] < 0)  # lift: upwards is −z
        True
    """
    values = np.array([u, v, w, p, q, r, alphadot, rho, sound_speed, de, da, dr, flap_deg, ct], dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"aero_forces_moments: every input must be finite, got {values.tolist()}")
    if not (u * u + v * v + w * w > 0.0 and rho > 0.0 and sound_speed > 0.0):
        raise ValueError("aero_forces_moments: the airspeed, rho and sound_speed must be > 0, got "
                         f"|V| = {math.sqrt(u * u + v * v + w * w)}, rho = {rho}, sound_speed = {sound_speed}")
    return np.array(aero_forces_moments_jit(*values, _tables_of(d)))


_tables_of = per_definition(aero_tables)
