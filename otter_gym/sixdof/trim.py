"""Trim and linearisation of the whole aircraft: steady straight flight, and the modes about it.

:func:`trim` solves steady, straight, level flight at a true airspeed and an altitude with no
sideslip, the unknowns and equations of JSBSim's full trim (``FGTrim``, mode ``tFull``)::

    α → ẇ = 0,  throttle (both engines) → u̇ = 0,  elevator → q̇ = 0,
    φ → v̇ = 0,  aileron → ṗ = 0,             rudder → ṙ = 0,

with θ from the flight path (γ = 0: ``tan θ = tan α cos φ`` at β = 0) and the engines in their steady
state (:func:`steady_engine`).  scipy's ``root`` solves it.

:func:`linearise` differentiates the equations of motion about a trim by central differences: the
state ``(V, α, θ, q, β, φ, p, r)`` and each propeller's speed (the slow state JSBSim's
``FGLinearization`` keeps too); the modes (:func:`modes`) are the eigenvalues of that matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, root

from ..units import PSF
from .atmosphere import isa
from .propulsion import (
    E_N1,
    E_PITCH,
    E_RPM,
    E_THROTTLE,
    E_TORQUE,
    N_ENGINE_STATE,
    P_IDLE_N1,
    P_IELU,
    P_MAX_PITCH,
    P_MAX_RPM,
    P_MIN_PITCH,
    P_MIN_RPM,
    P_N1_RANGE,
    PropulsionTables,
    equivalent_airspeed_kts,
    propeller_jit,
    propulsion_step_jit,
    shaft_power_jit,
)
from .rigid_body import (
    N_STATE,
    X_D,
    X_P,
    X_Q,
    X_Q0,
    X_R,
    X_U,
    X_V,
    X_W,
    RigidBody,
    quaternion_from_euler,
    sixdof_xdot_jit,
)

__all__ = ["LINEAR_STATE_NAMES", "Trim", "linearise", "modes", "steady_engine", "trim"]


@dataclass(frozen=True)
class SteadyEngine:
    """An engine and propeller in equilibrium (both engines alike)."""

    n1_pct: float
    rpm: float
    pitch_deg: float
    thrust_n: float
    ct: float
    power_w: float


def steady_engine(t: PropulsionTables, throttle: float, vel: float, rho: float, sound_speed: float, pressure: float,
                  vt: float, advance: float = 1.0) -> SteadyEngine:  # fmt: skip
    """The equilibrium of an engine at ``throttle`` with the axial air speed ``vel`` [m/s]: N1 at its setting,
    and the governor's speed (blade angle between its stops) or, with the blade on a stop, the speed at which
    the propeller absorbs the shaft power."""
    k = t.k
    n1 = k[P_IDLE_N1] + throttle * k[P_N1_RANGE]
    ve = equivalent_airspeed_kts(vt, rho, t.k)
    p_psf = pressure / PSF

    def excess(rpm: float, pitch: float) -> float:
        return shaft_power_jit(rpm, n1, p_psf, ve, t) - propeller_jit(rpm, pitch, vel, rho, sound_speed, t)[2]

    rpm_set = k[P_MIN_RPM] + (k[P_MAX_RPM] - k[P_MIN_RPM]) * advance
    lo, hi = k[P_MIN_PITCH], k[P_MAX_PITCH]
    if excess(rpm_set, lo) <= 0.0:  # too little power even at the finest pitch: the blade on its stop, slower
        rpm, pitch = brentq(lambda n: excess(n, lo), 201.0, rpm_set, xtol=1e-10), lo
    elif excess(rpm_set, hi) >= 0.0:  # too much at the coarsest: the blade on its stop, faster
        rpm, pitch = brentq(lambda n: excess(n, hi), rpm_set, 4.0 * rpm_set, xtol=1e-10), hi
    else:
        rpm, pitch = rpm_set, brentq(lambda b: excess(rpm_set, b), lo, hi, xtol=1e-12)
    thrust, ct, _ = propeller_jit(rpm, pitch, vel, rho, sound_speed, t)
    return SteadyEngine(n1, rpm, pitch, thrust, ct, shaft_power_jit(rpm, n1, p_psf, ve, t))


@dataclass(frozen=True)
class Trim:
    """A trimmed, steady, straight, level flight (SI units, radians)."""

    airspeed_mps: float
    altitude_m: float
    alpha: float
    theta: float
    phi: float
    elevator: float
    aileron: float
    rudder: float
    throttle: float
    engine: SteadyEngine
    state: np.ndarray
    """The rigid body's state (:data:`otter_gym.sixdof.rigid_body.STATE_NAMES`), at the origin."""
    engines: np.ndarray
    """(2, ENGINE_STATE) the engines' state."""
    propulsion: np.ndarray
    """The propulsive force, moment and C_T of the trim."""
    surfaces: np.ndarray
    advance: float = 1.0
    """The propellers' advance lever (1: the governor's highest speed)."""


