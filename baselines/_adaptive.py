r"""Shared configuration and policy scaffolding of the adaptive baselines.

``ppc-classic``, ``ppc-fixed-bound`` and ``abs-ftc`` are the reference controller
(:class:`otter_gym.policies.PPCFTC`, Bai et al. 2025) with a different *first* backstepping
step — a different error transformation / performance function, or none.  Everything after
``α1`` (the ``z2`` step, the fault compensation ``u = ϖ̂0 v/(bV²) + ϖ̂1``, the ϑ̂/ϖ̂ adaptation
with projection, rate bounds and anti-windup) is the reference's own code,
:func:`otter_gym.policies.adaptive_core.second_step`, so a comparison isolates the
performance function.

:class:`AdaptiveCoreConfig` holds the fields of that shared part; its defaults are *read from*
:class:`~otter_gym.policies.PPCFTCConfig` (one source of truth: change the reference's tuning
and the baselines follow).  :class:`AdaptiveBaseline` is the batched policy scaffolding: state
allocation, per-entry resets, the compiled kernel call and the read-outs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from otter_gym.policies import PPCFTCConfig
from otter_gym.policies.adaptive_core import AdaptiveBackstepping

__all__ = ["AdaptiveBaseline", "AdaptiveCoreConfig"]

_REF = PPCFTCConfig()


@dataclass(frozen=True)
class AdaptiveCoreConfig:
    """Fields shared with the reference controller (SI units, radians); defaults = PPCFTCConfig().

    Subclasses add the fields of their first step and validate them in :meth:`_validate`
    (call ``super()._validate()``).  A bad value raises ``ValueError`` naming the field and
    the allowed range.
    """

    k1: float = _REF.k1
    """Gain of the first backstepping step [1/s] (as in the reference)."""
    k2: float = _REF.k2
    """Gain of the second step on ``z2 = q − α1`` [1/s] (as in the reference)."""
    lyapunov_weight: float = _REF.lyapunov_weight
    """``c`` in ``V1 = ½ c z1²``: weight of the cross term ``c γ1 z1/γ3`` in ``v`` [units of z1⁻²·rad²/s²].

    Each baseline sets its default so that its small-error loop has the reference's
    stiffness (see the subclass)."""
    z2_barrier: bool = True
    """``True``: barrier Lyapunov function on ``z2`` (``V_b = (δ2² − z2²)^(−1/2)``, as the
    reference); ``False``: quadratic ``V2 = ½ z2²`` (classical adaptive backstepping)."""
    delta2_rad_s: float = _REF.delta2_rad_s
    """``δ2``: barrier of ``z2`` [rad/s] (unused without the barrier)."""
    guard_eps: float = _REF.guard_eps
    """Remark 4: transformed errors and ``z2`` are kept within ``(1 − ε)`` of their bounds [-]."""
    theta_hat0: tuple[float, float, float, float] | None = _REF.theta_hat0
    """``ϑ̂(0)`` [SI]; ``None`` = the nominal ``ϑ`` of the env's parameters."""
    gamma_theta: tuple[float, float, float, float] = _REF.gamma_theta
    """Diagonal of ``Γϑ`` [SI]."""
    theta_box_rel: float = _REF.theta_box_rel
    """Projection of ``ϑ̂``: half-width of the box around nominal, relative to ``|ϑ_nom|`` [-]."""
    theta_box_bias_rad_s2: float = _REF.theta_box_bias_rad_s2
    """Extra half-width of the box of the bias term ``ϑ3``, as a pitch acceleration at 75 m/s [rad/s²]."""
    varpi0_init: float = _REF.varpi0_init
    """``ϖ̂0(0)``: initial estimate of ``1/ζ`` [-]."""
    varpi1_init_rad: float = _REF.varpi1_init_rad
    """``ϖ̂1(0)``: initial estimate of the stuck-offset compensation [rad]."""
    gamma_varpi0: float = _REF.gamma_varpi0
    """``Γϖ0``: adaptation gain of ``ϖ̂0`` [SI]."""
    gamma_varpi1: float = _REF.gamma_varpi1
    """``Γϖ1``: adaptation gain of ``ϖ̂1`` [SI]."""
    varpi0_rate_max: float = _REF.varpi0_rate_max
    """Rate bound of ``ϖ̂0`` [1/s]."""
    varpi1_rate_max_rad_s: float = _REF.varpi1_rate_max_rad_s
    """Rate bound of ``ϖ̂1`` [rad/s]."""
    varpi0_max: float = _REF.varpi0_max
    """Projection: ``ϖ̂0 ∈ [1, varpi0_max]`` [-]."""
    varpi1_max_rad: float = _REF.varpi1_max_rad
    """Projection: ``|ϖ̂1| ≤ varpi1_max_rad`` [rad]."""
    freeze_adaptation_when_saturated: bool = _REF.freeze_adaptation_when_saturated
    """Anti-windup: no adaptation at steps whose command is clipped or cannot be followed."""
    adapt_tracking_tol_rad: float = _REF.adapt_tracking_tol_rad
    """Anti-windup: adaptation is also frozen while the command differs from the surface position
    predicted by the known actuator model by more than this [rad]."""

    def __post_init__(self) -> None:
        self._validate()

    # -- validation helpers ---------------------------------------------------------------------
    def _need(self, name: str, ok: bool, allowed: str) -> None:
        if not ok:
            raise ValueError(f"{type(self).__name__}.{name} must be {allowed}, got {getattr(self, name)!r}")

    def _number(self, name: str) -> float:
        v = getattr(self, name)
        self._need(name, isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                   "a finite number")  # fmt: skip
        return float(v)

    def _validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("theta_hat0", "gamma_theta"):
                if v is None and f.name == "theta_hat0":
                    continue
                self._need(f.name, isinstance(v, tuple) and len(v) == 4
                           and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                   for x in v), "a tuple of 4 finite numbers")  # fmt: skip
            elif isinstance(f.default, bool) or f.type in ("bool", bool):
                self._need(f.name, isinstance(v, bool), "a bool")
            elif f.type in ("int", int):
                self._need(f.name, isinstance(v, int) and not isinstance(v, bool), "an integer")
            else:
                self._number(f.name)
        for name in ("k1", "k2", "lyapunov_weight", "delta2_rad_s", "varpi0_rate_max", "varpi1_rate_max_rad_s",
                     "adapt_tracking_tol_rad"):  # fmt: skip
            self._need(name, getattr(self, name) > 0, "> 0")
        self._need("guard_eps", 0 < self.guard_eps < 0.5, "in (0, 0.5)")
        self._need("gamma_theta", all(g >= 0 for g in self.gamma_theta), "4 numbers >= 0")
        for name in ("gamma_varpi0", "gamma_varpi1", "theta_box_rel", "theta_box_bias_rad_s2", "varpi1_max_rad"):
            self._need(name, getattr(self, name) >= 0, ">= 0")
        self._need("varpi0_max", self.varpi0_max >= 1, ">= 1")
        self._need("varpi0_init", 1 <= self.varpi0_init <= self.varpi0_max, "in [1, varpi0_max]")
        self._need("varpi1_init_rad", abs(self.varpi1_init_rad) <= self.varpi1_max_rad,
                   "in [-varpi1_max_rad, varpi1_max_rad]")  # fmt: skip


