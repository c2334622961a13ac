"""What the single and the vector env share: construction, episode drawing, info assembly."""

from __future__ import annotations

import math

import numpy as np

from ..disturbances import TURBULENCE_LEVELS, dryden_filter
from ..dynamics import ActuatorParams, TwinOtterParams
from ..scenarios import EpisodeSpec, LossOfControlLimits, Scenario, apply_options, get_scenario
from ..validation import check_real, check_real_array
from . import kernel as K

DEG = math.pi / 180.0
V_REF_MPS = 75.0
"""Airspeed at which the Dryden filter is discretised (see otter_gym.disturbances)."""

DEFAULT_REWARD_WEIGHTS = (0.5, 0.1, 1.0)
"""(violation factor, chatter penalty, loss-of-control penalty) of the reward; see the env docstring."""


class PlantConfig:
    """Validated construction arguments common to both envs."""

    def __init__(self, scenario, dt, substeps, params, actuator, limits, reward_weights, max_duration_s):
        self.scenario: Scenario = get_scenario(scenario)
        self.dt = check_real("dt (control step) [s]", dt, 0.0, 0.1, low_open=True)
        self.substeps = int(check_real("substeps", substeps, 1, 100, integer=True))
        self.params = params if params is not None else TwinOtterParams()
        self.actuator = actuator if actuator is not None else ActuatorParams()
        self.limits = limits if limits is not None else LossOfControlLimits()
        if not isinstance(self.params, TwinOtterParams):
            raise ValueError(f"params must be a TwinOtterParams, got {type(self.params).__name__}")
        if not isinstance(self.actuator, ActuatorParams):
            raise ValueError(f"actuator must be an ActuatorParams, got {type(self.actuator).__name__}")
        w = check_real_array("reward_weights (violation factor, chatter, loss of control)", reward_weights,
                             shape=(3,))  # fmt: skip
        self.reward_weights = (check_real("reward_weights[0] (violation factor)", w[0], 0.0, 1.0),
                               check_real("reward_weights[1] (chatter)", w[1], 0.0),
                               check_real("reward_weights[2] (loss of control)", w[2], 0.0))  # fmt: skip
        self.max_duration_s = check_real("max_duration_s", max_duration_s, 0.0, low_open=True)
        if self.scenario.duration_s > self.max_duration_s:
            raise ValueError(
                f"scenario duration {self.scenario.duration_s} s exceeds max_duration_s {self.max_duration_s}"
            )

    def make_batch(self, n: int) -> K.PlantBatch:
        return K.PlantBatch(n, self.params, self.actuator, self.dt, self.substeps, self.limits, self.reward_weights)

    def draw_episode(self, rng: np.random.Generator, options: dict | None) -> EpisodeSpec:
        """Sample the scenario with ``rng``, then apply ``reset`` options (docs/API.md)."""
        ep = self.scenario.sample(rng, self.params, self.actuator)
        return apply_options(ep, options, rng, self.params, self.actuator, self.limits, self.max_duration_s)

    def load(self, batch: K.PlantBatch, i: int, ep: EpisodeSpec, rng: np.random.Generator) -> None:
        sigma = TURBULENCE_LEVELS[ep.turbulence]
        dryden = dryden_filter(sigma, self.dt, V_REF_MPS) if sigma > 0 else None
        batch.load_episode(i, ep, rng, dryden)


class PlantInfo:
    """What a controller may read from either env: dt, the nominal model, the actuator."""

    config: PlantConfig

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
    def scenario(self) -> Scenario:
        """The scenario suite episodes are drawn from (for logging; controllers must not use it)."""
        return self.config.scenario


def active_faults(ep: EpisodeSpec, t: float) -> list[dict]:
    """The faults of ``ep`` whose onset has passed at time ``t`` (the dict form of docs/API.md)."""
    return [f.to_dict() for f in sorted(ep.faults, key=lambda f: f.onset_s) if f.onset_s <= t]


def loss_reason(code: float) -> str | None:
    return K.LOSS_REASONS[int(code)]