def _flight(body: RigidBody, pt: PropulsionTables, vt: float, h: float, z: np.ndarray, flap_deg: float,
            advance: float, reaction_torque: bool = True):  # fmt: skip
    alpha, throttle, de, phi, da, dr = z
    theta = math.atan(math.tan(alpha) * math.cos(phi))
    x = np.zeros(N_STATE)
    x[X_D] = -h
    x[X_U], x[X_W] = vt * math.cos(alpha), vt * math.sin(alpha)
    x[X_Q0:X_Q0 + 4] = quaternion_from_euler(phi, theta, 0.0)
    rho, a, _, pressure = isa(h)
    eng = steady_engine(pt, float(throttle), x[X_U], rho, a, pressure, vt, advance)
    engines = np.zeros((2, N_ENGINE_STATE))
    engines[:, E_N1], engines[:, E_RPM], engines[:, E_PITCH] = eng.n1_pct, eng.rpm, eng.pitch_deg
    engines[:, E_THROTTLE] = throttle
    engines[:, E_TORQUE] = -eng.power_w / (eng.rpm / 60.0 * 2.0 * math.pi)
    propulsion = np.zeros(7)
    propulsion_step_jit(engines, np.full(2, throttle), advance, x[X_U], x[X_V], x[X_W], 0.0, 0.0, 0.0, rho, a,
                        pressure, 0.0, pt, propulsion)  # fmt: skip
    if not reaction_torque:
        propulsion[3] -= engines[:, E_TORQUE].sum()
    surfaces = np.array([de, da, dr, flap_deg])
    xdot = np.empty(N_STATE)
    sixdof_xdot_jit(x, surfaces, propulsion, body.body, body.tables, xdot)
    return x, theta, eng, engines, propulsion, surfaces, xdot


