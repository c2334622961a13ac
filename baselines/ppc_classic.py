r"""Conventional prescribed-performance control (Bechlioulis & Rovithakis 2008), adaptive, batched.

Source: C. P. Bechlioulis, G. A. Rovithakis, "Robust adaptive control of feedback linearizable
MIMO nonlinear systems with prescribed performance", *IEEE TAC* 53(9), 2008, 2090–2099 —
ref. [8] of Bai et al. (2025), whose first motivation is exactly this method's limit: it needs
``|e(0)| < p(0)``.  docs/CONTROLLER.md §7.

First step (the only part that differs from the reference :class:`~otter_gym.policies.PPCFTC`):

* exponential performance function ``p(t) = (p0 − p∞) e^(−l t) + p∞`` (B&R eq. 3);
* symmetric bound ``−p(t) < e(t) < p(t)`` (B&R with M̲ = M̄ = 1);
* transformation ``ξ = e/p``, ``z1 = ε = artanh ξ = ½ ln((1 + ξ)/(1 − ξ))`` (the inverse of
  B&R's ``S(ε) = tanh ε``);
* ``ż1 = γ1 (ė − ṗ ξ)`` with ``γ1 = ∂z1/∂e = 1/(p(1 − ξ²))``, so the virtual pitch-rate command
  ``α1 = θ̇r + ṗ ξ − k1 p (1 − ξ²) z1`` gives ``ż1 = −k1 z1 + γ1 z2``, and its exact derivative
  (``ξ̇ = (q − θ̇r − ṗ ξ)/p``, ``q`` measured)::

      α̇1 = θ̈r + p̈ ξ + ṗ ξ̇ − k1 (ṗ (1 − ξ²) z1 − 2 p ξ ξ̇ z1 + p ξ̇).

Second step, fault compensation, adaptation with projection, anti-windup: the reference's own
code (:func:`otter_gym.policies.adaptive_core.second_step`) with the cross term ``c γ1 z1``.
There is no monitoring function and no relaxation: the bound is fixed in advance.

**Infeasible start (documented behaviour).**  The method is defined only for
``|e(0)| < p(0)``.  When an episode starts with ``|e(0)| ≥ p0`` the policy

* emits one ``UserWarning`` per such reset (naming the entries and ``e(0)``; the env is not
  disturbed, and no ``RuntimeWarning`` or NaN is produced),
* sets ``infeasible_start[i] = True`` and ``status[i] == "infeasible-start"`` for the episode,
* and does **not** run the control law for that entry: it holds the action observed at the
  episode start (the env resets the surface to the nominal trim deflection, so this is
  "hold trim"), open loop, for the whole episode.  The benchmark scores that as the failure it is.

During the run, if the error reaches its bound (e.g. after a fault or while saturated) the
Remark-4 guard clamps ``|ξ|`` to ``1 − ε`` and counts an excursion
(``excursions_e``; ``status == "bound-left"``) — the transformation is never evaluated at or
beyond the boundary.

Choices (ours; the source is a general MIMO method): ``p0 = 6°`` so that the paper's small
offsets (−3°, 2°, 5°) start inside and the large ones (−15°, −7°, 8°) outside;
``p∞ = 0.3°`` (≈ the reference's final own bound 0.28–0.32°); ``l = 1 s⁻¹`` (the bound
reaches 0.5° by 3.4 s, within the scored 8 s, at a rate the elevator can follow from 5°);
the z2 barrier and all adaptive parts as in the reference; the weight ``c`` of ``V1 = ½ c z1²``
chosen so that the small-error loop has the reference's stiffness (below).

**The envelope is an input**, as for the reference (docs/SCORING.md, "Levels"; docs/CONTROLLER.md
§10): those numbers are level 0's, and the policy flies ``p∞`` × ``r_w`` and ``c`` × ``r_w²``
(:attr:`PPCClassic.design`), ``r_w`` the env's final half-width over level 0's
(:func:`~otter_gym.policies.ppc_ftc.envelope_ratios`): the final bound keeps its 0.6 of the scored
one, the small-error loop its stiffness.
"""

from __future__ import annotations

import math
import warnings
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

__all__ = ["PPCClassic", "PPCClassicConfig", "classic_virtual_control"]

_WARNED = [False]  # the infeasible-start warning has been shown in this process


