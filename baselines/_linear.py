"""Linear design tools of PID and LQR: the nominal linearisation with both segments together,
zero-order-hold discretisation, the servo as an extra state, and discrete loop margins.

They use only the nominal parameters and dt a designer knows
(:class:`otter_gym.dynamics.PlantKnowledge`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.signal import cont2discrete

from otter_gym.dynamics import TwinOtterParams, linearize

__all__ = ["discrete_margins", "elevator_model", "with_servo", "zoh"]


def elevator_model(theta_design: float, params: TwinOtterParams) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Linearised model with both segments commanded together: ``ẋ = A x + b δ``.

    Returns ``(A (4,4), b (4,), x_trim, δ_trim)`` where ``δ`` is the common segment deflection
    (``b = B @ [1, 1]``, the two segment columns summed).
    """
    lin = linearize(theta_design, params)
    return lin.A, lin.B @ np.ones(2), lin.x_trim, lin.u_trim


def zoh(A: NDArray, B: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` (scipy's ``cont2discrete``)."""
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(A.shape[0]), np.zeros_like(B)), dt, method="zoh")
    return Ad, Bd


def with_servo(A: NDArray, b: NDArray, tau: float) -> tuple[NDArray, NDArray]:
    """Append the first-order servo ``δ̇ = (δc − δ)/τ`` as a fifth state (``τ = 0``: unchanged)."""
    if tau <= 0.0:
        return A, b.reshape(-1, 1)
    n = A.shape[0]
    As = np.zeros((n + 1, n + 1))
    As[:n, :n] = A
    As[:n, n] = b
    As[n, n] = -1.0 / tau
    bs = np.zeros((n + 1, 1))
    bs[n, 0] = 1.0 / tau
    return As, bs


def discrete_margins(L: callable, dt: float, n: int = 20000) -> dict[str, float]:
    """Gain (dB) and phase (deg) margins of a discrete loop ``L(z)`` (negative feedback, ``1 + L``).

    Evaluated on a log grid of ``ω ∈ [1e-3, π/dt)`` rad/s with ``z = e^{jωdt}``; crossovers are
    located by linear interpolation between grid points.  Gain margin: the smallest
    ``1/|L|`` where the phase crosses −180° (mod 360°) downwards, in dB.
    """
    w = np.logspace(-3, math.log10(0.999 * math.pi / dt), n)
    Lw = np.array([L(np.exp(1j * wi * dt)) for wi in w])
    mag = np.abs(Lw)
    ph = np.unwrap(np.angle(Lw))
    out = {"gain_margin_db": math.inf, "phase_margin_deg": math.inf, "crossover_rad_s": math.nan,
           "phase_crossover_rad_s": math.nan}  # fmt: skip
    # gain crossover |L| = 1 (take the highest-frequency one: the loop's bandwidth)
    idx = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if idx.size:
        i = idx[-1]
        f = (mag[i] - 1.0) / (mag[i] - mag[i + 1])
        phc = ph[i] + f * (ph[i + 1] - ph[i])
        pm = (math.degrees(phc) + 180.0) % 360.0
        out["phase_margin_deg"] = pm if pm <= 180.0 else pm - 360.0
        out["crossover_rad_s"] = float(w[i] + f * (w[i + 1] - w[i]))
    # phase crossovers: phase = −180° + k·360°
    k = np.floor((ph + math.pi) / (2 * math.pi))
    idx = np.flatnonzero(k[1:] != k[:-1])
    gms = []
    for i in idx:
        gms.append((-20.0 * math.log10(max(0.5 * (mag[i] + mag[i + 1]), 1e-300)), w[i]))
    if gms:
        gm = min(gms, key=lambda t: abs(t[0]))
        out["gain_margin_db"], out["phase_crossover_rad_s"] = float(gm[0]), float(gm[1])
    return out
