"""Every policy returns a finite action in [-1, 1] or raises a ValueError naming the bad input.

Analytical policies take numbers only, and an empty batch gives an empty action batch (issue 27, item 13):
every policy checks its observation in one place (``otter_gym.observation.check_observation``, called by
``Policy.predict``): numeric strings, bytes, booleans and object arrays are refused with a ``ValueError``
saying what was given and what is expected (NumPy alone would read ``"75.1"`` as a number), as
``env.step`` refuses such actions.  ``(0, 13)`` returns ``(0, 2)`` and leaves the policy's state alone.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_array_equal

import baselines
import otter_gym
from otter_gym.observation import N_OBS, OBS_HIGH, OBS_LOW, OBSERVATION_NAMES, ObsIndex, check_observation

NAMES = [n for n in baselines.available()]
ANALYTICAL = ["ppc-ftc", "ppc-classic", "ppc-fixed-bound", "abs-ftc", "pid", "lqr", "indi", "oracle"]
EXPECTED = r"observation must be numeric, a float array of shape \(13,\) or \(n, 13\); got "


def test_the_analytical_policies_are_all_here():
    assert set(ANALYTICAL) <= set(baselines.available())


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


@pytest.mark.parametrize("name", ANALYTICAL)
@pytest.mark.parametrize(("make", "got"), [
    (lambda o: o.astype(str), r"dtype <U\d+, shape \(13,\)"),  # numeric strings
    (lambda o: [str(v) for v in o], r"dtype <U\d+, shape \(13,\)"),  # a list of them
    (lambda o: np.stack([o, o]).astype("S12"), r"dtype \|S12, shape \(2, 13\)"),  # bytes, a batch
    (lambda o: o.astype(object), r"dtype object, shape \(13,\)"),  # numbers, but in an object array
    (lambda o: np.array([*o[:-1], None], dtype=object), r"dtype object, shape \(13,\)"),
    (lambda o: o.astype(bool), r"dtype bool, shape \(13,\)"),
    (lambda o: "75.0", r"str"),
    (lambda o: [list(o), list(o[:5])], r"list"),  # ragged
])  # fmt: skip
def test_a_non_numeric_observation_is_refused_saying_what_was_given_and_what_is_expected(env_obs, name, make, got):
    env, obs = env_obs
    with pytest.raises(ValueError, match=EXPECTED + got):
        baselines.make(name, env).predict(make(obs))


@pytest.mark.parametrize("name", ANALYTICAL)
def test_an_empty_batch_gives_an_empty_action_batch_and_changes_no_state(env_obs, name):
    env, obs = env_obs
    env.reset(seed=4)
    plain, with_empty = baselines.make(name, env), baselines.make(name, env)
    a1 = plain.predict(obs)[0]
    assert_array_equal(with_empty.predict(obs)[0], a1)
    obs2 = env.step(a1)[0]
    action, state = with_empty.predict(np.zeros((0, N_OBS), dtype=np.float32))
    assert action.shape == (0, 2) and action.dtype == np.float32 and state is None
    # the empty call neither reset nor advanced the adaptive state: the next step is the plain policy's
    assert_array_equal(with_empty.predict(obs2)[0], plain.predict(obs2)[0])
