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

import numpy as np
from numpy.typing import NDArray

from otter_gym.policies.adaptive_core import (
    N_CNT_COMMON,
    AdaptiveBackstepping,
    AdaptiveCoreConfig,
)

__all__ = ["AdaptiveBaseline", "AdaptiveCoreConfig"]

class AdaptiveBaseline(AdaptiveBackstepping):
    """Batched scaffolding of the adaptive baselines (one compiled call per step for N aircraft).

    Subclasses define ``CONFIG`` (their config class), ``N_X`` (own float state columns),
    ``DIAG_NAMES`` (diagnostics columns), ``_KERNELS = (serial, parallel)`` with the signature
    ``kernel(obs, own_state, adaptive, counters, diag, box, k, kc, out)``, :meth:`_pack` (their parameter vector ``k``)
    and :meth:`_reset_own`.  Counters ``CNT``: the adaptive family's layout (``adaptive_core``'s
    ``CNT_EXC_E``, ``CNT_EXC_Z2``, ``CNT_SAT``).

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
        """Initialise the own state ``self._own_state[mask]`` (already zeroed) from the first observation."""

    # -- Policy hooks --------------------------------------------------------------------------------
    def _reset_state(self, n: int) -> None:
        super()._reset_state(n)
        self._own_state = np.zeros((n, self.N_X))
        self._counters = np.zeros((n, N_CNT_COMMON), dtype=np.int64)
        self._diag = np.zeros((n, len(self.DIAG_NAMES)))
        self._out = np.zeros((n, 2))
        serial, parallel = self._KERNELS
        self._kernel = parallel if n >= self.PARALLEL_THRESHOLD else serial

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        super()._reset_entries(mask, obs)
        self._own_state[mask] = 0.0
        self._counters[mask] = 0
        self._diag[mask] = 0.0
        self._reset_own(mask, obs)

    # -- read-outs (the counters' are AdaptiveBackstepping's) ---------------------------------------
    @property
    def diagnostics(self) -> dict[str, NDArray[np.float64]]:
        """Values at the last call (``u`` is the unclipped command [rad]) and the own bounds."""
        out = {n: self._diag[:, j].copy() for j, n in enumerate(self.DIAG_NAMES)}
        out["lower"], out["upper"] = self.own_bounds()
        return out

    def own_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The controller's own bounds ``(lower, upper)`` on ``e`` [rad] for the next step."""
        n = self._own_state.shape[0] if hasattr(self, "_X") else 0
        return np.full(n, -np.inf), np.full(n, np.inf)
