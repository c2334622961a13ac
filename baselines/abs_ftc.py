r"""Adaptive backstepping actuator-failure compensation without prescribed performance, batched.

Source family: X. Tang, G. Tao, S. M. Joshi, "Adaptive actuator failure compensation for
parametric strict feedback systems and an aircraft application", *Automatica* 39(11), 2003,
1975–1982 (adaptive backstepping whose control law carries adaptive estimates that absorb the
unknown failure pattern: effectiveness and stuck values); Bai et al. (2025) eq. 38 uses the
same compensation structure.  The original treats n-th order parametric strict-feedback
systems with several actuators; this is its second-order, one-command specialisation with the
reference's estimator (one gain estimate ϖ̂0 ≈ 1/ζ, one offset ϖ̂1).  docs/CONTROLLER.md §7.

Law (pitch channel of docs/MODEL.md, both segments commanded together)::

    z1 = e = θ − θr,     α1 = θ̇r − k1 z1,     α̇1 = θ̈r − k1 (q − θ̇r)   (exact: q is measured)
    z2 = q − α1,         v = −φᵀϑ̂ + α̇1 − k2 z2 − c z1,     u = ϖ̂0 v/(bV²) + ϖ̂1

with ``V = ½ c z1² + ½ z2² + ½ϑ̃ᵀΓϑ⁻¹ϑ̃ + ζϖ̃0²/(2Γϖ0) + ζϖ̃1²/(2Γϖ1)`` and the gradient laws
``ϑ̂̇ = Γϑ φ z2``, ``ϖ̂̇0 = −Γϖ0 z2 v``, ``ϖ̂̇1 = −Γϖ1 z2 bV²`` — the reference's adaptation with
``γ3 = 1``.  Everything after ``α1`` is the reference's own code
(:func:`otter_gym.policies.adaptive_core.second_step`, quadratic mode): projection, rate bounds
and anti-windup included, so the comparison isolates the absence of a performance bound.

Choices (ours): the quadratic ``V2`` of Tang et al. by default (``z2_barrier=False``; ``True``
gives the reference's barrier); adaptation gains, projection and anti-windup as the reference.
Gains: ``k1 = 2 s⁻¹`` (the reference's), ``k2 = 15 s⁻¹``, ``c = 9 s⁻²`` — the small-error loop
``ë + (k1 + k2) ė + (k1 k2 + c) e ≈ 0`` has ωn ≈ 6.2 rad/s, ζ ≈ 1.4.  Picked by a grid
(k1 ∈ {0.7, 1, 1.5, 2}, k2 ∈ {6, 10, 15}, c ∈ {9, 20, 36}; 100 episodes each of
nominal/loe/stuck/compound on the tuning seeds 100000…100099 plus the paper's six offsets).
Matching the reference's small-signal stiffness instead (``c = 36 s⁻²``, ``k2 = 10``) overshoots
the scored envelope from the large offsets: without a performance bound shaping the transient,
a saturated large-error response overshoots by up to 4° (success on nominal 0.53 vs 1.0).
There is no bound to leave, so no guard on ``z1`` (``excursions_e`` stays 0); :meth:`own_bounds` is ``(−∞, ∞)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from otter_gym.policies.adaptive_core import (
    batch_loops,
    read_observation_jit,
    second_step_and_outputs_jit,
)

from ._adaptive import AdaptiveBaseline, AdaptiveCoreConfig

__all__ = ["AdaptiveBacksteppingFTC", "AdaptiveBacksteppingFTCConfig"]


@dataclass(frozen=True)
class AdaptiveBacksteppingFTCConfig(AdaptiveCoreConfig):
    """Tuning of :class:`AdaptiveBacksteppingFTC` (SI, radians); shared fields: :class:`AdaptiveCoreConfig`."""

    k2: float = 15.0
    """Gain of the second step [1/s] (tuned, module docstring; the reference uses 10)."""
    lyapunov_weight: float = 9.0
    """``c`` in ``V1 = ½ c z1²``: stiffness of the cross term ``c z1`` [1/s²] (tuned, module docstring)."""
    z2_barrier: bool = False
    """Quadratic ``V2 = ½ z2²`` (Tang et al.); ``True``: the reference's barrier on ``z2``."""


K_K1, K_C = range(2)
N_K = 2


def _step_core(obs, own_state, adaptive, counters, diag, box, k, kc, out, i):
    V, al, q, thr_d, thr_dd, e, _ = read_observation_jit(obs, i)
    k1 = k[K_K1]
    alpha1 = thr_d - k1 * e
    alpha1_dot = thr_dd - k1 * (q - thr_d)
    second_step_and_outputs_jit(V, al, q, e, 1.0, alpha1, alpha1_dot, k[K_C] * e, adaptive, box, kc, counters, diag,
                                out, i)  # fmt: skip


class AdaptiveBacksteppingFTC(AdaptiveBaseline):
    """Adaptive backstepping failure compensation (Tang, Tao & Joshi 2003 family), no performance bound.

    Built like every adaptive baseline (``env``, ``config`` = a :class:`AdaptiveBacksteppingFTCConfig`, field
    overrides as keywords: :class:`~baselines._adaptive.AdaptiveBaseline`).

    Attributes: ``theta_hat``, ``varpi_hat``, ``saturated_steps``, ``excursions_z2`` (barrier mode
    only), ``diagnostics`` — as for the other adaptive policies.
    """

    CONFIG = AdaptiveBacksteppingFTCConfig
    N_X = 1
    _KERNELS = batch_loops(_step_core, __name__)

    def _pack(self) -> NDArray[np.float64]:
        c = self.config
        return np.array([c.k1, c.lyapunov_weight])