class AdaptiveBaseline(AdaptiveBackstepping):
    """Batched scaffolding of the adaptive baselines (one compiled call per step for N aircraft).

    Subclasses define ``CONFIG`` (their config class), ``N_X`` (own float state columns),
    ``DIAG_NAMES`` (diagnostics columns), ``_KERNELS = (serial, parallel)`` with the signature
    ``kernel(obs, X, A, CNT, D, box, k, kc, out)``, :meth:`_pack` (their parameter vector ``k``)
    and :meth:`_reset_own`.  Counters ``CNT`` columns: 0 excursions of the own bound (guard
    clamp of the transformed error), 1 excursions of the ``z2`` barrier, 2 saturated steps.

    Parameters
    ----------
    env :
        An otter_gym env (single or vector, wrapped or not); only ``dt``, the nominal
        parameters and the actuator limits are read.
    config :
        An instance of the subclass's config class; ``None`` = its defaults.
    **overrides :
        Field values replacing those of ``config`` (e.g. ``PPCClassic(env, p0_rad=0.2)``).
    """

    CONFIG: type = AdaptiveCoreConfig
    N_X: int = 1
    DIAG_NAMES: tuple[str, ...] = ("z1", "z2", "alpha1", "alpha1_dot", "u", "v", "gamma1", "gamma3")
    PARALLEL_THRESHOLD = 256
    _KERNELS: tuple = ()

    def __init__(self, env, config=None, **overrides):
        super().__init__(env)
        if config is None:
            config = self.CONFIG(**overrides)
        elif not isinstance(config, self.CONFIG):
            raise ValueError(f"config must be a {self.CONFIG.__name__}, got {type(config).__name__}")
        elif overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        self._init_core(barrier=config.z2_barrier)
        self._k = np.ascontiguousarray(self._pack(), dtype=np.float64)

    # -- to implement -----------------------------------------------------------------------------
    def _pack(self) -> NDArray[np.float64]:
        raise NotImplementedError

    def _reset_own(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        """Initialise the own state ``self._X[mask]`` (already zeroed) from the first observation."""

    # -- Policy hooks --------------------------------------------------------------------------------
    def _reset_state(self, n: int) -> None:
        super()._reset_state(n)
        self._X = np.zeros((n, self.N_X))
        self._CNT = np.zeros((n, 3), dtype=np.int64)
        self._D = np.zeros((n, len(self.DIAG_NAMES)))
        self._out = np.zeros((n, 2))
        serial, parallel = self._KERNELS
        self._kernel = parallel if n >= self.PARALLEL_THRESHOLD else serial

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        super()._reset_entries(mask, obs)
        self._X[mask] = 0.0
        self._CNT[mask] = 0
        self._D[mask] = 0.0
        self._reset_own(mask, obs)

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        self._kernel(obs, self._X, self._A, self._CNT, self._D, self._box, self._k, self._kc, self._out)
        return self._out

    # -- read-outs -----------------------------------------------------------------------------------
    @property
    def excursions_e(self) -> NDArray[np.int64]:
        """Steps at which the guard clamped the transformed error (the own bound was reached)."""
        return self._CNT[:, 0].copy()

    @property
    def excursions_z2(self) -> NDArray[np.int64]:
        """Steps at which the ``z2`` barrier guard clamped ``z2``."""
        return self._CNT[:, 1].copy()

    @property
    def saturated_steps(self) -> NDArray[np.int64]:
        """Steps whose command was clipped by the elevator travel."""
        return self._CNT[:, 2].copy()

    @property
    def diagnostics(self) -> dict[str, NDArray[np.float64]]:
        """Values at the last call (``u`` is the unclipped command [rad]) and the own bounds."""
        out = {n: self._D[:, j].copy() for j, n in enumerate(self.DIAG_NAMES)}
        out["lower"], out["upper"] = self.own_bounds()
        return out

    def own_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The controller's own bounds ``(lower, upper)`` on ``e`` [rad] for the next step."""
        n = self._X.shape[0] if hasattr(self, "_X") else 0
        return np.full(n, -np.inf), np.full(n, np.inf)
