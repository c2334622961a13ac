"""Six-degree-of-freedom rigid-body equations of the DHC-6 over a flat, non-rotating Earth.

State (:data:`STATE_NAMES`, SI units): the position in north-east-down axes, the velocity in body
axes, the attitude as the unit quaternion that takes north-east-down axes to body axes, the body
rates.  With ``F`` the aerodynamic (:mod:`otter_gym.sixdof.aerodynamics`) and propulsive forces in
body axes, ``M`` their moments about the CG and ``J`` the inertia tensor::

    v̇_b = F/m + C_bn g_n − ω × v_b
    ω̇   = J⁻¹ (M − ω × J ω)
    q̇   = ½ q ⊗ (0, ω)
    ṗ_n = C_bnᵀ v_b

The air is still (no wind yet), so the air-relative velocity and rates are ``v_b`` and ``ω``.  The
propulsive force, moment and thrust coefficient are inputs, held over the step (one frame of
:func:`otter_gym.sixdof.propulsion.propulsion_step_jit` gives them, as JSBSim holds its own over a frame).
α̇ for the aerodynamics' ``Cmadot`` term is ``(u ẇ − w u̇)/(u² + w²)`` with ``u̇, ẇ`` of the same
evaluation: the forces do not depend on α̇, so this is exact, not a lag.  :func:`rk4_step_jit`
renormalises the quaternion after each step (the guard: no singularity at θ = ±90°, no drift of its
norm).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from ..jit_utils import PURE
from ..units import G0
from .aerodynamics import PackedTables, aero_tables, aero_without_alphadot_jit
from .atmosphere import isa_jit
from .definition import DHC6Definition

__all__ = ["N_STATE", "STATE_NAMES", "RigidBody", "angular_response_jit", "euler_from_quaternion",
           "quaternion_from_euler", "rk4_step_jit", "sixdof_xdot_jit"]  # fmt: skip

STATE_NAMES = ("north_m", "east_m", "down_m", "u_mps", "v_mps", "w_mps", "q0", "q1", "q2", "q3", "p_radps",
               "q_radps", "r_radps")  # fmt: skip
X_N, X_E, X_D, X_U, X_V, X_W, X_Q0, X_Q1, X_Q2, X_Q3, X_P, X_Q, X_R = range(13)
N_STATE = 13

# the surface inputs: elevator, aileron (antisymmetric part), rudder [rad], flap [deg]
U_DE, U_DA, U_DR, U_FLAP = range(4)
# the propulsive inputs: force [N] and moment about the CG [N·m] in body axes, then the summed thrust coefficient
P_FX, P_FY, P_FZ, P_MX, P_MY, P_MZ, P_CT = range(7)

# body constants: mass, gravity, then the inertia tensor and its inverse (row major)
B_MASS, B_G = 0, 1
B_J = 2
B_JINV = 11
N_BODY = 20


class RigidBody:
    """The DHC-6's constants for :func:`sixdof_xdot_jit`: ``body`` (mass, g, J, J⁻¹) and the aerodynamic tables."""

    def __init__(self, d: DHC6Definition, gravity_mps2: float = G0):
        self.definition = d
        self.body = np.zeros(N_BODY)
        self.body[B_MASS] = d.mass_kg
        self.body[B_G] = gravity_mps2
        self.body[B_J:B_J + 9] = d.inertia_kgm2.ravel()
        self.body[B_JINV:B_JINV + 9] = np.linalg.inv(d.inertia_kgm2).ravel()
        self.tables: PackedTables = aero_tables(d)


@numba.njit(cache=True, inline="always")
def _dcm(q0, q1, q2, q3):
    """C_bn: north-east-down axes to body axes."""
    return ((q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2.0 * (q1 * q2 + q0 * q3), 2.0 * (q1 * q3 - q0 * q2)),
            (2.0 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2.0 * (q2 * q3 + q0 * q1)),
            (2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3))  # fmt: skip


@numba.njit(cache=True)
def sixdof_xdot_jit(x, surfaces, propulsion, body, tables, out):
    """Write dx/dt of the state ``x`` into ``out`` (module docstring); returns α̇ [rad/s]."""
    rho, a, _, _ = isa_jit(-x[X_D])
    return sixdof_xdot_in_air_jit(x, surfaces, propulsion, body, tables, rho, a, out)