def trim(body: RigidBody, pt: PropulsionTables, airspeed_mps: float, altitude_m: float, *, flap_deg: float = 0.0,
         advance: float = 1.0, reaction_torque: bool = True) -> Trim:  # fmt: skip
    """Steady straight level flight at the true airspeed ``airspeed_mps`` and ``altitude_m`` (module docstring).

    ``reaction_torque=False`` leaves the engines' reaction torque out of the roll balance, as JSBSim's own
    trim does (its turboprop gives no power while ``FGTrim`` runs: ``FGTurboProp``'s trim phase), to compare
    with it; the aileron and bank of such a trim do not hold once the engines turn.

    Raises ``ValueError`` when there is none within the controls' travel (the throttle in [0, 1], the
    surfaces within their stops) or the torque limiter would hold the engines back.

    Example:
        >>> from otter_gym.sixdof import load_dhc6
        >>> from otter_gym.sixdof.propulsion import load_propulsion, propulsion_tables
        >>> from otter_gym.sixdof.rigid_body import RigidBody
        >>> d = load_dhc6()
        >>> t = trim(RigidBody(d), propulsion_tables(d, load_propulsion(d)), 67.0, 1524.0)
        >>> 0.0 < t.throttle < 1.0
        True
    """
    d = body.definition
    if not (np.isfinite(airspeed_mps) and airspeed_mps > 0.0):
        raise ValueError(f"trim: airspeed_mps must be > 0, got {airspeed_mps}")

    def residual(z):
        *_, xdot = _flight(body, pt, airspeed_mps, altitude_m, z, flap_deg, advance, reaction_torque)
        return xdot[[X_W, X_U, X_Q, X_V, X_P, X_R]]

    # a first α from the lift the weight needs (the lift table is monotonic below the stall)
    rho = isa(altitude_m)[0]
    lift = d.table("aero/coefficient/CLalpha")
    cl = body.body[0] * body.body[1] / (0.5 * rho * airspeed_mps**2 * d.wing_area_m2)
    alphas = np.linspace(-0.1, 0.25, 351)
    alpha0 = float(alphas[np.argmin([abs(lift(a) - cl) for a in alphas])])
    sol = None
    for throttle0 in (0.6, 0.9, 0.3):
        sol = root(residual, np.array([alpha0, throttle0, 0.0, 0.0, 0.0, 0.0]), method="hybr",
                   options={"xtol": 1e-12})  # fmt: skip
        if sol.success and np.max(np.abs(sol.fun)) <= 1e-8:
            break
    if not sol.success or np.max(np.abs(sol.fun)) > 1e-8:
        raise ValueError(f"trim: no steady flight found at {airspeed_mps} m/s, {altitude_m} m: too slow for the "
                         f"lift the weight needs, or too fast for the engines? (scipy: {sol.message})")  # fmt: skip
    x, theta, eng, engines, propulsion, surfaces, _ = _flight(body, pt, airspeed_mps, altitude_m, sol.x, flap_deg,
                                                               advance, reaction_torque)  # fmt: skip
    alpha, throttle, de, phi, da, dr = (float(v) for v in sol.x)
    limits = {"throttle": (throttle, (0.0, 1.0)), "elevator": (de, d.elevator_range_rad),
              "aileron": (da, d.aileron_range_rad), "rudder": (dr, d.rudder_range_rad)}  # fmt: skip
    for name, (value, (lo, hi)) in limits.items():
        if not lo <= value <= hi:
            raise ValueError(f"trim: at {airspeed_mps} m/s, {altitude_m} m the {name} would be {value:.4f}, "
                             f"outside its travel [{lo}, {hi}]")  # fmt: skip
    if abs(engines[0, E_TORQUE]) > pt.k[P_IELU]:
        raise ValueError(f"trim: at {airspeed_mps} m/s, {altitude_m} m the engines' torque limiter would act")
    return Trim(airspeed_mps, altitude_m, alpha, theta, phi, de, da, dr, throttle, eng, x, engines, propulsion,
                surfaces, advance)  # fmt: skip


LINEAR_STATE_NAMES = ("V", "alpha", "theta", "q", "beta", "phi", "p", "r", "rpm_left", "rpm_right")


def _body_state(trim_: Trim, y: np.ndarray) -> np.ndarray:
    vt, alpha, theta, q, beta, phi, p, r = y[:8]
    x = trim_.state.copy()
    x[X_U] = vt * math.cos(alpha) * math.cos(beta)
    x[X_V] = vt * math.sin(beta)
    x[X_W] = vt * math.sin(alpha) * math.cos(beta)
    x[X_Q0:X_Q0 + 4] = quaternion_from_euler(phi, theta, 0.0)
    x[X_P], x[X_Q], x[X_R] = p, q, r
    return x


def _linear_rates(body: RigidBody, pt: PropulsionTables, trim_: Trim, y: np.ndarray, advance: float) -> np.ndarray:
    """d/dt of the linearisation's state (:data:`LINEAR_STATE_NAMES`) at ``y``, the controls at the trim."""
    x = _body_state(trim_, y)
    rho, a, _, pressure = isa(trim_.altitude_m)
    engines = trim_.engines.copy()
    engines[:, E_RPM] = y[8:10]
    tiny = 1e-7  # [s]: the propellers' speed rates as (one frame of length tiny) / tiny
    propulsion = np.zeros(7)
    propulsion_step_jit(engines, np.full(2, trim_.throttle), advance, x[X_U], x[X_V], x[X_W], x[X_P], x[X_Q], x[X_R],
                        rho, a, pressure, tiny, pt, propulsion)  # fmt: skip
    rpm_rate = (engines[:, E_RPM] - y[8:10]) / tiny
    xdot = np.empty(N_STATE)
    sixdof_xdot_jit(x, trim_.surfaces, propulsion, body.body, body.tables, xdot)
    u, v, w = x[X_U], x[X_V], x[X_W]
    du, dv, dw = xdot[X_U], xdot[X_V], xdot[X_W]
    vt = math.sqrt(u * u + v * v + w * w)
    vdot = (u * du + v * dv + w * dw) / vt
    alphadot = (u * dw - w * du) / (u * u + w * w)
    betadot = (dv * vt - v * vdot) / (vt * math.sqrt(u * u + w * w))
    phi, theta = y[5], y[2]
    p, q, r = x[X_P], x[X_Q], x[X_R]
    phidot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
    thetadot = q * math.cos(phi) - r * math.sin(phi)
    return np.array([vdot, alphadot, thetadot, xdot[X_Q], betadot, phidot, xdot[X_P], xdot[X_R], *rpm_rate])


