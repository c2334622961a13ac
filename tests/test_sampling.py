"""The compiled episode draw (otter_gym.sampling) and numpy generators in compiled code."""

from __future__ import annotations

import copy
import pickle

import numba
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from otter_gym import sampling as S
from otter_gym.dynamics import ActuatorParams, TwinOtterParams
from otter_gym.envs import TwinOtterPitchEnv, TwinOtterPitchVectorEnv
from otter_gym.faults import FaultSpec
from otter_gym.generators import GeneratorTable, generator_from_pointers
from otter_gym.scenarios import (
    Scenario,
    elevator_authority,
    episode_from_row,
    episode_to_row,
    plant_array,
    stuck_reachable_range,
)
from otter_gym.units import DEG

P, A = TwinOtterParams(), ActuatorParams()


@numba.njit
def _draws(pointers, rows, out):
    for k in range(rows.size):
        rng = generator_from_pointers(pointers[rows[k]])
        out[k, 0] = rng.uniform(-2.0, 3.0)
        out[k, 1] = rng.integers(0, 7)
        out[k, 2] = rng.standard_normal()
        out[k, 3] = rng.standard_normal(dtype=np.float32)
        out[k, 4] = rng.standard_gamma(1.0)
        out[k, 5] = rng.permutation(2)[0]


def test_compiled_draws_through_pointers_are_numpys_stream():
    table = GeneratorTable(5)
    twins = []
    for i in range(5):
        table.set(i, np.random.default_rng(40 + i))
        twins.append(np.random.default_rng(40 + i))
    rows = np.array([3, 0, 4, 4, 1])
    out = np.zeros((rows.size, 6))
    _draws(table.pointers, rows, out)
    expected = [[t.uniform(-2.0, 3.0), t.integers(0, 7), t.standard_normal(), t.standard_normal(dtype=np.float32),
                 t.standard_gamma(1.0), t.permutation(2)[0]] for t in (twins[i] for i in rows)]  # fmt: skip
    assert_array_equal(out, np.array(expected))
    for g, t in zip(table.generators, twins, strict=True):  # the Python objects advanced with them
        assert g.bit_generator.state == t.bit_generator.state
    with pytest.raises(ValueError, match=r"numpy\.random\.Generator"):
        table.set(0, np.random.RandomState(0))


def test_a_copied_or_unpickled_env_draws_from_its_own_generators():
    """Deep copies and pickles must not keep drawing through the original's pointers."""
    env = TwinOtterPitchVectorEnv(num_envs=3, scenario="compound")
    env.reset(seed=11)
    twin = TwinOtterPitchVectorEnv(num_envs=3, scenario="compound")
    twin.reset(seed=11)
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    a = np.full((3, 2), -0.1)
    for _ in range(40):
        outs = [c.step(a)[0] for c in copies]
    reference = [twin.step(a)[0] for _ in range(40)][-1]
    for o in outs:
        assert_array_equal(o, reference)
    # the original has not moved on: its next 40 steps are the twin's first 40 again
    twin.reset(seed=11)
    for _ in range(40):
        assert_array_equal(env.step(a)[0], twin.step(a)[0])


RICH = Scenario(
    name="rich", fault_count=(0, 2), fault_kinds=("loe", "stuck", "float"), fault_kind_weights=(1, 2, 1),
    turbulence=("none", "light", "severe"), parameter_spread=0.15, icing_severity=(0.1, 0.4), sensor_noise=True,
    reference_kinds=("random", "steps", "sine", "constant"), initial_error_deg=(-12.0, 6.0), theta_trim_deg=(0.0, 1.5),
    fault_onset_s=(1.0, 4.0), loe_health=(0.4, 0.8),
)  # fmt: skip


def test_drawn_episodes_respect_their_scenario():
    rng = np.random.default_rng(3)
    margin = RICH.min_elevator_margin_deg * DEG
    structural_kinds = {"stuck", "float"}
    for _ in range(300):
        ep = RICH.sample(rng, P, A)
        assert 0.0 <= ep.theta_trim_rad / DEG <= 1.5 and -12.0 <= ep.initial_error_rad / DEG <= 6.0 + 1e-9
        assert all(0.85 <= s <= 1.15 for s in ep.parameter_scale) and 0.1 <= ep.icing.severity <= 0.4
        assert ep.turbulence in RICH.turbulence and ep.sensor_noise and ep.reference.kind in RICH.reference_kinds
        assert 0 <= len(ep.faults) <= 2 and len({f.segment for f in ep.faults}) == len(ep.faults)
        assert sum(f.kind in structural_kinds for f in ep.faults) <= 1
        for f in ep.faults:
            assert 1.0 <= f.onset_s <= 4.0
            if f.kind == "loe":
                assert 0.4 <= f.health <= 0.8
            if f.kind == "stuck" and f.angle_rad is not None:
                lo, hi = stuck_reachable_range(f.segment, ep.trim_deflection_rad, P.d, A, 4.0 * DEG)
                assert lo <= f.angle_rad <= hi
        lo, hi = elevator_authority(ep.faults, ep.trim_deflection_rad, P.d, A)
        assert lo + margin <= ep.trim_deflection_rad <= hi - margin  # at least the starting trim
        assert ep.initial_state[3] == 0.0 and ep.rejected_fault_draws >= 0 and ep.rejected_initial_errors >= 0


