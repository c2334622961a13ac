r"""The reference policy: adaptive fault-tolerant control with a global prescribed performance function.

Bai et al., *Aerospace* 2025, 12(4), 311, Sections 3–4, written for the second-order pitch
channel (``docs/CONTROLLER.md`` is the authoritative derivation; the extracted text
of the paper garbles most formulas).  Control-design form (docs/MODEL.md)::

    θ̇ = q,    q̇ = φᵀϑ + b V² (ζ u + s),    φ = [V²α, V²α², V², V²q]

with ζ ∈ (0, 1] the unknown elevator health and s an unknown offset (a stuck segment).
Both segments receive the same command ``u`` (the effective elevator ``d1 u1 + d2 u2 = u``).

Per control step and aircraft (every formula elementwise; one compiled call for the batch):

1. **Performance function** ``p(s)`` (paper eq. 26) of a *performance clock* ``s`` that
   advances with time except while the boundary decay waits (step 8).
2. **Boundaries** ``δ̄ = ᾱ + η̄``, ``δ̲ = α̲ + η̲`` with the fixed-time decay
   ``η̇ = −λa η^ιa − λb η^ιb`` (paper eq. 27), **globally initialised** from ``e(0)``
   (docs/CONTROLLER.md §1): ``η(0) = max(0, |e(0)|/(κ p0) − α_side)`` on the side of ``e(0)``.
3. **Error transformation** ``e* = e/p``, ``z1 = e*/(δ² − e*²)`` (paper eqs. 5–8), with the
   Remark-4 guard: ``|e*|`` is clamped to ``(1 − ε)δ`` and the clamp is counted as an
   excursion (:attr:`PPCFTC.excursions_e`).
4. **Virtual control** (paper eq. 11/34, docs/CONTROLLER.md §3) ``α1 = θ̇r − (γ2 + μ1 δ̇ + k1 z1)/γ1``,
   which simplifies (no division by a vanishing quantity) to::

       α1 = θ̇r + ṗ e* + p · e*(2δδ̇ − k1(δ² − e*²)) / (δ² + e*²)

   and its **exact** time derivative ``α̇1`` by the chain rule in ``(e*, δ, δ̇, p, ṗ)``
   (:func:`virtual_control`; tests compare it with central finite differences).
5. **Barrier on z2** ``z2 = q − α1`` (paper eq. 9): ``V_b = (δ2² − z2²)^(−1/2)``,
   ``γ3 = (δ2² − z2²)^(−3/2)``, ``|z2|`` clamped to ``(1 − ε)δ2`` and counted
   (:attr:`PPCFTC.excursions_z2`).
6. **Desired pitch acceleration and fault compensation** (paper eqs. 38–40)::

       v = −φᵀϑ̂ + α̇1 − k2 z2 − c·(γ1/γ3)·z1,        u = ϖ̂0 · v/(b V²) + ϖ̂1

   ``c`` weights the first Lyapunov term, ``V1 = ½ c z1²`` (docs/CONTROLLER.md §8: with ``c = 1``
   the cross term chatters at 100 Hz; the weight keeps the proof intact).
7. **Adaptation** (gradient laws of the Lyapunov function
   ``V = ½ c z1² + V_b + ½ϑ̃ᵀΓϑ⁻¹ϑ̃ + ζ ϖ̃0²/(2Γϖ0) + ζ ϖ̃1²/(2Γϖ1)``)::

       ϑ̂̇ = Γϑ φ γ3 z2,     ϖ̂̇0 = −Γϖ0 γ3 z2 v,     ϖ̂̇1 = −Γϖ1 γ3 z2 b V²

   integrated by explicit Euler and **projected** onto known boxes (ϖ̂0 ∈ [1, ϖ0_max],
   |ϖ̂1| ≤ ϖ1_max, ϑ̂ in a box around the nominal model); *choice*: the ϖ̂ steps are also
   rate-bounded.  **Anti-windup**: adaptation is frozen at every step whose command is clipped
   by the elevator travel, or differs by more than ``adapt_tracking_tol_rad`` from the surface
   position predicted by the known actuator model (rate limit and lag, no faults).
8. **Saturation-aware boundary decay** (docs/CONTROLLER.md §6, after Ji et al. 2021): while the
   previous command was saturated and ``|e*|/δ`` exceeds ``sat_wait_ratio``, the performance
   clock and the decay of the active-side ``η`` stop (``ṡ = 0``, ``η̇ = 0``; ``α̇1`` uses the
   same rates, so it stays exact).
9. **Monitoring function** (paper eqs. 21–29, Remarks 5–7, docs/CONTROLLER.md §5): fault-free,
   ``V`` is non-increasing, so the normalised position ``r = e*/δ`` of the error in its own
   boundary cannot rise much above its running minimum.  A fault is declared (from measured
   signals only) when ``|r|`` exceeds both ``detect_ratio`` and its running minimum plus
   ``detect_margin``, or ``|z2|`` exceeds ``detect_z2_ratio·δ2``.  The controller then
   relaxes its *own* boundaries: the active side's ``η`` jumps so that ``e*`` sits at the
   fraction ``relax_kappa`` of its boundary (and to at least ``relax_min_eta``), the other
   side widens to at least ``relax_other_eta``, and both decay again in fixed time (step 2).
   *Choice*: the monitor is armed only once the performance clock has reached ``Tp`` (the
   initial transient is handled by the global initialisation; relaxing then makes the
   fixed-time decay *faster*, ``|η̇|`` grows with ``η``, and caused overshoot).  The true
   fault is never read.

Steps 5–7 (the ``z2`` barrier, the compensating command, adaptation with projection and
anti-windup) are :func:`~otter_gym.policies.adaptive_core.second_step`, shared with the adaptive
baselines (``baselines.ppc_classic``, ``baselines.ppc_fixed_bound``, ``baselines.abs_ftc``),
which differ from this controller only in the first step.

Choices that depart from (or fill gaps in) the garbled text are marked *choice* in
:class:`PPCFTCConfig`.  The policy reads only the observation, and from the env only
``dt``, the *nominal* parameters and the actuator limits (:class:`~otter_gym.policies.base.PlantKnowledge`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from ..observation import ObsIndex
from ..performance import (
    _performance_core,
    boundary_rate_jit,
    fixed_time_advance_jit,
    global_initial_eta,
    performance_function_jit,
)
from .adaptive_core import (
    KC_D2,
    KC_DT,
    KC_EPS,
    N_D_COMMON,
    AdaptiveBackstepping,
    make_kernels,
    second_step_jit,
    write_outputs_jit,
)

__all__ = ["PPCFTC", "PPCFTCConfig", "virtual_control"]

DEG = math.pi / 180.0


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PPCFTCConfig:
    """Tuning of :class:`PPCFTC` (SI units, radians; the default is the project's SI tuning).

    ``PPCFTCConfig()`` is tuned for the real elevator (travel −26°/+14°, 40°/s, 20 ms lag) at
    100 Hz; :meth:`paper` gives the paper's Section 5 values.  Every field is validated:
    a bad value raises ``ValueError`` naming the field and the allowed range.
    """

    # -- backstepping gains ---------------------------------------------------------------
    k1: float = 2.0
    """Gain of the first backstepping step, ``ż1 = −k1 z1 + γ1 z2`` [1/s] (paper k_z1 = 1.3)."""
    k2: float = 10.0
    """Gain of the second step on ``z2`` [1/s] (paper k_z2 = 2.05; the inner loop must be
    faster than the outer one, or ``q`` lags ``α1`` and the large offsets overshoot)."""
    lyapunov_weight: float = 1.0e-4
    """*choice*: ``c`` in ``V1 = ½ c z1²``; scales the cross term ``(γ1/γ3) z1`` [rad²/s²·…].

    docs/CONTROLLER.md §8: ``c ≈ 100 (p∞ δ∞²)²`` (≈ 1.6·10⁻⁴ here) removes the 100 Hz chatter
    (paper: c = 1).  Near e = 0 the cross term acts as a stiffness ``c/(p∞² δ∞⁴ γ3)`` ≈ 40 s⁻²,
    so with k1, k2 the small-error loop is ``ë + 12 ė + 60 e ≈ 0`` (ωn ≈ 7.7 rad/s, ζ ≈ 0.8)."""

    # -- performance function, paper eq. (26) ------------------------------------------------
    p0_rad: float = 20.0 * DEG
    """Initial value ``p0`` of the performance function [rad]."""
    p_inf_rad: float = 1.0 * DEG
    """Final value ``p∞`` [rad]."""
    tp_s: float = 3.0
    """Time ``Tp`` at which ``p`` reaches ``p∞`` [s] (docs/CONTROLLER.md §8: 3 s at the real travel)."""
    p_order: int = 1
    """Exponent ``n`` of ``((Tp − t)/Tp)^(n+2)`` (integer ≥ 1 so that ``p̈`` is continuous)."""

    # -- boundary functions, paper eq. (27) ---------------------------------------------------
    alpha_upper: float = 0.32
    """``ᾱ``: final upper boundary (final upper bound ``ᾱ p∞``) [-]."""
    alpha_lower: float = 0.28
    """``α̲``: final lower boundary [-]."""
    lam_a_upper: float = 0.12
    """``λ̄a`` of the upper boundary decay [1/s]."""
    lam_b_upper: float = 0.6
    """``λ̄b`` of the upper boundary decay [1/s]."""
    lam_a_lower: float = 0.1
    """``λ̲a`` of the lower boundary decay [1/s]."""
    lam_b_lower: float = 0.57
    """``λ̲b`` of the lower boundary decay [1/s]."""
    iota_a: float = 2.3
    """``ιa > 1``: exponent of the fast decay term [-]."""
    iota_b: float = 0.5
    """``0 < ιb < 1``: exponent of the finite-time decay term [-]."""
    kappa: float = 0.8
    """Global initialisation: ``e*(0)`` starts at this fraction of its boundary, in (0, 1) [-]."""

    # -- barrier on z2 and numerical guards ---------------------------------------------------
    delta2_rad_s: float = 60.0 * DEG
    """``δ2``: barrier of ``z2 = q − α1`` [rad/s] (paper δ_i)."""
    guard_eps: float = 1e-3
    """Remark 4: ``e*`` and ``z2`` are kept within ``(1 − ε)`` of their boundaries [-]."""

    # -- adaptation -----------------------------------------------------------------------------
    theta_hat0: tuple[float, float, float, float] | None = None
    """``ϑ̂(0)`` [SI: rad/(s² m² s⁻²) …]; ``None`` = the nominal ``ϑ`` of the env's parameters."""
    gamma_theta: tuple[float, float, float, float] = (1e-8, 1e-9, 1e-6, 1e-9)
    """Diagonal of ``Γϑ`` (SI; tiny because ``φ`` ~ V² ~ 6·10³).

    The bias entry Γϑ3 (the ``V²`` term of ``Cm3``) is 1e-6: a segment stuck away from trim
    adds a moment offset ``b V² d_j ū_j`` of exactly that form, so this entry acts as the
    integral action that removes it.  Tuned on seeds 100000–100199 (never the benchmark's):
    1e-9 → 1e-6 raised stuck-suite success 0.84 → 0.90 and compound 0.875 → 0.92 with the
    paper runs unchanged; 1e-5 starts to destabilise (compound 0.74), 3e-5 diverges."""
    theta_box_rel: float = 1.0
    """Projection of ``ϑ̂``: half-width of the box around nominal, relative to ``|ϑ_nom|`` [-]."""
    theta_box_bias_rad_s2: float = 1.0
    """Extra half-width of the box of the bias term ``ϑ3`` (multiplies ``V²``), expressed
    as a pitch acceleration at 75 m/s [rad/s²]."""
    varpi0_init: float = 1.0
    """``ϖ̂0(0)``: initial estimate of ``1/ζ`` [-]."""
    varpi1_init_rad: float = 0.0
    """``ϖ̂1(0)``: initial estimate of the stuck-offset compensation [rad]."""
    gamma_varpi0: float = 600.0
    """``Γϖ0``: adaptation gain of ``ϖ̂0`` [SI]."""
    gamma_varpi1: float = 3.0
    """``Γϖ1``: adaptation gain of ``ϖ̂1`` [SI]."""
    varpi0_rate_max: float = 2.0
    """*choice*: rate bound of ``ϖ̂0`` [1/s] (the gradient law is clipped to it: the large
    ``z2·v`` of a transient shaped by the unmodelled actuator lag would otherwise kick ϖ̂0)."""
    varpi1_rate_max_rad_s: float = 10.0 * DEG
    """*choice*: rate bound of ``ϖ̂1`` [rad/s]."""
    varpi0_max: float = 4.0
    """Projection: ``ϖ̂0 ∈ [1, varpi0_max]`` (health down to 1/varpi0_max) [-]."""
    varpi1_max_rad: float = 0.35
    """Projection: ``|ϖ̂1| ≤ varpi1_max_rad`` [rad]."""
    freeze_adaptation_when_saturated: bool = True
    """Anti-windup: no adaptation at steps whose command is clipped by the travel or cannot be
    followed by the actuator (see ``adapt_tracking_tol_rad``)."""

    # -- saturation-aware decay ------------------------------------------------------------------
    sat_wait_ratio: float = 0.95
    """*choice*: the boundary decay waits while saturated and ``|e*|/δ`` is above this [-]."""
    sat_wait_tau_s: float = 0.05
    """*choice*: the decay rate σ ∈ [0, 1] moves to 0 (wait) or 1 with this time constant, so
    the wait does not switch ``α1`` discontinuously (``σ̇`` enters the exact ``α̇1``) [s]."""
    adapt_tracking_tol_rad: float = 1.0 * DEG
    """Anti-windup: adaptation is also frozen while the command differs from the surface
    position predicted by the known actuator model (lag, rate limit, travel) by more than this [rad]."""

    # -- monitoring function (fault detection → boundary relaxation) ---------------------------
    detect_ratio: float = 0.6
    """*choice*: ``|e*|/δ`` must exceed this for a fault to be declared, in (0, 1) [-]."""
    detect_margin: float = 0.15
    """*choice*: ... and exceed its running minimum by this much [-]."""
    detect_z2_ratio: float = 0.85
    """*choice*: or ``|z2|`` must exceed this fraction of ``δ2`` [-]."""
    detect_leak_s: float = 2.0
    """*choice*: time constant with which the running minimum follows a rising ``|r|`` [s]."""
    detect_cooldown_s: float = 0.3
    """*choice*: minimum time between two declared faults [s]."""
    relax_kappa: float = 0.6
    """On detection, ``e*`` is placed at this fraction of the relaxed boundary, in (0, 1) [-]."""
    relax_min_eta: float = 1.0
    """*choice*: on detection, the active side's ``η`` is raised to at least this, so the
    relaxed bound leaves room for the post-fault transient (here ``(α + 1)·p∞`` ≈ 1.3°) [-]."""
    relax_other_eta: float = 1.0
    """On detection, the other side's ``η`` is raised to at least this [-]."""

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"PPCFTCConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("theta_hat0", "gamma_theta"):
                if v is None and f.name == "theta_hat0":
                    continue
                need(f.name, isinstance(v, tuple) and len(v) == 4
                     and all(isinstance(x, (int, float)) and math.isfinite(x) for x in v),
                     "a tuple of 4 finite numbers")  # fmt: skip
            elif f.name == "freeze_adaptation_when_saturated":
                need(f.name, isinstance(v, bool), "a bool")
            elif f.name == "p_order":
                need(f.name, isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 10, "an integer in [1, 10]")
            else:
                need(f.name, isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                     "a finite number")  # fmt: skip
        positive = ("k1", "k2", "lyapunov_weight", "p0_rad", "p_inf_rad", "tp_s", "alpha_upper", "alpha_lower",
                    "lam_a_upper", "lam_b_upper", "lam_a_lower", "lam_b_lower", "delta2_rad_s",
                    "detect_leak_s")  # fmt: skip
        for name in positive:
            need(name, getattr(self, name) > 0, "> 0")
        need("p_inf_rad", self.p_inf_rad <= self.p0_rad, "in (0, p0_rad]")
        need("iota_a", self.iota_a > 1, "> 1")
        need("iota_b", 0 < self.iota_b < 1, "in (0, 1)")
        for name in ("kappa", "relax_kappa", "detect_ratio"):
            need(name, 0 < getattr(self, name) < 1, "in (0, 1)")
        need("guard_eps", 0 < self.guard_eps < 0.5, "in (0, 0.5)")
        need("sat_wait_ratio", 0 <= self.sat_wait_ratio <= 1, "in [0, 1]")
        need("sat_wait_tau_s", self.sat_wait_tau_s > 0, "> 0")
        need("adapt_tracking_tol_rad", self.adapt_tracking_tol_rad > 0, "> 0")
        need("detect_margin", self.detect_margin >= 0, ">= 0")
        need("detect_z2_ratio", 0 < self.detect_z2_ratio <= 1, "in (0, 1]")
        need("detect_cooldown_s", self.detect_cooldown_s >= 0, ">= 0")
        need("relax_other_eta", self.relax_other_eta >= 0, ">= 0")
        need("relax_min_eta", self.relax_min_eta >= 0, ">= 0")
        need("gamma_theta", all(g >= 0 for g in self.gamma_theta), "4 numbers >= 0")
        for name in ("gamma_varpi0", "gamma_varpi1", "theta_box_rel", "theta_box_bias_rad_s2"):
            need(name, getattr(self, name) >= 0, ">= 0")
        need("varpi0_max", self.varpi0_max >= 1, ">= 1")
        need("varpi0_rate_max", self.varpi0_rate_max > 0, "> 0")
        need("varpi1_rate_max_rad_s", self.varpi1_rate_max_rad_s > 0, "> 0")
        need("varpi0_init", 1 <= self.varpi0_init <= self.varpi0_max, "in [1, varpi0_max]")
        need("varpi1_max_rad", self.varpi1_max_rad >= 0, ">= 0")
        need("varpi1_init_rad", abs(self.varpi1_init_rad) <= self.varpi1_max_rad,
             "in [-varpi1_max_rad, varpi1_max_rad]")

    @classmethod
    def paper(cls) -> PPCFTCConfig:
        """The paper's Section 5 values (docs/CONTROLLER.md §4), mapped to SI and reported as-is.

        Mapping (the paper states its values in its own degree-based scaling without units):

        * ``p∞ = 6``, ``p0 = 20`` are read as degrees → ``p_inf_rad = 6°``, ``p0_rad = 20°``;
          ``Tp = 0.5`` s.
        * ``δ_i = {1.2, 8, 0.05}``: the pitch channel has a single barrier (on ``z2``); we take the
          second entry, ``δ2 = 8`` read as deg/s → ``delta2_rad_s = 8°/s``.  The entries 1.2 and
          0.05 have no counterpart in the second-order channel and are unused.
        * ``k = {1.3, 2.05}``, ``ιa = 2.3``, ``ιb = 0.5``, ``λ̄ = (0.12, 0.6)``, ``ᾱ = 0.32``,
          ``λ̲ = (0.1, 0.57)``, ``α̲ = 0.28`` are dimensionless/[1/s] and used as given.
        * ``ϑ̂(0) = [0, 0, 0.05, 0]`` and ``Γϑ = diag(0.12, 0.05, 0.65, 0.01)`` are used as given
          on the SI regressor ``φ = [V²α, V²α², V², V²q]`` (the paper gives no scaling).
        * ``ϖ̂(0) = [2.1, 0.1]``: ``ϖ̂0 = 2.1``, ``ϖ̂1 = 0.1°`` (an elevator angle, read as degrees).
        * ``Γϖ = {1.2, 1, 0.02, 0.5}``: ``Γϖ0 = 1.2``, ``Γϖ1 = 1``; the entries 0.02 and 0.5 have
          no counterpart in the two-estimate law (eq. 40 with one fault compensation term) and
          are unused.  ``T1 = 0.001`` (the paper's step) is not used: ``dt`` comes from the env.
        * No Lyapunov weighting (``c = 1``, as in the paper); κ = 0.8 global initialisation.

        These values are **not** adjusted to the real elevator: with them the command saturates
        at once and the estimates run to their projection bounds (the projection box is widened
        to contain ``ϑ̂(0)``).  They are reported as they behave.
        """
        return cls(
            k1=1.3, k2=2.05, lyapunov_weight=1.0,
            p0_rad=20.0 * DEG, p_inf_rad=6.0 * DEG, tp_s=0.5,
            alpha_upper=0.32, alpha_lower=0.28, lam_a_upper=0.12, lam_b_upper=0.6,
            lam_a_lower=0.1, lam_b_lower=0.57, iota_a=2.3, iota_b=0.5,
            delta2_rad_s=8.0 * DEG,
            theta_hat0=(0.0, 0.0, 0.05, 0.0), gamma_theta=(0.12, 0.05, 0.65, 0.01),
            varpi0_init=2.1, varpi1_init_rad=0.1 * DEG, gamma_varpi0=1.2, gamma_varpi1=1.0,
        )  # fmt: skip


PRESETS = ("default", "si", "paper")


# ---------------------------------------------------------------------------------------------
# scalar math (plain Python arithmetic: numpy-broadcastable and numba-compilable)
# ---------------------------------------------------------------------------------------------


def virtual_control(e_star, theta_ref_dot, theta_ref_ddot, q, p, p_dot, p_ddot, delta, delta_dot, delta_ddot, k1):
    """Virtual pitch-rate command ``α1`` and its exact time derivative ``α̇1`` (docs/CONTROLLER.md §3).

    ``α1 = θ̇r − (γ2 + μ1 δ̇ + k1 z1)/γ1`` (paper eq. 11/34) with ``γ1 = μ2/p``,
    ``γ2 = −μ2 e ṗ/p²`` and ``(μ2, μ1)`` the partials of ``T`` (paper eq. 8); dividing through
    by ``μ2`` gives the singularity-free form

        ``α1 = θ̇r + ṗ e* + p·g``,   ``g = e*(2δδ̇ − k1(δ² − e*²))/(δ² + e*²)``

    and, with ``ė* = (q − θ̇r − ṗ e*)/p`` (``θ̇ = q`` is measured),

        ``α̇1 = θ̈r + p̈ e* + ṗ ė* + ṗ g + p (g_e ė* + g_δ δ̇ + g_δ̇ δ̈)``.

    Works elementwise on floats and numpy arrays (and is compiled by numba for the policy).
    Returns ``(α1, α̇1)``.
    """
    d2 = delta * delta
    e2 = e_star * e_star
    num = e_star * (2.0 * delta * delta_dot - k1 * (d2 - e2))
    den = d2 + e2
    g = num / den
    n_e = 2.0 * delta * delta_dot - k1 * d2 + 3.0 * k1 * e2
    n_d = 2.0 * delta_dot * e_star - 2.0 * k1 * delta * e_star
    n_dd = 2.0 * delta * e_star
    den2 = den * den
    g_e = (n_e * den - num * 2.0 * e_star) / den2
    g_d = (n_d * den - num * 2.0 * delta) / den2
    g_dd = n_dd / den
    es_dot = (q - theta_ref_dot - p_dot * e_star) / p
    alpha1 = theta_ref_dot + p_dot * e_star + p * g
    alpha1_dot = (theta_ref_ddot + p_ddot * e_star + p_dot * es_dot + p_dot * g
                  + p * (g_e * es_dot + g_d * delta_dot + g_dd * delta_ddot))  # fmt: skip
    return alpha1, alpha1_dot


_perf_jit = performance_function_jit
_eta_rate_jit = boundary_rate_jit
_advance_jit = fixed_time_advance_jit
_virtual_jit = numba.njit(cache=True, inline="always")(virtual_control)


# ---------------------------------------------------------------------------------------------
# the batched control law
# ---------------------------------------------------------------------------------------------

# float state columns of the first step, the boundaries and the monitor (the adaptive state
# ϑ̂, ϖ̂ and the predicted surface position are in A, see ``adaptive_core``)
X_ETA_UP, X_ETA_LO, X_CLOCK = 0, 1, 2
X_RMIN, X_LAST_DET, X_SAT, X_SIGMA = 3, 4, 5, 6
N_X = 7
# integer counters
C_EXC_E, C_EXC_Z2, C_DET, C_SAT = 0, 1, 2, 3
N_C = 4
# diagnostics (values at the last call)
D_WAIT = N_D_COMMON  # after the common diagnostics columns of adaptive_core
N_D = N_D_COMMON + 1

# packed configuration of the first step, the boundaries and the monitor (the second step's
# parameters are packed by ``adaptive_core.pack_core``)
(K_K1, K_C, K_P0, K_PINF, K_TP, K_N, K_AU, K_AL, K_LAU, K_LBU, K_LAL, K_LBL, K_IA, K_IB, K_SATWAIT, K_DR, K_DM,
 K_DZ2, K_LEAK, K_COOL, K_RK, K_ROTHER, K_TAU_SIG, K_RMIN) = range(24)  # fmt: skip
N_K = 24


def _step_core(obs, X, A, CNT, D, box, k, kc, out, i):
    """One control step of aircraft ``i`` (see the module docstring for the numbered steps)."""
    V = obs[i, 0]
    al = obs[i, 1]
    q = obs[i, 3]
    thr_d = obs[i, 5]
    thr_dd = obs[i, 6]
    e = obs[i, 7]
    t = obs[i, 10]
    dt = kc[KC_DT]
    eps = kc[KC_EPS]
    d2max = kc[KC_D2]
    eta_u = X[i, X_ETA_UP]
    eta_l = X[i, X_ETA_LO]
    upper_side = e >= 0.0
    # 1-2. performance function and boundary of the active side
    p, p1, p2 = _perf_jit(X[i, X_CLOCK], k[K_P0], k[K_PINF], k[K_TP], k[K_N])
    if upper_side:
        delta = k[K_AU] + eta_u
        rate, rate2 = _eta_rate_jit(eta_u, k[K_LAU], k[K_LBU], k[K_IA], k[K_IB])
    else:
        delta = k[K_AL] + eta_l
        rate, rate2 = _eta_rate_jit(eta_l, k[K_LAL], k[K_LBL], k[K_IA], k[K_IB])
    es = e / p
    ratio = abs(es) / delta
    # 8. saturation-aware decay: the clock and the active side's decay run at the rate σ, which
    # relaxes towards 0 while the last command saturated with e* near its boundary, else to 1
    sig = X[i, X_SIGMA]
    target = 0.0 if (X[i, X_SAT] != 0.0 and ratio > k[K_SATWAIT]) else 1.0
    sig_dot = (target - sig) / k[K_TAU_SIG]
    p_dot = p1 * sig
    p_ddot = p2 * sig * sig + p1 * sig_dot
    d_dot = rate * sig
    d_ddot = rate2 * sig * sig + rate * sig_dot
    # 3. transformation with the Remark-4 guard
    lim = (1.0 - eps) * delta
    if es > lim:
        es = lim
        CNT[i, C_EXC_E] += 1
    elif es < -lim:
        es = -lim
        CNT[i, C_EXC_E] += 1
    d2 = delta * delta
    den = d2 - es * es
    z1 = es / den
    mu2 = (d2 + es * es) / (den * den)
    gamma1 = mu2 / p
    # 4. virtual control and its exact derivative
    alpha1, alpha1_dot = _virtual_jit(es, thr_d, thr_dd, q, p, p_dot, p_ddot, delta, d_dot, d_ddot, k[K_K1])
    # 5-7. barrier on z2, desired acceleration, fault-compensating command, adaptation with
    # projection and anti-windup: the shared second step (adaptive_core)
    z2, gamma3, v, u, uc, sat, clamped = second_step_jit(V, al, q, alpha1, alpha1_dot, k[K_C] * gamma1 * z1,
                                                         A, box, kc, i)  # fmt: skip
    if clamped:
        CNT[i, C_EXC_Z2] += 1
    if sat:
        CNT[i, C_SAT] += 1
    # 9. monitoring function: detection from measured signals, relaxation of the own bounds
    r = abs(es) / delta
    rmin = X[i, X_RMIN]
    armed = X[i, X_CLOCK] >= k[K_TP] and t - X[i, X_LAST_DET] >= k[K_COOL]
    if armed and ((r > k[K_DR] and r > rmin + k[K_DM]) or abs(z2) > k[K_DZ2] * d2max):
        CNT[i, C_DET] += 1
        X[i, X_LAST_DET] = t
        if upper_side:
            eta_u = max(eta_u, abs(es) / k[K_RK] - k[K_AU], k[K_RMIN])
            eta_l = max(eta_l, k[K_ROTHER])
            rmin = abs(es) / (k[K_AU] + eta_u)
        else:
            eta_l = max(eta_l, abs(es) / k[K_RK] - k[K_AL], k[K_RMIN])
            eta_u = max(eta_u, k[K_ROTHER])
            rmin = abs(es) / (k[K_AL] + eta_l)
    elif r < rmin:
        rmin = r
    else:
        rmin += (r - rmin) * min(dt / k[K_LEAK], 1.0)
    X[i, X_RMIN] = rmin
    # advance the boundaries (the active side at the rate σ) and the clock over [t, t + dt]
    if upper_side:
        eta_u = _advance_jit(eta_u, dt * sig, k[K_LAU], k[K_LBU], k[K_IA], k[K_IB])
        eta_l = _advance_jit(eta_l, dt, k[K_LAL], k[K_LBL], k[K_IA], k[K_IB])
    else:
        eta_u = _advance_jit(eta_u, dt, k[K_LAU], k[K_LBU], k[K_IA], k[K_IB])
        eta_l = _advance_jit(eta_l, dt * sig, k[K_LAL], k[K_LBL], k[K_IA], k[K_IB])
    X[i, X_ETA_UP] = eta_u
    X[i, X_ETA_LO] = eta_l
    X[i, X_CLOCK] += dt * sig
    X[i, X_SIGMA] = target + (sig - target) * math.exp(-dt / k[K_TAU_SIG])
    X[i, X_SAT] = 1.0 if sat else 0.0
    # output: the same normalised command on both segments
    write_outputs_jit(out, D, i, uc, kc, z1, z2, alpha1, alpha1_dot, u, v, gamma1, gamma3)
    D[i, D_WAIT] = 1.0 - sig


_step_jit = numba.njit(cache=True, inline="always")(_step_core)
_control_kernel_serial, _control_kernel_parallel = make_kernels(_step_jit)


# ---------------------------------------------------------------------------------------------
# the policy
# ---------------------------------------------------------------------------------------------


class PPCFTC(AdaptiveBackstepping):
    """Adaptive fault-tolerant prescribed-performance controller (Bai et al. 2025), batched.

    Parameters
    ----------
    env :
        An otter_gym env (single or vector, wrapped or not); only ``dt``, the nominal
        parameters and the actuator limits are read.
    preset : {"default", "si", "paper"}, optional
        ``"default"``/``"si"``: :class:`PPCFTCConfig()` (the SI tuning); ``"paper"``:
        :meth:`PPCFTCConfig.paper`.
    config : PPCFTCConfig, optional
        An explicit configuration (overrides ``preset``).

    Attributes (per batch entry, since the entry's episode start)
    ----------
    excursions_e, excursions_z2 : ndarray of int
        Steps at which the Remark-4 guard clamped ``e*`` / ``z2`` (an excursion of the
        controller's own bound or barrier).
    fault_detections : ndarray of int
        Faults declared by the monitoring function; ``detection_time`` the last one [s].
    saturated_steps : ndarray of int
        Steps whose command was clipped by the elevator travel.
    theta_hat, varpi_hat : ndarray
        Current estimates ``ϑ̂`` (N, 4) and ``[ϖ̂0, ϖ̂1]`` (N, 2).
    diagnostics : dict of ndarray
        ``z1, z2, alpha1, alpha1_dot, u`` (unclipped command, rad), ``v``, ``gamma1``,
        ``gamma3``, ``wait`` at the last call, and the controller's own bounds ``upper``,
        ``lower`` [rad] for the next step.
    """

    stateful = True
    PARALLEL_THRESHOLD = 256

    def __init__(self, env, preset: str = "default", config: PPCFTCConfig | None = None):
        super().__init__(env)
        if config is None:
            if preset not in PRESETS:
                raise ValueError(f"preset must be one of {PRESETS}, got {preset!r}")
            config = PPCFTCConfig.paper() if preset == "paper" else PPCFTCConfig()
        elif not isinstance(config, PPCFTCConfig):
            raise ValueError(f"config must be a PPCFTCConfig, got {type(config).__name__}")
        self.config = config
        c = config
        # the second step (z2 barrier, compensation, adaptation): adaptive_core
        self._init_core(barrier=True)
        self._k = np.array([
            c.k1, c.lyapunov_weight, c.p0_rad, c.p_inf_rad, c.tp_s, float(c.p_order), c.alpha_upper,
            c.alpha_lower, c.lam_a_upper, c.lam_b_upper, c.lam_a_lower, c.lam_b_lower, c.iota_a, c.iota_b,
            c.sat_wait_ratio, c.detect_ratio, c.detect_margin, c.detect_z2_ratio, c.detect_leak_s,
            c.detect_cooldown_s, c.relax_kappa, c.relax_other_eta, c.sat_wait_tau_s, c.relax_min_eta,
        ], dtype=np.float64)  # fmt: skip
        assert self._k.size == N_K

    # -- state -------------------------------------------------------------------------------
    def _reset_state(self, n: int) -> None:
        super()._reset_state(n)
        self._X = np.zeros((n, N_X))
        self._CNT = np.zeros((n, N_C), dtype=np.int64)
        self._D = np.zeros((n, N_D))
        self._out = np.zeros((n, 2))
        self._kernel = _control_kernel_parallel if n >= self.PARALLEL_THRESHOLD else _control_kernel_serial

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        c = self.config
        e0 = obs[mask, ObsIndex.ERROR]
        # the clock starts at the observation's time (0 at a reset): scale e by p at that time
        # so a policy first called mid-episode starts at the fraction κ of its bound as well
        p_start = np.array([_performance_core(t, c.p0_rad, c.p_inf_rad, c.tp_s, c.p_order)[0]
                            for t in obs[mask, ObsIndex.TIME]])  # fmt: skip
        es0 = e0 / p_start
        up = e0 >= 0
        eta = global_initial_eta(es0, np.where(up, c.alpha_upper, c.alpha_lower), c.kappa)
        X = self._X
        X[mask] = 0.0
        X[mask, X_ETA_UP] = np.where(up, eta, 0.0)
        X[mask, X_ETA_LO] = np.where(up, 0.0, eta)
        X[mask, X_CLOCK] = obs[mask, ObsIndex.TIME]
        X[mask, X_RMIN] = np.abs(es0) / (np.where(up, c.alpha_upper, c.alpha_lower) + eta)
        X[mask, X_LAST_DET] = -np.inf
        X[mask, X_SIGMA] = 1.0
        super()._reset_entries(mask, obs)  # ϑ̂(0), ϖ̂(0), predicted surface position
        self._CNT[mask] = 0
        self._D[mask] = 0.0

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        self._kernel(obs, self._X, self._A, self._CNT, self._D, self._box, self._k, self._kc, self._out)
        return self._out

    # -- read-outs ---------------------------------------------------------------------------
    @property
    def excursions_e(self) -> NDArray[np.int64]:
        return self._CNT[:, C_EXC_E].copy()

    @property
    def excursions_z2(self) -> NDArray[np.int64]:
        return self._CNT[:, C_EXC_Z2].copy()

    @property
    def fault_detections(self) -> NDArray[np.int64]:
        return self._CNT[:, C_DET].copy()

    @property
    def saturated_steps(self) -> NDArray[np.int64]:
        return self._CNT[:, C_SAT].copy()

    @property
    def detection_time(self) -> NDArray[np.float64]:
        return self._X[:, X_LAST_DET].copy()

    def own_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The controller's own bounds ``(−p δ̲, p δ̄)`` [rad] for the next step."""
        c = self.config
        p = np.array([_performance_core(s, c.p0_rad, c.p_inf_rad, c.tp_s, c.p_order)[0] for s in self._X[:, X_CLOCK]])
        return -p * (c.alpha_lower + self._X[:, X_ETA_LO]), p * (c.alpha_upper + self._X[:, X_ETA_UP])

    @property
    def diagnostics(self) -> dict[str, NDArray[np.float64]]:
        names = ("z1", "z2", "alpha1", "alpha1_dot", "u", "v", "gamma1", "gamma3", "wait")
        out = {n: self._D[:, j].copy() for j, n in enumerate(names)}
        out["lower"], out["upper"] = self.own_bounds()
        return out