def linearise(body: RigidBody, pt: PropulsionTables, trim_: Trim, advance: float = 1.0) -> np.ndarray:
    """The system matrix ∂ẏ/∂y about ``trim_`` (``y`` = :data:`LINEAR_STATE_NAMES`; central differences)."""
    y0 = np.array([trim_.airspeed_mps, trim_.alpha, trim_.theta, 0.0, 0.0, trim_.phi, 0.0, 0.0,
                   *trim_.engines[:, E_RPM]])  # fmt: skip
    steps = np.array([1e-3, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 1e-2, 1e-2])
    a = np.empty((y0.size, y0.size))
    for j, s in enumerate(steps):
        e = np.zeros(y0.size)
        e[j] = s
        a[:, j] = (_linear_rates(body, pt, trim_, y0 + e, advance) - _linear_rates(body, pt, trim_, y0 - e, advance)) \
            / (2 * s)
    return a


_LONGITUDINAL = {"v", "vt", "alpha", "theta", "q"}
_LATERAL = {"beta", "phi", "p", "r"}
_KINEMATIC = {"psi", "latitude", "longitude", "alt"}  # integrals that hardly feed back: no weight


def modes(a: np.ndarray, names: tuple[str, ...] = LINEAR_STATE_NAMES,
          scale: dict[str, float] | None = None) -> dict[str, complex]:  # fmt: skip
    """The five classical modes of a linearisation: short period, phugoid, Dutch roll, roll subsidence, spiral.

    Each eigenvector is sorted by where its weight lies (states scaled by ``scale``, e.g. the speed by the
    trim speed): longitudinal (V, α, θ, q) or lateral (β, φ, p, r); one with 90 % of it elsewhere (the
    propellers' speeds) is not one of these modes; heading and position have no weight (the spiral turns
    the heading).  The longitudinal pairs are the short period and, slower,
    the phugoid; the lateral pair the Dutch roll; the lateral real roots the roll subsidence (the fastest)
    and the spiral (the slowest).  ``names`` may be JSBSim's ``FGLinearization.x_names``.
    """
    scale = scale or {}
    weights = np.array([0.0 if n.lower() in _KINEMATIC else 1.0 / scale.get(n, 1.0) for n in names])
    kind = np.array(["lon" if n.lower() in _LONGITUDINAL else "lat" if n.lower() in _LATERAL else "other"
                     for n in names])  # fmt: skip
    values, vectors = np.linalg.eig(a)
    found: dict[str, list[complex]] = {"lon": [], "lat_pair": [], "lat_real": []}
    for v, vec in zip(values, vectors.T):
        w = np.abs(vec) * weights
        share = {k: float(np.sum(w[kind == k] ** 2)) for k in ("lon", "lat", "other")}
        total = sum(share.values())
        if abs(v) < 1e-6 or total == 0.0 or share["other"] > 0.9 * total:  # a propeller's speed
            continue
        if share["lon"] >= share["lat"]:
            if v.imag > 0:
                found["lon"].append(v)
        elif v.imag > 0:
            found["lat_pair"].append(v)
        elif v.imag == 0:
            found["lat_real"].append(v)
    if len(found["lon"]) != 2 or len(found["lat_pair"]) != 1 or len(found["lat_real"]) != 2:
        raise ValueError(f"modes: not the classical set (longitudinal pairs {found['lon']}, lateral pairs "
                         f"{found['lat_pair']}, lateral real roots {found['lat_real']})")  # fmt: skip
    lon = sorted(found["lon"], key=abs)
    lat = sorted(found["lat_real"], key=lambda v: v.real)
    return {"short_period": lon[1], "phugoid": lon[0], "dutch_roll": found["lat_pair"][0],
            "roll_subsidence": lat[0], "spiral": lat[1]}  # fmt: skip
