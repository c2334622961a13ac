"""``otter_gym/TwinOtterPitch-v0``: the single-aircraft Gymnasium environment."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from ..scenarios import EpisodeSpec, LossOfControlLimits, Scenario
from ..validation import check_flag, check_real_array
from . import kernel as K
from .common import DEFAULT_REWARD_WEIGHTS, PlantConfig, PlantKnowledgeAttributes, active_faults
from .vector_env import FAULT_COLUMNS, pack_scenarios, scenario_arrays

ACTION_WHAT = "action (one command per elevator segment)"


def _row_value(column: np.ndarray) -> Any:
    """Row 0 of a vector info entry as the single env gives it, so that Gymnasium's ``SyncVectorEnv``
    stacks it back into the vector env's dtype: a (read-only) array for a block, np.int64 for an int
    (a Python int would stack as the platform's C long), a Python float or bool otherwise (a numpy
    bool is no ``np.number``: SyncVectorEnv would make an object array of it)."""
    if column.ndim > 1:
        return column[0]
    return column[0] if column.dtype == np.int64 else column[0].item()


class TwinOtterPitchEnv(PlantKnowledgeAttributes, gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    r"""Pitch-attitude tracking for a Twin Otter with randomized elevator faults.

    ## Description

    The longitudinal dynamics of the DHC-6 Twin Otter at 5000 m (Bai et al., *Aerospace*
    2025, 12(4), 311; ``docs/MODEL.md``) with two independently actuated elevator
    segments.  The task is to make the pitch angle θ track a reference θr while the tracking
    error e = θ − θr stays inside a prescribed envelope that starts wide enough for any
    initial error, shrinks in fixed time to ±0.5°, and widens at each fault onset.  Episodes
    are drawn from a scenario suite (``scenario=``): actuator faults (loss of effectiveness,
    stuck or floating segments), coefficient errors and icing drift, Dryden turbulence,
    sensor noise and random initial errors.  The controller never observes the faults.
    ``level=`` (or the ids ``otter_gym/TwinOtterPitch-L0-v0`` … ``-L2-v0``) picks a level of
    :mod:`otter_gym.levels`: level 0 is the suites above; levels 1 and 2 tighten the envelope
    (±0.25°, ±0.15°) and add range limitations, oscillatory failures, inverted and degraded servos,
    c.g. shifts, tail damage and sensor faults (``docs/MODEL.md`` §8a).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: one command per elevator segment, mapped onto the travel
    −26°…+14° (0 ↦ neutral, −1 ↦ −26° trailing edge up, +1 ↦ +14° trailing edge down).
    The surfaces follow through a 20 ms servo lag and a 40°/s rate limit (assumptions, see
    :class:`~otter_gym.dynamics.ActuatorParams`).  Out-of-range finite actions are clipped.

    | Num | Action                      | Min | Max |
    |-----|-----------------------------|-----|-----|
    | 0   | segment 1 command (d1 = 0.6)| -1  | 1   |
    | 1   | segment 2 command (d2 = 0.4)| -1  | 1   |

    ## Observation Space

    ``Box(float32, (13,))``; names in ``env.unwrapped.observation_names``.  Measured signals
    carry sensor noise when the episode has it.  Nothing reveals the faults: the envelope
    columns are the *nominal* envelope (a function of time and e(0) only, no relaxation at
    fault onsets), and an episode with a fault that has no effect (loss of effectiveness
    with health 1.0) gives bit-identical observations to the same episode without it.

    | Num | Observation              | Unit  | Min   | Max  |
    |-----|--------------------------|-------|-------|------|
    | 0   | airspeed V (measured)    | m/s   | 0     | 200  |
    | 1   | angle of attack α (meas.)| rad   | -π/2  | π/2  |
    | 2   | pitch angle θ (measured) | rad   | -π    | π    |
    | 3   | pitch rate q (measured)  | rad/s | -20   | 20   |
    | 4   | reference θr             | rad   | -π/2  | π/2  |
    | 5   | reference rate θ̇r        | rad/s | -10   | 10   |
    | 6   | reference accel. θ̈r      | rad/s²| -100  | 100  |
    | 7   | tracking error θ − θr (measured) | rad | -2π | 2π |
    | 8   | nominal envelope, lower  | rad   | -π    | 0    |
    | 9   | nominal envelope, upper  | rad   | 0     | π    |
    | 10  | time since reset         | s     | 0     | 1e4  |
    | 11  | last action, segment 1   | -     | -1    | 1    |
    | 12  | last action, segment 2   | -     | -1    | 1    |

    ## Rewards

    With the true error e, the envelope side h (upper for e ≥ 0, −lower otherwise), the
    margin m = |e|/h, the violation indicator c = ``info["cost"]``, the action change Δa and,
    at a loss of control, the number n_f of steps the episode would still have run (this one
    included; 0 otherwise):

    ``track(m) = 1 − m/2`` for m ≤ 1, ``½·exp(1 − m)`` beyond;
    ``r = track(m)·(1 − w_v·c) − w_c·|Δa|²/8 − w_l·n_f``,
    default ``(w_v, w_c, w_l) = (0.5, 0.1, 1.0)`` (``reward_weights=``).

    track is 1 for perfect tracking and 0.5 at the envelope's edge, and keeps a gradient
    beyond it (C¹ at m = 1; 0.25·e⁻¹ ≈ 0.09 at twice the width with the violation factor), so
    recovering from a post-fault excursion is rewarded step by step.  A loss of control costs
    w_l per step not flown — with w_l = 1 at least what flying on could have earned — so
    ending the episode never pays.  For constrained RL the cost is ``info["cost"]``;
    :class:`otter_gym.wrappers.SafetyCost` returns it in Safety-Gymnasium's six-tuple, a crash
    counting as the rest of the episode outside.

    ## Starting State

    Drawn from the scenario: a trim of the *true* (possibly mis-modelled) aircraft at the
    operating pitch θ_trim, with θ(0) = θr(0) + e(0), V, α at trim, q = 0 and both
    segments at the trim deflection.  ``reset(options=...)`` overrides any of
    ``initial_state``, ``initial_error_deg``, ``faults``, ``reference``, ``turbulence``,
    ``sensor_noise``, ``parameter_scale``, ``icing``, ``theta_trim_deg``, ``duration_s``
    (see :func:`otter_gym.scenarios.apply_options`).

    ## Episode End

    * Termination — loss of control: V outside 50–95 m/s, α outside −10°…15°, |θ| > 45° or
      a non-finite state; ``info["loss_of_control"]`` says which (a code, read by
      :func:`otter_gym.envs.loss_reason`).
    * Truncation — the scenario's duration (20 s by default) has elapsed.

    ## Info

    Numbers only, with the keys and dtypes of one row of the native vector env's info (one schema:
    Gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` stack them into the vector env's arrays, so
    ``gymnasium.wrappers.vector.NumpyToTorch`` converts them).  Every step and at reset:

    | key                          | type           | meaning                                              |
    |------------------------------|----------------|------------------------------------------------------|
    | time                         | float          | s                                                    |
    | reference                    | float          | θr [rad]                                             |
    | error                        | float          | true θ − θr [rad]                                    |
    | bound_lower, bound_upper     | float          | the *scored* envelope [rad]: widened at fault onsets |
    | cost                         | float          | 1.0 outside the scored envelope, else 0.0            |
    | loss_of_control              | np.int64       | 0 none, else a code into ``LOSS_REASONS``            |
    | state                        | float64 (4,)   | true [V, α, θ, q]                                    |
    | elevator                     | float64 (2,)   | applied deflections after faults, limits, lag [rad]  |
    | faults                       | float64 (4, 6) | active faults in onset order by ``FAULT_COLUMNS``    |
    | n_faults_active              | np.int64       | rows of ``faults`` in use (the rest are 0)           |

    ``FAULT_COLUMNS`` (:data:`otter_gym.envs.vector_env.FAULT_COLUMNS`): segment, kind
    (:data:`otter_gym.faults.KIND_CODE`), onset_s, health, ramp_s, angle_deg (NaN for none).

    At reset also ``scenario``, the drawn episode as numbers: ``theta_trim_deg``,
    ``initial_error_deg``, ``icing_severity``, ``icing_ramp_s``, ``turbulence_sigma_mps``,
    ``duration_s`` (float), ``n_faults``, ``rejected_fault_draws``, ``rejected_initial_errors``
    (np.int64), ``sensor_noise`` (bool), ``initial_state`` (4,), ``faults`` (4, 6), all of the
    episode's, and ``parameter_scale`` (14,) (float64, read-only).  The readable forms:
    :meth:`describe` (the episode dict, with the suite drawn and the reference), :meth:`active_faults`
    (the fault dicts), :func:`otter_gym.envs.fault_dicts` (the dicts of a kept info's packed rows) and
    :func:`otter_gym.envs.loss_reason`.  The key ``"episode"`` is left to Gymnasium's and SB3's
    episode statistics.

    ``light_info=True`` keeps only the scalars (``time``, ``reference``, ``error``,
    ``bound_lower``, ``bound_upper``, ``cost``, ``loss_of_control``), and leaves the blocks
    ``initial_state``, ``faults`` and ``parameter_scale`` out of ``scenario``, as the vector env's
    option does: for training loops that copy every info, as SB3's ``DummyVecEnv`` deep-copies
    each one every step (the arrays made that copy ~5× dearer).

    ## Arguments

    ``gym.make("otter_gym/TwinOtterPitch-v0", scenario="standard", render_mode=None,
    dt=0.01, substeps=1, params=None, actuator=None, limits=None, reward_weights=(0.5, 0.1, 1.0),
    max_duration_s=120.0, light_info=False, level=0)``.  ``level`` (0, 1 or 2) is the level whose suites a
    scenario name picks from (a :class:`~otter_gym.scenarios.Scenario` of your own is used as given).
    ``scenario``, ``params``, ``actuator`` and ``limits`` also take
    the dict of their fields (``dataclasses.asdict``, nested for a ``Scenario``), the form
    ``env.spec.to_json()`` writes, so ``gym.make(EnvSpec.from_json(env.spec.to_json()))``
    rebuilds the same env.

    ## Rendering

    ``render_mode="rgb_array"``: a 560×240 frame (the aircraft at its attitude with both
    elevator segments, and the error inside the scored envelope so far) drawn with numpy in
    about 2 ms; ``metadata["render_fps"]`` is ``1/dt`` (100), one frame per step, so
    ``gymnasium.wrappers.RecordVideo`` plays in real time (a 20 s episode records in about 10 s
    here).  ``render_mode="human"``: the labelled matplotlib figure in a window, at most 25
    frames per simulated second.  The vector env draws sub-environment 0 (``"rgb_array"``).

    ## Example

    >>> import gymnasium as gym, otter_gym
    >>> env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="stuck")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, int(info["scenario"]["n_faults"]), env.unwrapped.describe()["scenario"]
    ((13,), 1, 'stuck')
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> 0.0 < reward <= 1.0, info["cost"]
    (True, 0.0)

    ## Version History

    * v0 (this release): the physical fault model (jams and floats at the rate limit), the
      fault-blind observation, the post-fault hold of the scored envelope; the reward's tracking
      term with a gradient beyond the envelope and a crash penalty worth the steps not flown;
      ``info["scenario"]`` (was ``"episode"``); numeric vector-env info; ``render_fps = 1/dt``
      and the fast frame.  Earlier development builds are not supported.  Within v0: episodes are
      drawn by compiled code (``otter_gym.sampling``; every episode of every seed is the one the
      Python draw gave, checked on 3 600 episodes of nine scenarios) and the noise is drawn per
      step, not in chunks of 256 steps: an episode started by ``reset(seed=...)`` is unchanged,
      but an autoreset now continues the generator right after the noise the last episode used,
      so the second and later episodes of an unseeded stream differ from earlier builds.  Also
      within v0: the vector env's ``info["faults"]``, ``info["n_faults_active"]`` and
      ``info["scenario"]`` arrays are read-only and reused once nothing refers to them (an info
      that is kept never changes; copy an array to write to it).  Also within v0: the sin and cos
      of the equations of motion and of the reference's sines are computed in arithmetic within
      1 ulp of the C library's (``otter_gym.jit_utils.sincos``), so that the vector env's RK4 runs
      vectorised; trajectories agree with earlier builds to rounding (about 1e-15), and every
      scored table of the README came out the same.  Also within v0: levels 1 and 2 (``level=``, the
      ids ``TwinOtterPitch-L1-v0``, ``-L2-v0``) and the fault kinds beyond level 0; level-0 episodes are
      bit-identical to the build before them (``tests/test_levels.py`` hashes a block of every suite).
      Also within v0: the single env's info is numeric, one schema with the vector env's (issue 28):
      ``loss_of_control`` is a code into ``LOSS_REASONS`` (was None or the reason), ``faults`` the
      packed ``(4, 6)`` rows with ``n_faults_active`` (was a list of fault dicts) and ``scenario`` the
      vector env's numbers (was ``EpisodeSpec.describe()``, now :meth:`describe`), so ``SyncVectorEnv``
      and ``AsyncVectorEnv`` give numeric arrays; episodes, observations and rewards are unchanged.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    """``render_fps`` is one frame per control step (set per instance to ``1/dt``), so a video
    of every step plays in real time; ``"human"`` draws at most :data:`HUMAN_FPS` frames per
    simulated second."""
    HUMAN_FPS = 25

    def __init__(
        self,
        scenario: str | Scenario = "standard",
        render_mode: str | None = None,
        dt: float = 0.01,
        substeps: int = 1,
        params=None,
        actuator=None,
        limits: LossOfControlLimits | None = None,
        reward_weights: tuple[float, float, float] = DEFAULT_REWARD_WEIGHTS,
        max_duration_s: float = 120.0,
        light_info: bool = False,
        level: int = 0,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = PlantConfig(scenario, dt, substeps, params, actuator, limits, reward_weights, max_duration_s,
                                  level)
        self.light_info = check_flag("light_info", light_info)
        self.render_mode = render_mode
        self.observation_names = K.OBSERVATION_NAMES
        self.observation_space = spaces.Box(K.OBS_LOW, K.OBS_HIGH, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._batch = self.config.make_batch(1)
        self._active = np.ones(1, dtype=np.bool_)
        self._row0 = np.zeros(1, dtype=np.int64)
        self._obs = np.zeros((1, K.N_OBS), dtype=np.float32)
        self._info = np.zeros((1, K.N_INFO))
        self._reward = np.zeros(1)
        self._term = np.zeros(1, dtype=np.bool_)
        self._trunc = np.zeros(1, dtype=np.bool_)
        self._action = np.zeros((1, 2))
        self._step = self._batch.stepper(self._active, self._action, self._obs, self._info, self._reward,
                                         self._term, self._trunc)  # fmt: skip
        self.episode: EpisodeSpec | None = None
        self._ended = False
        self._time_zero = np.zeros(1)
        self._faults, self._n_faults = self._pack_faults(self._time_zero)  # (replaced at reset and fault onsets)
        self._renderer = None
        self._history: list[np.ndarray] = []
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.config.dt)}  # real time
        self._human_every = max(1, round(1.0 / (self.config.dt * self.HUMAN_FPS)))

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self._batch.generators.set(0, self.np_random)
        self.config.reset_rows(self._batch, self._row0, options)
        self.episode = self.config.episode(self._batch, 0)
        self._ended = False
        self._batch.observe(self._active, self._obs, self._info)
        if not self.light_info:
            self._faults, self._n_faults = self._pack_faults(self._time_zero)
        self._history = []
        info = self._make_info()
        # the vector env's numbers, row 0 (the readable dict is describe()); not "episode", which
        # belongs to Gymnasium's/SB3's episode statistics
        entries = pack_scenarios(self._batch, self._row0,
                                 scenario_arrays(1, self._batch.fault_table.shape[1], self.light_info))  # fmt: skip
        info["scenario"] = {key: _row_value(value) for key, value in entries.items()}
        self._record()
        if self.render_mode == "human":
            self.render()
        return self._obs[0].copy(), info

    def step(self, action: ArrayLike) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            # stepping on would integrate a lost aircraft (the state diverges) or run past the
            # scenario's duration: neither is an episode of this env
            raise RuntimeError("the episode has ended (terminated or truncated); call reset() before step()")
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
            # the usual action, checked without the general validator's copies (a third of the
            # step's Python time): a non-finite entry falls through to its error message
            a0, a1 = float(action[0]), float(action[1])
            if not (math.isfinite(a0) and math.isfinite(a1)):
                check_real_array(ACTION_WHAT, action, shape=(2,))
            self._action[0, 0], self._action[0, 1] = a0, a1
        else:
            self._action[0] = check_real_array(ACTION_WHAT, action, shape=(2,))
        self._step()  # (the kernel clips to [-1, 1])
        self._ended = bool(self._term[0] or self._trunc[0])
        if self._info[0, K.O_FAULT_EVENT] and not self.light_info:
            self._faults, self._n_faults = self._pack_faults(self._info[:, K.O_TIME])
        self._record()
        if self.render_mode == "human" and len(self._history) % self._human_every == 0:
            self.render()  # the matplotlib window: at most HUMAN_FPS frames per simulated second
        return self._obs[0].copy(), float(self._reward[0]), bool(self._term[0]), bool(self._trunc[0]), self._make_info()

    def _make_info(self) -> dict[str, Any]:
        row = self._info[0]
        values = row.tolist()  # Python floats in one call
        info = {
            "time": values[K.O_TIME],
            "reference": values[K.O_REF],
            "error": values[K.O_ERROR],
            "bound_lower": values[K.O_LOWER],
            "bound_upper": values[K.O_UPPER],
            "cost": values[K.O_COST],
            # a code into LOSS_REASONS (np.int64, the vector env's dtype); the batch keeps it as info[:, O_LOSS]
            "loss_of_control": self._batch.loss[0],
        }
        if not self.light_info:
            info["state"] = row[K.O_V:K.O_Q + 1].copy()
            info["elevator"] = row[K.O_ELEV1:K.O_ELEV2 + 1].copy()
            # a copy per info, as state and elevator (Gymnasium's env checker warns of infos sharing an array)
            info["faults"] = self._faults.copy()
            info["n_faults_active"] = self._n_faults
        return info

    def _pack_faults(self, t: np.ndarray) -> tuple[NDArray[np.float64], np.int64]:
        """The faults with onset <= ``t[0]``, packed as the vector env packs them (one row per fault in
        onset order by :data:`~otter_gym.envs.vector_env.FAULT_COLUMNS`, unused rows 0), and their number."""
        out = np.zeros((1, self._batch.fault_table.shape[1], len(FAULT_COLUMNS)))
        counts = np.zeros(1, dtype=np.int64)
        self._batch.active_faults(self._row0, t, out, counts)
        return out[0], counts[0]

    # -- readable forms of the numeric info ---------------------------------------------------
    def describe(self) -> dict:
        """The current episode as a dict (``EpisodeSpec.describe()``: the suite drawn, its reference,
        icing, turbulence level and faults by name), what ``info["scenario"]`` holds as numbers."""
        if self.episode is None:
            raise RuntimeError("call reset() before describe()")
        return self.episode.describe()

    def active_faults(self) -> list[dict]:
        """The faults whose onset has passed, as fault dicts (docs/API.md): ``info["faults"]`` readable
        (:func:`otter_gym.envs.fault_dicts` decodes a kept info's rows the same way)."""
        if self.episode is None:
            raise RuntimeError("call reset() before active_faults()")
        return active_faults(self.episode, float(self._info[0, K.O_TIME]))

    # -- privileged interface (the oracle's only) -----------------------------------------------
    def privileged_state(self) -> dict[str, np.ndarray]:
        """The true plant behind the current observation, for the privileged oracle only.

        No controller may read this (a test checks that only ``baselines/oracle.py`` calls
        it): it reveals the faults.  Arrays have a leading batch axis (1 here, ``num_envs``
        in the vector env):

        ================== ======== ===================================================
        key                shape    meaning
        ================== ======== ===================================================
        time               (N,)     simulated time [s]
        state              (N, 4)   true [V, α, θ, q] (SI, no sensor noise)
        actuator_position  (N, 2)   actuator (pre-fault) surface positions [rad]
        applied_deflection (N, 2)   applied deflections after the faults [rad]
        effectiveness_next (N, 2)   A in "applied = A·p + B" for the next step
        offset_next        (N, 2)   B: a jammed/floating surface's next position [rad]
        coefficients       (N, 14)  true aerodynamic coefficients now (errors, icing)
        expected_gust_mps  (N,)     expected vertical gust over the next step [m/s]
        ================== ======== ===================================================
        """
        if self.episode is None:
            raise RuntimeError("call reset() before privileged_state()")
        return self._batch.privileged(self._info)

    # -- rendering ----------------------------------------------------------------------------
    def _record(self) -> None:
        if self.render_mode is not None:
            self._history.append(self._info[0].copy())

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self.episode is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from .rendering import PitchRenderer, RasterRenderer

            self._renderer = (RasterRenderer(self.actuator) if self.render_mode == "rgb_array"
                              else PitchRenderer(self.render_mode, self.actuator))  # fmt: skip
        return self._renderer.draw(np.asarray(self._history), self.episode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures do not pickle; re-created on demand
        del state["_step"]  # bound to this object's buffers; rebuilt on unpickling
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._step = self._batch.stepper(self._active, self._action, self._obs, self._info, self._reward,
                                         self._term, self._trunc)  # fmt: skip
