"""Property-based: any input gives a clear ValueError/KeyError or a valid, finite episode.

Hypothesis generates reset options (valid values, values out of range and values of the wrong
type), actions and policy inputs.  The property: the env and the policies either refuse the
input with a ``ValueError`` or ``KeyError`` or run with every value finite and in its space;
never another exception, never a NaN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import baselines
from otter_gym.envs import TwinOtterPitchEnv
from otter_gym.references import MAX_ACCEL_RAD_S2, MAX_RATE_RAD_S, reference_from_dict
from otter_gym.scenarios import OPTION_KEYS, SUITES

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    derandomize=True)  # fmt: skip

junk = st.one_of(st.none(), st.text(max_size=3), st.lists(st.integers(), max_size=3), st.dictionaries(
    st.text(max_size=2), st.integers(), max_size=2), st.just(float("nan")), st.just(float("inf")),
    st.just(1e300), st.just(-1e300), st.booleans(), st.complex_numbers(max_magnitude=2),
    st.builds(np.array, st.lists(st.floats(-3, 3), max_size=3)))  # fmt: skip
number = st.one_of(st.floats(-50, 50, allow_nan=False), st.integers(-30, 30), st.builds(np.float32, st.floats(-5, 5)))
fault = st.fixed_dictionaries(
    {"segment": st.one_of(st.sampled_from([0, 1]), junk), "kind": st.one_of(st.sampled_from(["loe", "stuck", "float"]),
                                                                            junk),
     "onset_s": st.one_of(st.floats(0, 20), junk)},
    optional={"health": st.one_of(st.floats(0.01, 1.0), number, junk),
              "angle_deg": st.one_of(st.none(), st.floats(-26, 14), number, junk),
              "ramp_s": st.one_of(st.floats(0, 5), junk)})  # fmt: skip
reference = st.fixed_dictionaries(
    {"kind": st.one_of(st.sampled_from(["constant", "sine", "steps", "random"]), junk)},
    optional={"amplitude_deg": st.one_of(st.floats(0, 8), number, junk),
              "frequency_rad_s": st.one_of(st.floats(0, 5), junk), "offset_deg": st.one_of(st.floats(-3, 3), junk),
              "rise_time_s": st.one_of(st.floats(0.05, 3), junk), "period_s": st.one_of(st.floats(1, 10), junk),
              "times_s": st.one_of(st.lists(st.floats(0, 20), max_size=3), junk),
              "values_deg": st.one_of(st.lists(st.floats(-8, 8), max_size=3), junk)})  # fmt: skip
values = {
    "initial_state": st.one_of(st.lists(number, min_size=4, max_size=4), st.tuples(
        st.floats(50, 95), st.floats(-0.1, 0.2), st.floats(-0.3, 0.3), st.floats(-1, 1)), junk),
    "initial_error_deg": st.one_of(st.floats(-30, 30), number, junk),
    "faults": st.one_of(st.lists(fault, max_size=5), junk),
    "reference": st.one_of(reference, junk),
    "turbulence": st.one_of(st.sampled_from(["none", "light", "moderate", "severe"]), junk),
    "sensor_noise": st.one_of(st.booleans(), junk),
    "parameter_scale": st.one_of(st.dictionaries(st.sampled_from(["Cm4", "Cm1", "Cx2", "Cz1", "Cmx"]),
                                                 st.one_of(st.floats(0.01, 3), number, junk), max_size=3), junk),
    "icing": st.one_of(st.fixed_dictionaries({}, optional={"severity": st.one_of(st.floats(0, 0.5), junk),
                                                           "ramp_s": st.one_of(st.floats(1, 100), junk)}), junk),
    "theta_trim_deg": st.one_of(st.floats(-3, 6), number, junk),
    "duration_s": st.one_of(st.floats(0.01, 0.3), number, junk),
}  # fmt: skip
assert set(values) == set(OPTION_KEYS)
options = st.one_of(st.none(), junk, st.dictionaries(st.sampled_from([*OPTION_KEYS, "bogus"]), st.just(None),
                                                     max_size=4).flatmap(
    lambda d: st.fixed_dictionaries({k: values.get(k, junk) for k in d})))  # fmt: skip
action = st.one_of(st.lists(st.floats(-3, 3), min_size=2, max_size=2), st.builds(np.array, st.lists(
    st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=2, max_size=2)), junk)  # fmt: skip


def _valid(env, obs, reward=0.0):
    assert env.observation_space.contains(obs), obs
    assert np.isfinite(obs).all() and math.isfinite(reward)


@SETTINGS
@given(options=options, actions=st.lists(action, min_size=1, max_size=6), suite=st.sampled_from(sorted(SUITES)))
def test_reset_and_step_refuse_clearly_or_run_finite(options, actions, suite):
    env = TwinOtterPitchEnv(scenario=suite)
    try:
        obs, info = env.reset(seed=1, options=options)
    except (ValueError, KeyError):
        return
    _valid(env, obs)
    for a in actions:
        try:
            obs, reward, _, _, info = env.step(a)
        except ValueError:
            continue
        except RuntimeError as e:  # only: the episode has ended
            assert "ended" in str(e)
            return
        _valid(env, obs, reward)
        assert all(np.isfinite(np.asarray(info[k], dtype=float)).all() for k in ("state", "error", "elevator"))


@pytest.fixture(scope="module")
def policies():
    env = TwinOtterPitchEnv(scenario="compound")
    obs, _ = env.reset(seed=2)
    return obs, {name: baselines.make(name, env) for name in ("pid", "ppc-ftc", "indi", "ppc-fixed-bound")}


@SETTINGS
@given(rows=st.integers(1, 3),
       noise=st.lists(st.one_of(st.floats(-1e6, 1e6), st.just(float("nan"))), min_size=3, max_size=3),
       cols=st.lists(st.integers(0, 12), min_size=3, max_size=3),
       start=st.one_of(st.none(), st.booleans(), junk))  # fmt: skip
def test_predict_refuses_clearly_or_returns_finite_actions(policies, rows, noise, cols, start):
    obs0, pols = policies
    obs = np.tile(obs0.astype(np.float64), (rows, 1))
    obs[0, cols] = noise
    for name, pol in pols.items():
        try:
            a, _ = pol.predict(obs, episode_start=None if start is None else np.full(rows, start, dtype=object)
                               if not isinstance(start, (bool, np.bool_)) else np.full(rows, start))  # fmt: skip
        except ValueError:
            continue
        assert np.isfinite(a).all() and np.all(np.abs(a) <= 1.0), name


@settings(max_examples=200, deadline=None, derandomize=True)
@given(d=reference)
def test_reference_rates_are_bounded_and_within_the_observation(d):
    try:
        ref = reference_from_dict(d, np.random.default_rng(0))
    except (ValueError, KeyError):
        return
    rate, accel = ref.max_rates()
    assert rate <= MAX_RATE_RAD_S and accel <= MAX_ACCEL_RAD_S2
    t = np.linspace(0.0, 80.0, 4001)
    _, rd, rdd = ref.evaluate(t)
    assert np.abs(rd).max() <= rate * (1 + 1e-9) + 1e-12 and np.abs(rdd).max() <= accel * (1 + 1e-9) + 1e-12
