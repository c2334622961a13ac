"""Every policy returns a finite action in [-1, 1] or raises a ValueError naming the bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import baselines
import otter_gym
from otter_gym.observation import OBS_HIGH, OBS_LOW, OBSERVATION_NAMES, ObsIndex, check_observation

NAMES = [n for n in baselines.available()]


@pytest.fixture(scope="module")
def env_obs():
    env = gym.make(otter_gym.ENV_ID, scenario="compound")
    obs, _ = env.reset(seed=4)
    return env, obs


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("column", "value"), [("airspeed_mps", 1e30), ("time_s", -1.0), ("theta_rad", 1e300)])
def test_observation_outside_the_space_is_refused(env_obs, name, column, value):
    env, obs = env_obs
    o = obs.astype(np.float64).copy()
    o[OBSERVATION_NAMES.index(column)] = value
    with pytest.raises(ValueError, match=column):
        baselines.make(name, env).predict(o)


@pytest.mark.parametrize("name", NAMES)
def test_extreme_observations_inside_the_space_give_finite_actions_or_a_clear_error(env_obs, name):
    env, obs = env_obs
    rng = np.random.default_rng(0)
    for corner in (OBS_LOW, OBS_HIGH):
        for _ in range(3):
            o = obs.astype(np.float64).copy()
            cols = rng.choice(len(o), size=3, replace=False)
            o[cols] = corner[cols]
            o[ObsIndex.TIME] = max(o[ObsIndex.TIME], 0.01)
            try:
                a, _ = baselines.make(name, env).predict(o)
            except ValueError as e:
                assert "non-finite action" in str(e) or "cannot act on this observation" in str(e)
                continue
            assert np.isfinite(a).all() and np.all(np.abs(a) <= 1.0)


def test_check_observation_shapes_and_types():
    ok = np.zeros((3, len(OBSERVATION_NAMES)))
    ok[:, ObsIndex.V] = 70.0
    ok[:, ObsIndex.BOUND_UPPER] = 0.01
    ok[:, ObsIndex.BOUND_LOWER] = -0.01
    assert check_observation(ok).shape == (3, len(OBSERVATION_NAMES))
    assert check_observation(ok[0]).shape == (1, len(OBSERVATION_NAMES))
    for bad, match in [(np.zeros(5), "shape"), (np.zeros((2, 2, 13)), "shape"), ("abc", "numeric"),
                       (np.full(13, np.nan), "non-finite")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            check_observation(bad)
