"""What the single and the vector env share: construction, episode drawing, info assembly."""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from ..dynamics import ActuatorParams, PlantKnowledge, TwinOtterParams
from ..faults import FAULT_FIELDS, fault_dict_from_row
from ..levels import get_level, level_scenario, level_suites
from ..observation import MAX_TIME_S
from ..sampling import E_SCENARIO, ENVELOPE_FIELDS, T_ENVELOPE, draw_episode_jit
from ..scenarios import (
    EpisodeSpec,
    LossOfControlLimits,
    Scenario,
    apply_options,
    episode_from_row,
    episode_to_row,
    plant_array,
    raise_draw_error,
)
from ..validation import check_real, check_real_array
from . import kernel as K

DEFAULT_REWARD_WEIGHTS = (0.5, 0.1, 1.0)
"""(violation factor, chatter penalty, loss-of-control penalty) of the reward; see the env docstring."""


def frame_ready(render_mode: str | None, history: list) -> bool:
    """Whether ``render()`` draws a frame: False (with Gymnasium's warning) without a render mode; an error
    before the first reset (no ``history`` yet)."""
    if render_mode is None:
        import gymnasium as gym

        gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
        return False
    if not len(history):
        raise RuntimeError("call reset() before render()")
    return True


@functools.cache
def _field_types(cls) -> dict[str, typing.Any]:
    return typing.get_type_hints(cls)


def dataclass_from_dict(cls, value, what: str | None = None):
    """``cls`` built from its ``dataclasses.asdict`` form (as a JSON round trip leaves it).

    Nested dataclass fields are built from their dicts in turn, and lists become the tuples
    the field types name (``Scenario.envelope``, ``fixed_reference``, ``fixed_faults``,
    ``mixture``, ``TwinOtterParams.d``, ...).  An instance of ``cls`` is returned as is.
    Unknown or missing fields and values of the wrong structure raise ``ValueError`` naming
    the field; the values themselves are validated by ``cls`` as usual.
    """
    what = what or cls.__name__
    if isinstance(value, cls):
        return value
    if not isinstance(value, Mapping):
        raise ValueError(f"{what} must be a {cls.__name__} or a dict of its fields, got {value!r:.120}")
    fields = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = [k for k in value if k not in fields]
    if unknown:
        raise ValueError(f"{what}: unknown field(s) {unknown} for {cls.__name__}; known: {fields}")
    hints = _field_types(cls)
    kwargs = {k: _from_plain(hints[k], v, f"{what}.{k}") for k, v in value.items()}
    try:
        return cls(**kwargs)
    except TypeError as e:  # a missing required field
        raise ValueError(f"{what}: cannot build {cls.__name__} from the fields {sorted(value)}: {e}") from None


def _from_plain(hint, value, what: str):
    """``value`` (JSON-like: dicts, lists, scalars) as the type ``hint`` of a dataclass field."""
    if dataclasses.is_dataclass(hint):
        return dataclass_from_dict(hint, value, what)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _from_plain(options[0], value, what)
        classes = [a for a in options if dataclasses.is_dataclass(a)]
        if isinstance(value, Mapping) and len(classes) == 1:  # e.g. a mixture entry: a suite name or a Scenario
            return dataclass_from_dict(classes[0], value, what)
        return value
    if origin is tuple and args:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{what} must be a list or tuple, got {value!r:.120}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_plain(args[0], v, f"{what}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{what} must have {len(args)} entries, got {value!r:.120}")
        return tuple(_from_plain(a, v, f"{what}[{k}]") for k, (a, v) in enumerate(zip(args, value)))
    return value


def _dataclass_arg(name: str, cls, value):
    if value is None:
        return cls()
    if isinstance(value, (cls, Mapping)):
        return dataclass_from_dict(cls, value, name)
    raise ValueError(f"{name} must be a {cls.__name__} or a dict of its fields, got {type(value).__name__}")


