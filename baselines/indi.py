"""``indi``: incremental nonlinear dynamic inversion of the pitch-rate loop, θ outer loop.

INDI (Sieberling, Chu & Mulder 2010; Smeur, Chu & de Croon 2016; Grondman et al. 2018 for a
fixed-wing aircraft) inverts only the *increment* of the pitch acceleration the elevator
produces, and reads everything else — aerodynamics, faults, coefficient errors, icing — from
the measured angular acceleration.  That is what makes it fault tolerant with no fault model:
a segment that stops responding shows up as an acceleration that did not come, and the next
increment asks for more.  It reads only the observation (noisy V, θ, q) and the designer's
knowledge (dt, nominal parameters, the actuator), never the fault.

Per aircraft and step (SI, radians)::

    e = θ − θr
    q_c  = θ̇r − r_max·tanh(K_θ e / r_max)                     outer loop (bounded rate demand)
    ν    = θ̈r + K_q (q_c − q_f)                               desired pitch acceleration
    δ_c  = δ̂_f + (ν − q̇_f) / (b V²)                           the incremental inversion
    c    = δ̂ + (δ_c − δ̂) / (1 − e^(−dt/τ))  or  c = δ_c          servo lag inverted or not

``b V² = ρ S c Cm4 V²/(2 Iy)`` is the nominal elevator effectiveness at the measured airspeed
(docs/MODEL.md's strict-feedback form).  ``q_f`` and ``q̇_f`` come from a second-order low-pass
filter of the measured q (two first-order stages of time constant ``filter_s``; ``q̇_f`` is the
filtered q's backward difference); ``δ̂`` is the actuator model (lag, rate limit, travel) driven
by the policy's own commands, and ``δ̂_f`` the same model output through the same filter, so
that the acceleration and the deflection it is compared with have the same delay (the
synchronisation of Smeur et al.).  Both segments get the same command.

Tuning on the tuning seeds 100000–100199 only (200 episodes per suite), like the other
baselines; success stuck / compound and compound chatter (total variation, segment 1)::

    defaults below                         0.995 / 0.990   10.1 rad
    with the servo lag inverted            1.000 / 0.990   31.3 rad
    filter_s 0.01 (lag inverted)           1.000 / 0.990   62.7 rad
    filter_s 0.04 (lag inverted)           0.990 / 0.970   25.8 rad
    k_q 8 / 20 (lag inverted)              0.995 / 0.985,  1.000 / 0.980
    k_theta 2 / 4.5 (lag inverted)         1.000 / 0.990,  1.000 / 0.975
    k_theta 2 (lag not inverted)           0.995 / 0.985    8.4 rad

Inverting the lag buys one stuck episode in 200 for three times the chatter under sensor
noise; the default does not invert it.  Nominal and loe: 1.000 in every variant.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from otter_gym.observation import ObsIndex
from otter_gym.policies import Policy

from ._common import DEG, check_bool, check_number

__all__ = ["INDI"]


class INDI(Policy):
    """Incremental nonlinear dynamic inversion with a filtered angular-acceleration estimate.

    Parameters
    ----------
    env : otter_gym env (single or vector, possibly wrapped)
        Read for dt, the nominal parameters and the actuator only.
    k_theta : float, default 3.0, in (0, 50]
        Outer-loop gain from pitch error to pitch-rate demand [1/s].
    k_q : float, default 12.0, in (0, 200]
        Inner-loop gain from pitch-rate error to acceleration demand [1/s].
    max_rate_deg_s : float, default 12.0, in (0, 180]
        Largest pitch-rate demand relative to θ̇r [deg/s].
    filter_s : float, default 0.02, in (0, 1]
        Time constant of each of the two first-order stages filtering q (and δ̂).
    invert_lag : bool, default False
        Command through the inverse of the servo lag (faster, three times the chatter).
    """

    stateful = True

    def __init__(self, env: Any, k_theta: float = 3.0, k_q: float = 12.0, max_rate_deg_s: float = 12.0,
                 filter_s: float = 0.02, invert_lag: bool = False):  # fmt: skip
        super().__init__(env)
        self.k_theta = check_number("k_theta", k_theta, 0.0, 50.0, low_open=True)
        self.k_q = check_number("k_q", k_q, 0.0, 200.0, low_open=True)
        self.max_rate = check_number("max_rate_deg_s", max_rate_deg_s, 0.0, 180.0, low_open=True) * DEG
        self.filter_s = check_number("filter_s", filter_s, 0.0, 1.0, low_open=True)
        self.invert_lag = check_bool("invert_lag", invert_lag)
        dt = self.plant.dt
        act = self.plant.actuator
        self._a = 1.0 - math.exp(-dt / self.filter_s)  # one first-order stage per step
        tau = act.servo_time_constant_s
        self._lag = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        self._max_move = act.rate_limit_rad_s * dt
        self._b = self.plant.params.b  # ρ S c Cm4 / (2 Iy) < 0

    def _reset_state(self, n: int) -> None:
        # columns: q stage 1, q stage 2 (= q_f), previous q_f, δ̂, δ̂ stage 1, δ̂ stage 2 (= δ̂_f)
        self._s = np.zeros((n, 6))

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        q = obs[mask, ObsIndex.Q]
        act = self.plant.actuator
        # the surfaces start where the last action put them (the trim at reset)
        delta0 = act.to_deflection(obs[mask, ObsIndex.LAST_ACTION_1])
        self._s[mask] = np.stack([q, q, q, delta0, delta0, delta0], axis=1)

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        s, a, dt = self._s, self._a, self.plant.dt
        act = self.plant.actuator
        # filter q twice; the acceleration is the filtered q's backward difference
        s[:, 0] += a * (obs[:, ObsIndex.Q] - s[:, 0])
        s[:, 1] += a * (s[:, 0] - s[:, 1])
        q_f = s[:, 1]
        qdot_f = (q_f - s[:, 2]) / dt
        s[:, 2] = q_f
        delta_f = s[:, 5]  # the model deflection through the same filter (one step behind, as q̇_f)
        e = obs[:, ObsIndex.THETA] - obs[:, ObsIndex.THETA_REF]
        q_c = obs[:, ObsIndex.THETA_REF_DOT] - self.max_rate * np.tanh(self.k_theta * e / self.max_rate)
        nu = obs[:, ObsIndex.THETA_REF_DDOT] + self.k_q * (q_c - q_f)
        V = np.maximum(obs[:, ObsIndex.V], 1.0)
        delta_c = delta_f + (nu - qdot_f) / (self._b * V * V)
        delta_hat = s[:, 3]
        cmd = delta_hat + (delta_c - delta_hat) / self._lag if self.invert_lag else delta_c
        cmd = np.clip(cmd, act.min_deflection_rad, act.max_deflection_rad)
        # advance the actuator model with this command, then its filtered copy
        move = np.clip(self._lag * (cmd - delta_hat), -self._max_move, self._max_move)
        s[:, 3] = np.clip(delta_hat + move, act.min_deflection_rad, act.max_deflection_rad)
        s[:, 4] += a * (s[:, 3] - s[:, 4])
        s[:, 5] += a * (s[:, 4] - s[:, 5])
        u = act.to_action(cmd)
        return np.stack([u, u], axis=1)
