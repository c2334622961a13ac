"""Atmospheric turbulence, sensor noise and slow parameter drift (icing).

Turbulence — Dryden vertical gust (MIL-F-8785C).  The spectrum
``Φ_w(ω) = σ_w² (L_w/(πV)) (1 + 3(L_w ω/V)²)/(1 + (L_w ω/V)²)²`` is realised by the
shaping filter ``H(s) = σ_w √T (1 + √3 T s)/(1 + T s)²`` with ``T = L_w/V`` driven by
unit-intensity white noise; its stationary standard deviation is exactly ``σ_w`` (a test
checks it).  The filter is discretised exactly (zero-order hold on the noise, Van Loan's
method) at the control step, at the constant reference airspeed ``V_ref``: the frozen-
turbulence, constant-speed approximation customary for gust response, which is accurate
while V stays in the credible 50–95 m/s band.  The gust enters the aerodynamics as
``α_aero = α + w_g/V``.

At 5000 m the scale length is ``L_w = 533 m`` (1750 ft, the medium/high-altitude value).
Intensities ``σ_w`` (m/s) for the three levels follow the MIL-F-8785C high-altitude
exceedance curves at about 16 000 ft (probabilities 10⁻², 10⁻³, 10⁻⁵): light 1.5,
moderate 3.0, severe 6.0 — rounded; they are parameters, not claims of precision.

Sensor noise — white Gaussian on the measured V, α, θ, q with the standard deviations of
:data:`otter_gym.sensors.SENSOR_NOISE_STD` (typical of an air-data computer and a MEMS AHRS).

Icing — the coefficients named in :data:`ICING_COEFFICIENTS` lose a fraction of their
magnitude linearly over ``ramp_s`` seconds (the paper cites icing and heavy-rain studies as
the source of time-varying parameters): ``C(t) = C0 (1 − severity·min(t/ramp_s, 1))``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm, solve_discrete_lyapunov

from .dynamics import COEFFICIENT_NAMES
from .sensors import SENSOR_NOISE_STD

__all__ = [
    "ICING_COEFFICIENTS",
    "SENSOR_NOISE_STD",
    "TURBULENCE_LEVELS",
    "DrydenFilter",
    "IcingSpec",
    "dryden_filter",
]


TURBULENCE_LEVELS: dict[str, float] = {"none": 0.0, "light": 1.5, "moderate": 3.0, "severe": 6.0}
"""Vertical gust intensity σ_w [m/s] per level."""

DRYDEN_SCALE_LENGTH_M = 533.0
"""L_w at 5000 m (1750 ft), MIL-F-8785C medium/high altitude."""


ICING_COEFFICIENTS: tuple[str, ...] = ("Cz1", "Cm1", "Cm4")
"""Coefficients that icing degrades: lift slope, pitch stiffness, elevator power."""
ICING_INDEX = np.array([COEFFICIENT_NAMES.index(name) for name in ICING_COEFFICIENTS])
"""Their positions in :data:`otter_gym.dynamics.COEFFICIENT_NAMES` (compiled code's form)."""
ICING_INDEX.flags.writeable = False


@dataclass(frozen=True)
class DrydenFilter:
    """Exact discrete Dryden filter: ``s⁺ = Ad s + Ld ξ``, ``w = C s``, ``ξ ~ N(0, I₂)``."""

    Ad: NDArray[np.float64]
    Ld: NDArray[np.float64]
    C: NDArray[np.float64]
    P0: NDArray[np.float64]
    """Stationary covariance of ``s``."""
    P0_chol: NDArray[np.float64]
    """Its lower Cholesky factor: an episode's initial gust state is ``P0_chol @ ξ``."""
    sigma: float

    def stationary_std(self) -> float:
        """Standard deviation of ``w`` in stationarity (equals ``sigma``)."""
        return float(np.sqrt(self.C @ self.P0 @ self.C))


@functools.lru_cache(maxsize=64)
def dryden_filter(sigma_w: float, dt: float, v_ref: float, scale_length: float = DRYDEN_SCALE_LENGTH_M) -> DrydenFilter:
    """The exact discretisation of the Dryden vertical-gust filter at step ``dt``.

    Continuous realisation (controllable canonical form of ``1/(1+Ts)²``):
    ``ṡ = A s + B ν``, ``A = [[0, 1], [−1/T², −2/T]]``, ``B = [0, 1]ᵀ``,
    ``w = σ√T/T² · [1, √3 T] s``.
    """
    if not (sigma_w >= 0 and dt > 0 and v_ref > 0 and scale_length > 0):
        raise ValueError("dryden_filter needs sigma_w >= 0, dt > 0, v_ref > 0, scale_length > 0")
    T = scale_length / v_ref
    A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = sigma_w * math.sqrt(T) / T**2 * np.array([1.0, math.sqrt(3.0) * T])
    # Van Loan: exp([[-A, BBᵀ], [0, Aᵀ]] dt) gives Ad and the exact noise covariance Qd
    M = np.zeros((4, 4))
    M[:2, :2] = -A
    M[:2, 2:] = B @ B.T
    M[2:, 2:] = A.T
    E = expm(M * dt)
    Ad = E[2:, 2:].T
    Qd = Ad @ E[:2, 2:]
    Qd = 0.5 * (Qd + Qd.T)
    Ld = np.linalg.cholesky(Qd + 1e-300 * np.eye(2))
    P0 = solve_discrete_lyapunov(Ad, Qd)
    P0 = 0.5 * (P0 + P0.T)
    arrays = (Ad, Ld, C, P0, np.linalg.cholesky(P0))
    for a in arrays:
        a.flags.writeable = False
    return DrydenFilter(*arrays, float(sigma_w))


@dataclass(frozen=True)
class IcingSpec:
    """Slow loss of magnitude of :data:`ICING_COEFFICIENTS` (0 severity = no icing)."""

    severity: float = 0.0
    """Fraction of magnitude lost at the end of the ramp, in [0, 0.5]."""
    ramp_s: float = 60.0
    """Seconds over which the loss builds up."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.severity) and 0.0 <= self.severity <= 0.5):
            raise ValueError(f"icing severity must be in [0, 0.5], got {self.severity!r}")
        if not (math.isfinite(self.ramp_s) and self.ramp_s > 0.0):
            raise ValueError(f"icing ramp_s must be > 0, got {self.ramp_s!r}")
