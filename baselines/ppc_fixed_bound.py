r"""Fixed-bound global prescribed-performance control (after Zhao, Song & Chen 2022), adaptive, batched.

**What this is.**  Bai et al. (2025) compare their adjustable boundary (paper Fig. 11b) with
"the boundary in [14]" (Fig. 11a): K. Zhao, Y. D. Song, C. L. P. Chen, "Adaptive asymptotic
tracking with global performance for nonlinear systems with unknown control directions",
*IEEE TAC* 67(3), 2022, 1566–1573.  The original paper was not at hand; Bai et al. describe
it as: a performance function β(t) with an *infinite* initial value, *constant* bounds α1, α2,
and a transformed error that must be *normalised* to stay bounded (intro, §1, and docs/CONTROLLER.md
§7).  This module implements exactly that description, and nothing it does should be read as
a reproduction of ref. [14]'s own equations.  Its ingredients:

* **rate function** (ours) ``κ(t) = 1/β(t) = h(t/T)/p∞`` with the quintic "smootherstep"
  ``h(τ) = τ³(10 − 15τ + 6τ²)`` for ``τ < 1`` and ``h = 1`` after: ``κ(0) = 0``
  (``β(0) = ∞``), ``κ`` reaches ``1/p∞`` at ``T`` with ``κ̇ = κ̈ = 0`` there;
* **scaled error** ``s = κ(t) e`` — ``s(0) = 0`` whatever ``e(0)`` (the "global" property);
* **normalisation** ``ζ = s/√(1 + s²) ∈ (−1, 1)`` (choice: this particular normalisation);
* **constant bounds** ``−α̲ < ζ < ᾱ`` — on the error: ``−α̲ β(t)/√(1 − α̲²) < e <
  ᾱ β(t)/√(1 − ᾱ²)``, which cannot relax after a fault (paper Fig. 11a);
* **transformation** ``z1 = ζ/(δ² − ζ²)`` with ``δ = ᾱ`` (ζ ≥ 0) or ``α̲`` — the reference's
  transformation (paper eqs. 5–8) with constant δ, so the comparison isolates the boundary.

Backstepping: ``ż1 = γ1 (ė + r e)`` with ``γ1 = ∂z1/∂e = T'(ζ) N'(s) κ``, ``r = κ̇/κ``.  The
virtual control that gives ``ż1 = −k1 z1 + γ1 z2`` is (no division by the vanishing ``γ1``)::

    α1 = θ̇r − r e − k1 e G(s),    G(s) = z1/(γ1 e) = (1 + s²)(δ²(1 + s²) − s²)/(δ²(1 + s²) + s²)

(``G(0) = 1``).  **Regularisation (our choice):** ``r = κ̇/κ ≈ 3/t`` is unbounded at ``t = 0``
— exact cancellation would ask for an infinite pitch rate at the start (this is the
singularity the infinite initial value trades for the initial-error restriction).  We use the
smooth saturation ``r_s = r (1 + (r/r_max)⁴)^(−1/4)`` instead; ``r_s = r`` to within 1 % once
``r < 0.4 r_max`` (here from ≈ 2.2 s on), and while ``r > r_max`` the scaled error is still
small (``κ ≪ 1/p∞``), so the bound is far away.  ``α̇1`` is exact for this ``α1`` (chain rule
in ``e``, ``t``; tests compare it with finite differences).

Second step, fault compensation, adaptation with projection, anti-windup: the reference's own
code (:func:`otter_gym.policies.adaptive_core.second_step`).  No monitoring, no relaxation.

Default numbers (ours): ``p∞ = 1°``, ``ᾱ = 0.32``, ``α̲ = 0.28`` — the reference's final
boundary, so both controllers end with the same own bound (+0.338°/−0.292° here vs
+0.32°/−0.28°); ``T = 5 s`` — with it the reference's own trajectories from the paper's six
offsets would stay within 0.49 of this bound; ``r_max = 2 s⁻¹``; ``c`` as the reference
(at ``κ = 1/p∞`` and small ``s`` the cross term is the reference's).  Remark-4 guard: ``|ζ|``
is clamped to ``(1 − ε) δ`` and counted as an excursion of the own bound.

**The envelope is an input**, as for the reference (docs/SCORING.md, "Levels"; docs/CONTROLLER.md
§10): those numbers are level 0's, and the policy flies ``p∞`` × ``r_w`` and ``c`` × ``r_w²``
(:attr:`PPCFixedBound.design`), ``r_w`` the env's final half-width over level 0's
(:func:`~otter_gym.policies.ppc_ftc.envelope_ratios`): the final own bound keeps its 0.68 of the
scored one (+0.101°/−0.088° at level 2's ±0.15°), the small-error loop its stiffness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from otter_gym.observation import ObsIndex
from otter_gym.policies.adaptive_core import (
    KC_DT,
    KC_EPS,
    batch_loops,
    clamp_counted_jit,
    read_observation_jit,
    second_step_and_outputs_jit,
)
from otter_gym.policies.ppc_ftc import EnvelopeScaledConfig, EnvelopeScaledPolicy
from otter_gym.units import DEG

from ._adaptive import AdaptiveBaseline

__all__ = ["PPCFixedBound", "PPCFixedBoundConfig", "fixed_bound_virtual_control", "rate_function"]


@dataclass(frozen=True)
class PPCFixedBoundConfig(EnvelopeScaledConfig):
    """Tuning of :class:`PPCFixedBound` (SI units, radians).  Shared fields: :class:`AdaptiveCoreConfig`.

    The envelope is an input (:class:`~otter_gym.policies.ppc_ftc.EnvelopeScaledConfig`; docs/SCORING.md,
    "Levels"): ``p_inf_rad`` and ``lyapunov_weight`` are level 0's and are flown × ``r_w`` and × ``r_w²``
    at the env's nominal envelope (``r_w``: its final half-width over level 0's; the family's rule,
    :meth:`~otter_gym.policies.ppc_ftc.EnvelopeScaledConfig._envelope_fields`); ``envelope_scaled=False``
    flies them as given.  ``settle_s`` (the paper's offsets; the scored initial convergence, 8 s, is every
    level's), ``alpha_*`` (ratios) and ``rate_max`` are not tied to the envelope.
    """

    p_inf_rad: float = 1.0 * DEG
    """``p∞ = β(∞) = 1/κ(∞)``: final value of the performance function [rad]; level 0's, × ``r_w`` at
    the env's envelope."""
    settle_s: float = 5.0
    """``T``: time at which ``κ`` reaches ``1/p∞`` (the bound reaches its final value) [s]."""
    alpha_upper: float = 0.32
    """``ᾱ``: constant upper bound of the normalised scaled error ``ζ``, in (0, 1) [-]."""
    alpha_lower: float = 0.28
    """``α̲``: constant lower bound of ``ζ``, in (0, 1) [-]."""
    rate_max: float = 2.0
    """``r_max``: smooth saturation of the cancelled rate ``κ̇/κ`` (regularisation at t = 0) [1/s]."""

    def _validate(self) -> None:
        super()._validate()
        for name in ("p_inf_rad", "settle_s", "rate_max"):
            self._need(name, getattr(self, name) > 0, "> 0")
        for name in ("alpha_upper", "alpha_lower"):
            self._need(name, 0 < getattr(self, name) < 1, "in (0, 1)")


# ---------------------------------------------------------------------------------------------
# scalar math (plain arithmetic: numpy-broadcastable where noted, and numba-compilable)
# ---------------------------------------------------------------------------------------------


def rate_function(t, T, p_inf, r_max):
    """``(κ, κ̇, r_s, ṙ_s)`` at ``t`` (scalar): the rate function and the saturated ``κ̇/κ``."""
    if t >= T:
        return 1.0 / p_inf, 0.0, 0.0, 0.0
    if t <= 0.0:
        return 0.0, 0.0, r_max, 0.0
    tau = t / T
    om = 1.0 - tau
    P = 10.0 - 15.0 * tau + 6.0 * tau * tau
    h = tau * tau * tau * P
    hp = 30.0 * tau * tau * om * om
    kappa = h / p_inf
    kappa_dot = hp / (T * p_inf)
    g = 30.0 * om * om / (tau * P)  # h'/h
    r = g / T
    r_dot = g / (T * T) * (-2.0 / om - 1.0 / tau - (12.0 * tau - 15.0) / P)
    x4 = (r / r_max) ** 4
    w = 1.0 + x4
    return kappa, kappa_dot, r * w**-0.25, r_dot * w**-1.25


def fixed_bound_virtual_control(e, theta_ref_dot, theta_ref_ddot, q, kappa, kappa_dot, r_s, r_s_dot,
                                delta, k1):  # fmt: skip
    """``(z1, γ1, α1, α̇1)`` at the (guarded) error ``e``; elementwise on floats and arrays.

    ``s = κ e``, ``ζ = s/√(1+s²)``, ``z1 = ζ/(δ² − ζ²)``, ``α1 = θ̇r − r_s e − k1 e G(s)`` and its
    exact time derivative with ``ė = q − θ̇r`` (module docstring).
    """
    s = kappa * e
    a = 1.0 + s * s
    zeta = s / np.sqrt(a)
    d2 = delta * delta
    z2 = zeta * zeta
    den = d2 - z2
    z1 = zeta / den
    gamma1 = (d2 + z2) / (den * den) * a**-1.5 * kappa
    A = d2 * a - s * s
    B = d2 * a + s * s
    G = a * A / B
    G_s = 2.0 * s * (A * B + a * (d2 - 1.0) * B - a * A * (d2 + 1.0)) / (B * B)
    e_dot = q - theta_ref_dot
    s_dot = kappa_dot * e + kappa * e_dot
    alpha1 = theta_ref_dot - r_s * e - k1 * e * G
    alpha1_dot = theta_ref_ddot - r_s_dot * e - r_s * e_dot - k1 * (e_dot * G + e * G_s * s_dot)
    return z1, gamma1, alpha1, alpha1_dot


_rate_jit = numba.njit(cache=True, inline="always")(rate_function)
_virtual_jit = numba.njit(cache=True, inline="always")(fixed_bound_virtual_control)

# own state columns
X_T0 = 0
N_X = 1
# packed parameters
K_K1, K_C, K_PINF, K_T, K_AU, K_AL, K_RMAX = range(7)
N_K = 7


def _step_core(obs, own_state, adaptive, counters, diag, box, k, kc, out, i):
    V, al, q, thr_d, thr_dd, e, t = read_observation_jit(obs, i)
    t -= own_state[i, X_T0]
    eps = kc[KC_EPS]
    kappa, kappa_dot, r_s, r_s_dot = _rate_jit(t, k[K_T], k[K_PINF], k[K_RMAX])
    delta = k[K_AU] if e >= 0.0 else k[K_AL]
    # Remark-4 guard on ζ (only possible once κ > 0: ζ = 0 at κ = 0)
    s = kappa * e
    zeta = s / math.sqrt(1.0 + s * s)
    clamped = clamp_counted_jit(zeta, (1.0 - eps) * delta, counters, i)
    if clamped != zeta:
        e = clamped / math.sqrt(1.0 - clamped * clamped) / kappa
    z1, gamma1, alpha1, alpha1_dot = _virtual_jit(e, thr_d, thr_dd, q, kappa, kappa_dot, r_s, r_s_dot, delta,
                                                  k[K_K1])  # fmt: skip
    second_step_and_outputs_jit(V, al, q, z1, gamma1, alpha1, alpha1_dot, k[K_C] * gamma1 * z1, adaptive, box, kc,
                                counters, diag, out, i)  # fmt: skip


class PPCFixedBound(EnvelopeScaledPolicy, AdaptiveBaseline):
    """Fixed-bound global PPC (the paper's Fig. 11a comparison) + the reference's adaptive compensation.

    Built like every adaptive baseline (``env``, ``config`` = a :class:`PPCFixedBoundConfig`, field
    overrides as keywords: :class:`~baselines._adaptive.AdaptiveBaseline`); it flies :attr:`design`,
    ``config`` at the env's nominal envelope (:class:`PPCFixedBoundConfig`).

    Attributes (per batch entry, since its episode start)
    ----------
    excursions_e : ndarray of int
        Steps at which ``ζ`` reached its constant bound (guard clamp): the fixed bound was left.
    excursions_z2, saturated_steps : ndarray of int
        Guard clamps of ``z2`` and steps clipped by the travel.
    theta_hat, varpi_hat, diagnostics, own_bounds() :
        As for :class:`~otter_gym.policies.PPCFTC`; :meth:`own_bounds` is ``±α β(t)/√(1 − α²)``.
    """

    CONFIG = PPCFixedBoundConfig
    N_X = N_X
    _KERNELS = batch_loops(_step_core, __name__)

    def _pack(self) -> NDArray[np.float64]:
        c = self.design
        k = np.array([c.k1, c.lyapunov_weight, c.p_inf_rad, c.settle_s, c.alpha_upper, c.alpha_lower, c.rate_max])
        assert k.size == N_K
        return k

    def _reset_own(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        self._own_state[mask, X_T0] = obs[mask, ObsIndex.TIME]

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        self._last_t = obs[:, ObsIndex.TIME] - self._own_state[:, X_T0]
        return super()._act(obs)

    def bounds_at(self, t) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The own bounds ``(lower, upper)`` on ``e`` [rad] at times ``t`` since the episode start."""
        c = self.design
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        kappa = np.array([rate_function(float(x), c.settle_s, c.p_inf_rad, c.rate_max)[0] for x in t.ravel()])
        kappa = kappa.reshape(t.shape)
        with np.errstate(divide="ignore"):
            beta = np.where(kappa > 0, 1.0 / np.where(kappa > 0, kappa, 1.0), np.inf)
        up = c.alpha_upper / math.sqrt(1.0 - c.alpha_upper**2) * beta
        lo = -c.alpha_lower / math.sqrt(1.0 - c.alpha_lower**2) * beta
        return lo, up

    def own_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The own bounds ``(lower, upper)`` [rad] for the next step (infinite before κ > 0)."""
        if not hasattr(self, "_last_t"):
            return super().own_bounds()
        return self.bounds_at(self._last_t + self._kc[KC_DT])
