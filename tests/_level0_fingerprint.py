"""A fingerprint of level-0 episodes: what the levels must never change (tests/test_levels.py).

Run as a script to print the fingerprints of the current code (``python tests/_level0_fingerprint.py``);
``tests/data/level0_fingerprints.json`` holds the ones of the code before levels 1 and 2 were added.
Each suite: a native vector env of 8 aircraft flown by ``ppc-ftc`` for 600 steps with autoresets
(so the episode draws, the fault onsets, the noise, the gusts and the resets all enter), and a
single env's first episode under the same policy (the policy restarts an aircraft's state at each
observation with time 0, an autoreset's); SHA-256 of the observations, rewards,
terminations, truncations and the scored-envelope info columns, as float64 bytes.
"""

from __future__ import annotations

import hashlib
import json

import gymnasium as gym
import numpy as np

import otter_gym
from otter_gym.policies import PPCFTC

SUITES = ("paper", "nominal", "loe", "stuck", "compound", "standard")
N_ENVS = 8
VECTOR_STEPS = 600
SINGLE_STEPS = 400
SEED = 20261220


def _update(h, *arrays) -> None:
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes())


def vector_fingerprint(suite: str, **kwargs) -> str:
    """The native vector env's fingerprint for ``suite`` (extra ``kwargs`` go to ``gym.make_vec``)."""
    env = gym.make_vec(otter_gym.ENV_ID, num_envs=N_ENVS, vectorization_mode="vector_entry_point", scenario=suite,
                       **kwargs)  # fmt: skip
    policy = PPCFTC(env)
    h = hashlib.sha256()
    obs, info = env.reset(seed=SEED)
    _update(h, obs, info["error"], info["bound_lower"], info["bound_upper"])
    for _ in range(VECTOR_STEPS):
        action, _ = policy.predict(obs)
        obs, reward, term, trunc, info = env.step(action)
        _update(h, obs, reward, term, trunc, info["error"], info["bound_lower"], info["bound_upper"], info["cost"])
    env.close()
    return h.hexdigest()


def single_fingerprint(suite: str, **kwargs) -> str:
    """The single env's fingerprint for ``suite`` (its first episode, at most SINGLE_STEPS steps)."""
    env = gym.make(otter_gym.ENV_ID, scenario=suite, **kwargs)
    policy = PPCFTC(env)
    h = hashlib.sha256()
    obs, info = env.reset(seed=SEED)
    _update(h, obs, info["error"], info["bound_lower"], info["bound_upper"])
    for _ in range(SINGLE_STEPS):
        action, _ = policy.predict(obs)
        obs, reward, term, trunc, info = env.step(action)
        _update(h, obs, [reward, term, trunc, info["error"], info["bound_lower"], info["bound_upper"], info["cost"]],
                info["state"], info["elevator"])  # fmt: skip
        if term or trunc:
            break
    env.close()
    return h.hexdigest()


def fingerprints(**kwargs) -> dict[str, dict[str, str]]:
    return {s: {"vector": vector_fingerprint(s, **kwargs), "single": single_fingerprint(s, **kwargs)} for s in SUITES}


if __name__ == "__main__":
    print(json.dumps(fingerprints(), indent=1))