def test_weights_and_mixtures_draw_in_their_proportions():
    rng = np.random.default_rng(5)
    stuck = Scenario(name="w", fault_count=(1, 1), fault_kinds=("stuck", "float"), fault_kind_weights=(3, 1))
    kinds = [stuck.sample(rng, P, A).faults[0].kind for _ in range(2000)]
    assert abs(kinds.count("stuck") / 2000 - 0.75) < 0.04  # 4 standard errors
    mix = Scenario(name="m", duration_s=12.0, mixture=(("loe", 1.0), (Scenario(name="inner", mixture=(
        ("stuck", 2.0), ("nominal", 1.0))), 3.0)))  # fmt: skip
    eps = [mix.sample(rng, P, A) for _ in range(2000)]
    names = [e.scenario for e in eps]
    assert abs(names.count("loe") / 2000 - 0.25) < 0.04 and abs(names.count("stuck") / 2000 - 0.5) < 0.045
    assert {e.duration_s for e in eps} == {12.0}  # the outermost mixture's duration


def test_episode_rows_round_trip_exactly():
    rng = np.random.default_rng(9)
    tables, names = RICH.table()
    row = np.empty(S.EPISODE_ROW)
    for _ in range(50):
        code, _ = S.draw_episode_jit(rng, tables, plant_array(P, A), row)
        assert code == S.OK
        again = np.empty(S.EPISODE_ROW)
        episode_to_row(episode_from_row(row, names), int(row[S.E_SCENARIO]), again)
        assert_array_equal(again, row)


def test_the_env_and_sample_draw_the_same_episode():
    env = TwinOtterPitchEnv(scenario=RICH)
    env.reset(seed=21)
    assert env.episode == RICH.sample(np.random.default_rng(21), P, A)
    venv = TwinOtterPitchVectorEnv(num_envs=3, scenario=RICH)
    venv.reset(seed=20)
    assert venv.episode(1) == env.episode and venv.episodes[1] is venv.episode(1)


@pytest.mark.parametrize(("changes", "match"), [
    ({"theta_trim_deg": (1.0, 0.0)}, "theta_trim_deg must have low <= high"),
    ({"reference_amplitude_deg": (0.5, 20.0)}, "reference_amplitude_deg"),
    ({"reference_kinds": ("sine",), "reference_frequency_rad_s": (0.2, 9.0)}, "reference_frequency_rad_s"),
    ({"reference_step_period_s": (2.0, 4.0)}, "at least twice the longest"),
    ({"initial_error_choices_deg": tuple(range(40))}, "at most 32"),
    ({"initial_error_deg": (-40.0, 0.0)}, "initial_error_deg"),
    ({"fault_count": (2, 1)}, "fault_count"),
    ({"loe_health": (0.0, 0.5), "fault_count": (1, 1)}, "loe_health"),
    ({"icing_severity": (0.0, 0.9)}, "icing_severity"),
    ({"turbulence": ()}, "turbulence needs 1 to 16"),
    ({"stuck_hold_probability": 1.5, "fault_count": (1, 1), "fault_kinds": ("stuck",)}, "stuck_hold_probability"),
])  # fmt: skip
def test_bad_scenarios_are_refused_when_the_env_is_built(changes, match):
    with pytest.raises(ValueError, match=match):
        TwinOtterPitchEnv(scenario=Scenario(name="bad", **changes))


@pytest.mark.parametrize(("changes", "match"), [
    ({"name": 123}, "Scenario.name must be a non-empty string"),
    ({"name": " "}, "Scenario.name must be a non-empty string"),
    ({"duration_s": "20"}, "duration_s must be a real number"),
    ({"envelope": None}, "envelope must be an EnvelopeSpec"),
    ({"fault_kinds": "loe"}, "fault_kinds must be a tuple"),
    ({"turbulence": "severe"}, "turbulence must be a tuple"),
    ({"reference_kinds": "sine"}, "reference_kinds must be a tuple"),
    ({"mixture": "loe"}, "mixture must be a tuple"),
])  # fmt: skip
def test_a_field_of_the_wrong_type_is_refused_when_the_scenario_is_built(changes, match):
    with pytest.raises(ValueError, match=match):
        Scenario(**{"name": "bad", **changes})


