"""One RK4 step, and one frame of the engines, of a block of whole aircraft at once, aircraft innermost: the batch
kernel's integration and propulsion.

The arithmetic is the one of :func:`otter_gym.sixdof.rigid_body.rk4_into_jit` (the same helpers:
:func:`~otter_gym.sixdof.aerodynamics.aero_from_values_jit`, :func:`~otter_gym.sixdof.rigid_body.body_derivatives_jit`,
the tables' interpolations), and every aircraft's result is bit for bit the one that function gives it
(``tests/test_sixdof_lanes.py``).  What differs is the order of the work: each pass goes over the
:data:`LANES` aircraft of a block (its *lanes*) before the next begins, so that LLVM vectorises the passes
that are arithmetic only (8 aircraft per AVX-512 instruction, 4 with AVX2).  Per RK4 stage:

1. the airspeeds and the Mach number (vectorised);
2. α and β (libm's ``atan2``, aircraft by aircraft: a libm call cannot be vectorised, and an own ``atan2``
   would change the trajectories' last bits);
3. each table's search on its axis, as a count of the breakpoints below the value (vectorised; for the
   ascending axes of JSBSim's tables the count is the linear search's bracket, so the same index and
   fraction);
4. the tables' values at those places (aircraft by aircraft: indexed loads);
5. forces, moments and the state's derivatives (vectorised), then the RK4 sums.

The engines (:func:`propulsion_lanes_jit`) take the same passes over the lanes, with
:func:`otter_gym.sixdof.propulsion.propulsion_step_jit`'s helpers (the engine's throttle and N1, the governor,
the propeller's inputs and forces, the shaft), and the same results bit for bit.  Their constants reach the passes
as a tuple: loads of an array's entries, which LLVM must repeat after every store to the scratch, kept the
passes scalar.

Why the flat scratch: every row a block works on (state, stage, sums, searches, constants; :data:`N_ROWS`
of them) is a slice of one 1-D array at a fixed pitch, so LLVM sees that a pass's stores cannot overlap
its loads (rows of separate arrays, or of a 2-D array whose pitch is only known at run time, kept the
derivative pass scalar).
"""

from __future__ import annotations

import math

import numba

from ..jit_utils import PURE
from ..units import PSF
from .aerodynamics import (
    K_CMDE_ALPHA_IS_CLALPHA,
    K_CNB_ALPHA_IS_CMA,
    N_K,
    T_CD0,
    T_CDBETA,
    T_CDMACH,
    T_CLALPHA,
    T_CLB,
    T_CLDA,
    T_CMA,
    T_CMDE,
    T_CMT,
    T_CNB,
    T_DCLFLAP,
    aero_from_values_jit,
    airspeeds,
    interpolate1,
    interpolate2,
    interpolate3,
)
from .propulsion import (
    E_FAILED,
    E_IELU,
    E_N1,
    E_PITCH,
    E_RPM,
    E_THROTTLE,
    E_TORQUE,
    N_ENGINE_STATE,
    P_CT_CP_SHARED,
    P_GEAR,
    P_POSITIONS,
    T_CP,
    T_CPM,
    T_CT,
    T_CTM,
    T_RN,
    T_VC,
    engine_control_jit,
    equivalent_airspeed_kts,
    governor_jit,
    propeller_from_values_jit,
    propeller_inputs_jit,
    seek_factors_jit,
    shaft_jit,
    shaft_power_from_jit,
)
from .rigid_body import N_BODY, N_STATE, X_P, X_Q, X_Q0, X_Q1, X_Q2, X_Q3, X_R, X_U, X_V, X_W, body_derivatives_jit

__all__ = ["LANES", "N_ROWS", "PITCH", "R_AIN", "R_ALIVE", "R_ENGINE", "R_HELD", "R_K", "R_K_CLEAN", "R_PRESSURE",
           "R_RHO", "R_SOUND", "R_THROTTLE", "R_X", "R_Y", "at", "propulsion_lanes_jit", "rk4_lanes_jit"]  # fmt: skip

LANES = 64
"""Aircraft per block (a thread's unit of work in the batch kernel)."""
PITCH = LANES + 8
"""Doubles from one row to the next (padded: rows 4 KB apart would share L1 cache sets)."""