@dataclass(frozen=True)
class PPCClassicConfig(EnvelopeScaledConfig):
    """Tuning of :class:`PPCClassic` (SI units, radians).  Shared fields: :class:`AdaptiveCoreConfig`.

    The envelope is an input (:class:`~otter_gym.policies.ppc_ftc.EnvelopeScaledConfig`; docs/SCORING.md,
    "Levels"): ``p_inf_rad`` and ``lyapunov_weight`` are level 0's and are flown × ``r_w`` and × ``r_w²``
    at the env's nominal envelope (``r_w``: its final half-width over level 0's; the family's rule,
    :meth:`~otter_gym.policies.ppc_ftc.EnvelopeScaledConfig._envelope_fields`); ``envelope_scaled=False``
    flies them as given.  ``p0_rad`` (the paper's offsets) and ``decay_rate`` (the elevator's pace; the
    scored initial convergence, 8 s, is every level's) are not tied to the envelope.
    """

    p0_rad: float = 6.0 * DEG
    """``p(0) = p0``: the initial bound; episodes with ``|e(0)| ≥ p0`` are infeasible [rad]."""
    p_inf_rad: float = 0.3 * DEG
    """``p∞``: the final bound [rad]; level 0's (0.6 of its ±0.5°), × ``r_w`` at the env's envelope."""
    decay_rate: float = 1.0
    """``l`` in ``e^(−l t)`` [1/s]."""
    lyapunov_weight: float = 8.6e-4
    """``c`` in ``V1 = ½ c z1²`` [rad²/s²].  Near ``e = 0`` the cross term is ``c e/(p² γ3)``; at
    ``p = p∞`` with ``γ3 = δ2⁻³`` this is a stiffness ``c/(p∞² γ3)`` ≈ 36 s⁻², the reference's
    ``c/(p∞² ᾱ⁴ γ3)`` at its defaults."""

    def _validate(self) -> None:
        super()._validate()
        for name in ("p0_rad", "p_inf_rad", "decay_rate"):
            self._need(name, getattr(self, name) > 0, "> 0")
        self._need("p_inf_rad", self.p_inf_rad <= self.p0_rad, "in (0, p0_rad]")
        self._need("p0_rad", self.p0_rad < math.pi / 2, "< pi/2")


# ---------------------------------------------------------------------------------------------
# scalar math (numpy-broadcastable and numba-compilable)
# ---------------------------------------------------------------------------------------------


def classic_virtual_control(xi, theta_ref_dot, theta_ref_ddot, q, p, p_dot, p_ddot, k1):
    """``(z1, γ1, α1, α̇1)`` of the artanh transformation at ``ξ = e/p``, ``|ξ| < 1`` (module docstring).

    Elementwise on floats and numpy arrays; compiled by numba for the policy.
    """
    om = 1.0 - xi * xi
    z1 = np.arctanh(xi)
    gamma1 = 1.0 / (p * om)
    alpha1 = theta_ref_dot + p_dot * xi - k1 * p * om * z1
    xi_dot = (q - theta_ref_dot - p_dot * xi) / p
    alpha1_dot = theta_ref_ddot + p_ddot * xi + p_dot * xi_dot - k1 * (
        p_dot * om * z1 - 2.0 * p * xi * xi_dot * z1 + p * xi_dot)  # fmt: skip
    return z1, gamma1, alpha1, alpha1_dot


_virtual_jit = numba.njit(cache=True, inline="always")(classic_virtual_control)

# own state columns
X_T0, X_INFEASIBLE, X_HOLD1, X_HOLD2 = 0, 1, 2, 3
N_X = 4
# packed parameters
K_K1, K_C, K_P0, K_PINF, K_L = range(5)
N_K = 5
# diagnostics


def _step_core(obs, own_state, adaptive, counters, diag, box, k, kc, out, i):
    if own_state[i, X_INFEASIBLE] != 0.0:  # the documented fallback: hold the action of the episode start
        out[i, 0] = own_state[i, X_HOLD1]
        out[i, 1] = own_state[i, X_HOLD2]
        return
    V, al, q, thr_d, thr_dd, e, t = read_observation_jit(obs, i)
    t -= own_state[i, X_T0]
    eps = kc[KC_EPS]
    lam = k[K_L]
    dp = k[K_P0] - k[K_PINF]
    ex = math.exp(-lam * t)
    p = dp * ex + k[K_PINF]
    p_dot = -lam * dp * ex
    p_ddot = lam * lam * dp * ex
    xi = clamp_counted_jit(e / p, 1.0 - eps, counters, i)
    z1, gamma1, alpha1, alpha1_dot = _virtual_jit(xi, thr_d, thr_dd, q, p, p_dot, p_ddot, k[K_K1])
    second_step_and_outputs_jit(V, al, q, z1, gamma1, alpha1, alpha1_dot, k[K_C] * gamma1 * z1, adaptive, box, kc,
                                counters, diag, out, i)  # fmt: skip