def test_a_scenario_that_cannot_be_drawn_names_the_reason():
    only_jams = Scenario(name="jams", fault_count=(2, 2), fault_kinds=("stuck",))
    with pytest.raises(ValueError, match=r"'jams'.*at most one jam or float"):
        TwinOtterPitchVectorEnv(num_envs=2, scenario=only_jams).reset(seed=0)
    no_room = Scenario(name="tight", fixed_faults=(), fault_count=(1, 1), fault_kinds=("float",),
                       min_elevator_margin_deg=30.0)  # fmt: skip
    with pytest.raises(ValueError, match=r"'tight'.*no fault set in 1000 draws"):
        TwinOtterPitchEnv(scenario=no_room).reset(seed=0)


def test_sample_refuses_what_is_not_a_generator():
    with pytest.raises(ValueError, match=r"needs a numpy\.random\.Generator.*RandomState"):
        RICH.sample(np.random.RandomState(0), P, A)


def test_fixed_faults_keep_their_order_and_values():
    faults = (FaultSpec(1, "stuck", 2.0, angle_rad=0.05), FaultSpec(0, "loe", 1.0, 0.5, ramp_s=2.0))
    ep = Scenario(name="fixed", fixed_faults=faults).sample(np.random.default_rng(0), P, A)
    assert ep.faults == faults and ep.rejected_fault_draws == 0


def test_a_failed_reset_changes_no_sub_environment():
    """Half the draws of this scenario cannot be completed: a reset that fails leaves every
    sub-environment's episode, plant state and readable episode as they were."""
    bad = Scenario(name="half", fault_kinds=("stuck",), fault_count=(1, 2))
    env = TwinOtterPitchVectorEnv(num_envs=3, scenario=bad)
    outcomes = {}
    for seed in range(0, 200, 3):
        try:
            env.reset(seed=seed)
            outcomes.setdefault("ok", seed)
        except ValueError as e:
            assert "at most one jam or float" in str(e)
            outcomes.setdefault("failed", seed)
    assert {"ok", "failed"} <= set(outcomes)
    env.reset(seed=outcomes["ok"])
    env.step(np.zeros((3, 2)))
    before = (env._batch.episodes.copy(), env._batch.state.copy(), env.episodes)
    with pytest.raises(ValueError, match="at most one jam or float"):
        env.reset(seed=outcomes["failed"])
    assert_array_equal(env._batch.episodes, before[0])
    assert_array_equal(env._batch.state, before[1])
    assert env.episodes == before[2]
    with pytest.raises(KeyError, match="unknown reset option"):  # the options path too
        env.reset(seed=outcomes["ok"], options={"bogus": 1})
    assert_array_equal(env._batch.episodes, before[0])


def test_every_field_keeps_its_range_and_combinations_are_checked_where_drawn_from():
    # each field's own range holds whether or not the draw uses it ...
    refused = [
        {"reference_kinds": ("constant",), "reference_frequency_rad_s": (0.2, 6.0)},  # frequency unused
        {"initial_error_choices_deg": (1.0, 2.0), "initial_error_deg": (-40.0, 40.0)},  # range unused
        {"loe_health": (0.0, 0.9), "fault_count": (0, 0)},  # no faults drawn
        {"reference_kinds": ("sine",), "reference_step_period_s": (6.0, 2.0)},  # no steps drawn
    ]
    for changes in refused:
        with pytest.raises(ValueError, match=next(iter(changes.keys() - {"reference_kinds", "fault_count",
                                                                          "initial_error_choices_deg"}))):
            Scenario(name="bad", **changes)
    # ... but what ties fields together only where the draw uses them
    accepted = [
        {"theta_trim_deg": [-0.5, 2.0]},  # a list, as JSON gives it
        {"reference_kinds": ("sine",), "reference_step_period_s": (2.0, 4.0)},  # no steps: no period >= 2 rise
        {"duration_s": 5.0, "fault_onset_s": (2.0, 10.0)},  # no faults drawn: onsets beyond the end unused
        {"reference_kinds": ("constant",), "reference_frequency_rad_s": (0.0, 0.5)},  # no 'random' reference
    ]
    for changes in accepted:
        TwinOtterPitchEnv(scenario=Scenario(name="ok", **changes)).reset(seed=0)
    with pytest.raises(ValueError, match="sensor_noise must be True or False"):
        TwinOtterPitchEnv(scenario=Scenario(name="y", sensor_noise=1))


def test_a_shallow_copy_of_a_generator_table_keeps_its_own_generators():
    table = GeneratorTable(2)
    table.set(0, np.random.default_rng(1))
    other = copy.copy(table)
    other.set(0, np.random.default_rng(2))
    assert other.generators is not table.generators
    assert table.generators[0].bit_generator.state == np.random.default_rng(1).bit_generator.state
