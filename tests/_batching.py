"""Shared by the controller tests: a batched policy on the vector env against single episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def assert_batch_equals_single(make_policy, n: int, seed: int, steps: int, picks: tuple[int, ...]):
    """Run ``make_policy(venv)`` on ``n`` aircraft and ``make_policy(env)`` on single envs for the
    entries ``picks`` (same seeds); assert identical observations and actions at every step.

    Returns ``(batch_policy, [single_policy, ...])`` for further checks of their internal state.
    """
    from otter_gym.envs import TwinOtterPitchVectorEnv

    venv = TwinOtterPitchVectorEnv(num_envs=n, scenario="standard")
    batch = make_policy(venv)
    obs, _ = venv.reset(seed=seed)
    singles = []
    for i in picks:
        env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="standard")
        o, _ = env.reset(seed=seed + i)
        singles.append([env, make_policy(env), o])
    for _ in range(steps):
        a, _ = batch.predict(obs)
        for j, i in enumerate(picks):
            env, pol, o = singles[j]
            np.testing.assert_array_equal(o, obs[i])
            b, _ = pol.predict(o)
            np.testing.assert_array_equal(b, a[i])
            singles[j][2] = env.step(b)[0]
        obs = venv.step(a)[0]
    return batch, [s[1] for s in singles]
