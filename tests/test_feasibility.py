"""The feasibility certifier (experiments/feasibility.py): deterministic copies, the linearisation,
a feasible and an impossible episode, bad input, the CLI."""

from __future__ import annotations

import copy
import json

import gymnasium as gym
import numpy as np
import pytest

import otter_gym  # noqa: F401
from experiments import cli
from experiments import feasibility as FZ

BOTH_LOST = {"faults": [{"segment": 0, "kind": "float", "onset_s": 0.5},
                        {"segment": 1, "kind": "stuck", "onset_s": 0.5, "angle_deg": 12.0}],
             "initial_error_deg": 0.0}  # fmt: skip


def _replay_margin(scenario, seed, actions, options=None):
    """Worst margin of ``actions`` flown from reset by a fresh env (start_s = 0)."""
    env = gym.make(FZ.ENV_ID, scenario=scenario)
    env.reset(seed=seed, options=options)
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
