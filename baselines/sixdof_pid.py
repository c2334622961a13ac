"""A classical three-axis PID for ``otter_gym/TwinOtter-v0`` (the whole aircraft).

Per axis, from the observation only (SI, radians; the trim of the episode from the last-action columns
of the first observation, which hold the trim)::

    pitch:     δe = δe_trim + kθ·(θ − θr) + kq·(q − θ̇r) + kθi·∫(θ − θr)           (δe > 0 pitches the nose down)
    roll:      δa = δa_trim + kφ·(φr − φ) + kp·(φ̇r − p) + kφi·∫(φr − φ)           (δa > 0 rolls right)
    yaw:       δr = δr_trim + kr·(r − r_turn) − kβ·β                              (δr > 0 yaws left)
    throttle:  τ  = τ_trim + kV·(V0 − V) + kVi·∫(V0 − V)

with ``q_turn = g·sin φ·tan φ·cos θ / V`` and ``r_turn = g·sin φ·cos θ / V`` the body rates of a coordinated
level turn (the pitch damper ``kq`` acts on ``q − θ̇r − q_turn``), both elevator segments at δe and
the ailerons at ±δa (left down for a right roll).  The angles' integrators are conditional (frozen while
their error exceeds a zone), as in :class:`baselines.pid.PID`; the airspeed's is not.

Gains (:data:`DEFAULT_GAINS`): hand-tuned on 64 episodes of the tuning seeds (100 000 and up; docs/seeds.md)
by raising each loop's gain until its error fit its envelope. Two changes mattered most. The turn's pitch
rate taken out of the pitch damper lowered the steps outside after 8 s from 18 to 2 an episode. A
roll-rate gain of 3 instead of 1.6 ended the overshoots of the initial bank error (59 % of the episodes had
them before). Those figures are of the first references (1.5 s steps, 2.5 s roll-ins); on today's, the fresh
block 250 000 + i (1 000 episodes a suite, docs/seeds.md): no loss of control, 98.9 % of the nominal episodes
never outside, 98.5–98.9 % of the fault suites' (docs/environment.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from otter_gym.units import DEG, G0

from ._sixdof import OBS, SixDofPolicy, SpeedHold

__all__ = ["DEFAULT_GAINS", "SixDofGains", "SixDofPID"]


@dataclass(frozen=True)
class SixDofGains:
    """The PID's gains (rad of surface per rad of error, per rad/s, per rad·s; throttle per m/s)."""

    k_theta: float = 20.0
    k_q: float = 6.0
    k_theta_i: float = 30.0
    k_phi: float = 12.0
    k_p: float = 3.0
    k_phi_i: float = 3.0
    k_r: float = 1.0
    k_beta: float = 1.0
    k_v: float = 0.08
    k_v_i: float = 0.02
    integral_zone_rad: float = 2.0 * DEG
    """Each angle's integrator runs only while its error is below this (conditional integration)."""


DEFAULT_GAINS = SixDofGains()


class SixDofPID(SixDofPolicy):
    """The three-axis PID above for a single ``TwinOtter-v0`` or its native vector env (SB3's ``predict``).

    Example:
        >>> import gymnasium as gym, otter_gym
        >>> from baselines.sixdof_pid import SixDofPID
        >>> env = gym.make("otter_gym/TwinOtter-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> action, _ = SixDofPID(env).predict(obs)
        >>> action.shape
        (7,)
    """

    def __init__(self, env: Any, gains: SixDofGains = DEFAULT_GAINS):
        super().__init__(env)
        self.gains = gains
        self.speed = SpeedHold(gains.k_v, gains.k_v_i)

    def _reset_state(self, n: int) -> None:
        self._trim = np.zeros((n, 5))  # the surfaces' trim deflections
        self._xi = np.zeros((n, 2))  # the angles' integrals
        self.speed.reset_state(n)

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        self._trim[mask] = self.trim_deflections(obs[mask])
        self._xi[mask] = 0.0
        self.speed.reset_entries(mask, obs)

    def _act(self, o: NDArray[np.float64]) -> NDArray[np.float64]:
        g, trim_d, xi = self.gains, self._trim, self._xi
        e_theta = o[:, OBS["error_theta"]]
        e_phi = -o[:, OBS["error_phi"]]  # φr − φ
        zone = g.integral_zone_rad
        xi[:, 0] += self.dt * np.where(np.abs(e_theta) < zone, e_theta, 0.0)
        xi[:, 1] += self.dt * np.where(np.abs(e_phi) < zone, e_phi, 0.0)
        v = np.maximum(o[:, OBS["V"]], 1.0)
        phi, theta = o[:, OBS["phi"]], o[:, OBS["theta"]]
        # the body rates of a coordinated level turn at this bank: the dampers leave them alone
        q_turn = G0 * np.sin(phi) * np.tan(phi) * np.cos(theta) / v
        r_turn = G0 * np.sin(phi) * np.cos(theta) / v
        de = trim_d[:, 0] + g.k_theta * e_theta + g.k_q * (o[:, OBS["q"]] - o[:, OBS["theta_ref_dot"]] - q_turn) \
            + g.k_theta_i * xi[:, 0]
        da = 0.5 * (trim_d[:, 2] - trim_d[:, 3]) + g.k_phi * e_phi \
            + g.k_p * (o[:, OBS["phi_ref_dot"]] - o[:, OBS["p"]]) + g.k_phi_i * xi[:, 1]
        dr = trim_d[:, 4] + g.k_r * (o[:, OBS["r"]] - r_turn) - g.k_beta * o[:, OBS["beta"]]
        return self.actions(np.column_stack([de, de, da, -da, dr]), self.speed(o, self.dt))
