"""A classical three-axis PID for ``otter_gym/TwinOtter-v0`` (the whole-aircraft preview, issue 30).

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
them before). On a fresh block of 512 episodes (seed 200 000): no loss of control, 96.5 % of the episodes
never outside, the largest |θ − θr| after 8 s 0.86°, |φ − φr| 1.29°, |β| 0.82° (after the fix of the pitch
steps' draw; 96.3 % before it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from otter_gym.envs.sixdof_env import (
    DT,
    N_ACTIONS,
    SIXDOF_OBSERVATION_NAMES,
    TwinOtterVectorEnv,
    action_from_deflection,
    deflection_from_action,
)
from otter_gym.units import DEG, G0

__all__ = ["DEFAULT_GAINS", "SixDofGains", "SixDofPID"]

_I = {name: k for k, name in enumerate(SIXDOF_OBSERVATION_NAMES)}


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


class SixDofPID:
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

    def __init__(self, env, gains: SixDofGains = DEFAULT_GAINS):
        vec = getattr(env.unwrapped, "_vec", env.unwrapped)
        if not isinstance(vec, TwinOtterVectorEnv):
            raise ValueError(f"SixDofPID flies otter_gym/TwinOtter-v0, got {type(env.unwrapped).__name__}")
        self.gains = gains
        self._travel = vec.batch.travel
        self._state: dict[str, np.ndarray] | None = None

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        o = np.asarray(obs, dtype=np.float64)
        single = o.ndim == 1
        o = np.atleast_2d(o)
        n = o.shape[0]
        start = np.ones(n, dtype=bool) if self._state is None or self._state["trim"].shape[0] != n else (
            np.zeros(n, dtype=bool) if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(n))
        start |= o[:, _I["time"]] == 0.0
        if self._state is None or self._state["trim"].shape[0] != n:
            self._state = {"trim": np.zeros((n, N_ACTIONS)), "v0": np.zeros(n), "xi": np.zeros((n, 3))}
        s = self._state
        last = o[:, _I["last_elevator_1"]:_I["last_elevator_1"] + N_ACTIONS]
        s["trim"][start] = last[start]
        s["v0"][start] = o[start, _I["V"]]
        s["xi"][start] = 0.0
        g = self.gains
        trim_d = deflection_from_action(s["trim"][:, :5], self._travel)
        e_theta = o[:, _I["error_theta"]]
        e_phi = -o[:, _I["error_phi"]]  # φr − φ
        e_v = s["v0"] - o[:, _I["V"]]
        zone = g.integral_zone_rad
        s["xi"][:, 0] += DT * np.where(np.abs(e_theta) < zone, e_theta, 0.0)
        s["xi"][:, 1] += DT * np.where(np.abs(e_phi) < zone, e_phi, 0.0)
        s["xi"][:, 2] += DT * e_v
        v = np.maximum(o[:, _I["V"]], 1.0)
        phi, theta = o[:, _I["phi"]], o[:, _I["theta"]]
        # the body rates of a coordinated level turn at this bank: the dampers leave them alone
        q_turn = G0 * np.sin(phi) * np.tan(phi) * np.cos(theta) / v
        r_turn = G0 * np.sin(phi) * np.cos(theta) / v
        de = trim_d[:, 0] + g.k_theta * e_theta + g.k_q * (o[:, _I["q"]] - o[:, _I["theta_ref_dot"]] - q_turn) \
            + g.k_theta_i * s["xi"][:, 0]
        da = 0.5 * (trim_d[:, 2] - trim_d[:, 3]) + g.k_phi * e_phi + g.k_p * (o[:, _I["phi_ref_dot"]] - o[:, _I["p"]]) \
            + g.k_phi_i * s["xi"][:, 1]
        dr = trim_d[:, 4] + g.k_r * (o[:, _I["r"]] - r_turn) - g.k_beta * o[:, _I["beta"]]
        throttle = 0.5 * (s["trim"][:, 5] + 1.0) + g.k_v * e_v + g.k_v_i * s["xi"][:, 2]
        action = np.empty((n, N_ACTIONS), dtype=np.float32)
        action[:, :5] = action_from_deflection(np.column_stack([de, de, da, -da, dr]), self._travel)
        action[:, 5] = action[:, 6] = 2.0 * np.clip(throttle, 0.0, 1.0) - 1.0
        return (action[0] if single else action), None
