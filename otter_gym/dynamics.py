"""Twin Otter longitudinal (pitch) dynamics: parameters, derivatives, trim, linearisation, RK4.

This module is the single definition of the plant physics.  The single environment, the
native vector environment and the controllers' nominal model all use it: the vector kernel
calls the numba-compiled twins of the very same Python functions defined here, so there is
no second copy of the equations to drift out of sync.

Model (``docs/MODEL.md``; Bai et al., Aerospace 2025, 12(4), 311, Section 5, with
the minus signs the text extraction lost restored from the body-axis derivation)::

    V̇ = (Fx cos α + Fz sin α) / m
    α̇ = q + (−Fx sin α + Fz cos α) / (m V)
    θ̇ = q
    q̇ = M / Iy
    Fx = q̄ S Cx + Tx − m g sin θ,   Fz = q̄ S Cz + Tz + m g cos θ,   M = q̄ S c Cm,  q̄ = ½ρV²
    δ  = d1 u1 + d2 u2
    Cx = Cx1 α + Cx2 α² + Cx3 + Cx4 δ
    Cz = Cz1 α + Cz2 α² + Cz3 + Cz4 δ + Cz5 q
    Cm = Cm1 α + Cm2 α² + Cm3 + Cm4 δ + Cm5 q

State ``x = [V, alpha, theta, q]`` in SI units (m/s, rad, rad, rad/s); input ``u = [u1, u2]``,
the *applied* deflections of the two elevator segments in rad, positive trailing edge down.
A vertical gust enters the aerodynamics only, as ``α_aero = α + w_g / V``.

Layout convention used by the kernels: physical constants are packed in a ``(8,)`` array
(:data:`PHYSICAL_NAMES`) and aerodynamic coefficients in a ``(14,)`` array
(:data:`COEFFICIENT_NAMES`), *leading* axis first, so ``coef[k]`` is a scalar for one aircraft
and a row for a batch whose coefficient array has shape ``(14, N)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.typing import ArrayLike, NDArray

from .jit_utils import sincos as _sincos
from .performance import EnvelopeSpec
from .sensors import SENSOR_NOISE_STD
from .units import DEG

V_REF_MPS = 75.0
"""The design airspeed [m/s]: the Dryden filter is discretised at it, and accelerations that scale
with V² (the controllers' projection box) are quoted at it."""

PARALLEL_THRESHOLD = 256
"""Batch size from which the compiled kernels (the env's and the controllers') loop in parallel
(``prange``); below it the threads cost more than they save.  Serial and parallel give the same numbers."""

__all__ = [
    "COEFFICIENT_NAMES",
    "PARALLEL_THRESHOLD",
    "PHYSICAL_NAMES",
    "V_REF_MPS",
    "ActuatorParams",
    "Linearization",
    "PlantKnowledge",
    "Trim",
    "TwinOtterParams",
    "control_design_terms",
    "derivatives",
    "integrate",
    "linearize",
    "rk4_step",
    "trim",
    "trim_scaled",
]

COEFFICIENT_NAMES: tuple[str, ...] = (
    "Cx1", "Cx2", "Cx3", "Cx4",
    "Cz1", "Cz2", "Cz3", "Cz4", "Cz5",
    "Cm1", "Cm2", "Cm3", "Cm4", "Cm5",
)  # fmt: skip
"""Names of the 14 aerodynamic coefficients (paper Table 2), in kernel order."""

PHYSICAL_NAMES: tuple[str, ...] = ("m", "S", "c", "Iy", "rho", "g", "Tx", "Tz")
"""Names of the 8 physical constants (paper Table 1), in kernel order."""


@dataclass(frozen=True)
class TwinOtterParams:
    """Physical and aerodynamic parameters of the Twin Otter (paper Tables 1 and 2).

    All values SI. The instance is frozen and validated: non-finite values, a non-positive
    mass, area, chord, inertia, density or gravity, segment weights that are negative or do
    not sum to one, or a non-negative pitch-control derivative ``Cm4`` raise ``ValueError``.
    """

    m: float = 4600.0
    """Mass [kg]."""
    S: float = 39.2
    """Wing reference area [m²]."""
    c: float = 1.98
    """Mean aerodynamic chord [m]."""
    Iy: float = 3.10e4
    """Pitch moment of inertia [kg m²]."""
    rho: float = 0.7377
    """Air density at 5000 m [kg/m³]."""
    g: float = 9.81
    """Gravitational acceleration [m/s²]."""
    Tx: float = 4.864e3
    """Thrust along body x [N]."""
    Tz: float = 2.12e3
    """Thrust along body z [N] (acts along +z, as in the paper)."""
    Cx1: float = 0.39
    Cx2: float = 2.9
    Cx3: float = -0.0758
    Cx4: float = 0.0961
    Cz1: float = -7.01
    Cz2: float = 4.11
    Cz3: float = -0.31
    Cz4: float = -0.23
    Cz5: float = -0.12
    Cm1: float = -0.87
    Cm2: float = -3.85
    Cm3: float = -0.01
    Cm4: float = -1.89
    Cm5: float = -0.63
    d: tuple[float, float] = (0.6, 0.4)
    """Effectiveness weights of the two elevator segments, δ = d1 u1 + d2 u2."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                    raise ValueError(f"TwinOtterParams.{f.name} must be finite, got {value!r}")
        for name in ("m", "S", "c", "Iy", "rho", "g"):
            if getattr(self, name) <= 0.0:
                raise ValueError(
                    f"TwinOtterParams.{name} must be > 0, got {getattr(self, name)!r}"
                )
        if len(self.d) != 2 or min(self.d) < 0.0 or abs(sum(self.d) - 1.0) > 1e-9:
            raise ValueError(
                f"TwinOtterParams.d must be two non-negative weights summing to 1, got {self.d!r}"
            )
        if self.Cm4 >= 0.0:
            raise ValueError(
                f"TwinOtterParams.Cm4 must be < 0 (elevator down pitches nose down), got {self.Cm4!r}"
            )

    # -- packed views for the kernels -------------------------------------------------
    def physical_array(self) -> NDArray[np.float64]:
        """The physical constants as a ``(8,)`` array in :data:`PHYSICAL_NAMES` order."""
        return np.array([getattr(self, n) for n in PHYSICAL_NAMES], dtype=np.float64)

    def coefficient_array(self) -> NDArray[np.float64]:
        """The aerodynamic coefficients as a ``(14,)`` array in :data:`COEFFICIENT_NAMES` order."""
        return np.array([getattr(self, n) for n in COEFFICIENT_NAMES], dtype=np.float64)

    def scaled(self, scale: dict[str, float]) -> TwinOtterParams:
        """A copy with coefficients multiplied by ``scale`` (``{"Cm4": 0.8, ...}``)."""
        unknown = set(scale) - set(COEFFICIENT_NAMES)
        if unknown:
            raise KeyError(
                f"unknown coefficient name(s) {sorted(unknown)}; known: {list(COEFFICIENT_NAMES)}"
            )
        return dataclasses.replace(self, **{k: getattr(self, k) * v for k, v in scale.items()})

    # -- strict-feedback (control design) constants ---------------------------------------
    @property
    def pitch_scale(self) -> float:
        """ρ S c / (2 Iy): converts V²·Cm into pitch acceleration [1/(m·rad)]."""
        return self.rho * self.S * self.c / (2.0 * self.Iy)

    @property
    def theta_vector(self) -> NDArray[np.float64]:
        """ϑ = (ρSc/2Iy)·[Cm1, Cm2, Cm3, Cm5] of the strict-feedback form (docs/MODEL.md)."""
        return self.pitch_scale * np.array([self.Cm1, self.Cm2, self.Cm3, self.Cm5])

    @property
    def b(self) -> float:
        """b = ρ S c Cm4 / (2 Iy) < 0, control gain of q̇ = φᵀϑ + b V² δ."""
        return self.pitch_scale * self.Cm4


@dataclass(frozen=True)
class ActuatorParams:
    """Elevator segment actuators, identical for both segments.

    Travel is the DHC-6 elevator travel of the FlightGear JSBSim model.  The rate limit is
    **an assumption** (not published for the Twin Otter); so is the servo time constant.
    """

    min_deflection_rad: float = -26.0 * DEG
    """Travel limit, trailing edge up [rad]."""
    max_deflection_rad: float = 14.0 * DEG
    """Travel limit, trailing edge down [rad]."""
    rate_limit_rad_s: float = 40.0 * DEG
    """Rate limit [rad/s]. ASSUMPTION: 40°/s, not published."""
    servo_time_constant_s: float = 0.02
    """First-order servo lag [s]; 0 disables the lag. ASSUMPTION."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"ActuatorParams.{f.name} must be finite, got {v!r}")
        if not self.min_deflection_rad < 0.0 < self.max_deflection_rad:
            raise ValueError(
                "ActuatorParams travel must satisfy min < 0 < max, got "
                f"[{self.min_deflection_rad}, {self.max_deflection_rad}]"
            )
        if self.rate_limit_rad_s <= 0.0:
            raise ValueError(f"ActuatorParams.rate_limit_rad_s must be > 0, got {self.rate_limit_rad_s}")
        if self.servo_time_constant_s < 0.0:
            raise ValueError(
                f"ActuatorParams.servo_time_constant_s must be >= 0, got {self.servo_time_constant_s}"
            )

    def to_deflection(self, action: ArrayLike) -> NDArray[np.float64]:
        """Map a normalised action in [−1, 1] onto the (asymmetric) travel, 0 ↦ 0 rad.

        Negative actions scale the up travel, positive ones the down travel, so that the
        zero action is the neutral surface and ±1 are the two stops.
        """
        a = np.asarray(action, dtype=np.float64)
        return np.where(a >= 0.0, a * self.max_deflection_rad, -a * self.min_deflection_rad)

    def to_action(self, deflection_rad: ArrayLike) -> NDArray[np.float64]:
        """Inverse of :meth:`to_deflection` (deflections beyond the travel map beyond ±1)."""
        d = np.asarray(deflection_rad, dtype=np.float64)
        return np.where(d >= 0.0, d / self.max_deflection_rad, -d / self.min_deflection_rad)


@dataclass(frozen=True)
class PlantKnowledge:
    """What a controller's designer knows of the plant: the control step, the *nominal*
    parameters and the actuator, the prescribed envelope it is asked to meet and the sensors'
    datasheet (never the drawn coefficient errors, faults or disturbances).

    Both envs carry one (``env.unwrapped.plant_knowledge``, with ``dt``, ``params`` and
    ``actuator`` as attributes of the env too); every policy builds from it.
    """

    dt: float
    """Control step [s]."""
    params: TwinOtterParams
    """The nominal aircraft."""
    actuator: ActuatorParams
    """Travel, rate limit and lag of each elevator segment."""
    envelope: EnvelopeSpec = field(default_factory=EnvelopeSpec)
    """The prescribed performance: the nominal envelope of the env's level (docs/SCORING.md).  A
    prescribed-performance law takes it as its input rather than being retuned per level."""
    sensor_noise_std: tuple[float, float, float, float] = SENSOR_NOISE_STD
    """σ of the measurement noise on [V, α, θ, q] as the datasheet gives it (SI)."""

    @classmethod
    def from_env(cls, env: object) -> PlantKnowledge:
        """Read it from a (possibly wrapped, possibly vector) otter_gym env."""
        base = getattr(env, "unwrapped", env)
        known = getattr(base, "plant_knowledge", None)
        if isinstance(known, cls):
            return known
        for name in ("dt", "params", "actuator"):
            if not hasattr(base, name):
                raise ValueError(
                    f"{type(env).__name__} has no attribute {name!r}: build policies from an otter_gym env "
                    "(gym.make('otter_gym/TwinOtterPitch-v0') or its vector env)"
                )
        return cls(float(base.dt), base.params, base.actuator)


# -------------------------------------------------------------------------------------------
# Core physics, written once.  Each function works elementwise on floats (numba) and on numpy
# arrays (batched public API).  The numba twins below are compiled from these same objects.
# -------------------------------------------------------------------------------------------


@register_jitable(inline="always")  # callable from compiled code by name (see rk4_jit), still a plain function here
def _xdot(V, alpha, theta, q, delta, alpha_gust, phys, coef):
    """State derivative for effective elevator ``delta``; see the module docstring."""
    m = phys[0]
    S = phys[1]
    c = phys[2]
    Iy = phys[3]
    rho = phys[4]
    g = phys[5]
    a = alpha + alpha_gust  # aerodynamic angle of attack (gust enters the aerodynamics only)
    qbar_s = 0.5 * rho * V * V * S
    cx = coef[0] * a + coef[1] * a * a + coef[2] + coef[3] * delta
    cz = coef[4] * a + coef[5] * a * a + coef[6] + coef[7] * delta + coef[8] * q
    cm = coef[9] * a + coef[10] * a * a + coef[11] + coef[12] * delta + coef[13] * q
    st, ct = _sincos(theta)
    sa, ca = _sincos(alpha)
    fx = qbar_s * cx + phys[6] - m * g * st
    fz = qbar_s * cz + phys[7] + m * g * ct
    v_dot = (fx * ca + fz * sa) / m
    alpha_dot = q + (fz * ca - fx * sa) / (m * V)
    q_dot = qbar_s * c * cm / Iy
    return v_dot, alpha_dot, q, q_dot


def _rk4(V, alpha, theta, q, delta, alpha_gust, phys, coef, h):
    """One classical RK4 step of length ``h`` with ``delta`` and the gust held (ZOH)."""
    k1 = _xdot(V, alpha, theta, q, delta, alpha_gust, phys, coef)
    hh = 0.5 * h
    k2 = _xdot(V + hh * k1[0], alpha + hh * k1[1], theta + hh * k1[2], q + hh * k1[3],
               delta, alpha_gust, phys, coef)  # fmt: skip
    k3 = _xdot(V + hh * k2[0], alpha + hh * k2[1], theta + hh * k2[2], q + hh * k2[3],
               delta, alpha_gust, phys, coef)  # fmt: skip
    k4 = _xdot(V + h * k3[0], alpha + h * k3[1], theta + h * k3[2], q + h * k3[3],
               delta, alpha_gust, phys, coef)  # fmt: skip
    s = h / 6.0
    return (
        V + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        alpha + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        theta + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        q + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )


def _trim_core(theta, phys, coef, d_sum):
    """Closed-form trim at pitch ``theta`` with q = 0 and both segments at the same angle.

    With q = 0, q̇ = 0 gives δ linear in α:  δ(α) = −(Cm1 α + Cm2 α² + Cm3)/Cm4.
    V̇ = α̇ = 0 is equivalent to Fx = Fz = 0 (a rotation of the force vector).  Eliminating
    q̄S between the two leaves a quadratic in α:

        (Tx − m g sin θ)·Cz(α) − (Tz + m g cos θ)·Cx(α) = 0,

    solved exactly; V follows from q̄ = −(Tz + m g cos θ)/(S Cz(α)).  Scalar code (also
    compiled by numba).  Returns ``(V, alpha, segment_deflection, ok)``.
    """
    m = phys[0]
    S = phys[1]
    rho = phys[4]
    g = phys[5]
    fx0 = phys[6] - m * g * math.sin(theta)
    fz0 = phys[7] + m * g * math.cos(theta)
    cm4 = coef[12]
    # δ(α) = e0 + e1 α + e2 α²
    e0 = -coef[11] / cm4
    e1 = -coef[9] / cm4
    e2 = -coef[10] / cm4
    # Cx(α) = x0 + x1 α + x2 α²  and the same for Cz, with δ(α) substituted
    x0 = coef[2] + coef[3] * e0
    x1 = coef[0] + coef[3] * e1
    x2 = coef[1] + coef[3] * e2
    z0 = coef[6] + coef[7] * e0
    z1 = coef[4] + coef[7] * e1
    z2 = coef[5] + coef[7] * e2
    a2 = fx0 * z2 - fz0 * x2
    a1 = fx0 * z1 - fz0 * x1
    a0 = fx0 * z0 - fz0 * x0
    disc = a1 * a1 - 4.0 * a2 * a0
    if disc < 0.0:
        return math.nan, math.nan, math.nan, False
    # numerically stable quadratic roots; the physical one is the small-|α| root
    qq = -0.5 * (a1 + math.copysign(math.sqrt(disc), a1))
    r1 = qq / a2 if a2 != 0.0 else math.inf
    r2 = a0 / qq
    alpha = r1 if abs(r1) < abs(r2) else r2
    cz = z0 + z1 * alpha + z2 * alpha * alpha
    qbar_s = -fz0 / cz
    if not qbar_s > 0.0:
        return math.nan, math.nan, math.nan, False
    V = math.sqrt(2.0 * qbar_s / (rho * S))
    delta = e0 + e1 * alpha + e2 * alpha * alpha
    return V, alpha, delta / d_sum, True


# The numba twin of _rk4 (used by the vector kernel in otter_gym.envs.kernel).  _rk4 is a
# module-level function that calls _xdot by name, which numba compiles through the overload
# registered on _xdot: no closure, so the on-disk cache is keyed by the source alone (a closure
# over a compiled _xdot was keyed by its pickled dispatcher, which differs per process: every
# process compiled rk4 again and left another cache file behind).
# inline="always": inlined into the vector kernel's RK4 loop, which LLVM then vectorises (it is
# arithmetic only, with _sincos); error_model="numpy": a float division is not checked for a zero
# divisor (that check is a branch to a Python exception, and it alone kept the loop scalar).
rk4_jit = numba.njit(cache=True, inline="always", error_model="numpy")(_rk4)


# -------------------------------------------------------------------------------------------
# Public, batched numpy API
# -------------------------------------------------------------------------------------------


def _split_state(x: ArrayLike, u: ArrayLike) -> tuple[NDArray, NDArray]:
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if x.shape[-1:] != (4,):
        raise ValueError(f"state x must have shape (..., 4) = [V, alpha, theta, q], got {x.shape}")
    if u.shape[-1:] != (2,):
        raise ValueError(f"deflections u must have shape (..., 2) = [u1, u2], got {u.shape}")
    return x, u


def derivatives(
    x: ArrayLike, u: ArrayLike, p: TwinOtterParams | None = None, alpha_gust: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """State derivative ``ẋ = f(x, u)`` of the longitudinal model, batched.

    Parameters
    ----------
    x : array_like, shape (..., 4)
        ``[V, alpha, theta, q]`` in m/s, rad, rad, rad/s.
    u : array_like, shape (..., 2)
        Applied deflections of the two elevator segments [rad] (after faults and limits).
    p : TwinOtterParams, optional
        Parameters; the paper's values by default.
    alpha_gust : array_like, optional
        Gust angle of attack ``w_g / V`` [rad] added to α in the aerodynamics only.

    Returns
    -------
    ndarray, shape broadcast(x, u)
        ``[V̇, α̇, θ̇, q̇]``.
    """
    p = p or TwinOtterParams()
    x, u = _split_state(x, u)
    delta = p.d[0] * u[..., 0] + p.d[1] * u[..., 1]
    out = _xdot(x[..., 0], x[..., 1], x[..., 2], x[..., 3], delta, np.asarray(alpha_gust, float),
                p.physical_array(), p.coefficient_array())  # fmt: skip
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def rk4_step(
    x: ArrayLike, u: ArrayLike, h: float, p: TwinOtterParams | None = None, alpha_gust: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """One RK4 step of length ``h`` [s] with ``u`` and the gust held; batched like :func:`derivatives`."""
    p = p or TwinOtterParams()
    x, u = _split_state(x, u)
    delta = p.d[0] * u[..., 0] + p.d[1] * u[..., 1]
    out = _rk4(x[..., 0], x[..., 1], x[..., 2], x[..., 3], delta, np.asarray(alpha_gust, float),
               p.physical_array(), p.coefficient_array(), h)  # fmt: skip
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def integrate(
    x0: ArrayLike, u: ArrayLike, duration_s: float, h: float, p: TwinOtterParams | None = None
) -> NDArray[np.float64]:
    """Integrate with constant deflections ``u`` using the fixed-step RK4 the envs use.

    Returns the states at ``t = 0, h, 2h, ...`` up to ``duration_s`` (inclusive), shape
    ``(n_steps + 1, ..., 4)``.  ``duration_s`` must be a whole number of steps.
    """
    n = round(duration_s / h)
    if n < 1 or abs(n * h - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"duration_s={duration_s} must be a positive multiple of h={h}")
    x = np.asarray(x0, dtype=np.float64)
    out = [x]
    for _ in range(n):
        x = rk4_step(x, u, h, p)
        out.append(x)
    return np.stack(out)


class Trim(NamedTuple):
    """A trim point: airspeed [m/s], angle of attack [rad], segment deflection [rad]."""

    V: NDArray | float
    alpha: NDArray | float
    delta: NDArray | float


def trim(theta: ArrayLike, p: TwinOtterParams | None = None) -> Trim:
    """Trim (V̇ = α̇ = q̇ = 0, q = 0) at pitch angle ``theta`` [rad], both segments equal.

    The trim is a shallow descent at every θ (thrust is fixed, altitude is not a state).
    Solved in closed form (see :func:`_trim_core`); ``tests/test_dynamics.py`` checks it
    against ``scipy.optimize.root`` and the independent known answers.

    Returns
    -------
    Trim
        ``(V, alpha, delta)`` with ``delta`` the deflection of *each* segment [rad]; floats
        for a scalar ``theta``, arrays of its shape otherwise.

    Raises
    ------
    ValueError
        If ``theta`` is not finite or no trim with positive dynamic pressure exists.
    """
    p = p or TwinOtterParams()
    th = np.asarray(theta, dtype=np.float64)
    if not np.all(np.isfinite(th)):
        raise ValueError(f"trim: theta must be finite, got {theta!r}")
    phys, coef, d_sum = _packed(p)
    out = np.empty((*th.shape, 3))
    for idx in np.ndindex(th.shape):
        V, alpha, delta, ok = _trim_core(float(th[idx]), phys, coef, d_sum)
        if not ok:
            raise ValueError(f"trim: no trim with positive dynamic pressure at theta={float(th[idx])!r} rad")
        out[idx] = V, alpha, delta
    if th.ndim == 0:
        return Trim(float(out[0]), float(out[1]), float(out[2]))
    return Trim(out[..., 0], out[..., 1], out[..., 2])


def trim_scaled(theta: float, p: TwinOtterParams, scale: NDArray[np.float64]) -> Trim:
    """:func:`trim` of the aircraft whose coefficients are ``p``'s times ``scale`` (fast path).

    Used at every episode reset (the aircraft starts trimmed with its *true* coefficients);
    it skips building a new :class:`TwinOtterParams` and calls the compiled closed form.
    """
    phys, coef, d_sum = _packed(p)
    V, alpha, delta, ok = trim_jit(float(theta), phys, coef * scale, d_sum)
    if not ok:
        raise ValueError(f"trim: no trim with positive dynamic pressure at theta={theta!r} rad for scale {scale}")
    return Trim(V, alpha, delta)


@functools.lru_cache(maxsize=32)
def _packed(p: TwinOtterParams) -> tuple[NDArray, NDArray, float]:
    return p.physical_array(), p.coefficient_array(), float(sum(p.d))


trim_jit = numba.njit(cache=True)(_trim_core)


@dataclass(frozen=True)
class Linearization:
    """Linear model ``ẋ = A x + B u`` about a trim (x = [V, α, θ, q], u = [u1, u2])."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    x_trim: NDArray[np.float64]
    u_trim: NDArray[np.float64]
    eigenvalues: NDArray[np.complex128] = field(repr=False)

    def modes(self) -> dict[str, tuple[float, float]]:
        """Natural frequency [rad/s] and damping ratio of the short-period and phugoid modes."""
        ev = self.eigenvalues[self.eigenvalues.imag > 0]
        out = {}
        for name, lam in zip(("phugoid", "short_period"), sorted(ev, key=abs), strict=False):
            wn = abs(lam)
            out[name] = (float(wn), float(-lam.real / wn))
        return out


def linearize(theta: float, p: TwinOtterParams | None = None, eps: float = 1e-6) -> Linearization:
    """Jacobians of :func:`derivatives` at the trim for pitch ``theta`` [rad] (central differences)."""
    p = p or TwinOtterParams()
    tr = trim(theta, p)
    x0 = np.array([tr.V, tr.alpha, theta, 0.0])
    u0 = np.array([tr.delta, tr.delta])
    scale_x = np.array([max(1.0, abs(tr.V)), 1.0, 1.0, 1.0]) * eps
    A = np.empty((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = scale_x[j]
        A[:, j] = (derivatives(x0 + dx, u0, p) - derivatives(x0 - dx, u0, p)) / (2 * scale_x[j])
    B = np.empty((4, 2))
    for j in range(2):
        du = np.zeros(2)
        du[j] = eps
        B[:, j] = (derivatives(x0, u0 + du, p) - derivatives(x0, u0 - du, p)) / (2 * eps)
    return Linearization(A, B, x0, u0, np.linalg.eigvals(A))


def control_design_terms(
    V: ArrayLike, alpha: ArrayLike, q: ArrayLike, p: TwinOtterParams | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Strict-feedback form ``q̇ = φᵀϑ + b V² δ`` used by the controllers (docs/MODEL.md).

    Returns ``(phi, theta_vec, b)`` with ``phi = [V²α, V²α², V², V²q]`` of shape (..., 4).
    It equals ``derivatives(...)[..., 3]`` exactly for ``δ`` the effective elevator.
    """
    p = p or TwinOtterParams()
    V = np.asarray(V, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    v2 = V * V
    phi = np.stack(np.broadcast_arrays(v2 * alpha, v2 * alpha * alpha, v2, v2 * q), axis=-1)
    return phi, p.theta_vector, p.b