class PlantConfig:
    """Validated construction arguments common to both envs.

    ``scenario``, ``params``, ``actuator`` and ``limits`` are also accepted in their dict form
    (``dataclasses.asdict``, what ``EnvSpec.to_json`` writes), so that
    ``gym.make(EnvSpec.from_json(env.spec.to_json()))`` rebuilds the same env.
    """

    def __init__(self, scenario, dt, substeps, params, actuator, limits, reward_weights, max_duration_s, level=0):
        self.level: int = get_level(level).number
        if isinstance(scenario, Mapping):
            scenario = dataclass_from_dict(Scenario, scenario, "scenario")
        elif not isinstance(scenario, (str, Scenario)):
            raise ValueError(f"scenario must be a suite name {list(level_suites(self.level))}, a Scenario or a dict "
                             f"of its fields, got {scenario!r:.120}")  # fmt: skip
        # a name is one of the level's suites; a Scenario of your own is used as it is (with its envelope)
        self.scenario: Scenario = scenario if isinstance(scenario, Scenario) else level_scenario(scenario, self.level)
        self.dt = check_real("dt (control step) [s]", dt, 0.0, 0.1, low_open=True)
        self.substeps = int(check_real("substeps", substeps, 1, 100, integer=True))
        self.params: TwinOtterParams = _dataclass_arg("params", TwinOtterParams, params)
        self.actuator: ActuatorParams = _dataclass_arg("actuator", ActuatorParams, actuator)
        self.limits: LossOfControlLimits = _dataclass_arg("limits", LossOfControlLimits, limits)
        w = check_real_array("reward_weights (violation factor, chatter, loss of control)", reward_weights,
                             shape=(3,))  # fmt: skip
        self.reward_weights = (check_real("reward_weights[0] (violation factor)", w[0], 0.0, 1.0),
                               check_real("reward_weights[1] (chatter)", w[1], 0.0),
                               check_real("reward_weights[2] (loss of control)", w[2], 0.0))  # fmt: skip
        # the observation's time column ends at MAX_TIME_S: a longer episode would clip it silently
        self.max_duration_s = check_real("max_duration_s [s]", max_duration_s, 0.0, MAX_TIME_S, low_open=True)
        if self.scenario.duration_s > self.max_duration_s:
            raise ValueError(
                f"scenario duration {self.scenario.duration_s} s exceeds max_duration_s {self.max_duration_s}"
            )
        # the scenario as numbers (a scenario that cannot be drawn from is refused here, not at the
        # first reset) and the plant facts the draw needs, looked up once: hashing them costs more
        # than drawing an episode
        self._tables, self._names = self.scenario.table()
        self._plant = plant_array(self.params, self.actuator)

    def make_batch(self, n: int) -> K.PlantBatch:
        batch = K.PlantBatch(n, self.params, self.actuator, self.dt, self.substeps, self.limits, self.reward_weights)
        # the scenario's envelope (one for every episode it draws): the side away from e(0) read from a table
        envelope = self._tables[0, T_ENVELOPE:T_ENVELOPE + ENVELOPE_FIELDS]
        batch.set_envelope_decay(envelope, round(self.max_duration_s / self.dt) + 1)
        return batch

    def reset_rows(self, batch: K.PlantBatch, rows: np.ndarray, options: dict | None) -> None:
        """Draw and start a fresh episode for each aircraft in ``rows`` with its own generator.

        Without options one compiled call does it all; with ``reset`` options (docs/API.md) each
        drawn episode is read back as an :class:`EpisodeSpec`, the options applied, and written
        again before it starts (options are applied after the draw, so the random stream is the
        same with or without them).
        """
        rows = np.asarray(rows, dtype=np.int64)
        tables, names, plant = self._tables, self._names, self._plant
        if options is None:
            code, _, row = batch.draw_and_load(rows, tables, plant)
            raise_draw_error(code, names[row])
            return
        fresh = np.empty((rows.size, batch.episodes.shape[1]))  # written to the batch once all succeed
        for k, i in enumerate(rows):
            code, row = draw_episode_jit(batch.generators.generators[i], tables, plant, fresh[k])
            raise_draw_error(code, names[row])
            ep = episode_from_row(fresh[k], names)
            ep = apply_options(ep, options, batch.generators.generators[i], self.params, self.actuator, self.limits,
                               self.max_duration_s)  # fmt: skip
            episode_to_row(ep, int(fresh[k, E_SCENARIO]), fresh[k])
        batch.episodes[rows] = fresh
        batch.load(rows)

    def episode(self, batch: K.PlantBatch, i: int) -> EpisodeSpec:
        """Aircraft ``i``'s current episode, readable."""
        return episode_from_row(batch.episodes[i], self._names)


