"""``oracle``: the privileged bound row of the benchmark, not a competitor.

A controller that knows everything the others must not: the true state (no sensor noise),
the true aerodynamic coefficients (errors and icing included), the expected gust, the
surface positions and the exact effect of every active fault (an inverted or degraded servo, a range
limitation, an oscillation, the damaged coefficients; the sensor faults do not reach it: it reads the true
state).  It reads them through the
env's one privileged interface, ``env.unwrapped.privileged_state()``; nothing else in the
package calls it (``tests/test_oracle.py`` checks the source tree).  Its success rate is
what a controller can achieve on a suite's episodes: the benchmark shows it as the bound
row, and the suites are built so that it reaches at least 0.99 (``docs/SCORING.md``).

Control law, per aircraft and step (SI, radians)::

    e = θ − θr,  ė = q − θ̇r                                 (true θ, q; exact reference)
    q̇_d = θ̈r − 2ζω ė − ω² e                                 (second-order error dynamics)
    δ_d = ( q̇_d / k_m − Cm0(α + w_g/V, q) ) / Cm4            (pitch-moment inversion, true
                                                              coefficients, k_m = q̄Sc/Iy)

``Cm0`` is the pitch-moment coefficient without the elevator term (docs/MODEL.md).  The effective
elevator ``δ = d1 u1 + d2 u2`` of the next step is affine in the actuator positions,
``u_j = A_j p_j + B_j`` (A_j the product of the segment's loss-of-effectiveness healths, 0 for
a jammed or floating surface with B_j its next rate-limited position).  The actuator is
inverted: the positions reachable in one step are ``p_j ± rate·dt`` within what the servo
lag can reach toward the stops, the δ they span is an interval, and ``δ_d`` is clipped to it.
The change of δ is shared between the working segments in proportion to the authority each
has in that direction, and each command is the one the servo lag turns into that position,
``c = p + (p' − p)/(1 − e^(−dt/τ))``.

``privileged_inputs`` names what it reads from the privileged interface; each input left out is
replaced by what every controller has, so the row of an ablation says what that knowledge is
worth (``experiments/oracle_ablation.py``, docs/CONTROLLER.md §7.8): ``"state"`` (else the
measured V, α, θ, q of the observation, sensor noise included), ``"coefficients"`` (else the
nominal ones), ``"gust"`` (else 0) and ``"faults"`` (else healthy surfaces: gain 1, offset 0).
The servo positions are read in every variant: a model of the servo driven by the commands
gives them to any controller.

Tuning (``bandwidth_rad_s``, ``damping``) on the tuning seeds 100000+ only, like every other
policy.  Known approximation: with ``substeps > 1`` the servo is inverted as one step of
``dt`` (exact for the default ``substeps = 1``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from otter_gym.observation import OBS_HIGH, OBS_LOW, ObsIndex
from otter_gym.policies import Policy

from ._common import check_bool, check_number

__all__ = ["PRIVILEGED_INPUTS", "Oracle", "TrueSensors", "check_law"]

PRIVILEGED_INPUTS = ("state", "coefficients", "gust", "faults")
"""What the oracle can read from the privileged interface (all of it by default)."""


class Oracle(Policy):
    """Privileged feedback linearisation with the actuator and the true faults inverted.

    Parameters
    ----------
    env : otter_gym env (single or vector, possibly wrapped)
        The env whose episodes it flies: it reads that env's ``privileged_state()`` at every
        call, so ``predict`` must be given that env's current observation.
    bandwidth_rad_s : float, default 6.0, in (0, 50]
        ω of the error dynamics ``ë + 2ζω ė + ω² e = 0``.
    damping : float, default 1.0, in (0, 3]
        ζ of the error dynamics.
    max_rate_deg_s : float, default 12.0, in (0, 180]
        Largest error rate |ė| the law demands (large errors are removed at this rate).
    privileged_inputs : sequence of str, default all of :data:`PRIVILEGED_INPUTS`
        What it reads from the privileged interface; the rest is what every controller has (see
        the module docstring).  For ablations: the benchmark's oracle reads everything.

    Example
    -------
    >>> import gymnasium as gym, otter_gym
    >>> from baselines.oracle import Oracle
    >>> env = gym.make(otter_gym.ENV_ID, scenario="stuck")
    >>> obs, _ = env.reset(seed=3)
    >>> Oracle(env).predict(obs)[0].shape, Oracle(env, privileged_inputs=("faults",)).knows
    ((2,), ('faults',))
    """

    privileged = True
    """Reads the true faults: the benchmark marks it as an achievable bound, not a competitor."""

    def __init__(self, env: Any, bandwidth_rad_s: float = 6.0, damping: float = 1.0, max_rate_deg_s: float = 12.0,
                 privileged_inputs: Sequence[str] = PRIVILEGED_INPUTS):  # fmt: skip
        super().__init__(env)
        if isinstance(privileged_inputs, str) or not all(isinstance(k, str) for k in privileged_inputs):
            raise ValueError(f"privileged_inputs must be a sequence of names from {PRIVILEGED_INPUTS}, "
                             f"got {privileged_inputs!r}")  # fmt: skip
        unknown = sorted(set(privileged_inputs) - set(PRIVILEGED_INPUTS))
        if unknown:
            raise ValueError(f"unknown privileged_inputs {unknown}; allowed: {PRIVILEGED_INPUTS}")
        self.knows = tuple(k for k in PRIVILEGED_INPUTS if k in privileged_inputs)
        """The privileged inputs it reads, in the order of :data:`PRIVILEGED_INPUTS`."""
        base = getattr(env, "unwrapped", env)
        if not hasattr(base, "privileged_state"):
            raise ValueError(f"the oracle needs an otter_gym env with privileged_state(), got {type(env).__name__}")
        self._env = base
        self.bandwidth = check_number("bandwidth_rad_s", bandwidth_rad_s, 0.0, 50.0, low_open=True)
        self.damping = check_number("damping", damping, 0.0, 3.0, low_open=True)
        self.max_rate = check_number("max_rate_deg_s", max_rate_deg_s, 0.0, 180.0, low_open=True) * math.pi / 180
        p = self.plant.params
        act = self.plant.actuator
        self._d = np.array(p.d, dtype=np.float64)
        self._km_per_v2 = 0.5 * p.rho * p.S * p.c / p.Iy
        self._dmin, self._dmax = act.min_deflection_rad, act.max_deflection_rad
        tau = act.servo_time_constant_s
        self._lag = 1.0 - math.exp(-self.plant.dt / tau) if tau > 0 else 1.0
        self._max_move = act.rate_limit_rad_s * self.plant.dt
        self._nominal_coefficients = p.coefficient_array()

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        ps = self._env.privileged_state()
        x = ps["state"]
        if x.shape[0] != obs.shape[0]:
            raise ValueError(f"the oracle flies its own env's {x.shape[0]} aircraft; got {obs.shape[0]} observations")
        knows = self.knows
        if "state" not in knows:  # what the sensors say
            x = obs[:, [ObsIndex.V, ObsIndex.ALPHA, ObsIndex.THETA, ObsIndex.Q]]
        V, alpha, q = x[:, 0], x[:, 1], x[:, 3]
        coef = ps["coefficients"] if "coefficients" in knows else self._nominal_coefficients[None, :]
        gust = ps["expected_gust_mps"] if "gust" in knows else 0.0
        e = x[:, 2] - obs[:, ObsIndex.THETA_REF]
        edot = q - obs[:, ObsIndex.THETA_REF_DOT]
        w, z = self.bandwidth, self.damping
        # cascade: the error-rate demand saturates smoothly at max_rate, so a large initial
        # error is removed at a bounded pitch rate (a linear law would pitch at ~36°/s from
        # 20° and push α beyond the credible range); for small e it is ë + 2ζω ė + ω² e = 0
        w_in, w_out = 2.0 * z * w, w / (2.0 * z)
        edot_d = -self.max_rate * np.tanh(w_out * e / self.max_rate)
        qdot_d = obs[:, ObsIndex.THETA_REF_DDOT] - w_in * (edot - edot_d)
        a = alpha + gust / V
        cm0 = coef[:, 9] * a + coef[:, 10] * a * a + coef[:, 11] + coef[:, 13] * q
        delta_d = (qdot_d / (self._km_per_v2 * V * V) - cm0) / coef[:, 12]

        # the next step's effective elevator is affine in the actuator positions p
        p = ps["actuator_position"]
        lag, max_move, low, high, sign = self._lag, self._max_move, self._dmin, self._dmax, 1.0
        if "faults" in knows:
            gain = ps["effectiveness_next"] * self._d  # ∂δ/∂p_j
            offset = ps["offset_next"]
            lag, max_move, low, high, sign = self._servo(ps)
        else:  # healthy surfaces
            gain = np.broadcast_to(self._d, p.shape)
            offset = np.zeros_like(p)
        delta_hold = (gain * p).sum(axis=1) + (offset * self._d).sum(axis=1)
        up = np.minimum(max_move, lag * (high - p))  # reachable moves, ≥ 0 (p inside [low, high])
        down = np.maximum(-max_move, lag * (low - p))  # ≤ 0
        need = delta_d - delta_hold
        room = np.where(need[:, None] >= 0.0, up, down)  # each segment's move in that direction
        authority = (gain * room).sum(axis=1)
        frac = np.divide(need, authority, out=np.zeros_like(need), where=np.abs(authority) > 1e-12)
        frac = np.clip(frac, 0.0, 1.0)
        p_next = p + frac[:, None] * room
        cmd = np.clip(p + (p_next - p) / lag, low, high)
        return self.plant.actuator.to_action(sign * cmd)

    def _servo(self, ps: dict[str, NDArray[np.float64]]) -> tuple[NDArray[np.float64], ...]:
        """Each segment's servo under its faults: the lag and the move one step allows (a degraded servo's),
        the actuator positions that still move the surface (a range limitation's interval) and the sign the
        command takes (an inverted segment is commanded the mirror of where it should go, so it reaches
        only the mirror of the travel)."""
        tau = ps["servo_time_constant_s"]
        with np.errstate(divide="ignore"):
            lag = np.where(tau > 0.0, 1.0 - np.exp(-self.plant.dt / tau), 1.0)
        sign = ps["command_sign"]
        low = np.where(sign < 0.0, np.maximum(ps["position_low"], -self._dmax), ps["position_low"])
        high = np.where(sign < 0.0, np.minimum(ps["position_high"], -self._dmin), ps["position_high"])
        return lag, ps["rate_limit_rad_s"] * self.plant.dt, low, high, sign


def check_law(law: Any) -> str:
    """``law`` if it is a registry name of a non-privileged law (any but the oracle's), else ``ValueError``
    listing them (imports no policy)."""
    import baselines

    allowed = [k for k in baselines.KNOWN if k != "oracle"]
    if not isinstance(law, str) or law not in allowed:
        raise ValueError(f"law must be a registry name of a non-privileged law, one of {allowed}; got {law!r}")
    return law


class TrueSensors(Policy):
    """A non-privileged law flown on fault-free sensors: what a perfect sensor monitor would be worth.

    The law (any registry name but the oracle's) is given the observation with the measured
    ``V, α, θ, q`` (and the tracking error) replaced by the true state read from the privileged
    interface, plus, with ``noise=True``, white noise of the sensors' datasheet σ
    (:data:`otter_gym.sensors.SENSOR_NOISE_STD`).  So a sensor fault (bias, drift, freeze,
    delay) never reaches it while everything else does: the actuator faults, the damage, the
    gust.  Its row is a bound for a method that monitors the sensors of that law, not a
    competitor (``experiments/sensor_headroom.py``, docs/CONTROLLER.md §11).

    Parameters
    ----------
    env : otter_gym env (single or vector, possibly wrapped)
        The env whose episodes it flies (``predict`` must be given that env's current observation).
    law : str, default ``"ppc-ftc"``
        The registry name of the law flown (``baselines.make(law, env)``).
    noise : bool, default True
        Add the datasheet's sensor noise to the true state (False: the noise-free truth).
    seed : int, default 0
        Seed of the noise's own generator (the draws depend on the batch size, unlike the env's).

    Example
    -------
    >>> import gymnasium as gym, otter_gym
    >>> from baselines.oracle import TrueSensors
    >>> env = gym.make(otter_gym.ENV_ID, scenario="sensor", level=2)
    >>> obs, _ = env.reset(seed=3)
    >>> TrueSensors(env, law="indi").predict(obs)[0].shape
    (2,)
    """

    privileged = True
    """Reads the true state: the benchmark marks it as a bound, not a competitor."""
    stateful = True

    def __init__(self, env: Any, law: str = "ppc-ftc", noise: bool = True, seed: int = 0):
        super().__init__(env)
        import baselines
        from otter_gym.sensors import SENSOR_NOISE_STD

        check_law(law)
        base = getattr(env, "unwrapped", env)
        if not hasattr(base, "privileged_state"):
            raise ValueError(f"TrueSensors needs an otter_gym env with privileged_state(), got {type(env).__name__}")
        self._env = base
        self.law = baselines.make(law, env)
        self.noise = check_bool("noise", noise)
        self._std = np.asarray(SENSOR_NOISE_STD, dtype=np.float64)
        self._rng = np.random.default_rng(int(check_number("seed", seed, 0, 2**63 - 1, integer=True)))

    def _reset_state(self, n: int) -> None:
        self._starts = np.ones(n, dtype=np.bool_)

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        self._starts[mask] = True  # handed on to the law, which resets those entries itself

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        x = self._env.privileged_state()["state"]
        if x.shape[0] != obs.shape[0]:
            raise ValueError(f"TrueSensors flies its own env's {x.shape[0]} aircraft; got {obs.shape[0]} observations")
        if self.noise:
            x = x + self._rng.normal(size=x.shape) * self._std
        fed = obs.copy()
        fed[:, [ObsIndex.V, ObsIndex.ALPHA, ObsIndex.THETA, ObsIndex.Q]] = x
        fed[:, ObsIndex.ERROR] = x[:, 2] - obs[:, ObsIndex.THETA_REF]
        fed = np.clip(fed, OBS_LOW, OBS_HIGH)  # (the env clips its observations into the same space)
        action = self.law.predict(fed, episode_start=self._starts)[0]
        self._starts[:] = False
        return np.asarray(action, dtype=np.float64)