@numba.njit(**PURE)
def sixdof_xdot_in_air_jit(x, surfaces, propulsion, body, tables, rho, a, out):
    """:func:`sixdof_xdot_jit` with the air's density and speed of sound given (held over a step, as JSBSim
    evaluates its atmosphere once a frame)."""
    u, v, w = x[X_U], x[X_V], x[X_W]
    p, q, r = x[X_P], x[X_Q], x[X_R]
    # the forces do not depend on α̇; the one moment term that does is linear in it (added below)
    fx, fy, fz, mx, my, mz, my_per_alphadot = aero_without_alphadot_jit(
        u, v, w, p, q, r, rho, a, surfaces[U_DE], surfaces[U_DA], surfaces[U_DR], surfaces[U_FLAP], propulsion[P_CT],
        tables)  # fmt: skip
    d = body_derivatives_jit(u, v, w, x[X_Q0], x[X_Q1], x[X_Q2], x[X_Q3], p, q, r, fx, fy, fz, mx, my, mz,
                             my_per_alphadot, propulsion[P_FX], propulsion[P_FY], propulsion[P_FZ], propulsion[P_MX],
                             propulsion[P_MY], propulsion[P_MZ], body)  # fmt: skip
    for k in range(N_STATE):
        out[k] = d[k]
    return d[N_STATE]


@numba.njit(cache=True, inline="always")
def body_derivatives_jit(u, v, w, q0, q1, q2, q3, p, q, r, fx, fy, fz, mx, my, mz, my_per_alphadot, pfx, pfy, pfz, pmx,
                         pmy, pmz, body):  # fmt: skip
    """The state's derivatives (in :data:`STATE_NAMES` order), then α̇, from the aerodynamic force and moment
    (``my_per_alphadot`` the pitching moment per unit α̇) and the propulsive ones ``pfx`` … ``pmz`` (module
    docstring): the arithmetic, one definition for an aircraft and for a block of them."""
    c = _dcm(q0, q1, q2, q3)
    m = body[B_MASS]
    g = body[B_G]
    fx += pfx
    fy += pfy
    fz += pfz
    du = fx / m + g * c[0][2] - (q * w - r * v)
    dv = fy / m + g * c[1][2] - (r * u - p * w)
    dw = fz / m + g * c[2][2] - (p * v - q * u)
    alphadot = (u * dw - w * du) / (u * u + w * w)
    mx += pmx
    my += pmy + my_per_alphadot * alphadot
    mz += pmz
    j = (body[B_J], body[B_J + 1], body[B_J + 2], body[B_J + 3], body[B_J + 4], body[B_J + 5], body[B_J + 6],
         body[B_J + 7], body[B_J + 8])  # fmt: skip
    hx = j[0] * p + j[1] * q + j[2] * r
    hy = j[3] * p + j[4] * q + j[5] * r
    hz = j[6] * p + j[7] * q + j[8] * r
    tx = mx - (q * hz - r * hy)
    ty = my - (r * hx - p * hz)
    tz = mz - (p * hy - q * hx)
    ji = (body[B_JINV], body[B_JINV + 1], body[B_JINV + 2], body[B_JINV + 3], body[B_JINV + 4], body[B_JINV + 5],
          body[B_JINV + 6], body[B_JINV + 7], body[B_JINV + 8])  # fmt: skip
    return (c[0][0] * u + c[1][0] * v + c[2][0] * w, c[0][1] * u + c[1][1] * v + c[2][1] * w,
            c[0][2] * u + c[1][2] * v + c[2][2] * w, du, dv, dw,
            0.5 * (-p * q1 - q * q2 - r * q3), 0.5 * (p * q0 + r * q2 - q * q3), 0.5 * (q * q0 - r * q1 + p * q3),
            0.5 * (r * q0 + q * q1 - p * q2),
            ji[0] * tx + ji[1] * ty + ji[2] * tz, ji[3] * tx + ji[4] * ty + ji[5] * tz,
            ji[6] * tx + ji[7] * ty + ji[8] * tz, alphadot)  # fmt: skip


@numba.njit(cache=True)
def rk4_step_jit(x, surfaces, propulsion, body, tables, h):
    """One RK4 step of length ``h`` (inputs and the air at the start held), the quaternion renormalised; a new
    state."""
    y = np.empty(N_STATE)
    work = np.empty((5, N_STATE))
    rho, a, _, _ = isa_jit(-x[X_D])
    rk4_into_jit(x, surfaces, propulsion, body, tables, rho, a, h, work, y)
    return y