# the rows (each PITCH doubles, lane l at offset l): inputs the caller writes, then the work
R_X = 0  # N_STATE rows: the state at the step's start (the caller's)
R_AIN = R_X + N_STATE  # 4: elevator, aileron, rudder [rad], flap [deg] (the caller's)
R_HELD = R_AIN + 4  # 7: the propulsive force, moment and C_T held over the step (the caller's)
R_RHO = R_HELD + 7  # the air's density (the caller's)
R_SOUND = R_RHO + 1  # its speed of sound (the caller's)
R_K = R_SOUND + 1  # N_K: the aerodynamic constants, lane-major (the caller's)
R_ALIVE = R_K + N_K  # the caller's own flag per lane (not read here)
R_Y = R_ALIVE + 1  # N_STATE: the result
R_Z = R_Y + N_STATE  # N_STATE: a stage's state
R_KD = R_Z + N_STATE  # N_STATE: a stage's derivatives
R_ACC = R_KD + N_STATE  # N_STATE: k1 + 2 k2 + 2 k3, as it accumulates
R_VUW, R_VT, R_MACH, R_ALPHA, R_BETA, R_ABS_BETA = range(R_ACC + N_STATE, R_ACC + N_STATE + 6)
# the searches: one (index, fraction) pair of rows per (table, axis, input)
# (the aerodynamics' 16, then the engines' 10)
(S_CLALPHA, S_CMA, S_CD0, S_CMT_ALPHA, S_CLB_ALPHA, S_CMDE_ALPHA, S_CNB_ALPHA, S_CLB_BETA, S_CDBETA, S_CDMACH,
 S_CLDA, S_CMDE_DE, S_CMDE_FLAP, S_CMT_FLAP, S_CNB_FLAP, S_DCLFLAP,
 S_VC_PRESSURE, S_VC_SPEED, S_RN_RPM, S_RN_N1, S_CT_J, S_CT_PITCH, S_CP_J, S_CP_PITCH, S_CTM, S_CPM) = range(
    26)  # fmt: skip
N_SEARCHES = 26
R_INDEX = R_ABS_BETA + 1  # N_SEARCHES: the brackets' indices (as floats)
R_FRACTION = R_INDEX + N_SEARCHES  # N_SEARCHES: their fractions
# the tables' values
(V_CLALPHA, V_DCLFLAP, V_CD0, V_CDMACH, V_CDBETA, V_CLB, V_CLDA, V_CMA, V_CMDE, V_CMT, V_CNB) = range(11)
R_VALUE = R_FRACTION + N_SEARCHES  # 11
# the engines' frame (propulsion_lanes_jit): inputs the caller writes, then the work
R_PRESSURE = R_VALUE + 11  # the air's static pressure [Pa] (the caller's)
R_THROTTLE = R_PRESSURE + 1  # 2: each engine's throttle (the caller's)
R_ENGINE = R_THROTTLE + 2  # 2 · N_ENGINE_STATE: each engine's state (the caller's, updated in place)
(R_VE_KTS, R_P_PSF, R_VC, R_RPM_GEAR, R_TIP_MACH, R_JADV, R_RN, R_CT, R_CP, R_CTM, R_CPM) = range(
    R_ENGINE + 2 * N_ENGINE_STATE, R_ENGINE + 2 * N_ENGINE_STATE + 11)  # fmt: skip
R_K_CLEAN = R_CPM + 1  # the caller's own: 1 where the rows R_K hold the definition's constants (not read here)
N_ROWS = R_K_CLEAN + 1
"""Rows of a block's scratch: ``N_ROWS · PITCH`` doubles."""


@numba.njit(cache=True, inline="always")
def at(row, lane):
    """The index in a block's scratch of lane ``lane`` of row ``row``."""
    return row * PITCH + lane


