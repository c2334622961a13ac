"""The native batched vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from .. import sampling as S
from ..disturbances import TURBULENCE_LEVELS
from ..dynamics import COEFFICIENT_NAMES
from ..scenarios import EpisodeSpec, LossOfControlLimits, Scenario
from ..units import DEG
from ..validation import check_flag, check_real, check_real_array
from . import kernel as K
from .common import DEFAULT_REWARD_WEIGHTS, PlantConfig, PlantKnowledgeAttributes, active_faults
from .kernel import LOSS_REASONS

__all__ = ["FAULT_COLUMNS", "LOSS_REASONS", "TwinOtterPitchVectorEnv"]


FAULT_COLUMNS = ("segment", "kind", "onset_s", "health", "ramp_s", "angle_deg")
"""Columns of the packed fault rows ``info["faults"]`` and ``info["scenario"]["faults"]``
(``(num_envs, 4, 6)`` float64, one row per fault in order of onset, unused rows all 0):
``kind`` is :data:`otter_gym.faults.KIND_CODE` (1 loe, 2 stuck, 3 float; 0 = unused row),
``health`` is 1.0 for a stuck or floating segment, ``angle_deg`` NaN except for a jam at a
given angle (a stuck fault holding its position at onset has NaN, like ``None`` in its dict)."""

_SCENARIO_FLOATS = (("theta_trim_deg", S.E_THETA_TRIM, DEG), ("initial_error_deg", S.E_INITIAL_ERROR, DEG),
                    ("icing_severity", S.E_ICE_SEV, 1.0), ("icing_ramp_s", S.E_ICE_RAMP, 1.0),
                    ("turbulence_sigma_mps", S.E_TURB, 1.0), ("duration_s", S.E_DURATION, 1.0))  # fmt: skip
"""The float entries of ``info["scenario"]``: (name, episode-row column, divisor to its unit)."""
_SIGMA_ROW = [name for name, _, _ in _SCENARIO_FLOATS].index("turbulence_sigma_mps")  # σ, not the code
_TURBULENCE_SIGMA = np.array(list(TURBULENCE_LEVELS.values()))
_SCENARIO_INTS = {"n_faults": S.E_N_FAULTS, "rejected_fault_draws": S.E_REJECTED_FAULTS,
                  "rejected_initial_errors": S.E_REJECTED_E0}  # fmt: skip

_INFO_SCALARS = {
    "time": K.O_TIME,
    "reference": K.O_REF,
    "error": K.O_ERROR,
    "bound_lower": K.O_LOWER,
    "bound_upper": K.O_UPPER,
    "cost": K.O_COST,
}


class TwinOtterPitchVectorEnv(PlantKnowledgeAttributes, VectorEnv[NDArray[np.float32], NDArray[np.float32], Any]):
    """N Twin Otters advanced by one compiled call per step (numba, parallel over cores).

    Each sub-environment ``i`` has its own generator, seeded ``seed + i`` by
    ``reset(seed=seed)`` exactly as :class:`gymnasium.vector.SyncVectorEnv` seeds its copies,
    and runs the same transition as :class:`~otter_gym.envs.TwinOtterPitchEnv`, so the batch
    reproduces N single environments step for step and bit for bit (a test checks it).

    Autoreset follows Gymnasium 1.x.  ``autoreset_mode=AutoresetMode.NEXT_STEP`` (default):
    the step after an episode ends resets that sub-environment, returning its first
    observation with reward 0 and ``terminated = truncated = False``; that step's action is
    ignored.  ``AutoresetMode.SAME_STEP``: a sub-environment whose episode ends is reset in the
    same step; the returned observation is the new episode's first, and the last one is in
    ``info["final_obs"]`` (object array) with its info in ``info["final_info"]`` (masked).

    ``info`` holds numeric arrays over the batch (so array-converting wrappers such as
    ``gymnasium.wrappers.vector.NumpyToTorch`` work), each with its ``_key`` mask:
    ``state`` (N, 4), ``time``, ``reference``, ``error``, ``bound_lower``, ``bound_upper``,
    ``cost`` (N,), ``elevator`` (N, 2) as float64 (the single env's values);
    ``loss_of_control`` (N,) int64, a code into :data:`LOSS_REASONS` (0 = none, else the
    single env's reason ``LOSS_REASONS[code]``); ``n_faults_active`` (N,) int64 and
    ``faults`` (N, 4, 6) float64, the active faults packed by :data:`FAULT_COLUMNS`.  The
    nested dict ``scenario`` (masked by ``_scenario``, each entry by its own mask) describes
    the episodes drawn for the sub-environments reset in that call or step: ``theta_trim_deg``,
    ``initial_error_deg``, ``duration_s``, ``icing_severity``, ``icing_ramp_s``,
    ``turbulence_sigma_mps`` (N,) float64, ``initial_state`` (N, 4), ``parameter_scale``
    (N, 14) float64, ``sensor_noise`` (N,) bool, ``n_faults``, ``rejected_fault_draws``,
    ``rejected_initial_errors`` (N,) int64 and ``faults`` (N, 4, 6), all of the episode's
    faults.  ``light_info=True`` (the training path) leaves out ``state``, ``elevator``,
    ``faults`` and ``n_faults_active`` at every step, as the single env's option does, and the
    ``scenario`` blocks ``initial_state``, ``parameter_scale`` and ``faults`` at resets.  The readable forms
    of the single env are :meth:`describe` (the episode dict, ``EpisodeSpec.describe()``) and
    :meth:`active_faults` (the fault dicts).

    ``reset(options=...)`` applies the same options to every sub-environment, and accepts
    Gymnasium's ``reset_mask`` to reset only some (at least one, as SyncVectorEnv requires).
    ``np_random_seed`` and ``np_random`` are tuples over the sub-environments, as in
    :class:`gymnasium.vector.SyncVectorEnv`.  ``render_mode="rgb_array"`` draws sub-environment 0.

    Example
    -------
    >>> import numpy as np
    >>> from otter_gym.envs import TwinOtterPitchVectorEnv
    >>> envs = TwinOtterPitchVectorEnv(num_envs=4, scenario="compound")
    >>> obs, info = envs.reset(seed=100)
    >>> obs.shape, envs.describe(0)["scenario"]
    ((4, 13), 'compound')
    >>> obs, reward, terminated, truncated, info = envs.step(np.zeros((4, 2)))
    >>> reward.shape, info["loss_of_control"].dtype
    ((4,), dtype('int64'))
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario = "standard",
        render_mode: str | None = None,
        dt: float = 0.01,
        substeps: int = 1,
        params=None,
        actuator=None,
        limits: LossOfControlLimits | None = None,
        reward_weights: tuple[float, float, float] = DEFAULT_REWARD_WEIGHTS,
        max_duration_s: float = 120.0,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        light_info: bool = False,
    ):
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be AutoresetMode.NEXT_STEP or SAME_STEP, got {autoreset_mode!r}"
            ) from None
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode must be AutoresetMode.NEXT_STEP or SAME_STEP, got {mode!r}")
        self.metadata = {**self.metadata, "autoreset_mode": mode}  # render_fps (1/dt) is set below
        self.autoreset_mode = mode
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']} (the vector env "
                             f"draws sub-environment 0), got {render_mode!r}")  # fmt: skip
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.config = PlantConfig(scenario, dt, substeps, params, actuator, limits, reward_weights, max_duration_s)
        self.light_info = check_flag("light_info", light_info)
        self.metadata["render_fps"] = round(1.0 / self.config.dt)  # one frame per step: videos play in real time
        self._renderer = None
        self._history0: list[np.ndarray] = []  # sub-environment 0's info rows since its last reset (render)
        self.observation_names = K.OBSERVATION_NAMES
        self.single_observation_space = spaces.Box(K.OBS_LOW, K.OBS_HIGH, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._batch = self.config.make_batch(n)
        self._seeds: list[int] = []
        for i in range(n):
            rng, s = seeding.np_random(None)
            self._batch.generators.set(i, rng)
            self._seeds.append(int(s))
        self._episode_cache: dict[int, EpisodeSpec] = {}  # readable episodes, decoded on demand
        self._slots = self._batch.fault_table.shape[1]
        self._faults = np.zeros((n, self._slots, len(FAULT_COLUMNS)))  # active faults, packed
        self._n_faults = np.zeros(n, dtype=np.int64)
        self._published: tuple[np.ndarray, np.ndarray] | None = None  # read-only copies info hands out
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._started = False
        self._all_rows = np.ones(n, dtype=np.bool_)
        self._last_obs = np.zeros((n, K.N_OBS), dtype=np.float32)
        self._last_info = np.zeros((n, K.N_INFO))

    # -- gymnasium API ------------------------------------------------------------------------
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        n = self.num_envs
        options = dict(options) if options else {}
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},)")
        elif not mask.any():  # as gymnasium.vector.SyncVectorEnv
            raise ValueError(f"options['reset_mask'] must contain at least one True value, got {mask}")
        elif not self._started and not mask.all():
            raise ValueError("the first reset must reset every sub-environment (reset_mask all True)")
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        elif isinstance(seed, (list, tuple)) and len(seed) == n:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int, or a list of {n} ints/None, got {seed!r}")
        idx = np.flatnonzero(mask)
        for i in idx:
            if seeds[i] is not None:
                rng, seed_i = seeding.np_random(seeds[i])
                self._batch.generators.set(int(i), rng)
                self._seeds[i] = int(seed_i)
        self._reset_envs(idx, options or None)
        self._started = True
        self._autoreset[idx] = False
        # rows not in reset_mask keep their last observation and info (as SyncVectorEnv does)
        obs = self._last_obs.copy()
        info = self._last_info.copy()
        self._batch.observe(mask, obs, info)
        self._last_obs, self._last_info = obs, info
        infos = self._make_info(info, mask)
        self._add_episodes(infos, idx)
        if mask[0]:
            self._record0(info, restarted=True)
        return obs.copy(), infos

    def _record0(self, info: np.ndarray, restarted: bool) -> None:
        if self.render_mode is not None:
            if restarted:
                self._history0 = []
            self._history0.append(info[0].copy())

    def render(self) -> NDArray[np.uint8] | None:
        """A frame of sub-environment 0 (uint8 H×W×3, :class:`~otter_gym.envs.rendering.RasterRenderer`)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if not self._history0:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            from .rendering import RasterRenderer

            self._renderer = RasterRenderer(self.config.actuator)
        return self._renderer.draw(np.asarray(self._history0), self.episode(0))

    def _reset_envs(self, idx: np.ndarray, options: dict | None) -> None:
        self.config.reset_rows(self._batch, idx, options)
        for i in idx:
            self._episode_cache.pop(int(i), None)
        self._batch.active_faults(idx, np.zeros(self.num_envs), self._faults, self._n_faults)
        self._published = None

    @property
    def episodes(self) -> tuple[EpisodeSpec | None, ...]:
        """Each sub-environment's current episode (``EpisodeSpec``; None before the first reset).

        Episodes are drawn and kept as rows of numbers; this builds the readable form of each
        (cached until the sub-environment resets), so ask for ``episodes[i]`` through
        :meth:`episode` when only one is needed.
        """
        return tuple(self.episode(i) if self._started else None for i in range(self.num_envs))

    def episode(self, i: int) -> EpisodeSpec:
        """Sub-environment ``i``'s current episode."""
        i = self._index(i)
        ep = self._episode_cache.get(i)
        if ep is None:
            ep = self._episode_cache[i] = self.config.episode(self._batch, i)
        return ep

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """The seeds of the sub-environments' generators (as ``SyncVectorEnv.np_random_seed``)."""
        return tuple(self._seeds)

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-environments' generators (as ``SyncVectorEnv.np_random``)."""
        return tuple(self._batch.generators.generators)

    def _index(self, i) -> int:
        if not self._started:
            raise RuntimeError("call reset() before asking about an episode")
        return int(check_real("sub-environment index i", i, 0, self.num_envs - 1, integer=True))

    def describe(self, i: int) -> dict:
        """Sub-environment ``i``'s current episode as a dict (``EpisodeSpec.describe()``, the
        single env's ``info["scenario"]``)."""
        return self.episode(i).describe()

    def active_faults(self, i: int) -> list[dict]:
        """Sub-environment ``i``'s active faults as the single env's ``info["faults"]`` (fault dicts)."""
        i = self._index(i)
        return active_faults(self.episode(i), float(self._last_info[i, K.O_TIME]))

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        a = check_real_array(f"actions (num_envs={n} x elevator segments)", actions, shape=(n, 2))
        batch = self._batch  # (the kernel clips out-of-range actions to [-1, 1])
        resetting = self._autoreset
        any_reset = bool(resetting.any())
        active = ~resetting if any_reset else self._all_rows
        obs = np.empty((n, K.N_OBS), dtype=np.float32)
        info = np.empty((n, K.N_INFO))
        reward = np.zeros(n)
        term = np.zeros(n, dtype=np.bool_)
        trunc = np.zeros(n, dtype=np.bool_)
        batch.step(active, a, obs, info, reward, term, trunc)
        events = np.flatnonzero((info[:, K.O_FAULT_EVENT] != 0.0) & active)
        if events.size:
            batch.active_faults(events, info[:, K.O_TIME], self._faults, self._n_faults)
            self._published = None
        if any_reset:
            idx = np.flatnonzero(resetting)
            self._reset_envs(idx, None)
            batch.observe(resetting, obs, info)
        done = term | trunc
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
            # reset in this step: keep the last observation and info, then overwrite the rows
            idx = np.flatnonzero(done)
            final_obs = np.full(n, None, dtype=object)
            for i in idx:
                final_obs[i] = obs[i].copy()
            final_info = self._make_info(info.copy(), done)
            self._reset_envs(idx, None)
            batch.observe(done, obs, info)
            infos = self._make_info(info, self._all_rows)
            infos["final_obs"], infos["_final_obs"] = final_obs, done
            infos["final_info"], infos["_final_info"] = final_info, done
            self._add_episodes(infos, idx)
            self._last_obs, self._last_info = obs, info  # fresh arrays every step: no copy needed
            self._record0(info, restarted=bool(done[0]))
            return obs, reward, term, trunc, infos
        infos = self._make_info(info, self._all_rows)
        self._record0(info, restarted=bool(resetting[0]))
        if any_reset:
            self._add_episodes(infos, idx)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._autoreset = done
        self._last_obs, self._last_info = obs, info  # fresh arrays every step: no copy needed
        return obs, reward, term, trunc, infos

    def privileged_state(self) -> dict[str, np.ndarray]:
        """The true plant behind the current observations, for the privileged oracle only
        (see :meth:`otter_gym.envs.TwinOtterPitchEnv.privileged_state`; arrays (num_envs, ...))."""
        if not self._started:
            raise RuntimeError("call reset() before privileged_state()")
        return self._batch.privileged(self._last_info)

    def _make_info(self, info: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, col in _INFO_SCALARS.items():
            out[key] = info[:, col]
            out["_" + key] = mask
        out["loss_of_control"] = info[:, K.O_LOSS].astype(np.int64)  # LOSS_REASONS[code]
        out["_loss_of_control"] = mask
        if not self.light_info:
            out["state"], out["_state"] = info[:, K.O_V:K.O_Q + 1], mask
            out["elevator"], out["_elevator"] = info[:, K.O_ELEV1:K.O_ELEV2 + 1], mask
            if self._published is None:  # copied only when they change (a reset, a fault onset)
                self._published = (self._faults.copy(), self._n_faults.copy())
                for a in self._published:
                    a.flags.writeable = False
            out["faults"], out["_faults"] = self._published[0], mask
            out["n_faults_active"], out["_n_faults_active"] = self._published[1], mask
        return out

    def _add_episodes(self, infos: dict, idx: np.ndarray) -> None:
        n = self.num_envs
        m = np.zeros(n, dtype=np.bool_)
        m[idx] = True
        rows = self._batch.episodes[idx]
        # the per-row numbers, one (k, N) array per dtype (each entry a contiguous row of it): an
        # autoreset step builds this dict, so it is cheap to build
        floats = np.zeros((len(_SCENARIO_FLOATS), n))
        floats[:, idx] = (rows[:, [c for _, c, _ in _SCENARIO_FLOATS]] / [s for _, _, s in _SCENARIO_FLOATS]).T
        floats[_SIGMA_ROW, idx] = _TURBULENCE_SIGMA[rows[:, S.E_TURB].astype(np.int64)]
        ints = np.zeros((len(_SCENARIO_INTS), n), dtype=np.int64)
        ints[:, idx] = rows[:, list(_SCENARIO_INTS.values())].T
        sensor = np.zeros(n, dtype=np.bool_)
        sensor[idx] = rows[:, S.E_SENSOR] != 0.0
        d: dict[str, np.ndarray] = {name: floats[k] for k, (name, _, _) in enumerate(_SCENARIO_FLOATS)}
        d.update({name: ints[k] for k, name in enumerate(_SCENARIO_INTS)})
        d["sensor_noise"] = sensor
        rows = self._batch.episodes

        def block(col: int, width: int) -> np.ndarray:
            out = np.zeros((n, width))
            out[idx] = rows[idx, col:col + width]
            return out

        if not self.light_info:  # the (N, ...) blocks: most of the memory an autoreset step writes
            faults = np.zeros((n, self._slots, len(FAULT_COLUMNS)))
            self._batch.active_faults(idx, np.full(n, np.inf), faults, np.zeros(n, dtype=np.int64))
            d["initial_state"] = block(S.E_STATE, 4)
            d["faults"] = faults
            d["parameter_scale"] = block(S.E_SCALE, len(COEFFICIENT_NAMES))
        for key in list(d):
            d["_" + key] = m
        # not "episode": that key is Gymnasium's episode statistics; the readable dict is describe(i)
        infos["scenario"] = d
        infos["_scenario"] = m
