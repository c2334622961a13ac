"""The feasibility certifier (experiments/feasibility.py): deterministic copies, the linearisation,
a feasible and an impossible episode, bad input, the CLI; level 2's servo and range faults."""

from __future__ import annotations

import copy
import json

import gymnasium as gym
import numpy as np
import pytest

import otter_gym  # noqa: F401
from experiments import cli
from experiments import feasibility as FZ
from otter_gym.units import DEG

BOTH_LOST = {"faults": [{"segment": 0, "kind": "float", "onset_s": 0.5},
                        {"segment": 1, "kind": "stuck", "onset_s": 0.5, "angle_deg": 12.0}],
             "initial_error_deg": 0.0}  # fmt: skip
SERVO_AND_RANGE = {"faults": [{"segment": 0, "kind": "inversion", "onset_s": 0.2},
                              {"segment": 0, "kind": "degraded", "onset_s": 0.3, "rate_limit_deg_s": 10.0,
                               "time_constant_s": 0.08},
                              {"segment": 1, "kind": "range", "onset_s": 0.4, "half_range_deg": 1.0}],
                   "initial_error_deg": 0.0}  # fmt: skip
LEVEL2_EPISODES = {"degraded": ("loe", 100031, 2.84), "inversion": ("stuck", 100032, 2.43),
                   "range": ("stuck", 100039, 3.24)}
"""Level-2 tuning episodes with one fault of the kind, and the certifier's default start (onset − 0.2 s)."""


def _replay_margin(scenario, seed, actions, options=None, level=0, start_s=0.0):
    """Worst margin of ``actions`` flown by a fresh env from ``start_s`` (the oracle flies it up to there)."""
    env = gym.make(FZ.ENV_ID, scenario=scenario, level=level)
    env.reset(seed=seed, options=options)
    FZ._fly_oracle(env.unwrapped, round(start_s / env.unwrapped.dt))
    worst = 0.0
    for a in actions:
        info = env.step(np.asarray(a))[4]
        e = info["error"]
        worst = max(worst, e / info["bound_upper"] if e >= 0 else e / info["bound_lower"])
    return worst


def test_env_copies_step_identically():
    # turbulence and sensor noise: each copy draws its noise from its own copy of the generator
    env = gym.make(FZ.ENV_ID, scenario="compound").unwrapped
    env.reset(seed=7)
    a_env, b_env = copy.deepcopy(env), copy.deepcopy(env)
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = rng.uniform(-0.3, 0.1, size=2)
        ia, ib = a_env.step(a)[4], b_env.step(a)[4]
        assert ia["error"] == ib["error"] and np.array_equal(ia["state"], ib["state"])
        assert ia["bound_lower"] == ib["bound_lower"] and np.array_equal(ia["elevator"], ib["elevator"])


def test_linearisation_matches_finite_differences_of_the_env():
    env = gym.make(FZ.ENV_ID, scenario="nominal").unwrapped
    env.reset(seed=1, options=BOTH_LOST)
    plant = FZ.Plant(copy.deepcopy(env), 80)  # the faults hit at step 50: captures included
    hold = np.tile(plant.p0, (80, 1))
    tr = plant.simulate(hold)
    G = plant.linearise(tr)
    for k, j in [(10, 0), (30, 1), (49, 0), (60, 1)]:
        moved = hold.copy()
        moved[k, j] += 1e-5  # one step out and back: well inside the rate limit
        fd = (plant.simulate(moved).error - tr.error) / 1e-5
        np.testing.assert_allclose(G[:, 2 * k + j], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    assert np.all(G[:60, 2 * 60:] == 0.0)  # causal: no step depends on later positions


def test_easy_episode_is_certified_feasible():
    r = FZ.certify("nominal", 1, horizon_s=1.0, warm_start="hold")
    assert r.feasible is True and r.worst_margin < 1.0 and r.start_s == 0.0
    assert r.iterations >= 1 and len(r.actions) == 100  # the LP had to work: holding the trim fails
    assert r.history[0]["actual"] is not None
    # the returned commands fly the episode on a fresh env
    assert _replay_margin("nominal", 1, r.actions) == pytest.approx(r.worst_margin, rel=1e-12)


def test_both_surfaces_lost_is_not_certified_feasible():
    r = FZ.certify("nominal", 1, start_s=0.0, horizon_s=2.0, options=BOTH_LOST)
    assert r.feasible is not True
    assert r.worst_margin > 1.0 and r.lp_bound is not None and r.lp_bound > 1.0
    assert r.feasible is False and "linearised plant" in r.message
    assert _replay_margin("nominal", 1, r.actions, BOTH_LOST) == pytest.approx(r.worst_margin, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"scenario": "no-such-suite"}, KeyError, "unknown suite"),
        ({"horizon_s": 0.0}, ValueError, "horizon_s"),
        ({"horizon_s": -1.0}, ValueError, "horizon_s"),
        ({"horizon_s": float("nan")}, ValueError, "horizon_s"),
        ({"iterations": -1}, ValueError, "iterations"),
        ({"start_s": -0.5}, ValueError, "start_s"),
        ({"start_s": 25.0}, ValueError, "end of the episode"),
        ({"warm_start": "pid"}, ValueError, "warm_start"),
    ],
)
def test_bad_input_is_rejected(kwargs, error, match):
    args = {"scenario": "nominal", "seed": 1, "horizon_s": 0.5, **kwargs}
    with pytest.raises(error, match=match):
        FZ.certify(**args)