class PlantKnowledgeAttributes:
    """Gives both envs what a controller may read (:class:`~otter_gym.dynamics.PlantKnowledge`):
    ``plant_knowledge`` and, as attributes, its ``dt``, nominal ``params`` and ``actuator``."""

    config: PlantConfig

    @property
    def plant_knowledge(self) -> PlantKnowledge:
        """dt, the nominal parameters, the actuator, the prescribed envelope and the sensors' datasheet, as one
        frozen object."""
        c = self.config
        return PlantKnowledge(c.dt, c.params, c.actuator, envelope=c.scenario.envelope)

    @property
    def dt(self) -> float:
        """Control step [s]."""
        return self.config.dt

    @property
    def params(self) -> TwinOtterParams:
        """The *nominal* plant parameters (what a model-based controller may know)."""
        return self.config.params

    @property
    def actuator(self) -> ActuatorParams:
        """Actuator travel, rate limit and lag (known to the designer)."""
        return self.config.actuator

    @property
    def level(self) -> int:
        """The benchmark level (otter_gym.levels) whose suites a scenario name picks from."""
        return self.config.level

    @property
    def scenario(self) -> Scenario:
        """The scenario suite episodes are drawn from (for logging; controllers must not use it)."""
        return self.config.scenario


def active_faults(ep: EpisodeSpec, t: float) -> list[dict]:
    """The faults of ``ep`` whose onset has passed at time ``t`` (the dict form of docs/API.md)."""
    return [f.to_dict() for f in sorted(ep.faults, key=lambda f: f.onset_s) if f.onset_s <= t]


def loss_reason(code: ArrayLike) -> str | None:
    """The readable reason of a loss-of-control code (``info["loss_of_control"]``; None for 0, no loss).

    Parameters
    ----------
    code : int or 0-d array
        A code into :data:`~otter_gym.envs.kernel.LOSS_REASONS`: the single env's
        ``info["loss_of_control"]`` or one entry of the vector env's (a numpy or torch scalar too).

    Returns
    -------
    str or None
        ``LOSS_REASONS[code]``, e.g. ``"pitch angle beyond the credible range"``.
    """
    value = float(code)  # (numpy and torch scalars alike)
    if not (value.is_integer() and 0 <= value < len(K.LOSS_REASONS)):
        raise ValueError(f"a loss-of-control code is a whole number in 0..{len(K.LOSS_REASONS) - 1}, got {code!r}")
    return K.LOSS_REASONS[int(value)]


def fault_dicts(rows: ArrayLike) -> list[dict]:
    """The fault dicts (docs/API.md's form, ``FaultSpec.to_dict``) of one aircraft's packed fault rows.

    Parameters
    ----------
    rows : array of shape (slots, 6)
        The single env's ``info["faults"]`` or ``info["scenario"]["faults"]``, or one row ``[i]`` of
        the vector env's: one fault per row by :data:`~otter_gym.envs.vector_env.FAULT_COLUMNS`,
        unused rows (kind 0) after the used ones.

    Returns
    -------
    list of dict
        One dict per used row, in the rows' order (onset order), e.g. ``{"segment": 1, "kind": "loe",
        "onset_s": 3.2, "health": 0.4}``.
    """
    table = np.asarray(rows, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"fault_dicts takes one aircraft's fault rows (slots, {FAULT_FIELDS}); got shape "
                         f"{table.shape} (index a vector env's info['faults'] by its sub-environment "
                         "first)")  # fmt: skip
    return [d for d in map(fault_dict_from_row, table) if d is not None]
