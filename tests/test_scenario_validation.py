"""A Scenario checks every field when it is built (issue 27, items 9, 11 and 12).

One table of rules (``otter_gym.scenarios._FIELD_RULES``: type, range, finiteness, ``low <= high``) and
the rules that tie fields together (faults inside the episode, a minimum duration, one weight per kind):
a bad value is a ``ValueError`` naming the field, the value and what is allowed, ``KeyError`` for an
unknown suite name.  The property test at the end: random field values either build a scenario the
env can reset with, or are refused naming a field they set.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import baselines
from otter_gym.envs import TwinOtterPitchEnv
from otter_gym.envs.common import dataclass_from_dict
from otter_gym.faults import FAULT_KINDS, FaultSpec
from otter_gym.levels import LEVELS
from otter_gym.observation import MAX_TIME_S
from otter_gym.performance import EnvelopeSpec
from otter_gym.references import REFERENCE_KINDS, ReferenceSpec
from otter_gym.scenarios import _FIELD_RULES, _KIND_RANGE_FIELDS, MIN_DURATION_S, SUITES, Scenario
from otter_gym.units import DEG

FIELDS = {f.name: f for f in dataclasses.fields(Scenario)}
RANGE_FIELDS = [name for name, f in FIELDS.items() if isinstance(f.default, tuple) and len(f.default) == 2
                and all(isinstance(v, float) for v in f.default)]  # fmt: skip
NUMBER_FIELDS = [name for name, f in FIELDS.items() if isinstance(f.default, float)]


def _scenario(**changes) -> Scenario:
    return Scenario(**{"name": "x", **changes})


# -- one value of the wrong type or out of its range: the field, the value, what is allowed --------------


@pytest.mark.parametrize(("changes", "match"), [
    # item 9: a string for a number, None for the envelope
    ({"duration_s": "20"}, r"'x' duration_s must be a real number in \[1, 10000\], got '20' \(str\)"),
    ({"envelope": None}, r"'x' envelope must be an EnvelopeSpec, got None"),
    # item 11: a string where a tuple of names belongs is named whole, not letter by letter
    ({"fault_kinds": "loe"}, r"fault_kinds must be a tuple \(or list\) of names from \['loe', .*got 'loe' \(str\)"),
    ({"turbulence": "severe"}, r"turbulence must be a tuple \(or list\) of names from \['none', .*got 'severe'"),
    ({"reference_kinds": "sine"}, r"reference_kinds must be a tuple \(or list\) of names from .*got 'sine'"),
    # item 12: a name that is not a string, a one-step episode
    ({"name": 123}, r"Scenario\.name must be a non-empty string, got 123 \(int\)"),
    ({"duration_s": 1e-9}, r"'x' duration_s must be in \[1, 10000\], got 1e-09"),
    ({"duration_s": 0.5}, r"duration_s must be in \[1, 10000\], got 0.5"),
    ({"duration_s": 2e4}, r"duration_s must be in \[1, 10000\], got 20000"),
    ({"duration_s": math.inf}, r"duration_s must be finite and in \[1, 10000\], got inf"),
    ({"theta_trim_deg": 1.0}, r"theta_trim_deg must be a \(low, high\) pair of real numbers in \[-3, 6\], got 1.0"),
    ({"theta_trim_deg": (-5.0, 1.0)}, r"theta_trim_deg\[0\] must be in \[-3, 6\], got -5.0"),
    ({"initial_error_deg": (-40.0, 0.0)}, r"initial_error_deg\[0\] must be in \[-30, 30\], got -40.0"),
    ({"initial_error_choices_deg": (1.0, "2")}, r"initial_error_choices_deg\[1\] must be a real number"),
    ({"loe_health": (0.0, 0.5)}, r"loe_health\[0\] must be in \(0, 1\], got 0.0"),
    ({"fault_onset_s": (-1.0, 2.0)}, r"fault_onset_s\[0\] must be in \[0, 10000\], got -1.0"),
    ({"fault_count": (0.5, 1)}, r"fault_count must be whole numbers \(low, high\) with 0 <= low <= high <= 4, got"),
    ({"fault_count": (0, 5)}, r"fault_count must be whole numbers .* <= 4, got \(0, 5\)"),
    ({"fault_kinds": ("loe", "jam")}, r"fault_kinds\[1\] must be one of \['loe', .*got 'jam'"),
    ({"fault_kinds": ("loe", "loe")}, r"fault_kinds \('loe', 'loe'\) repeats a kind"),
    ({"fault_kind_weights": (1.5,), "fault_kinds": ("loe",)}, r"fault_kind_weights must be whole numbers >= 1"),
    ({"stuck_hold_probability": 1.5}, r"stuck_hold_probability must be in \[0, 1\], got 1.5"),
    ({"stuck_max_offset_deg": 0.0}, r"stuck_max_offset_deg must be in \(0, inf\], got 0.0"),
    ({"min_elevator_margin_deg": -1.0}, r"min_elevator_margin_deg must be in \[0, inf\], got -1.0"),
    ({"tail_health": (0.0, 0.5)}, r"tail_health\[0\] must be in \(0, 1\], got 0.0"),
    ({"delay_s": (0.05, 5.0)}, r"delay_s\[1\] must be in \[0, "),
    ({"max_divergence_rate_s": 0}, r"max_divergence_rate_s must be in \(0, inf\], got 0"),
    ({"parameter_spread": 1.0}, r"parameter_spread must be in \[0, 1\), got 1.0"),
    ({"icing_severity": (0.0, 0.9)}, r"icing_severity\[1\] must be in \[0, 0.5\], got 0.9"),
    ({"icing_ramp_s": "60"}, r"icing_ramp_s must be a real number in \(0, inf\], got '60'"),
    ({"turbulence": ()}, r"turbulence needs 1 to 16 entries, got \(\)"),
    ({"sensor_noise": 1}, r"sensor_noise must be True or False, got 1"),
    ({"fixed_reference": "sine"}, r"fixed_reference must be None or a ReferenceSpec, got 'sine'"),
    ({"fixed_faults": ({"kind": "loe"},)}, r"fixed_faults\[0\] must be a FaultSpec, got \{'kind': 'loe'\}"),
    ({"fixed_faults": (FaultSpec(3, "loe", 1.0, 0.5),)}, r"fixed_faults\[0\] .*segment"),
    ({"fixed_faults": (FaultSpec(0, "loe", 1.0, 1.5),)}, r"fixed_faults\[0\] .*health"),
    ({"fixed_faults": (FaultSpec(0, "stuck", 1.0, angle_rad="x"),)}, r"fixed_faults\[0\]"),
    ({"mixture": "loe"}, r"mixture must be a tuple \(or list\) of \(scenario, weight\) pairs, got 'loe'"),
    ({"mixture": (("loe", 0.0),)}, r"mixture\[0\] weight must be in \(0, inf\], got 0.0"),
    ({"mixture": ((3, 1.0),)}, r"mixture\[0\] must name a suite or be a Scenario, got 3"),
])  # fmt: skip
def test_a_bad_field_is_refused_naming_the_field_the_value_and_what_is_allowed(changes, match):
    with pytest.raises(ValueError, match=match):
        _scenario(**changes)


def test_an_unknown_suite_in_a_mixture_is_a_key_error():
    with pytest.raises(KeyError, match=r"'x' mixture\[1\]: unknown suite 'bogus'; known: \["):
        _scenario(mixture=(("loe", 1.0), ("bogus", 1.0)))


@pytest.mark.parametrize("name", RANGE_FIELDS)
def test_every_range_must_be_ordered(name):
    low, high = FIELDS[name].default
    if low == high:  # (icing_severity: (0, 0) by default)
        low, high = 0.0, 0.3
    with pytest.raises(ValueError, match=rf"'x' {name} must have low <= high, got \({high}, {low}\)"):
        _scenario(**{name: (high, low)})


@pytest.mark.parametrize("name", RANGE_FIELDS + NUMBER_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, -math.inf, "1.0", None, True])
def test_every_number_must_be_a_finite_real(name, bad):
    value = (bad, FIELDS[name].default[1]) if name in RANGE_FIELDS else bad
    with pytest.raises(ValueError, match=rf"'x' {name}(\[0\])? must be "):
        _scenario(**{name: value})


def test_the_table_has_a_rule_for_every_field():
    assert list(_FIELD_RULES) == list(FIELDS)  # in field order: the name first, the other messages use it


# -- combinations ------------------------------------------------------------------------------------------


def test_faults_must_begin_inside_the_episode():
    """Item 12: ``fault_onset_s=(50, 60)`` in a 20 s episode drew faults that never happen."""
    with pytest.raises(ValueError, match=r"'x': fault_onset_s \(50.0, 60.0\) must lie inside the episode "
                                         r"\(high < duration_s 20 s\)"):  # fmt: skip
        _scenario(fault_count=(1, 1), fault_onset_s=(50, 60))
    with pytest.raises(ValueError, match=r"fault_onset_s \(2.0, 10.0\) must lie inside .*duration_s 8 s"):
        _scenario(duration_s=8.0, fault_count=(1, 2))
    _scenario(duration_s=8.0, fault_count=(1, 2), fault_onset_s=(2.0, 7.5))
    _scenario(duration_s=8.0, fault_count=(0, 0))  # no faults drawn: the (unused) default onsets do not matter
    with pytest.raises(ValueError, match=r"fixed_faults\[0\] begins at onset_s 30 s, not inside the episode"):
        _scenario(fixed_faults=(FaultSpec(0, "loe", 30.0, 0.5),))


def test_a_mixture_draws_its_entries_with_its_own_duration():
    with pytest.raises(ValueError, match=r"'m': its mixture entry 'loe': fault_onset_s .* duration_s 6 s"):
        Scenario(name="m", duration_s=6.0, mixture=(("nominal", 1.0), ("loe", 1.0)))
    inner = Scenario(name="inner", mixture=(("paper", 1.0),))  # paper's fault begins at 3 s
    with pytest.raises(ValueError, match=r"'outer': its mixture entry 'paper': fixed_faults\[0\] begins at onset_s 3"):
        Scenario(name="outer", duration_s=2.0, mixture=((inner, 1.0),))
    Scenario(name="m", duration_s=6.0, mixture=(("nominal", 1.0),))


def test_the_episode_outlasts_the_envelope_s_initial_hold():
    with pytest.raises(ValueError, match=r"duration_s 2 s must exceed the envelope's initial_hold_s 3 s"):
        _scenario(duration_s=2.0, envelope=EnvelopeSpec(initial_hold_s=3.0))


@pytest.mark.parametrize(("changes", "match"), [
    ({"fault_kinds": ("stuck", "float"), "fault_kind_weights": (1,)}, "one whole number per fault kind"),
    ({"fault_count": (1, 1), "fault_kinds": ()}, r"fault_count \(1, 1\) draws faults, but fault_kinds names no"),
    ({"fault_count": (1, 4), "fault_kinds": ("loe", "gyro_bias")}, "hold at most 3"),
    ({"reference_kinds": ("random",), "reference_frequency_rad_s": (0.0, 1.0)}, "at 0.01 rad/s or above"),
    ({"reference_step_period_s": (2.0, 4.0)}, "at least twice the longest reference_step_rise_s"),
    ({"reference_kinds": ("steps",), "reference_amplitude_deg": (1.0, 8.0), "reference_step_rise_s": (0.05, 0.1),
      "reference_step_period_s": (1.0, 2.0)},
     r"with reference_amplitude_deg \(1.0, 8.0\), reference_step_rise_s \(0.05, 0.1\) its references can reach"),
])  # fmt: skip
def test_fields_that_tie_together_are_checked_together(changes, match):
    with pytest.raises(ValueError, match=match):
        _scenario(**changes)


# -- what must still build ---------------------------------------------------------------------------------


def test_every_shipped_suite_builds_and_its_dict_form_builds_the_same_scenario():
    for level in LEVELS.values():
        for name, sc in level.suites.items():
            again = dataclass_from_dict(Scenario, dataclasses.asdict(sc))
            assert again == sc and hash(again) == hash(sc), (level.number, name)
    assert SUITES["paper"].theta_trim_deg == (-0.54, -0.54)


def test_lists_and_ints_are_kept_as_tuples_and_floats():
    sc = _scenario(theta_trim_deg=[0, 1], turbulence=["light"], fault_count=[1, 1], duration_s=np.float32(12))
    assert sc.theta_trim_deg == (0.0, 1.0) and isinstance(sc.theta_trim_deg[0], float)
    assert sc.turbulence == ("light",) and sc.fault_count == (1, 1) and type(sc.duration_s) is float
    assert sc == _scenario(theta_trim_deg=(0.0, 1.0), turbulence=("light",), fault_count=(1, 1), duration_s=12.0)


def test_the_shortest_scenario_runs_its_minimum_duration():
    env = TwinOtterPitchEnv(scenario=_scenario(duration_s=MIN_DURATION_S, fault_count=(1, 1), fault_onset_s=(0.2, 0.5)))
    policy = baselines.make("pid", env)
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
        steps += 1
        done = terminated or truncated
    assert truncated and steps == round(MIN_DURATION_S / env.dt) and len(env.episode.faults) == 1


# -- the property: build and reset, or a clear refusal naming a field that was set ------------------------

junk = st.one_of(st.none(), st.text(max_size=3), st.just(float("nan")), st.just(math.inf), st.just(-1e300),
                 st.booleans(), st.complex_numbers(max_magnitude=2), st.lists(st.integers(-2, 5), max_size=3),
                 st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))  # fmt: skip
number = st.one_of(st.floats(-5.0, 40.0, allow_nan=False), st.integers(-2, 30), st.builds(np.float32, st.floats(0, 5)))


def _mostly(valid, *bad):
    """``valid`` three times in four, else one of ``bad`` or junk (``one_of`` would weigh every junk branch alike)."""
    wrong = st.one_of(*bad, junk)
    return st.integers(0, 3).flatmap(lambda k: wrong if k == 3 else valid)  # (shrinks to valid)


def _range(low: float, high: float):
    value = st.floats(low, high, allow_nan=False)
    return _mostly(st.tuples(value, value).map(sorted).map(tuple), st.tuples(number, number))


def _names(allowed, max_size: int = 4):
    return _mostly(st.lists(st.sampled_from(allowed), min_size=1, max_size=max_size, unique=True),
                   st.lists(st.one_of(st.sampled_from(allowed), st.text(max_size=3)), max_size=3),
                   st.sampled_from(allowed))  # fmt: skip


faults = st.lists(st.one_of(
    st.builds(FaultSpec, st.sampled_from([0, 1]), st.just("loe"), st.floats(0, 30), st.floats(0.1, 1.0)),
    st.builds(FaultSpec, st.sampled_from([0, 1]), st.sampled_from(["stuck", "float"]), st.floats(0, 30)),
    st.builds(FaultSpec, st.integers(-2, 3), st.sampled_from([*FAULT_KINDS, "jam"]), number, number), junk,
), max_size=3)  # fmt: skip
VALUES = {
    "name": st.integers(0, 7).flatmap(lambda k: junk if k == 7 else st.sampled_from(["h", "q"])),
    "duration_s": _mostly(st.floats(0.5, 40.0), number),
    "theta_trim_deg": _range(-4.0, 7.0),
    "initial_error_deg": _range(-35.0, 35.0),
    "initial_error_choices_deg": _mostly(st.lists(st.floats(-30, 30), max_size=4), st.lists(number, max_size=4)),
    "reference_kinds": _names(REFERENCE_KINDS),
    "reference_amplitude_deg": _range(0.0, 9.0),
    "reference_frequency_rad_s": _range(0.0, 6.0),
    "reference_step_period_s": _range(0.0, 20.0),
    "reference_step_rise_s": _range(0.0, 6.0),
    "fixed_reference": _mostly(st.sampled_from([None, ReferenceSpec("sine", 0.0, ((1.0 * DEG, 0.5, 0.0),))])),
    "fault_count": _mostly(st.tuples(st.integers(0, 2), st.integers(0, 3)).map(sorted).map(tuple),
                           st.tuples(st.integers(0, 5), st.integers(0, 5))),
    "fault_kinds": _names(FAULT_KINDS),
    "fault_kind_weights": _mostly(st.lists(st.integers(1, 3), max_size=2), st.lists(st.integers(0, 3), max_size=4)),
    "fault_onset_s": _range(0.0, 30.0),
    "loe_health": _range(0.0, 1.0),
    "stuck_hold_probability": _mostly(st.floats(0, 1), number),
    "stuck_max_offset_deg": _mostly(st.floats(0.1, 10), number, st.just(math.inf)),
    "fixed_faults": _mostly(faults),
    "parameter_spread": _mostly(st.floats(0, 0.3), number),
    "icing_severity": _range(0.0, 0.6),
    "turbulence": _names(("none", "light", "moderate", "severe", "storm")),
    "sensor_noise": _mostly(st.booleans()),
    "envelope": _mostly(st.builds(EnvelopeSpec, initial_hold_s=st.floats(0, 7.9))),
    "mixture": _mostly(st.lists(st.tuples(st.sampled_from(["nominal", "loe", "paper"]), st.floats(0.1, 2)), max_size=3),
                       st.lists(st.tuples(st.sampled_from(["nominal", "bogus"]), number), max_size=3)),
}  # fmt: skip
VALUES.update({name: _range(0.01, 0.9) for name in _KIND_RANGE_FIELDS})  # (most inside each kind's bounds)
VALUES.update({name: _mostly(st.floats(0.1, 10.0), number) for name in NUMBER_FIELDS if name not in VALUES})
assert set(VALUES) == set(FIELDS)
scenario_fields = st.lists(st.sampled_from([n for n in FIELDS if n != "name"]), max_size=4, unique=True).flatmap(
    lambda names: st.fixed_dictionaries({n: VALUES[n] for n in names}))
DRAW_FAILURE = re.compile(r"^scenario '[hq]\w*': (no fault set|no initial error|a drawn operating point|"
                          r"a second fault)")  # (raise_draw_error's messages)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(changes=scenario_fields, name=VALUES["name"])
def test_random_fields_build_a_scenario_the_env_resets_with_or_are_refused_naming_one(changes, name):
    try:
        sc = Scenario(name=name, **changes)
    except (ValueError, KeyError, TypeError) as e:
        given_names = {"name", *changes}
        assert any(n in str(e) for n in given_names), (changes, str(e))
        return
    env = TwinOtterPitchEnv(scenario=sc, max_duration_s=MAX_TIME_S)
    try:
        obs, _ = env.reset(seed=0)
    except ValueError as e:  # a draw that cannot be completed is only known when drawn; it says why
        assert DRAW_FAILURE.match(str(e)), str(e)
        return
    assert env.observation_space.contains(obs)
    obs, reward, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.isfinite(obs).all() and math.isfinite(reward)