class PPCClassic(EnvelopeScaledPolicy, AdaptiveBaseline):
    """Conventional PPC (Bechlioulis & Rovithakis 2008) + the reference's adaptive compensation.

    Built like every adaptive baseline (``env``, ``config`` = a :class:`PPCClassicConfig`, field
    overrides as keywords: :class:`~baselines._adaptive.AdaptiveBaseline`); it flies :attr:`design`,
    ``config`` at the env's nominal envelope (:class:`PPCClassicConfig`).

    Attributes (per batch entry, since its episode start)
    ----------
    infeasible_start : ndarray of bool
        ``|e(0)| ≥ p0``: the law is not defined; the entry holds its initial action (module docstring).
    status : ndarray of str
        ``"ok"``, ``"infeasible-start"`` or ``"bound-left"`` (the guard had to clamp ``ξ``).
    excursions_e, excursions_z2, saturated_steps : ndarray of int
        Guard clamps of ``ξ`` / ``z2`` and steps clipped by the travel.
    theta_hat, varpi_hat, diagnostics, own_bounds() :
        As for :class:`~otter_gym.policies.PPCFTC`.
    """

    CONFIG = PPCClassicConfig
    N_X = N_X
    _KERNELS = batch_loops(_step_core, __name__)

    def _pack(self) -> NDArray[np.float64]:
        c = self.design
        k = np.array([c.k1, c.lyapunov_weight, c.p0_rad, c.p_inf_rad, c.decay_rate])
        assert k.size == N_K
        return k

    def _reset_own(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        own_state = self._own_state
        own_state[mask, X_T0] = obs[mask, ObsIndex.TIME]
        e0 = obs[mask, ObsIndex.ERROR]
        bad = np.abs(e0) >= self.design.p0_rad
        own_state[mask, X_INFEASIBLE] = bad.astype(np.float64)
        own_state[mask, X_HOLD1] = obs[mask, ObsIndex.LAST_ACTION_1]
        own_state[mask, X_HOLD2] = obs[mask, ObsIndex.LAST_ACTION_2]
        if bad.any() and not _WARNED[0]:  # once per process: the benchmark builds one per job
            _WARNED[0] = True
            idx = np.flatnonzero(mask)[bad]
            shown = ", ".join(f"{i}: {e / DEG:+.2f}°" for i, e in zip(idx[:5], e0[bad][:5]))
            more = f" (+{len(idx) - 5} more)" if len(idx) > 5 else ""
            warnings.warn(
                f"PPCClassic: initial error outside the performance bound |e(0)| < p0 = "
                f"{self.design.p0_rad / DEG:.2f}° "
                f"for {len(idx)} entr{'y' if len(idx) == 1 else 'ies'} [{shown}{more}]; conventional PPC is not "
                "defined there: these entries hold their initial action for the episode (see infeasible_start; "
                "this warning is shown once per process)",
                UserWarning,
                stacklevel=4,
            )

    @property
    def infeasible_start(self) -> NDArray[np.bool_]:
        """Per entry: the episode started with ``|e(0)| ≥ p0`` (the law is not run)."""
        return self._own_state[:, X_INFEASIBLE] != 0.0

    @property
    def status(self) -> NDArray[np.str_]:
        """Per entry: ``"infeasible-start"``, ``"bound-left"`` (ξ was clamped at least once) or ``"ok"``."""
        out = np.full(self._own_state.shape[0], "ok", dtype="<U16")
        out[self._counters[:, 0] > 0] = "bound-left"
        out[self.infeasible_start] = "infeasible-start"
        return out

    def performance(self, t) -> NDArray[np.float64]:
        """``p(t)`` [rad] at time ``t`` since the episode start."""
        c = self.design
        return (c.p0_rad - c.p_inf_rad) * np.exp(-c.decay_rate * np.asarray(t, float)) + c.p_inf_rad

    def own_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(−p, p)`` [rad] for the next step (time of the last observation + dt)."""
        if not hasattr(self, "_last_t"):
            return super().own_bounds()
        p = self.performance(self._last_t + self._kc[KC_DT])
        return -p, p

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        self._last_t = obs[:, ObsIndex.TIME] - self._own_state[:, X_T0]
        return super()._act(obs)
