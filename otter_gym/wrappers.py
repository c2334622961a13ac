"""Wrappers: a learned residual on top of an analytical base policy; a cost channel for safe RL.

:class:`ResidualPolicyWrapper` (single env) and :class:`ResidualPolicyVectorWrapper` (the
native vector env) turn the task into "correct the base controller":

* **action** — the agent's residual ``r ∈ [−1, 1]²``; the env receives
  ``clip(a_base + scale · r, −1, 1)``, where ``a_base`` is the base policy's normalised
  action.  ``scale = 0.1`` lets the residual move each segment by 10 % of the normalised
  range (≈ 1.4° down, 2.6° up): enough to reshape transients and to fight chatter, too little
  to undo the base controller's stabilisation while the agent is still random;
* **observation** — the env's 13 entries, then the base action (2 entries) and the measured
  envelope margin ``m = e/upper`` for e ≥ 0, ``e/(−lower)`` otherwise (clipped to [−2, 2];
  |m| < 1 inside), 16 entries in all.

The base policy sees the env's own observations and keeps its adaptive state per episode:
it is told ``episode_start`` at every reset (and resets itself on ``time_s == 0``).  The
shipped ``ppo-residual`` uses ``scale = 0.3`` (``baselines/configs/ppo-residual.yaml``) and
``rl-ftc`` ``scale = 2``: full authority, any action reachable from any base action.

:class:`CommandHistory` (single env) and :class:`CommandHistoryVector` (the native vector env)
give a memoryless agent what identifying a fault needs — the commands and how the aircraft
answered them: the observation gains, for each of the last ``steps`` control steps, the two
commanded segment actions and the measured pitch acceleration ``(q_k − q_{k−1})/dt`` (clipped to
±:data:`MAX_PITCH_ACCEL_RAD_S2`), oldest first; at an episode start the history holds the
starting action and zero acceleration.  :class:`HistoryBuffer` computes them, for the wrappers
and for a learned policy that was trained with them.

:class:`SafetyCost` gives the task in Safety-Gymnasium's convention for constrained RL:
``step`` returns ``(obs, reward, cost, terminated, truncated, info)`` with the cost

    ``cost = c + l · (steps the episode would still have run after this one)``,

``c = info["cost"]`` (1 outside the scored envelope, else 0) and ``l`` the loss-of-control
indicator: a crash costs as much as flying the rest of the episode outside the envelope, so a
cost budget cannot be met by ending the episode early.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

from .observation import OBSERVATION_NAMES, ObsIndex

__all__ = ["HISTORY_CHANNELS", "MAX_PITCH_ACCEL_RAD_S2", "RESIDUAL_OBSERVATION_NAMES", "CommandHistory",
           "CommandHistoryVector", "HistoryBuffer", "ResidualPolicyVectorWrapper", "ResidualPolicyWrapper",
           "SafetyCost", "augment_observation", "history_observation_names"]

RESIDUAL_OBSERVATION_NAMES = (*OBSERVATION_NAMES, "base_action_segment1", "base_action_segment2", "envelope_margin")
_EXTRA_LOW = np.array([-1.0, -1.0, -2.0], dtype=np.float32)
_EXTRA_HIGH = np.array([1.0, 1.0, 2.0], dtype=np.float32)


def _check_scale(scale: float) -> float:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 < scale <= 2.0:
        raise ValueError(f"residual scale must be a number in (0, 2], got {scale!r}")
    return float(scale)


def _replace_final_obs(final_obs: np.ndarray, ended: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``info["final_obs"]`` of a SAME_STEP autoreset with the ended rows replaced by ``rows`` ``(k, m)`` (a
    wrapper's observations of them), in the form it came in: a numeric ``(N, ·)`` array, 0 where no episode
    ended (the native vector env; the result is ``(N, m)`` float32), or an object array of rows (Gymnasium's
    ``SyncVectorEnv``)."""
    if final_obs.dtype == object:
        out = final_obs.copy()
        for k, i in enumerate(np.flatnonzero(ended)):
            out[i] = rows[k]
        return out
    out = np.zeros((final_obs.shape[0], rows.shape[-1]), dtype=np.float32)
    out[ended] = rows
    return out