@numba.njit(**PURE)
def rk4_into_jit(x, surfaces, propulsion, body, tables, rho, a, h, work, y):
    """:func:`rk4_step_jit` into ``y`` with the air given and ``work`` a (5, N_STATE) scratch array (no
    allocation: the batch kernel's form)."""
    k1, k2, k3, k4, z = work[0], work[1], work[2], work[3], work[4]
    sixdof_xdot_in_air_jit(x, surfaces, propulsion, body, tables, rho, a, k1)
    for i in range(N_STATE):
        z[i] = x[i] + 0.5 * h * k1[i]
    sixdof_xdot_in_air_jit(z, surfaces, propulsion, body, tables, rho, a, k2)
    for i in range(N_STATE):
        z[i] = x[i] + 0.5 * h * k2[i]
    sixdof_xdot_in_air_jit(z, surfaces, propulsion, body, tables, rho, a, k3)
    for i in range(N_STATE):
        z[i] = x[i] + h * k3[i]
    sixdof_xdot_in_air_jit(z, surfaces, propulsion, body, tables, rho, a, k4)
    for i in range(N_STATE):
        y[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    n = math.sqrt(y[X_Q0] ** 2 + y[X_Q1] ** 2 + y[X_Q2] ** 2 + y[X_Q3] ** 2)
    for i in range(X_Q0, X_Q3 + 1):
        y[i] /= n


@numba.njit(cache=True)
def angular_response_jit(state, aero_in, held, body, tables, coefficients, step, rate_dot, jacobian):
    """Each aircraft's angular acceleration and its derivatives with respect to the surfaces: the nominal model
    a controller inverts (the same equations as the plant: :func:`sixdof_xdot_jit`), with row i's aerodynamic
    constants ``coefficients[i]`` (one row: every aircraft's; ``tables.k[None]`` for the nominal model, the
    privileged ``coefficients_next`` for the true one).

    For row i: ``rate_dot[i]`` (ṗ, q̇, ṙ) [rad/s²] at ``state[i]`` with the aerodynamic inputs ``aero_in[i]``
    (elevator, aileron, rudder [rad], flap [deg]) and the propulsion ``held[i]`` (force, moment, C_T); and
    ``jacobian[i, k, j]`` = ∂ω̇_k/∂u_j for the three surfaces j, by central differences of ``step`` rad (the
    elevator's table is not linear in it).
    """
    xdot = np.empty(N_STATE)
    u = np.empty(4)
    shared = coefficients.shape[0] == 1
    for i in range(state.shape[0]):
        x = state[i]
        rho, a, _, _ = isa_jit(-x[X_D])
        for k in range(4):
            u[k] = aero_in[i, k]
        row = PackedTables(tables.blob, tables.index, coefficients[0] if shared else coefficients[i])
        sixdof_xdot_in_air_jit(x, u, held[i], body, row, rho, a, xdot)
        rate_dot[i, 0], rate_dot[i, 1], rate_dot[i, 2] = xdot[X_P], xdot[X_Q], xdot[X_R]
        for j in range(3):
            u[j] = aero_in[i, j] + step
            sixdof_xdot_in_air_jit(x, u, held[i], body, row, rho, a, xdot)
            up = (xdot[X_P], xdot[X_Q], xdot[X_R])
            u[j] = aero_in[i, j] - step
            sixdof_xdot_in_air_jit(x, u, held[i], body, row, rho, a, xdot)
            jacobian[i, 0, j] = (up[0] - xdot[X_P]) / (2.0 * step)
            jacobian[i, 1, j] = (up[1] - xdot[X_Q]) / (2.0 * step)
            jacobian[i, 2, j] = (up[2] - xdot[X_R]) / (2.0 * step)
            u[j] = aero_in[i, j]


def quaternion_from_euler(phi, theta, psi) -> np.ndarray:
    """The attitude quaternion of the Euler angles (roll, pitch, yaw: z-y-x order) [rad]: (4,) for floats,
    (4, n) for arrays (n,) of angles."""
    if np.ndim(phi) == np.ndim(theta) == np.ndim(psi) == 0:
        cos, sin = math.cos, math.sin  # (libm's, as the episodes' starts have always been drawn)
        phi, theta, psi = float(phi), float(theta), float(psi)
    else:
        cos, sin = np.cos, np.sin
        phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (phi, theta, psi)))
    cp, sp = cos(phi / 2), sin(phi / 2)
    ct, st = cos(theta / 2), sin(theta / 2)
    cy, sy = cos(psi / 2), sin(psi / 2)
    return np.array([cp * ct * cy + sp * st * sy, sp * ct * cy - cp * st * sy, cp * st * cy + sp * ct * sy,
                     cp * ct * sy - sp * st * cy])  # fmt: skip


@register_jitable
def euler_jit(q0, q1, q2, q3):
    """(φ, θ, ψ) [rad] of the unit attitude quaternion (q0, q1, q2, q3) (θ clipped to ±90° at the poles)."""
    phi, theta = roll_pitch_jit(q0, q1, q2, q3)
    psi = math.atan2(2 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3)
    return phi, theta, psi


@register_jitable
def roll_pitch_jit(q0, q1, q2, q3):
    """(φ, θ) of :func:`euler_jit` without ψ (whose ``atan2`` the compiler keeps even when unused: a libm call)."""
    phi = math.atan2(2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3)
    theta = math.asin(max(-1.0, min(1.0, -2 * (q1 * q3 - q0 * q2))))
    return phi, theta


def euler_from_quaternion(q: np.ndarray) -> tuple[float, float, float]:
    """(φ, θ, ψ) [rad] of a unit attitude quaternion (:func:`euler_jit`)."""
    return euler_jit(*(float(v) for v in q))
