"""Prescribed-performance mathematics shared by the scored envelope and the controllers.

Everything here is elementwise numpy (works on floats and on batches) and follows
``docs/CONTROLLER.md`` §1–2, i.e. Bai et al. (2025):

* the fixed-time performance function ``p(t)`` (paper eq. 26);
* the fixed-time boundary functions ``δ(t) = α + η(t)``, ``η̇ = −λa η^ιa − λb η^ιb``
  (paper eq. 27) with Polyakov's settling-time bound and the least one;
* the global initialisation of the boundary from the initial error (no limit on e(0));
* the asymmetric error transformation ``z1 = T(e*) = e*/(δ² − e*²)`` (paper eqs. 5–8) and its
  derivatives.

The boundary ODE is integrated in the variable ``y = η^(1−ιb)`` for η ≤ 1, in which it is
Lipschitz (``ẏ = −(1−ιb)(λa y^r + λb)``, ``r = (ιa−ιb)/(1−ιb)``) and reaches 0 with a
non-zero slope, and in ``w = η^(1−ιa)`` for η > 1, where the η^ιa term would make it stiff.

The scalar cores (``_performance_core``, ``_boundary_rate_core``, ``_advance_core``) are the one
definition; their numba twins (``*_jit``) run inside the controllers' compiled kernels and the
public functions apply them elementwise.  For the exponents
``(ιa, ιb) = (3/2, 1/2)`` it has the closed form used by the scored envelope::

    √η(t) = √(λb/λa) · tan( max(0, arctan(√(η0 λa/λb)) − ½√(λa λb) t) ),

whose settling time from any η0 is below ``π/√(λa λb)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DECAY_KEY",
    "EnvelopeSpec",
    "boundary_rate",
    "boundary_rate_jit",
    "decay_at_jit",
    "decay_by_step",
    "envelope_rates",
    "fixed_time_advance",
    "fixed_time_advance_jit",
    "fixed_time_decay_closed_form",
    "global_initial_eta",
    "inverse_transform",
    "performance_function",
    "performance_function_jit",
    "settling_time_bound_least",
    "settling_time_bound_polyakov",
    "settling_time_from",
    "transform",
    "transform_partials",
]


# --- performance function p(t), paper eq. (26) ---------------------------------------------


def _performance_core(t, p0, p_inf, t_p, n):
    """``(p, ṗ, p̈)`` at time ``t`` (scalar code; compiled by numba for the controllers)."""
    if t >= t_p:
        return p_inf, 0.0, 0.0
    r = (t_p - t) / t_p
    k = n + 2
    dp = p0 - p_inf
    return dp * r**k + p_inf, -dp * k * r ** (k - 1) / t_p, dp * k * (k - 1) * r ** (k - 2) / (t_p * t_p)


performance_function_jit = numba.njit(cache=True, inline="always")(_performance_core)


def performance_function(
    t: ArrayLike, p0: float, p_inf: float, t_p: float, n: int = 1
) -> tuple[NDArray, NDArray, NDArray]:
    """Fixed-time performance function and its first two time derivatives (paper eq. 26).

    ``p(t) = (p0 − p∞)((Tp − t)/Tp)^(n+2) + p∞`` for ``t < Tp``, ``p∞`` afterwards; it is
    ``C^(n+1)`` at ``Tp``, so ``ṗ`` and ``p̈`` (needed by the exact ``α̇1``) are continuous.

    Returns
    -------
    p, p_dot, p_ddot : ndarray
    """
    if not (p0 > 0 and p_inf > 0 and t_p > 0 and n >= 0):
        raise ValueError(f"need p0 > 0, p_inf > 0, t_p > 0, n >= 0; got {p0}, {p_inf}, {t_p}, {n}")
    out = np.vectorize(_performance_core, otypes=[float, float, float])(np.asarray(t, float), p0, p_inf, t_p, n)
    return out[0], out[1], out[2]


# --- fixed-time boundary functions, paper eq. (27) ------------------------------------------


def _boundary_rate_core(eta, lam_a, lam_b, iota_a, iota_b):
    """``(η̇, η̈)`` of ``η̇ = −λa η^ιa − λb η^ιb`` (both 0 at η ≤ 0); scalar code."""
    if eta <= 0.0:
        return 0.0, 0.0
    rate = -lam_a * eta**iota_a - lam_b * eta**iota_b
    slope = -lam_a * iota_a * eta ** (iota_a - 1.0) - lam_b * iota_b * eta ** (iota_b - 1.0)
    return rate, slope * rate


boundary_rate_jit = numba.njit(cache=True, inline="always")(_boundary_rate_core)


def boundary_rate(eta: ArrayLike, lam_a: float, lam_b: float, iota_a: float, iota_b: float) -> NDArray:
    """``η̇ = −λa η^ιa − λb η^ιb`` for ``η ≥ 0`` (0 at η = 0)."""
    return np.vectorize(_boundary_rate_core, otypes=[float, float])(np.asarray(eta, float), lam_a, lam_b,
                                                                   iota_a, iota_b)[0]  # fmt: skip


def _check_exponents(lam_a: float, lam_b: float, iota_a: float, iota_b: float) -> None:
    if not (lam_a > 0 and lam_b > 0):
        raise ValueError(f"boundary rates must be > 0, got lam_a={lam_a}, lam_b={lam_b}")
    if not (iota_a > 1 and 0 < iota_b < 1):
        raise ValueError(f"need iota_a > 1 and 0 < iota_b < 1, got {iota_a}, {iota_b}")


def settling_time_bound_polyakov(lam_a: float, lam_b: float, iota_a: float, iota_b: float) -> float:
    """Polyakov (2012): ``T ≤ 1/(λa(ιa−1)) + 1/(λb(1−ιb))`` for every η(0)."""
    _check_exponents(lam_a, lam_b, iota_a, iota_b)
    return 1.0 / (lam_a * (iota_a - 1.0)) + 1.0 / (lam_b * (1.0 - iota_b))


def settling_time_bound_least(lam_a: float, lam_b: float, iota_a: float, iota_b: float) -> float:
    """The least uniform bound ``Γ(mp)Γ(mq)(λb/λa)^mp / (λb(ιa−ιb))`` (time from η = ∞)."""
    _check_exponents(lam_a, lam_b, iota_a, iota_b)
    mp = (1.0 - iota_b) / (iota_a - iota_b)
    mq = (iota_a - 1.0) / (iota_a - iota_b)
    # math.gamma, not scipy.special's: the same to an ulp here, and importing scipy.special (with
    # numpy.f2py) added ~45 ms to every process's start-up
    return math.gamma(mp) * math.gamma(mq) * (lam_b / lam_a) ** mp / (lam_b * (iota_a - iota_b))


def settling_time_from(eta0: float, lam_a: float, lam_b: float, iota_a: float, iota_b: float) -> float:
    """Exact settling time ``∫₀^η0 dη / (λa η^ιa + λb η^ιb)`` from a given η0 (by quadrature)."""
    from scipy.integrate import quad

    _check_exponents(lam_a, lam_b, iota_a, iota_b)
    if eta0 <= 0:
        return 0.0
    # substitute y = η^(1-ιb) so the integrand is smooth at 0
    k = 1.0 - iota_b
    r = (iota_a - iota_b) / k
    val, _ = quad(lambda y: 1.0 / (k * (lam_a * y**r + lam_b)), 0.0, eta0**k)
    return float(val)


def _advance_core(eta, dt, lam_a, lam_b, iota_a, iota_b):
    """One RK4 step of ``η̇ = −λa η^ιa − λb η^ιb`` in a variable where the ODE is not stiff.

    For η ≤ 1: ``y = η^(1−ιb)``, ``ẏ = −(1−ιb)(λa y^r + λb)``, ``r = (ιa−ιb)/(1−ιb)``, which
    reaches 0 with slope ≤ −(1−ιb)λb (no stall, no overshoot below 0).  For η > 1 the
    ``η^ιa`` term makes that stiff (an explicit step from η = 1e4 with dt = 1 ms jumped
    straight to 0); there ``w = η^(1−ιa)`` is used, ``ẇ = (ιa−1)(λa + λb w^s)``,
    ``s = (ιa−ιb)/(ιa−1)``, bounded for w ≤ 1.  Scalar code (numba-compiled too).
    """
    if eta <= 0.0:
        return 0.0
    if eta > 1.0:
        m = iota_a - 1.0
        sx = (iota_a - iota_b) / m
        w = eta ** (-m)
        k1 = m * (lam_a + lam_b * w**sx)
        k2 = m * (lam_a + lam_b * (w + 0.5 * dt * k1) ** sx)
        k3 = m * (lam_a + lam_b * (w + 0.5 * dt * k2) ** sx)
        k4 = m * (lam_a + lam_b * (w + dt * k3) ** sx)
        wn = w + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return wn ** (-1.0 / m)
    k = 1.0 - iota_b
    r = (iota_a - iota_b) / k
    y = eta**k
    k1 = -k * (lam_a * y**r + lam_b)
    y2 = max(y + 0.5 * dt * k1, 0.0)
    k2 = -k * (lam_a * y2**r + lam_b)
    y3 = max(y + 0.5 * dt * k2, 0.0)
    k3 = -k * (lam_a * y3**r + lam_b)
    y4 = max(y + dt * k3, 0.0)
    k4 = -k * (lam_a * y4**r + lam_b)
    yn = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if yn <= 0.0:  # reached 0 within the step: the fixed-time property, exactly
        return 0.0
    return yn ** (1.0 / k)


fixed_time_advance_jit = numba.njit(cache=True, inline="always")(_advance_core)


def fixed_time_advance(
    eta: ArrayLike, dt: float, lam_a: float, lam_b: float, iota_a: float, iota_b: float
) -> NDArray:
    """Advance ``η̇ = −λa η^ιa − λb η^ιb`` by ``dt`` (see :func:`_advance_core`).

    ``η`` stays ≥ 0 and, once 0, stays 0: the fixed-time property is preserved exactly.
    """
    return np.vectorize(_advance_core, otypes=[float])(np.asarray(eta, float), dt, lam_a, lam_b, iota_a, iota_b)


@register_jitable  # plain Python for numpy callers, and callable from compiled code
def _closed_form_phase(eta0, lam_a, lam_b):
    """``(φ0, ω, r)`` of the closed form ``η(t) = (r·tan(max(φ0 − ω t, 0)))²``: ``r = √(λb/λa)``,
    ``φ0 = atan(√η0 / r)``, ``ω = ½√(λa λb)``; constant over an episode, so the env's kernel
    computes them once per boundary at reset."""
    ratio = math.sqrt(lam_b / lam_a)
    return np.arctan(np.sqrt(eta0) / ratio), 0.5 * math.sqrt(lam_a * lam_b), ratio


def _closed_form_core(eta0, t, lam_a, lam_b):
    phase0, omega, ratio = _closed_form_phase(eta0, lam_a, lam_b)
    y = ratio * np.tan(np.maximum(phase0 - omega * t, 0.0))
    return y * y


closed_form_jit = numba.njit(cache=True)(_closed_form_core)
closed_form_phase_jit = numba.njit(cache=True)(_closed_form_phase)


@numba.njit(cache=True, inline="always")
def closed_form_from_phase_jit(phase0, omega, ratio, t):
    """:func:`_closed_form_core` from its :func:`_closed_form_phase` constants (scalars), exactly;
    0 without a ``tan`` once the boundary has converged (``φ0 − ω t ≤ 0``)."""
    phase = phase0 - omega * t
    if phase <= 0.0:
        return 0.0
    y = ratio * math.tan(phase)
    return y * y


DK_PHASE0, DK_OMEGA, DK_RATIO, DK_HOLD, DK_CONVERGED, DK_LENGTH = range(6)
DECAY_KEY = 6
"""A decay table's key (:func:`decay_by_step`): the constants it was made of, whether its last entry is the
converged 0, and its length."""


@numba.njit(cache=True)
def _decay_by_step_jit(phase0, omega, ratio, hold, dt, out):
    for n in range(out.shape[0]):  # (t and tau as the kernels form them: n·dt, then the hold)
        tau = max(n * dt - hold, 0.0)
        out[n] = closed_form_from_phase_jit(phase0, omega, ratio, tau)
        if phase0 - omega * tau <= 0.0:
            return n + 1, True
    return out.shape[0], False


def decay_by_step(phase0: float, omega: float, ratio: float, hold_s: float, dt: float,
                  max_steps: int) -> tuple[NDArray, NDArray]:  # fmt: skip
    """One boundary's decay at every control step, ``(table, key)``: ``table[n]`` is
    :func:`closed_form_from_phase_jit` ``(φ0, ω, r, max(n·dt − hold, 0))`` bit for bit, from step 0 to the one at which
    the boundary has converged (or ``max_steps``); ``key`` (:data:`DECAY_KEY`) says of which constants.

    The side of an envelope away from e(0) has the level's constants, the same for every aircraft: the kernels read
    its value here (:func:`decay_at_jit`) instead of calling ``tan`` once a step per aircraft while it decays."""
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
        raise ValueError(f"decay_by_step: max_steps must be an integer >= 1, got {max_steps!r}")
    if not all(math.isfinite(v) for v in (phase0, omega, ratio, hold_s, dt)) or dt <= 0.0:
        raise ValueError(f"decay_by_step: the constants must be finite and dt > 0, got phase0={phase0}, "
                         f"omega={omega}, ratio={ratio}, hold_s={hold_s}, dt={dt}")  # fmt: skip
    table = np.empty(int(max_steps))
    length, converged = _decay_by_step_jit(float(phase0), float(omega), float(ratio), float(hold_s), float(dt), table)
    key = np.array([phase0, omega, ratio, hold_s, 1.0 if converged else 0.0, length], dtype=np.float64)
    return table[:length].copy(), key


@numba.njit(cache=True, inline="always")
def decay_at_jit(phase0, omega, ratio, hold, tau, n, table, key):
    """:func:`closed_form_from_phase_jit` ``(phase0, omega, ratio, tau)`` at control step ``n`` (``tau`` its time
    after the ``hold``, the time being ``n·dt``): read from ``table`` (:func:`decay_by_step`'s, ``key`` its key) when
    the constants are the table's, computed otherwise.  The same value either way, bit for bit."""
    if (phase0 == key[DK_PHASE0] and omega == key[DK_OMEGA] and ratio == key[DK_RATIO] and hold == key[DK_HOLD]
            and n >= 0):  # fmt: skip
        if n < key[DK_LENGTH]:
            return table[n]
        if key[DK_CONVERGED] != 0.0:
            return 0.0
    return closed_form_from_phase_jit(phase0, omega, ratio, tau)


def fixed_time_decay_closed_form(eta0: ArrayLike, t: ArrayLike, lam_a: float, lam_b: float) -> NDArray:
    """Exact solution of ``η̇ = −λa η^{3/2} − λb η^{1/2}`` from ``η0`` after time ``t ≥ 0``.

    The scored envelope of the environments evaluates the numba twin of the same function.
    """
    eta0 = np.maximum(np.asarray(eta0, dtype=np.float64), 0.0)
    return _closed_form_core(eta0, np.asarray(t, dtype=np.float64), lam_a, lam_b)


def envelope_rates(settle_s: float, knee: float) -> tuple[float, float]:
    """``(λa, λb)`` of the (3/2, 1/2) boundary whose uniform settling bound is ``settle_s``.

    ``knee`` is the η at which both terms of η̇ are equal (λb/λa): above it the decay is
    dominated by the fast ``η^{3/2}`` term, below it by the finite-time ``η^{1/2}`` term.
    The least settling bound of this pair is ``π/√(λa λb)`` (Γ(½)² = π).
    """
    if not (settle_s > 0 and knee > 0):
        raise ValueError(f"settle_s and knee must be > 0, got {settle_s}, {knee}")
    return envelope_rates_core(settle_s, knee)


@register_jitable
def envelope_rates_core(settle_s, knee):
    """:func:`envelope_rates` without its checks (compiled code calls it with a valid EnvelopeSpec's values)."""
    lam_a = math.pi / (settle_s * math.sqrt(knee))
    return lam_a, lam_a * knee


# --- global initialisation and the transformation, docs/CONTROLLER.md §1–2 -----------------------


def global_initial_eta(e_scaled: ArrayLike, alpha_side: ArrayLike, kappa: float) -> NDArray:
    """``η(0) = max(0, |e*(0)|/κ − α_side)``: puts e*(0) at the fraction κ of its boundary.

    With this choice any initial error is admissible (the paper's "global" property).
    """
    if not 0 < kappa < 1:
        raise ValueError(f"kappa must be in (0, 1), got {kappa}")
    return np.maximum(0.0, np.abs(np.asarray(e_scaled, float)) / kappa - np.asarray(alpha_side, float))


def transform(e_star: ArrayLike, delta: ArrayLike) -> NDArray:
    """``z1 = T(e*) = e*/(δ² − e*²)``, mapping ``(−δ̲, δ̄)`` onto ℝ (δ chosen by the sign of e*)."""
    e_star = np.asarray(e_star, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    return e_star / (delta * delta - e_star * e_star)


def inverse_transform(z: ArrayLike, delta: ArrayLike) -> NDArray:
    """Inverse of :func:`transform` on the branch |e*| < δ: ``e* = 2zδ²/(1 + √(1 + 4z²δ²))``."""
    z = np.asarray(z, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    return 2.0 * z * delta * delta / (1.0 + np.sqrt(1.0 + 4.0 * z * z * delta * delta))


def transform_partials(e_star: ArrayLike, delta: ArrayLike) -> tuple[NDArray, NDArray]:
    """``(μ2, μ1) = (∂T/∂e*, ∂T/∂δ)`` so that ``ż1 = μ2 ė* + μ1 δ̇`` (paper eq. 8)."""
    e_star = np.asarray(e_star, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    den = delta * delta - e_star * e_star
    return (delta * delta + e_star * e_star) / (den * den), -2.0 * delta * e_star / (den * den)


_HOLD_FIELDS = ("initial_hold_s", "fault_hold_s")  # the only EnvelopeSpec fields that may be 0


@dataclass(frozen=True)
class EnvelopeSpec:
    """The scored error envelope (docs/SCORING.md); the same for every policy.

    ``upper(t) = w + η̄(t)``, ``lower(t) = −(w + η̲(t))`` with the fixed-time boundary of
    docs/CONTROLLER.md §1 (p ≡ 1, ᾱ = α̲ = w, exponents (3/2, 1/2), closed form in
    :func:`otter_gym.performance.fixed_time_decay_closed_form`).
    """

    final_half_width_deg: float = 0.5
    """w: final half-width of each side."""
    initial_fraction: float = 0.8
    """κ: e(0) starts at this fraction of its side, so the side's initial half-width is |e(0)|/κ."""
    initial_other_side_deg: float = 2.0
    """Initial half-width of the side opposite e(0) (at least w)."""
    settle_s: float = 8.0
    """Uniform settling-time bound of the initial boundary (from any e(0))."""
    fault_half_width_deg: float = 2.0
    """At each fault onset each side widens to at least this half-width ..."""
    fault_hold_s: float = 0.5
    """... holds that width this long after the onset (the post-fault hold) ..."""
    fault_settle_s: float = 6.0
    """... and returns to w within this time of the onset (uniform bound, hold included)."""
    knee_deg: float = 1.5
    """η at which the fast and the finite-time terms of the decay are equal (shape)."""
    initial_hold_s: float = 0.5
    """The initial boundary stays at its initial width this long before it starts to converge.

    Why: the aircraft starts with q = 0 and the elevator needs ~0.6 s at the 40°/s rate
    limit to reach full travel.  A boundary that starts shrinking at t = 0 (≈ 27°/s for
    e(0) = −15°) cannot be met by any policy for |e(0)| ≳ 11° — not even full deflection
    from t = 0 (worst margin 1.10 at 15°, 1.23 at 20°).  0.5 s (about the elevator's time to
    full travel) makes the start feasible for every admissible |e(0)| ≤ 30° (0.3 s fails at
    30°: margin 1.01 to 1.07; tests/test_env.py) and leaves the 8 s convergence bound intact."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or f.name in _HOLD_FIELDS)):
                raise ValueError(f"EnvelopeSpec.{f.name} must be a finite number > 0, got {v!r}")
        if not 0 <= self.initial_hold_s < self.settle_s:
            raise ValueError(f"EnvelopeSpec.initial_hold_s must be in [0, settle_s), got {self.initial_hold_s}")
        if not 0 <= self.fault_hold_s < self.fault_settle_s:
            raise ValueError(f"EnvelopeSpec.fault_hold_s must be in [0, fault_settle_s), got {self.fault_hold_s}")
        if not self.initial_fraction < 1:
            raise ValueError(f"EnvelopeSpec.initial_fraction must be < 1, got {self.initial_fraction}")

    def describe(self) -> str:
        """The envelope in words, built from the fields (the benchmark header states it)."""
        return (
            f"final half-width ±{self.final_half_width_deg:g}° each side; initially |e(0)|/{self.initial_fraction:g}"
            f" on the side of e(0) and the larger of {self.initial_other_side_deg:g}° and the final width on the"
            f" other, held for {self.initial_hold_s:g} s, then converging in fixed time within {self.settle_s:g} s"
            f" of t = 0; at each fault onset each side widens to at least {self.fault_half_width_deg:g}°, holds"
            f" that width for {self.fault_hold_s:g} s and returns to the final width within"
            f" {self.fault_settle_s:g} s of the onset"
        )