def augment_observation(obs: np.ndarray, base_action: np.ndarray) -> np.ndarray:
    """The residual agent's observation: env observation, base action, envelope margin."""
    e = obs[..., ObsIndex.ERROR]
    side = np.where(e >= 0, obs[..., ObsIndex.BOUND_UPPER], -obs[..., ObsIndex.BOUND_LOWER])
    margin = np.clip(e / np.maximum(side, 1e-9), -2.0, 2.0)
    return np.concatenate([obs, base_action, margin[..., None]], axis=-1).astype(np.float32)


def _augmented_space(space: spaces.Box) -> spaces.Box:
    return spaces.Box(np.concatenate([space.low, _EXTRA_LOW]), np.concatenate([space.high, _EXTRA_HIGH]),
                      dtype=np.float32)  # fmt: skip


class ResidualPolicyWrapper(gym.Wrapper):
    """Single env: the agent's action is a scaled residual on top of ``base_policy``.

    Parameters
    ----------
    env : gym.Env
        An ``otter_gym/TwinOtterPitch-v0`` env.
    base_policy : object with ``predict``
        Typically ``otter_gym.policies.PPCFTC(env)``.
    scale : float
        Residual authority in normalised action units (see the module docstring).
    """

    def __init__(self, env: gym.Env, base_policy, scale: float = 0.1):
        super().__init__(env)
        self.base_policy = base_policy
        self.scale = _check_scale(scale)
        self.observation_space = _augmented_space(env.observation_space)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_names = RESIDUAL_OBSERVATION_NAMES
        self._base = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._base = np.asarray(self.base_policy.predict(obs, episode_start=np.array([True]))[0], dtype=np.float64)
        info["base_action"] = self._base.copy()
        return augment_observation(obs, self._base), info

    def step(self, action):
        r = np.asarray(action, dtype=np.float64)
        if r.shape != (2,) or not np.isfinite(r).all():
            raise ValueError(f"residual action must be 2 finite numbers, got {action!r}")
        applied = np.clip(self._base + self.scale * np.clip(r, -1.0, 1.0), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["applied_action"] = applied
        self._base = np.asarray(self.base_policy.predict(obs, episode_start=np.array([False]))[0], dtype=np.float64)
        info["base_action"] = self._base.copy()
        return augment_observation(obs, self._base), reward, terminated, truncated, info


class ResidualPolicyVectorWrapper(VectorWrapper):
    """The same for the native vector env (``AutoresetMode.NEXT_STEP``), batched.

    The base policy is called once per step on the whole batch; sub-environments that were
    reset in this step are flagged to it as ``episode_start``.
    """

    def __init__(self, env, base_policy, scale: float = 0.1):
        super().__init__(env)
        self.base_policy = base_policy
        self.scale = _check_scale(scale)
        self.single_observation_space = _augmented_space(env.single_observation_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_names = RESIDUAL_OBSERVATION_NAMES
        self._base = np.zeros((self.num_envs, 2))
        self._just_reset = np.ones(self.num_envs, dtype=np.bool_)

    def reset(self, *, seed=None, options=None):
        mask = None if not options else options.get("reset_mask")
        if mask is not None and not np.all(mask):
            # the base policy advances every batch entry on each call: a partial reset would step
            # the adaptive state of the entries that were not reset a second time
            raise ValueError(
                "ResidualPolicyVectorWrapper resets all sub-environments together; reset_mask with False "
                "entries is not supported (autoreset handles episode ends)"
            )
        obs, info = self.env.reset(seed=seed, options=options)
        start = np.ones(self.num_envs, dtype=np.bool_)
        self._base = np.asarray(self.base_policy.predict(obs, episode_start=start)[0], dtype=np.float64)
        self._just_reset[:] = False
        return augment_observation(obs, self._base), info

    def step(self, actions):
        r = np.asarray(actions, dtype=np.float64)
        if r.shape != (self.num_envs, 2) or not np.isfinite(r).all():
            raise ValueError(f"residual actions must be finite with shape ({self.num_envs}, 2), got {r.shape}")
        applied = np.clip(self._base + self.scale * np.clip(r, -1.0, 1.0), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        done = terminated | truncated
        same_step = "final_obs" in info
        if same_step:
            # SAME_STEP autoreset: this step's observation of a finished env is already its next
            # episode's first; its last one is in final_obs.  The base policy is not asked about
            # that last observation (its state has moved on to the new episode): the augmented
            # final observation carries the base action applied in this step instead.
            ended = info["_final_obs"]
            rows = augment_observation(np.stack(info["final_obs"][ended]), self._base[ended])
            info["final_obs"] = _replace_final_obs(info["final_obs"], ended, rows)
            started = done
        else:
            # NEXT_STEP autoreset: sub-envs that ended last step were reset in this one
            started = self._just_reset
        self._base = np.asarray(self.base_policy.predict(obs, episode_start=started)[0], dtype=np.float64)
        self._just_reset = np.zeros_like(done) if same_step else done
        info["applied_action"] = applied
        return augment_observation(obs, self._base), reward, terminated, truncated, info


HISTORY_CHANNELS = ("command_segment1", "command_segment2", "pitch_accel")
"""What each past step of :class:`HistoryBuffer` holds (normalised actions; rad/s²)."""
MAX_PITCH_ACCEL_RAD_S2 = 20.0
"""Clip of the measured pitch acceleration feature: ~5× what full elevator gives at cruise, so
only sensor-noise spikes at the finest time steps reach it."""
MAX_HISTORY_STEPS = 100


def history_observation_names(steps: int, base: tuple[str, ...] = OBSERVATION_NAMES) -> tuple[str, ...]:
    """``base`` (the wrapped env's observation names), then ``<channel>_t-<k>`` for k = steps … 1
    (oldest first)."""
    return (*base, *(f"{c}_t-{k}" for k in range(steps, 0, -1) for c in HISTORY_CHANNELS))


class HistoryBuffer:
    """The last ``steps`` (command, command, measured pitch acceleration) triples of N episodes.

    Parameters
    ----------
    n : int
        Batch size.
    steps : int
        Past control steps kept, in [1, 100].
    dt : float
        Control step [s] (the env's ``dt``).
    """

    def __init__(self, n: int, steps: int, dt: float):
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 1 <= steps <= MAX_HISTORY_STEPS:
            raise ValueError(f"history steps must be an integer in [1, {MAX_HISTORY_STEPS}], got {steps!r}")
        self.steps, self.dt = int(steps), float(dt)
        self.buffer = np.zeros((n, self.steps, len(HISTORY_CHANNELS)))
        self.q_prev = np.zeros(n)

    def reset(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """Start the episodes of ``rows`` (bool mask) from their first observations ``obs[rows]``."""
        self.buffer[rows] = 0.0
        self.buffer[rows, :, 0] = obs[rows, ObsIndex.LAST_ACTION_1, None]
        self.buffer[rows, :, 1] = obs[rows, ObsIndex.LAST_ACTION_2, None]
        self.q_prev[rows] = obs[rows, ObsIndex.Q]

    def push(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """Append the step that led to ``obs[rows]`` (its command is the observation's last action)."""
        q = obs[rows, ObsIndex.Q].astype(np.float64)
        accel = np.clip((q - self.q_prev[rows]) / self.dt, -MAX_PITCH_ACCEL_RAD_S2, MAX_PITCH_ACCEL_RAD_S2)
        b = self.buffer[rows]
        b[:, :-1] = b[:, 1:]
        b[:, -1] = np.stack([obs[rows, ObsIndex.LAST_ACTION_1], obs[rows, ObsIndex.LAST_ACTION_2], accel], axis=-1)
        self.buffer[rows] = b
        self.q_prev[rows] = q

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with the history appended (float32, ``(N, 13 + 3·steps)``)."""
        return np.concatenate([obs, self.buffer.reshape(len(obs), -1)], axis=-1).astype(np.float32)

    def space(self, single: spaces.Box) -> spaces.Box:
        """The observation space of one env with the history appended."""
        lo = np.tile([-1.0, -1.0, -MAX_PITCH_ACCEL_RAD_S2], self.steps)
        return spaces.Box(np.concatenate([single.low, lo]).astype(np.float32),
                          np.concatenate([single.high, -lo]).astype(np.float32), dtype=np.float32)  # fmt: skip


class CommandHistory(gym.Wrapper):
    """Single env: the observation with the last ``steps`` commands and pitch accelerations
    (module docstring).

    Example
    -------
    >>> import gymnasium as gym, otter_gym
    >>> from otter_gym.wrappers import CommandHistory
    >>> env = CommandHistory(gym.make(otter_gym.ENV_ID, scenario="stuck"), steps=8)
    >>> env.reset(seed=0)[0].shape, env.observation_names[-1]
    ((37,), 'pitch_accel_t-1')
    """

    def __init__(self, env: gym.Env, steps: int = 8):
        super().__init__(env)
        self.history = HistoryBuffer(1, steps, env.unwrapped.dt)
        self.observation_space = self.history.space(env.observation_space)
        self.observation_names = history_observation_names(self.history.steps,
                                                           getattr(env, "observation_names", OBSERVATION_NAMES))
        self._one = np.ones(1, dtype=np.bool_)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.history.reset(self._one, obs[None])
        return self.history.observe(obs[None])[0], info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.history.push(self._one, obs[None])
        return self.history.observe(obs[None])[0], reward, terminated, truncated, info


class CommandHistoryVector(VectorWrapper):
    """The same for the native vector env, either autoreset mode: a row whose observation is an
    episode's first (``time_s == 0``) starts a fresh history; in ``SAME_STEP`` mode
    ``info["final_obs"]`` gets the ended episode's history appended too."""

    def __init__(self, env, steps: int = 8):
        super().__init__(env)
        self.history = HistoryBuffer(self.num_envs, steps, env.unwrapped.dt)
        self.single_observation_space = self.history.space(env.single_observation_space)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        # over a residual wrapper the history follows its 16 entries (obs, base action, margin)
        self.observation_names = history_observation_names(self.history.steps,
                                                           getattr(env, "observation_names", OBSERVATION_NAMES))

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        mask = None if not options else options.get("reset_mask")
        self.history.reset(np.ones(self.num_envs, dtype=np.bool_) if mask is None else mask, obs)
        return self.history.observe(obs), info

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        started = obs[:, ObsIndex.TIME] == 0.0
        if "final_obs" in info:  # SAME_STEP: the ended episodes' last step, pushed before they restart
            ended = info["_final_obs"]
            last = obs.copy()
            last[ended] = np.stack(info["final_obs"][ended])
            self.history.push(ended, last)
            features = self.history.observe(last)
            info["final_obs"] = _replace_final_obs(info["final_obs"], ended, features[ended])
        self.history.push(~started, obs)
        self.history.reset(started, obs)
        return self.history.observe(obs), reward, terminated, truncated, info


class SafetyCost(gym.Wrapper):
    """The env in Safety-Gymnasium's convention: ``step`` → ``(obs, reward, cost, terminated, truncated, info)``.

    ``cost`` is ``info["cost"]`` (1.0 while the true error is outside the scored envelope), and
    at a loss of control additionally the number of steps the episode would still have run
    (module docstring).  ``reward`` is the env's own.  ``reset`` is unchanged.

    Example
    -------
    >>> import gymnasium as gym, otter_gym
    >>> from otter_gym.wrappers import SafetyCost
    >>> env = SafetyCost(gym.make("otter_gym/TwinOtterPitch-v0"))
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
    >>> cost in (0.0, 1.0) or terminated
    True
    """

    def step(self, action):  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        cost = float(info["cost"])
        if terminated:  # a loss of control: the rest of the episode counts as outside
            base = self.env.unwrapped
            remaining = round((base.episode.duration_s - float(info["time"])) / base.dt)
            cost += max(remaining, 0)
        return obs, reward, cost, terminated, truncated, info
