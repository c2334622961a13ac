"""Shared pieces of the classical baselines: nominal trim feedforward and keyword checks.

Nothing here reads the episode: only the nominal parameters, the actuator and dt a designer
knows (:class:`otter_gym.dynamics.PlantKnowledge`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from otter_gym.dynamics import TwinOtterParams, trim
from otter_gym.observation import ObsIndex
from otter_gym.policies.base import Policy
from otter_gym.units import DEG
from otter_gym.validation import check_flag, check_real

#: θ grid of the tabulated nominal trim [rad].  Above ≈ 9.1° the nominal model has no trim
#: with positive dynamic pressure (docs/MODEL.md: every trim is a shallow descent), so θr beyond the
#: grid is clamped to its ends for the feedforward only.
TRIM_GRID_RAD = np.arange(-20.0, 9.0 + 1e-9, 0.05) * DEG


class TrimTable:
    """Nominal trim ``(V, α, δ)`` as a function of pitch, tabulated once and interpolated.

    ``trim(θ, p)`` (closed form) is evaluated on :data:`TRIM_GRID_RAD` with the *nominal*
    parameters at construction; lookups are ``np.interp`` (piecewise linear, 0.05° grid,
    interpolation error far below the sensor noise), so a batch of N references costs one
    vectorised call per step instead of N Python-level trim solutions.
    """

    def __init__(self, params: TwinOtterParams, grid_rad: NDArray[np.float64] = TRIM_GRID_RAD):
        tr = trim(grid_rad, params)
        self.grid = np.asarray(grid_rad, dtype=np.float64)
        self.V = np.asarray(tr.V)
        self.alpha = np.asarray(tr.alpha)
        self.delta = np.asarray(tr.delta)  # per segment == effective, both segments equal

    def __call__(self, theta: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        th = np.asarray(theta, dtype=np.float64)
        return (np.interp(th, self.grid, self.V), np.interp(th, self.grid, self.alpha),
                np.interp(th, self.grid, self.delta))  # fmt: skip


# the package's one validation of numbers and flags (kept under the names the baselines use)
check_number = check_real
check_bool = check_flag


def theta_at_alpha(alpha_rad: float, params: TwinOtterParams) -> float:
    """Trim pitch whose trim angle of attack is ``alpha_rad`` (nominal model; bisection on the table)."""
    table = TrimTable(params)
    a = table.alpha
    if not a.min() <= alpha_rad <= a.max():
        raise ValueError(
            f"design_alpha_deg must be within the nominal trim range [{a.min() / DEG:.2f}, {a.max() / DEG:.2f}] deg, "
            f"got {alpha_rad / DEG}"
        )
    order = np.argsort(a)
    th0 = float(np.interp(alpha_rad, a[order], table.grid[order]))
    # refine with the closed-form trim (secant), so the design point is exact, not interpolated
    lo, hi = th0 - 0.2 * DEG, th0 + 0.2 * DEG
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if trim(mid, params).alpha < alpha_rad:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


class TrimIntegralPolicy(Policy):
    """What PID and LQR share: nominal trim feedforward at the current reference (plus the
    inversion of θ̈r), saturation at the travel, and an integrator ``ξ`` of the pitch error with
    back-calculation anti-windup and conditional integration (frozen outside the zone).

    Subclasses call :meth:`_init_feedforward` in ``__init__`` and, in ``_act``, build their
    command from :meth:`_feedforward` and pass it to :meth:`_saturate_and_integrate`.
    """

    stateful = True

    def _init_feedforward(self, accel_feedforward: bool, tracking_time_s: float, integral_zone_rad: float) -> None:
        p = self.plant.params
        act = self.plant.actuator
        self._trim = TrimTable(p)
        self._dmin, self._dmax = act.min_deflection_rad, act.max_deflection_rad
        self._b = p.b  # ρScCm4/(2Iy) < 0
        self.accel_feedforward = accel_feedforward
        self.tracking_time_s = tracking_time_s
        self.integral_zone = integral_zone_rad
        self._xi = np.zeros(0)

    def _reset_state(self, n: int) -> None:
        self._xi = np.zeros(n)

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        self._xi[mask] = 0.0

    def _feedforward(self, obs: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
        """``(δ_ff, V_trim, α_trim)`` at the current reference (nominal model)."""
        V = obs[:, ObsIndex.V]
        Vt, at, ff = self._trim(obs[:, ObsIndex.THETA_REF])
        if self.accel_feedforward:
            Vs = np.maximum(V, 1.0)
            ff = ff + obs[:, ObsIndex.THETA_REF_DDOT] / (self._b * Vs * Vs)
        return ff, Vt, at

    def _saturate_and_integrate(self, cmd: NDArray, e: NDArray, integral_gain: NDArray | float) -> NDArray:
        """Clip ``cmd`` to the travel, advance ``ξ``; return the normalised action (N, 2).

        Back-calculation: ``ξ̇ = e + (sat − cmd)/(g Tt)`` with ``g`` the integral gain of ``ξ`` in
        ``cmd``; inside |e| < zone only (outside, neither e nor the bleed act, else the bleed
        alone would wind ξ against the proportional term and hold it).
        """
        sat = np.clip(cmd, self._dmin, self._dmax)
        g = np.asarray(integral_gain, dtype=np.float64)
        if np.any(g != 0.0):
            bleed = (sat - cmd) / (np.where(np.abs(g) > 1e-12, g, 1e-12) * self.tracking_time_s)
            inside = np.abs(e) < self.integral_zone
            self._xi = np.where(inside, self._xi + self.plant.dt * (e + bleed), self._xi)
        a = self.plant.actuator.to_action(sat)
        return np.stack([a, a], axis=-1)