def test_cli_one_line_per_seed_and_json(tmp_path, capsys):
    out = tmp_path / "feasibility.json"
    code = cli.main(["feasibility", "--suite", "nominal", "--seeds", "1", "2", "--horizon-s", "0.3",
                     "--iterations", "3", "--out", str(out)])  # fmt: skip
    assert code == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("nominal seed")]
    assert len(lines) == 2 and lines[0].startswith("nominal seed 1: feasible, worst margin")
    data = json.loads(out.read_text())
    assert [r["seed"] for r in data["results"]] == [1, 2]
    assert data["results"][0]["verdict"] == "feasible" and len(data["results"][0]["actions"]) == 30
    assert cli.main(["feasibility", "--suite", "nope", "--seeds", "1"]) == 2


def _start_plant(scenario, seed, start_s, steps, level=2, options=None):
    env = gym.make(FZ.ENV_ID, scenario=scenario, level=level).unwrapped
    env.reset(seed=seed, options=options)
    FZ._fly_oracle(env, round(start_s / env.dt))
    return env, FZ.Plant(copy.deepcopy(env), steps)


def test_servo_and_range_faults_enter_the_actuator_and_the_linearisation():
    env, plant = _start_plant("nominal", 1, 0.0, 60, options=SERVO_AND_RANGE)
    dt = env.dt
    # segment 0 inverted from step 20 (its targets mirrored), degraded from step 30; segment 1 healthy
    assert plant.command_sign[19, 0] == 1.0 and np.all(plant.command_sign[20:, 0] == -1.0)
    assert np.all(plant.command_sign[:, 1] == 1.0)
    assert plant.target_low[20, 0] == pytest.approx(-14 * DEG) and plant.target_low[20, 1] == pytest.approx(-26 * DEG)
    assert plant.servo_move[29, 0] == pytest.approx(40 * DEG * dt)
    assert plant.servo_move[30, 0] == pytest.approx(10 * DEG * dt)
    assert plant.servo_lag[30, 0] == pytest.approx(1 - np.exp(-dt / 0.08)) and plant.servo_move[30, 1] == plant.max_move
    hold = np.tile(plant.p0, (60, 1))
    tr = plant.simulate(hold)
    assert np.array_equal(tr.positions, hold)  # the (sign-flipped) commands hold the positions exactly
    # the range captures segment 1 at step 40: its interval bounds the positions from step 41 on
    assert tr.ranges[40] == [] and tr.ranges[41] == [(1, 2)]
    np.testing.assert_allclose(tr.limits[41, :, 1], plant.p0[1] + np.array([-1.0, 1.0]) * DEG, atol=1e-15)
    G = plant.linearise(tr)
    assert set(tr.centre_sens) == {2} and np.flatnonzero(tr.centre_sens[2][45]).tolist() == [2 * 40 + 1]
    for k, j in [(10, 0), (25, 0), (35, 0), (40, 1), (50, 1)]:
        moved = hold.copy()
        moved[k, j] += 1e-5
        sim = plant.simulate(moved)
        assert np.array_equal(sim.positions, moved)
        fd = (sim.error - tr.error) / 1e-5
        np.testing.assert_allclose(G[:, 2 * k + j], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    too_fast = hold.copy()
    too_fast[31:, 0] += np.arange(1, 30) * 0.2 * DEG  # twice the degraded servo's rate: clipped to it
    assert np.diff(plant.simulate(too_fast).positions[30:, 0]).max() == pytest.approx(0.1 * DEG, rel=1e-12)


@pytest.mark.parametrize("kind", sorted(LEVEL2_EPISODES))
def test_lp_positions_are_exactly_reachable_at_level_2(kind):
    # the LP's actuator constraints are the servo's own (rate, lag, mirror, interval): the commands reach them
    scenario, seed, start = LEVEL2_EPISODES[kind]
    env, plant = _start_plant(scenario, seed, start, 60)
    assert [f.kind for f in env.episode.faults] == [kind]
    tr = plant.simulate(np.tile(plant.p0, (60, 1)))
    G = plant.linearise(tr)
    dP, t_star = FZ.solve_lp(plant, tr, G, None)
    want = tr.positions + dP
    sim = plant.simulate(want)
    np.testing.assert_allclose(sim.positions, want, rtol=0, atol=1e-12)
    step = np.abs(np.diff(np.vstack([plant.p0, want]), axis=0))
    assert np.all(step <= plant.servo_move * (1 + 1e-12)) and (step / plant.servo_move).max() > 0.99  # the rate binds
    assert sim.worst < min(0.1, tr.worst) and sim.worst == pytest.approx(t_star, abs=1e-3)


@pytest.mark.parametrize("kind", ["degraded", "inversion"])
def test_level_2_servo_fault_is_certified_and_replays(kind):
    scenario, seed, start = LEVEL2_EPISODES[kind]
    r = FZ.certify(scenario, seed, horizon_s=0.6, warm_start="hold", stop_margin=0.05, level=2)
    assert r.level == 2 and r.start_s == pytest.approx(start) and len(r.actions) == 60
    assert r.feasible is True and r.iterations >= 1 and r.worst_margin < 0.05
    worst = _replay_margin(scenario, seed, r.actions, level=2, start_s=r.start_s)
    assert worst == pytest.approx(r.worst_margin, rel=1e-12) and worst < 1.0


def test_range_limited_segment_with_the_other_floating_is_infeasible():
    # segment 1 keeps ±1° about where it was at 0.5 s, segment 0 floats to the trail: no trim is left
    faults = {"faults": [{"segment": 1, "kind": "range", "onset_s": 0.5, "half_range_deg": 1.0},
                         {"segment": 0, "kind": "float", "onset_s": 0.5}], "initial_error_deg": 0.0}  # fmt: skip
    r = FZ.certify("nominal", 1, start_s=0.6, horizon_s=1.0, options=faults, level=2)
    assert r.feasible is False and r.model_checked and r.lp_bound > 1.0  # the linear model holds inside the range
    assert _replay_margin("nominal", 1, r.actions, faults, 2, r.start_s) == pytest.approx(r.worst_margin, rel=1e-12)


def test_level_option_and_suites_of_the_level(capsys):
    assert cli.main(["feasibility", "--level", "2", "--suite", "paper", "--seeds", "1"]) == 2
    assert "unknown suite 'paper' at level 2; known: ['compound', 'damage'" in capsys.readouterr().err
    assert cli.main(["feasibility", "--level", "3", "--suite", "nominal", "--seeds", "1"]) == 2
    assert "level must be one of [0, 1, 2], got 3" in capsys.readouterr().err
    with pytest.raises(KeyError, match="unknown suite 'sensor'; known"):
        FZ.certify("sensor", 1, level=0)
    assert cli.main(["feasibility", "--level", "2", "--suite", "damage", "--seeds", "1", "--horizon-s", "0.2",
                     "--start-s", "1.0", "--iterations", "2"]) == 0  # fmt: skip
    assert capsys.readouterr().out.startswith("damage seed 1 (level 2): feasible")