@numba.njit(**PURE)
def _search_lanes(s, m, x_row, t, table, axis, slot):
    """The bracket of each lane's ``s[x_row]`` on axis ``axis`` of table ``table`` into search ``slot``
    (:func:`otter_gym.sixdof.aerodynamics.search`'s index and fraction)."""
    blob = t.blob
    o = t.index[table, 0]
    for a in range(axis):
        o += t.index[table, 1 + a]
    n = t.index[table, 1 + axis]
    ki, kf, xr = R_INDEX + slot, R_FRACTION + slot, x_row
    for lane in range(m):
        s[at(ki, lane)] = 1.0
    for j in range(1, n - 1):  # the breakpoints below x (the last one never counts: the bracket is held there)
        b = blob[o + j]
        for lane in range(m):
            s[at(ki, lane)] += 1.0 if s[at(xr, lane)] > b else 0.0
    for lane in range(m):
        k = int(s[at(ki, lane)])
        x0 = blob[o + k - 1]
        f = (s[at(xr, lane)] - x0) / (blob[o + k] - x0)
        s[at(kf, lane)] = min(max(f, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def _bracket_of(s, slot, lane):
    return int(s[at(R_INDEX + slot, lane)]), s[at(R_FRACTION + slot, lane)]


@numba.njit(**PURE)
def _step_searches(s, m, t):
    """The searches on the step's inputs (elevator, flap), the same for the four stages."""
    _search_lanes(s, m, R_AIN, t, T_CMDE, 1, S_CMDE_DE)
    _search_lanes(s, m, R_AIN + 3, t, T_CMDE, 2, S_CMDE_FLAP)
    _search_lanes(s, m, R_AIN + 3, t, T_CMT, 1, S_CMT_FLAP)
    _search_lanes(s, m, R_AIN + 3, t, T_CNB, 1, S_CNB_FLAP)
    _search_lanes(s, m, R_AIN + 3, t, T_DCLFLAP, 0, S_DCLFLAP)


@numba.njit(**PURE)
def _air_data(s, m):
    """Airspeeds, Mach number, α, β and |β| of each lane's stage state (the rows ``R_Z``)."""
    z_row = R_Z
    for lane in range(m):
        vuw, vt = airspeeds(s[at(z_row + X_U, lane)], s[at(z_row + X_V, lane)], s[at(z_row + X_W, lane)])
        s[at(R_VUW, lane)] = vuw
        s[at(R_VT, lane)] = vt
        s[at(R_MACH, lane)] = vt / s[at(R_SOUND, lane)]
    for lane in range(m):  # (libm: aircraft by aircraft)
        alpha = math.atan2(s[at(z_row + X_W, lane)], s[at(z_row + X_U, lane)])
        beta = math.atan2(s[at(z_row + X_V, lane)], s[at(R_VUW, lane)])
        s[at(R_ALPHA, lane)] = alpha
        s[at(R_BETA, lane)] = beta
        s[at(R_ABS_BETA, lane)] = abs(beta)


@numba.njit(**PURE)
def _stage_searches(s, m, t, shared_cmde_alpha, shared_cnb_alpha):
    _search_lanes(s, m, R_ALPHA, t, T_CLALPHA, 0, S_CLALPHA)
    _search_lanes(s, m, R_ALPHA, t, T_CMA, 0, S_CMA)
    _search_lanes(s, m, R_ALPHA, t, T_CD0, 0, S_CD0)
    _search_lanes(s, m, R_ALPHA, t, T_CMT, 0, S_CMT_ALPHA)
    _search_lanes(s, m, R_ALPHA, t, T_CLB, 1, S_CLB_ALPHA)
    if not shared_cmde_alpha:
        _search_lanes(s, m, R_ALPHA, t, T_CMDE, 0, S_CMDE_ALPHA)
    if not shared_cnb_alpha:
        _search_lanes(s, m, R_ALPHA, t, T_CNB, 0, S_CNB_ALPHA)
    _search_lanes(s, m, R_BETA, t, T_CLB, 0, S_CLB_BETA)
    _search_lanes(s, m, R_ABS_BETA, t, T_CDBETA, 0, S_CDBETA)
    _search_lanes(s, m, R_MACH, t, T_CDMACH, 0, S_CDMACH)
    _search_lanes(s, m, R_MACH, t, T_CLDA, 0, S_CLDA)


@numba.njit(cache=True, inline="always")
def _value1(s, lane, t, slot, table, value):
    """Row ``value`` of lane ``lane``: the one-variable table ``table`` at the search ``slot``."""
    k, f = _bracket_of(s, slot, lane)
    s[at(R_VALUE + value, lane)] = interpolate1(t, table, k, f)


@numba.njit(**PURE)
def _table_values(s, m, t, shared_cmde_alpha, shared_cnb_alpha):
    """Each table at each lane's searches (:func:`otter_gym.sixdof.aerodynamics.aero_without_alphadot_jit`'s)."""
    for lane in range(m):
        a1, af1 = _bracket_of(s, S_CLALPHA, lane)
        a3, af3 = _bracket_of(s, S_CMA, lane)
        a2, af2 = (a1, af1) if shared_cmde_alpha else _bracket_of(s, S_CMDE_ALPHA, lane)
        a4, af4 = (a3, af3) if shared_cnb_alpha else _bracket_of(s, S_CNB_ALPHA, lane)
        e, ef = _bracket_of(s, S_CMDE_DE, lane)
        fl, ff = _bracket_of(s, S_CMDE_FLAP, lane)
        s[at(R_VALUE + V_CMDE, lane)] = interpolate3(t, T_CMDE, a2, af2, e, ef, fl, ff)
        fl, ff = _bracket_of(s, S_CNB_FLAP, lane)
        s[at(R_VALUE + V_CNB, lane)] = interpolate2(t, T_CNB, a4, af4, fl, ff)
        s[at(R_VALUE + V_CLALPHA, lane)] = interpolate1(t, T_CLALPHA, a1, af1)
        s[at(R_VALUE + V_CMA, lane)] = interpolate1(t, T_CMA, a3, af3)
        _value1(s, lane, t, S_DCLFLAP, T_DCLFLAP, V_DCLFLAP)
        _value1(s, lane, t, S_CD0, T_CD0, V_CD0)
        _value1(s, lane, t, S_CDMACH, T_CDMACH, V_CDMACH)
        _value1(s, lane, t, S_CDBETA, T_CDBETA, V_CDBETA)
        _value1(s, lane, t, S_CLDA, T_CLDA, V_CLDA)
        r, rf = _bracket_of(s, S_CLB_BETA, lane)
        c, cf = _bracket_of(s, S_CLB_ALPHA, lane)
        s[at(R_VALUE + V_CLB, lane)] = interpolate2(t, T_CLB, r, rf, c, cf)
        r, rf = _bracket_of(s, S_CMT_ALPHA, lane)
        c, cf = _bracket_of(s, S_CMT_FLAP, lane)
        s[at(R_VALUE + V_CMT, lane)] = interpolate2(t, T_CMT, r, rf, c, cf)


@numba.njit(**PURE)
def _derivatives(s, m, body):
    """Each lane's state derivatives at its stage state (the rows ``R_Z``) into the rows ``R_KD`` (arithmetic only:
    vectorised).  ``body`` is :class:`otter_gym.sixdof.rigid_body.RigidBody`'s ``body`` as a tuple (no loads LLVM
    must keep in the loop)."""
    z_row = R_Z
    for lane in range(m):
        u, v, w = s[at(z_row + X_U, lane)], s[at(z_row + X_V, lane)], s[at(z_row + X_W, lane)]
        p, q, r = s[at(z_row + X_P, lane)], s[at(z_row + X_Q, lane)], s[at(z_row + X_R, lane)]
        fx, fy, fz, mx, my, mz, my_per_alphadot = aero_from_values_jit(
            s, at(R_K, lane), PITCH, u, v, w, p, q, r, s[at(R_VUW, lane)], s[at(R_VT, lane)],
            s[at(R_BETA, lane)], s[at(R_RHO, lane)], s[at(R_AIN, lane)], s[at(R_AIN + 1, lane)],
            s[at(R_AIN + 2, lane)], s[at(R_AIN + 3, lane)], s[at(R_HELD + 6, lane)],
            s[at(R_VALUE + V_CLALPHA, lane)], s[at(R_VALUE + V_DCLFLAP, lane)], s[at(R_VALUE + V_CD0, lane)],
            s[at(R_VALUE + V_CDMACH, lane)], s[at(R_VALUE + V_CDBETA, lane)], s[at(R_VALUE + V_CLB, lane)],
            s[at(R_VALUE + V_CLDA, lane)], s[at(R_VALUE + V_CMA, lane)], s[at(R_VALUE + V_CMDE, lane)],
            s[at(R_VALUE + V_CMT, lane)], s[at(R_VALUE + V_CNB, lane)])  # fmt: skip
        d = body_derivatives_jit(u, v, w, s[at(z_row + X_Q0, lane)], s[at(z_row + X_Q1, lane)],
                                 s[at(z_row + X_Q2, lane)], s[at(z_row + X_Q3, lane)], p, q, r, fx, fy, fz, mx, my,
                                 mz, my_per_alphadot, s[at(R_HELD, lane)], s[at(R_HELD + 1, lane)],
                                 s[at(R_HELD + 2, lane)], s[at(R_HELD + 3, lane)], s[at(R_HELD + 4, lane)],
                                 s[at(R_HELD + 5, lane)], body)  # fmt: skip
        # (written out: a loop over a tuple's entries would be the innermost loop, not the lanes')
        s[at(R_KD, lane)], s[at(R_KD + 1, lane)], s[at(R_KD + 2, lane)] = d[0], d[1], d[2]
        s[at(R_KD + 3, lane)], s[at(R_KD + 4, lane)], s[at(R_KD + 5, lane)] = d[3], d[4], d[5]
        s[at(R_KD + 6, lane)], s[at(R_KD + 7, lane)], s[at(R_KD + 8, lane)] = d[6], d[7], d[8]
        s[at(R_KD + 9, lane)], s[at(R_KD + 10, lane)], s[at(R_KD + 11, lane)] = d[9], d[10], d[11]
        s[at(R_KD + 12, lane)] = d[12]


@numba.njit(**PURE)
def rk4_lanes_jit(s, m, body, t, h):
    """One RK4 step of length ``h`` of the first ``m`` lanes of the block scratch ``s`` (``N_ROWS · PITCH``
    doubles): from the rows ``R_X`` into the rows ``R_Y``, the quaternion renormalised, with the inputs, air and
    constants of the rows ``R_AIN`` … ``R_K`` held (:func:`otter_gym.sixdof.rigid_body.rk4_into_jit`, bit for
    bit).  ``body`` is the rigid body's constants (array), ``t`` the packed tables (of their ``k`` only the flags of
    shared α axes are read: each lane's constants are its rows ``R_K``)."""
    b = (body[0], body[1], body[2], body[3], body[4], body[5], body[6], body[7], body[8], body[9], body[10], body[11],
         body[12], body[13], body[14], body[15], body[16], body[17], body[18], body[19])  # fmt: skip
    shared_cmde_alpha = t.k[K_CMDE_ALPHA_IS_CLALPHA] != 0.0
    shared_cnb_alpha = t.k[K_CNB_ALPHA_IS_CMA] != 0.0
    _step_searches(s, m, t)
    half = 0.5 * h
    # every pass reads its stage's state from the rows R_Z, a constant: with a row chosen at run time LLVM could
    # not tell a pass's stores from its loads, and left the pass scalar
    for c in range(N_STATE):
        for lane in range(m):
            s[at(R_Z + c, lane)] = s[at(R_X + c, lane)]
    for stage in range(4):
        _air_data(s, m)
        _stage_searches(s, m, t, shared_cmde_alpha, shared_cnb_alpha)
        _table_values(s, m, t, shared_cmde_alpha, shared_cnb_alpha)
        _derivatives(s, m, b)
        _combine(s, m, stage, h, half)
    for lane in range(m):
        n = math.sqrt(s[at(R_Y + X_Q0, lane)] ** 2 + s[at(R_Y + X_Q1, lane)] ** 2
                      + s[at(R_Y + X_Q2, lane)] ** 2 + s[at(R_Y + X_Q3, lane)] ** 2)  # fmt: skip
        for c in range(X_Q0, X_Q3 + 1):
            s[at(R_Y + c, lane)] /= n


@numba.njit(**PURE)
def _combine(s, m, stage, h, half):
    """RK4's sums after stage ``stage``: the next stage's state and k1 + 2 k2 + 2 k3 (+ k4: the result), in the
    order of :func:`otter_gym.sixdof.rigid_body.rk4_into_jit`."""
    for c in range(N_STATE):
        x, kd, acc, z, y = R_X + c, R_KD + c, R_ACC + c, R_Z + c, R_Y + c
        if stage == 0:
            for lane in range(m):
                s[at(acc, lane)] = s[at(kd, lane)]
                s[at(z, lane)] = s[at(x, lane)] + half * s[at(kd, lane)]
        elif stage == 1:
            for lane in range(m):
                s[at(acc, lane)] = s[at(acc, lane)] + 2.0 * s[at(kd, lane)]
                s[at(z, lane)] = s[at(x, lane)] + half * s[at(kd, lane)]
        elif stage == 2:
            for lane in range(m):
                s[at(acc, lane)] = s[at(acc, lane)] + 2.0 * s[at(kd, lane)]
                s[at(z, lane)] = s[at(x, lane)] + h * s[at(kd, lane)]
        else:
            for lane in range(m):
                s[at(y, lane)] = s[at(x, lane)] + (h / 6.0) * (s[at(acc, lane)] + s[at(kd, lane)])


@numba.njit(**PURE)
def propulsion_lanes_jit(s, m, t, advance, dt):
    """One frame of both engines of the first ``m`` lanes of the block scratch ``s``
    (:func:`otter_gym.sixdof.propulsion.propulsion_step_jit`, bit for bit): each lane's engines (the rows
    ``R_ENGINE``, updated in place) at its throttles (``R_THROTTLE``), air (``R_RHO``, ``R_SOUND``, ``R_PRESSURE``)
    and body velocity and rates (``R_X``), its propulsive force, moment and summed C_T into the rows ``R_HELD``.
    ``t`` is the propulsion's packed tables.  The same passes as :func:`rk4_lanes_jit`'s: arithmetic vectorised,
    the searches counted, the tables' values aircraft by aircraft."""
    k = t.k
    # the constants as a tuple: values, not loads that LLVM must repeat after every store (which kept the passes
    # scalar); the same values as the scalar path's k
    kc = (k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12], k[13], k[14], k[15], k[16],
          k[17])  # fmt: skip
    shared = k[P_CT_CP_SHARED] != 0.0
    up, down = seek_factors_jit(dt, kc)
    for lane in range(m):
        u, v, w = s[at(R_X + X_U, lane)], s[at(R_X + X_V, lane)], s[at(R_X + X_W, lane)]
        s[at(R_VE_KTS, lane)] = equivalent_airspeed_kts(math.sqrt(u * u + v * v + w * w), s[at(R_RHO, lane)], kc)
        s[at(R_P_PSF, lane)] = s[at(R_PRESSURE, lane)] / PSF
    for c in range(7):
        for lane in range(m):
            s[at(R_HELD + c, lane)] = 0.0
    _search_lanes(s, m, R_P_PSF, t, T_VC, 0, S_VC_PRESSURE)
    _search_lanes(s, m, R_VE_KTS, t, T_VC, 1, S_VC_SPEED)
    for lane in range(m):
        r, rf = _bracket_of(s, S_VC_PRESSURE, lane)
        c, cf = _bracket_of(s, S_VC_SPEED, lane)
        s[at(R_VC, lane)] = interpolate2(t, T_VC, r, rf, c, cf)
    # each engine's rows are constants of its passes (rows chosen at run time kept LLVM from vectorising them)
    _engine_lanes(s, m, t, kc, advance, dt, up, down, shared, 0, R_ENGINE)
    _engine_lanes(s, m, t, kc, advance, dt, up, down, shared, 1, R_ENGINE + N_ENGINE_STATE)


@numba.njit(cache=True, inline="always")
def _engine_lanes(s, m, t, kc, advance, dt, up, down, shared, e, g):
    """:func:`propulsion_lanes_jit`'s frame of engine ``e``, its state in the rows from ``g`` (``kc`` the
    propulsion's constants as a tuple)."""
    y, z = t.k[P_POSITIONS + 3 * e + 1], t.k[P_POSITIONS + 3 * e + 2]
    for lane in range(m):  # the engine's throttle and N1, the governor, the propeller's inputs
        rpm = s[at(g + E_RPM, lane)]
        limited, ielu_active, n1 = engine_control_jit(s[at(R_THROTTLE + e, lane)], s[at(g + E_N1, lane)],
                                                      s[at(g + E_THROTTLE, lane)], s[at(g + E_IELU, lane)],
                                                      s[at(g + E_TORQUE, lane)], up, down, dt, kc)  # fmt: skip
        s[at(g + E_THROTTLE, lane)], s[at(g + E_IELU, lane)], s[at(g + E_N1, lane)] = limited, ielu_active, n1
        s[at(R_RPM_GEAR, lane)] = rpm * kc[P_GEAR]
        s[at(g + E_PITCH, lane)] = governor_jit(s[at(g + E_PITCH, lane)], rpm, advance, dt, kc)
        vel = s[at(R_X + X_U, lane)] + (s[at(R_X + X_Q, lane)] * z - s[at(R_X + X_R, lane)] * y)
        s[at(R_TIP_MACH, lane)], s[at(R_JADV, lane)] = propeller_inputs_jit(rpm, vel, s[at(R_SOUND, lane)], kc)
    _search_lanes(s, m, R_RPM_GEAR, t, T_RN, 0, S_RN_RPM)
    _search_lanes(s, m, g + E_N1, t, T_RN, 1, S_RN_N1)
    _search_lanes(s, m, R_JADV, t, T_CT, 0, S_CT_J)
    _search_lanes(s, m, g + E_PITCH, t, T_CT, 1, S_CT_PITCH)
    if not shared:
        _search_lanes(s, m, R_JADV, t, T_CP, 0, S_CP_J)
        _search_lanes(s, m, g + E_PITCH, t, T_CP, 1, S_CP_PITCH)
    _search_lanes(s, m, R_TIP_MACH, t, T_CTM, 0, S_CTM)
    _search_lanes(s, m, R_TIP_MACH, t, T_CPM, 0, S_CPM)
    for lane in range(m):  # (indexed loads: aircraft by aircraft)
        r, rf = _bracket_of(s, S_RN_RPM, lane)
        c, cf = _bracket_of(s, S_RN_N1, lane)
        s[at(R_RN, lane)] = interpolate2(t, T_RN, r, rf, c, cf)
        r, rf = _bracket_of(s, S_CT_J, lane)
        c, cf = _bracket_of(s, S_CT_PITCH, lane)
        s[at(R_CT, lane)] = interpolate2(t, T_CT, r, rf, c, cf)
        if not shared:
            r, rf = _bracket_of(s, S_CP_J, lane)
            c, cf = _bracket_of(s, S_CP_PITCH, lane)
        s[at(R_CP, lane)] = interpolate2(t, T_CP, r, rf, c, cf)
        kk, f = _bracket_of(s, S_CTM, lane)
        s[at(R_CTM, lane)] = interpolate1(t, T_CTM, kk, f)
        kk, f = _bracket_of(s, S_CPM, lane)
        s[at(R_CPM, lane)] = interpolate1(t, T_CPM, kk, f)
    for lane in range(m):  # power, the blade's forces, the shaft, the sums
        rpm = s[at(g + E_RPM, lane)]
        # a failed engine gives no power; its propeller windmills, the governor at the fine-pitch stop
        failed = s[at(g + E_FAILED, lane)] != 0.0
        power = 0.0 if failed else shaft_power_from_jit(s[at(R_RN, lane)], s[at(R_VC, lane)], kc)
        thrust, ct, required = propeller_from_values_jit(rpm, s[at(R_RHO, lane)], s[at(R_CT, lane)],
                                                         s[at(R_CP, lane)], s[at(R_CTM, lane)],
                                                         s[at(R_CPM, lane)], kc)  # fmt: skip
        torque, rpm_next, h = shaft_jit(rpm, power, required, dt, kc)
        s[at(g + E_TORQUE, lane)], s[at(g + E_RPM, lane)] = torque, rpm_next
        q, r = s[at(R_X + X_Q, lane)], s[at(R_X + X_R, lane)]
        s[at(R_HELD, lane)] += thrust
        s[at(R_HELD + 3, lane)] += torque
        s[at(R_HELD + 4, lane)] += z * thrust + r * h
        s[at(R_HELD + 5, lane)] += -y * thrust - q * h
        s[at(R_HELD + 6, lane)] += ct

if N_BODY != 20:  # pragma: no cover
    raise ImportError(f"otter_gym.sixdof.lanes.rk4_lanes_jit lists 20 constants of the body; N_BODY is {N_BODY}")
if P_POSITIONS != 18:  # pragma: no cover
    raise ImportError("otter_gym.sixdof.lanes.propulsion_lanes_jit lists 18 constants of the propulsion; "
                      f"P_POSITIONS is {P_POSITIONS}")
