"""The native batched vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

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
from .common import DEFAULT_REWARD_WEIGHTS, PlantConfig, PlantKnowledgeAttributes, active_faults, frame_ready
from .kernel import LOSS_REASONS

__all__ = ["FAULT_COLUMNS", "LOSS_REASONS", "TwinOtterPitchVectorEnv"]


FAULT_COLUMNS = ("segment", "kind", "onset_s", "health", "ramp_s", "angle_deg")
"""Columns of the packed fault rows ``info["faults"]`` and ``info["scenario"]["faults"]``
(``(num_envs, 4, 6)`` float64 here, ``(4, 6)`` in the single env; one row per fault in order of
onset, unused rows all 0; :func:`otter_gym.envs.fault_dicts` turns one aircraft's rows into dicts):
``kind`` is :data:`otter_gym.faults.KIND_CODE` (1 loe, 2 stuck, 3 float at level 0; 4–14 the kinds of
levels 1 and 2; 0 = unused row), ``health`` is 1.0 for a stuck or floating segment, ``angle_deg`` NaN
except for a jam at a given angle (a stuck fault holding its position at onset has NaN, like ``None``
in its dict).  For the kinds beyond level 0 the three value columns hold
:class:`otter_gym.faults.FaultSpec`'s ``health``, ``ramp_s`` and ``angle_rad`` (in degrees) with the
meaning its docstring gives per kind, and ``segment`` is -1 for a fault on no segment."""

_SCENARIO_FLOATS = (("theta_trim_deg", S.E_THETA_TRIM, DEG), ("initial_error_deg", S.E_INITIAL_ERROR, DEG),
                    ("icing_severity", S.E_ICE_SEV, 1.0), ("icing_ramp_s", S.E_ICE_RAMP, 1.0),
                    ("turbulence_sigma_mps", S.E_TURB, 1.0), ("duration_s", S.E_DURATION, 1.0))  # fmt: skip
"""The float entries of ``info["scenario"]``: (name, episode-row column, divisor to its unit)."""
_SIGMA_ROW = [name for name, _, _ in _SCENARIO_FLOATS].index("turbulence_sigma_mps")  # σ, not the code
_TURBULENCE_SIGMA = np.array(list(TURBULENCE_LEVELS.values()))
_SCENARIO_INTS = {"n_faults": S.E_N_FAULTS, "rejected_fault_draws": S.E_REJECTED_FAULTS,
                  "rejected_initial_errors": S.E_REJECTED_E0}  # fmt: skip
_SCENARIO_FLOAT_NAMES = tuple(name for name, _, _ in _SCENARIO_FLOATS)
_SCENARIO_MASKS_LIGHT = tuple("_" + k for k in (*_SCENARIO_FLOAT_NAMES, *_SCENARIO_INTS, "sensor_noise"))
_SCENARIO_MASKS_FULL = (*_SCENARIO_MASKS_LIGHT, "_initial_state", "_faults", "_parameter_scale")
_SCENARIO_FLOAT_COLUMNS = np.array([c for _, c, _ in _SCENARIO_FLOATS], dtype=np.int64)
_SCENARIO_FLOAT_DIVISORS = np.array([s for _, _, s in _SCENARIO_FLOATS])
_SCENARIO_INT_COLUMNS = np.array(list(_SCENARIO_INTS.values()), dtype=np.int64)

_INFO_SCALARS = {
    "time": K.O_TIME,
    "reference": K.O_REF,
    "error": K.O_ERROR,
    "bound_lower": K.O_LOWER,
    "bound_upper": K.O_UPPER,
    "cost": K.O_COST,
}
_ACTIONS_WHAT = "actions (num_envs={n} x elevator segments)"
"""How an error about the actions names them."""
_INFO_SCALAR_KEYS = tuple((key, "_" + key, col) for key, col in _INFO_SCALARS.items())  # (key, its mask, column)

_NO_ROWS = np.zeros(0, dtype=np.int64)  # (read-only: shared)
_NO_ROWS.flags.writeable = False


def scenario_arrays(n: int, slots: int, light: bool) -> tuple[np.ndarray, ...]:
    """A zeroed set of the arrays behind ``info["scenario"]`` for ``n`` aircraft.

    The mask, the float and int entries as ``(k, n)`` (each entry a contiguous row), the sensor
    flags and, unless ``light``, the ``(n, ...)`` fault (``slots`` rows), initial-state and
    parameter-scale blocks.  Filled by :func:`pack_scenarios`.
    """
    arrays = (np.zeros(n, dtype=np.bool_), np.zeros((len(_SCENARIO_FLOATS), n)),
              np.zeros((len(_SCENARIO_INTS), n), dtype=np.int64), np.zeros(n, dtype=np.bool_))  # fmt: skip
    if light:
        return arrays
    return (*arrays, np.zeros((n, slots, len(FAULT_COLUMNS))), np.zeros((n, 4)),
            np.zeros((n, len(COEFFICIENT_NAMES))))  # fmt: skip


def pack_scenarios(batch: K.PlantBatch, rows: np.ndarray, arrays: tuple[np.ndarray, ...],
                   last: np.ndarray = _NO_ROWS) -> dict[str, np.ndarray]:  # fmt: skip
    """The entries of ``info["scenario"]`` (no masks) for the episodes the aircraft ``rows`` start.

    The one packing of an episode into numbers, for both envs: writes the episodes of ``rows`` into
    ``arrays`` (:func:`scenario_arrays`) after setting the rows ``last`` (none by default) back to 0,
    marks the arrays read-only (an info handed out never changes) and returns each entry as an
    ``(n, ...)`` array:
    the float entries of ``_SCENARIO_FLOATS``, the int entries of ``_SCENARIO_INTS``,
    ``sensor_noise`` and, with the full set of arrays, ``initial_state``, ``faults`` (all of the
    episode's, packed by :data:`FAULT_COLUMNS`) and ``parameter_scale``.
    """
    K.scenario_rows_jit(rows, last, batch.episodes, batch.fault_table, _SCENARIO_FLOAT_COLUMNS,
                        _SCENARIO_FLOAT_DIVISORS, _SIGMA_ROW, _TURBULENCE_SIGMA, _SCENARIO_INT_COLUMNS,
                        *arrays)  # fmt: skip
    for a in arrays:  # read-only before the views below are taken (a view keeps the flag it was made with)
        a.flags.writeable = False
    _mask, floats, ints, sensor, *blocks = arrays
    d: dict[str, np.ndarray] = dict(zip(_SCENARIO_FLOAT_NAMES, floats))  # (k, n): its rows, contiguous
    d.update(zip(_SCENARIO_INTS, ints))
    d["sensor_noise"] = sensor
    if blocks:  # the full info: (n, ...) blocks, most of the memory an autoreset step writes
        faults, initial_state, scale = blocks
        d["initial_state"] = initial_state
        d["faults"] = faults
        d["parameter_scale"] = scale
    return d


class _Recycled:
    """Sets of arrays for the infos, reused once no caller holds any of them.

    An autoreset step's info holds ``(num_envs, ...)`` arrays in which only the resetting rows
    mean anything (Gymnasium's array-plus-mask convention, the rest 0), and a fault onset or a
    reset publishes a fresh copy of the ``(num_envs, 4, 6)`` fault table.  Allocating and
    filling them anew cost more than the step's physics when a few rows reset every step
    (page faults and copies of ~2 MB).  A set is reused only when nothing but this object
    refers to any of its arrays (CPython's reference count: no info dict, no view, no wrapper
    still holds one), so an array once handed out never changes; they are handed out read-only,
    so that a set comes back holding what it was given out with.  Each set keeps the rows in
    which it may differ from what the caller wants now (:meth:`stale_after`, :meth:`touch`),
    so bringing a reused set up to date costs those rows only.
    """

    def __init__(self, make: Callable[[], tuple[np.ndarray, ...]], n: int, new_is_stale: bool) -> None:
        # what the count shows for an array held by nothing but a set's tuple, read through the same
        # code as the sets' (interpreters differ in which references they count, e.g. borrowed ones)
        self._unreferenced = self._references((np.empty(0),))[0]
        self._make = make
        self._n = n
        self._new_is_stale = new_is_stale
        self._sets: list[tuple[np.ndarray, ...]] = []
        # per set, the row arrays in which it may be out of date (a few a step: scanning an (N,) mask
        # for them cost more than the rows); past N rows in all they are replaced by every row
        self._stale: list[list[np.ndarray]] = []
        self._stale_count: list[int] = []
        self._every_row = np.arange(n)
        self._last = -1

    def take(self) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """A free set (writeable) and the rows in which it may be out of date (possibly repeated);
        it is then up to date.

        Only references to the arrays count: holding the returned tuple does not keep the set
        from being taken again (the env holds it only while it is current, and hands out the arrays).
        """
        unreferenced = self._unreferenced
        k = 0
        for arrays in self._sets:
            if max(self._references(arrays)) <= unreferenced:
                break
            k += 1
        if k == len(self._sets):
            self._sets.append(self._make())
            self._stale.append([self._every_row] if self._new_is_stale else [])
            self._stale_count.append(self._n if self._new_is_stale else 0)
        for a in self._sets[k]:
            a.flags.writeable = True
        rows = self._stale[k]
        stale = rows[0] if len(rows) == 1 else (np.concatenate(rows) if rows else _NO_ROWS)
        self._stale[k] = []
        self._stale_count[k] = 0
        self._last = k
        return self._sets[k], stale

    @staticmethod
    def _references(arrays: tuple[np.ndarray, ...]) -> list[int]:
        return [sys.getrefcount(a) for a in arrays]

    def _add(self, k: int, rows: np.ndarray) -> None:
        if self._stale_count[k] + rows.size >= self._n:
            self._stale[k] = [self._every_row]
            self._stale_count[k] = self._n
        elif rows.size:
            self._stale[k].append(rows)
            self._stale_count[k] += rows.size

    def stale_after(self, rows: np.ndarray) -> None:
        """The set last taken will be out of date in ``rows`` at its next use."""
        self._add(self._last, rows)

    def touch(self, rows: np.ndarray) -> None:
        """What the sets hold changed in ``rows``: every set is out of date there."""
        for k in range(len(self._sets)):
            self._add(k, rows)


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
    ``info["final_obs"]``, an ``(N, 13)`` float32 array (0 in the rows whose episode did not end)
    masked by ``info["_final_obs"]``, with its info in ``info["final_info"]``, the numeric arrays
    below, each masked by its ``_key`` to the rows that ended (and by ``info["_final_info"]``).
    Numeric, unlike the object array of rows Gymnasium's ``SyncVectorEnv`` gives, so that
    array-converting wrappers convert the step that ends an episode too; ``info["final_obs"][i]``
    reads an ended row either way.

    ``info`` holds numeric arrays over the batch (so array-converting wrappers such as
    ``gymnasium.wrappers.vector.NumpyToTorch`` work), each with its ``_key`` mask, row ``i`` holding
    sub-environment ``i``'s single-env info (one schema: the single env gives each row's keys and
    dtypes, so ``gym.make_vec`` with ``vectorization_mode="sync"`` or ``"async"`` gives these
    arrays too, all but Gymnasium's own ``final_obs`` of ``SAME_STEP``): ``state`` (N, 4),
    ``time``, ``reference``, ``error``, ``bound_lower``, ``bound_upper``, ``cost`` (N,),
    ``elevator`` (N, 2) as float64; ``loss_of_control`` (N,) int64, a code into
    :data:`LOSS_REASONS` (0 = none, :func:`otter_gym.envs.loss_reason` reads it);
    ``n_faults_active`` (N,) int64 and ``faults`` (N, 4, 6) float64, the active faults packed by
    :data:`FAULT_COLUMNS` (:func:`otter_gym.envs.fault_dicts` of ``faults[i]`` gives the dicts).  The
    nested dict ``scenario`` (masked by ``_scenario``, each entry by its own mask) describes
    the episodes drawn for the sub-environments reset in that call or step: ``theta_trim_deg``,
    ``initial_error_deg``, ``duration_s``, ``icing_severity``, ``icing_ramp_s``,
    ``turbulence_sigma_mps`` (N,) float64, ``initial_state`` (N, 4), ``parameter_scale``
    (N, 14) float64, ``sensor_noise`` (N,) bool, ``n_faults``, ``rejected_fault_draws``,
    ``rejected_initial_errors`` (N,) int64 and ``faults`` (N, 4, 6), all of the episode's
    faults.  ``light_info=True`` (the training path) leaves out ``state``, ``elevator``,
    ``faults`` and ``n_faults_active`` at every step, as the single env's option does, and the
    ``scenario`` blocks ``initial_state``, ``parameter_scale`` and ``faults`` at resets.  The readable forms
    are :meth:`describe` (the episode dict, ``EpisodeSpec.describe()``, as the single env's
    ``describe()``) and :meth:`active_faults` (the fault dicts).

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
        level: int = 0,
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
        self.config = PlantConfig(scenario, dt, substeps, params, actuator, limits, reward_weights, max_duration_s,
                                  level)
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
        self._time_zero = np.zeros(n)  # every aircraft's time at a reset
        self._published: tuple[np.ndarray, np.ndarray] | None = None  # read-only copies info hands out
        # the sets of arrays infos hand out: copies of the two above, and the arrays of info["scenario"]
        self._published_sets = _Recycled(self._published_arrays, n, new_is_stale=True)
        self._scenario_sets = _Recycled(self._scenario_arrays, n, new_is_stale=False)
        self._no_rows = np.zeros(n, dtype=np.bool_)  # no sub-environment (shared; only ever written with False)
        self._autoreset = self._no_rows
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
        if not frame_ready(self.render_mode, self._history0):
            return None
        if self._renderer is None:
            from .rendering import RasterRenderer

            self._renderer = RasterRenderer(self.config.actuator)
        return self._renderer.draw(np.asarray(self._history0), self.episode(0))

    def _reset_envs(self, idx: np.ndarray, options: dict | None) -> None:
        self.config.reset_rows(self._batch, idx, options)
        if self._episode_cache:
            for i in idx:
                self._episode_cache.pop(int(i), None)
        if not self.light_info:
            self._batch.active_faults(idx, self._time_zero, self._faults, self._n_faults)
            self._published_sets.touch(idx)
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
        """Sub-environment ``i``'s current episode as a dict (``EpisodeSpec.describe()``, the single
        env's ``describe()``): ``info["scenario"]`` readable, with the suite drawn and the reference."""
        return self.episode(i).describe()

    def active_faults(self, i: int) -> list[dict]:
        """Sub-environment ``i``'s active faults as fault dicts (``info["faults"][i]`` readable, as the
        single env's ``active_faults()``)."""
        i = self._index(i)
        return active_faults(self.episode(i), float(self._last_info[i, K.O_TIME]))

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        if (type(actions) is np.ndarray and actions.dtype == np.float64 and actions.shape == (n, 2)
                and actions.flags.c_contiguous):  # fmt: skip
            a = actions  # the usual form: the kernel checks that it is finite (checked here, a numpy pass)
        else:
            a = check_real_array(_ACTIONS_WHAT.format(n=n), actions, shape=(n, 2), copy=False)
        batch = self._batch  # (the kernel clips out-of-range actions to [-1, 1])
        resetting = self._autoreset
        any_reset = resetting is not self._no_rows and bool(resetting.any())
        active = ~resetting if any_reset else self._all_rows
        obs = np.empty((n, K.N_OBS), dtype=np.float32)
        info = np.empty((n, K.N_INFO))
        reward = np.zeros(n)
        term = np.zeros(n, dtype=np.bool_)
        trunc = np.zeros(n, dtype=np.bool_)
        onsets, ended = batch.step(active, a, obs, info, reward, term, trunc)
        if onsets < 0:  # a non-finite action: nothing moved
            check_real_array(_ACTIONS_WHAT.format(n=n), a, shape=(n, 2))
            raise AssertionError("the step kernel refused actions that check_real_array accepts")  # pragma: no cover
        if onsets and not self.light_info:
            events = np.flatnonzero(batch.onset)  # (0 for the rows the step skipped; only the full info shows them)
            batch.active_faults(events, info[:, K.O_TIME], self._faults, self._n_faults)
            self._published_sets.touch(events)
            self._published = None
        if any_reset:
            idx = np.flatnonzero(resetting)
            self._reset_envs(idx, None)
            batch.observe(resetting, obs, info)
        done = term | trunc if ended else self._no_rows  # (_no_rows: all False, never written but with False)
        if self.autoreset_mode is AutoresetMode.SAME_STEP and ended:
            # reset in this step: keep the last observation and info, then overwrite the rows
            idx = np.flatnonzero(done)
            # numeric, array plus mask (not SyncVectorEnv's object array: NumpyToTorch cannot convert one)
            final_obs = np.zeros((n, K.N_OBS), dtype=np.float32)
            final_obs[idx] = obs[idx]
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
        for key, mask_key, col in _INFO_SCALAR_KEYS:
            out[key] = info[:, col]
            out[mask_key] = mask
        # LOSS_REASONS[code]; the batch keeps the codes of info[:, O_LOSS] contiguous (cheaper to copy)
        out["loss_of_control"] = self._batch.loss.copy()
        out["_loss_of_control"] = mask
        if not self.light_info:
            out["state"], out["_state"] = info[:, K.O_V:K.O_Q + 1], mask
            out["elevator"], out["_elevator"] = info[:, K.O_ELEV1:K.O_ELEV2 + 1], mask
            if self._published is None:  # copied only when they change (a reset, a fault onset)
                self._published, stale = self._published_sets.take()
                for a, now in zip(self._published, (self._faults, self._n_faults)):
                    a[stale] = now[stale]
                    a.flags.writeable = False
            out["faults"], out["_faults"] = self._published[0], mask
            out["n_faults_active"], out["_n_faults_active"] = self._published[1], mask
        return out

    def _published_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """A set of arrays for ``info["faults"]`` and ``info["n_faults_active"]`` (copied in whole at first use)."""
        return np.zeros_like(self._faults), np.zeros_like(self._n_faults)

    def _scenario_arrays(self) -> tuple[np.ndarray, ...]:
        """A zeroed set of the arrays behind ``info["scenario"]`` (:func:`scenario_arrays`)."""
        return scenario_arrays(self.num_envs, self._slots, self.light_info)

    def _add_episodes(self, infos: dict, idx: np.ndarray) -> None:
        """``info["scenario"]``: the episodes the rows ``idx`` start, in (N, ...) arrays masked to them."""
        arrays, last = self._scenario_sets.take()  # 0 but in the rows `last`, which it set back to 0
        # read-only, as the fault table: a reused set must hold 0 outside the rows it wrote
        d = pack_scenarios(self._batch, idx, arrays, last)
        self._scenario_sets.stale_after(idx)
        m = arrays[0]
        d.update(dict.fromkeys(_SCENARIO_MASKS_FULL if "faults" in d else _SCENARIO_MASKS_LIGHT, m))
        # not "episode": that key is Gymnasium's episode statistics; the readable dict is describe(i)
        infos["scenario"] = d
        infos["_scenario"] = m
