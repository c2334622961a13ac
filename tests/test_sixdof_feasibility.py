"""The whole aircraft's feasibility certifier (experiments/sixdof_feasibility.py): kept rows repeat the flight, the
linearisation against finite differences of the plant, the LP's positions reachable, a window the oracle fails
certified feasible (and replayed), one certified infeasible, bad input, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import cli
from experiments import sixdof_feasibility as SF
from otter_gym.envs.sixdof_env import TwinOtterVectorEnv
from otter_gym.faults import F_SURFACE

JAM_WINDOW = ("compound", 200163, 1, 8.3)
"""A level-1 test episode (a floating left aileron at 5.7 s, the rudder jammed at 8.5 s) and a start 0.2 s before
the jam: the window holds the jam's capture."""
ORACLE_FAILURE = ("stuck", 200433, 1, 17.0)
"""The level-1 test episode the oracle fails latest (right aileron jammed at 11.2 s; outside from 17.5 s): the
benchmark's published failure, not a tuning episode."""
LATERAL_LOST = {"faults": [{"surface": s, "kind": "stuck", "onset_s": 0.5, "angle_deg": 0.0}
                           for s in ("aileron_left", "aileron_right", "rudder")]}  # fmt: skip
"""Both ailerons and the rudder jammed at neutral: no bank turn can be flown (nominal seed 5 rolls in at 5 s)."""


def _plant(scenario, seed, level, start_s, steps, options=None):
    env = TwinOtterVectorEnv(1, scenario=scenario, level=level)
    env.reset(seed=seed, options=options)
    flight = SF._fly_oracle(env)
    k0 = round(start_s / env.batch.dt)
    return SF.WholeAircraftPlant(flight.snaps[k0], steps, scenario, level), flight.snaps, k0


def _replay_margin(scenario, seed, level, start_s, actions, options=None) -> float:
    """The worst margin of ``actions`` flown by a fresh env from ``start_s`` (the oracle flies it up to there)."""
    import baselines

    env = TwinOtterVectorEnv(1, scenario=scenario, level=level)
    obs, _ = env.reset(seed=seed, options=options)
    oracle = baselines.make("oracle", env)
    for k in range(round(start_s / env.batch.dt)):
        obs = env.step(np.asarray(oracle.predict(obs, episode_start=np.array([k == 0]))[0], dtype=np.float64))[0]
    worst = 0.0
    for a in actions:
        info = env.step(np.asarray(a)[None])[4]
        assert info["loss_of_control"][0] == 0
        for e, lo, up in (("error_theta", "theta_bound_lower", "theta_bound_upper"),
                          ("error_phi", "phi_bound_lower", "phi_bound_upper")):  # fmt: skip
            x = info[e][0]
            worst = max(worst, x / info[up][0] if x >= 0 else x / info[lo][0])
        worst = max(worst, abs(info["beta"][0]) / (env.level.beta_bound_deg * np.pi / 180))
    return worst


def test_kept_rows_repeat_the_flight_in_a_batch_of_any_size():
    plant, snaps, k0 = _plant(*JAM_WINDOW, steps=1)
    rows = [snaps[k0 + k] for k in range(0, 60, 3)]
    actions = np.stack([snaps[k0 + k + 1]["_last"] for k in range(0, 60, 3)])
    # the rows stepped side by side (numba's threads from 64 rows on) and one at a time: the oracle's infos
    big = TwinOtterVectorEnv(128, scenario=JAM_WINDOW[0], level=JAM_WINDOW[2])
    SF._put(big, {k: np.resize(np.stack([r[k] for r in rows]), (128, *rows[0][k].shape)) for k in rows[0]})
    info_big, _ = plant._step(big, np.resize(actions, (128, 7)))
    one = plant._env(1)
    for i, r in enumerate(rows):
        SF._put(one, r)
        info_one, _ = plant._step(one, actions[i][None])
        assert np.array_equal(info_one[0], info_big[i]) and np.array_equal(info_one[0], info_big[i + len(rows)])
        after = snaps[k0 + 3 * i + 1]
        assert np.array_equal(one.batch.state[0], after["state"])
        assert np.array_equal(one.batch.faults[0], after["faults"], equal_nan=True)  # (NaN: a surface not captured)


def test_linearisation_matches_finite_differences_of_the_plant():
    steps = 40
    plant, snaps, k0 = _plant(*JAM_WINDOW, steps=steps)
    hold = np.tile(np.r_[plant.p0, snaps[k0]["_last"][5:]], (steps, 1))
    tr = plant.simulate(hold)
    assert np.isnan(tr.rows["faults"][0, plant.slots, F_SURFACE]).any()  # a jam not yet captured...
    assert np.isfinite(tr.rows["faults"][-1, plant.slots, F_SURFACE]).all()  # ... and captured in the window
    G = plant.linearise(tr)
    assert G.shape == (steps, 3, 7 * steps)
    h = 1e-5
    for k, j in [(5, 0), (12, 2), (18, 4), (25, 3), (8, 5), (30, 6)]:  # segments, ailerons, rudder, throttles
        moved = hold.copy()
        moved[k, j] += h  # one step out and back: well inside the rate limit
        fd = (plant.simulate(moved).error - tr.error) / h
        np.testing.assert_allclose(G[:, :, 7 * k + j], fd, atol=1e-4 * max(1e-3, np.abs(fd).max()))
        # the floating left aileron moves nothing; every other input moves the outputs
        assert (np.abs(fd).max() == 0.0) == (j == 2)
    # nor does the rudder from the step after its jam captured it
    captured = int(np.argmax(np.isfinite(tr.rows["faults"][:, plant.slots, F_SURFACE]).all(axis=1)))
    assert 5 < captured < steps and np.all(G[:, :, 7 * captured + 4::7] == 0.0)
    assert np.abs(G[:, :, 7 * (captured - 2) + 4]).max() > 0.0
    assert np.all(G[:20, :, 7 * 20:] == 0.0)  # causal: no step depends on later inputs


def test_lp_inputs_are_exactly_reachable():
    steps = 30
    plant, snaps, k0 = _plant(*JAM_WINDOW, steps=steps)
    tr = plant.simulate(np.tile(np.r_[plant.p0, snaps[k0]["_last"][5:]], (steps, 1)))
    d, t = plant.solve_lp(tr, plant.linearise(tr), None)
    assert d.shape == (steps, 7) and np.isfinite(t)
    want = tr.inputs + d
    sim = plant.simulate(want)
    np.testing.assert_allclose(sim.inputs, want, rtol=0.0, atol=1e-12)


def test_window_the_oracle_fails_is_certified_feasible_by_the_cli(tmp_path, capsys):
    scenario, seed, level, start = ORACLE_FAILURE
    out = tmp_path / "feasibility.json"
    code = cli.main(["feasibility", "--env", "TwinOtter-v0", "--level", str(level), "--suite", scenario, "--seeds",
                     str(seed), "--start-s", str(start), "--horizon-s", "0.6", "--out", str(out)])  # fmt: skip
    assert code == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith(f"{scenario} seed {seed}")]
    assert len(line) == 1 and line[0].startswith(f"{scenario} seed {seed} (level 1): feasible, worst margin")
    data = json.loads(out.read_text())
    assert data["config"]["env"] == "TwinOtter-v0"
    r = data["results"][0]
    assert r["verdict"] == "feasible" and r["worst_margin"] < 1.0 < r["oracle_worst_margin"]
    assert r["iterations"] >= 1 and len(r["actions"]) == 60 and len(r["positions_deg"][0]) == 5
    # the returned actions fly the window on a fresh env
    assert _replay_margin(scenario, seed, level, start, r["actions"]) == pytest.approx(r["worst_margin"], rel=1e-12)


def test_window_already_lost_is_certified_infeasible():
    r = SF.certify_whole_aircraft("nominal", 5, start_s=6.0, horizon_s=0.5, options=LATERAL_LOST)
    assert r.feasible is False and r.verdict == "infeasible" and "linearised plant" in r.message
    assert r.lp_bound > 1.0 and r.worst_margin > 1.0 and r.model_checked and r.model_error < r.lp_bound - 1.0
    assert _replay_margin("nominal", 5, 0, 6.0, r.actions, LATERAL_LOST) == pytest.approx(r.worst_margin, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"scenario": "damage"}, KeyError, "unknown TwinOtter-v0 suite 'damage' at level 0"),
        ({"level": 3}, ValueError, "level must be one of"),
        ({"horizon_s": 0.0}, ValueError, "horizon_s"),
        ({"iterations": -1}, ValueError, "iterations"),
        ({"start_s": -0.5}, ValueError, "start_s"),
        ({"start_s": 30.0}, ValueError, "end of the episode"),
        ({"warm_start": "pid"}, ValueError, "warm_start"),
        ({"seed": None}, ValueError, "seed must be an integer"),
        ({"seed": 1.5}, ValueError, "seed must be an integer"),
        ({"horizon_s": 9.0}, ValueError, r"horizon_s must be within \[0.01, 8\] s"),
        ({"horizon_s": 0.004}, ValueError, "horizon_s must be within"),
        ({"stop_margin": 0.0}, ValueError, "stop_margin"),
        ({"options": {"faults": [{"surface": "rudder", "kind": "range", "onset_s": 1.0, "half_range_deg": 2.0}]}},
         ValueError, "range limitation"),
    ],
)
def test_bad_input_is_rejected(kwargs, error, match):
    args = {"scenario": "nominal", "seed": 1, "horizon_s": 0.1, **kwargs}
    with pytest.raises(error, match=match):
        SF.certify_whole_aircraft(**args)


def test_cli_refuses_a_suite_or_level_the_whole_aircraft_lacks(capsys):
    assert cli.main(["feasibility", "--env", "TwinOtter-v0", "--suite", "nope", "--seeds", "1"]) == 2
    assert "unknown TwinOtter-v0 suite 'nope'" in capsys.readouterr().err
    assert cli.main(["feasibility", "--env", "TwinOtter-v0", "--level", "4", "--suite", "loe", "--seeds", "1"]) == 2
    assert "--level must be one of [0, 1, 2]" in capsys.readouterr().err


def test_episode_the_oracle_fails_is_shown_flyable_whole(tmp_path, capsys):
    # level 0's compound test episode 200 382: the oracle is outside at 18.98 s (a floating right aileron)
    out = tmp_path / "episode.json"
    code = cli.main(["feasibility", "--env", "TwinOtter-v0", "--suite", "compound", "--seeds", "200382", "--episode",
                     "--out", str(out)])  # fmt: skip
    assert code == 0
    assert "compound seed 200382: flyable, worst margin" in capsys.readouterr().out
    r = json.loads(out.read_text())["results"][0]
    assert r["verdict"] == "flyable" and r["worst_margin"] < 1.0 < r["oracle_worst_margin"]
    assert len(r["windows"]) >= 1 and all(w["verdict"] == "feasible" for w in r["windows"])
    assert len(r["actions"]) == 3000  # the whole episode's, from reset: replayed, they keep it inside
    assert _replay_margin("compound", 200382, 0, 0.0, r["actions"]) == pytest.approx(r["worst_margin"], rel=1e-12)


def test_episode_option_is_for_the_whole_aircraft_only(capsys):
    assert cli.main(["feasibility", "--suite", "nominal", "--seeds", "1", "--episode"]) == 2
    assert "--episode is for --env TwinOtter-v0" in capsys.readouterr().err
    assert cli.main(["feasibility", "--env", "TwinOtter-v0", "--suite", "nominal", "--seeds", "1",
                     "--lead-s", "2"]) == 2  # fmt: skip
    assert "options of --episode" in capsys.readouterr().err
    with pytest.raises(ValueError, match="max_windows"):
        SF.certify_episode("nominal", 1, max_windows=0)
    # a lead that rounds to the window's length would leave the violation outside the window it repairs
    with pytest.raises(ValueError, match="lead_s must be"):
        SF.certify_episode("nominal", 1, horizon_s=1.0, lead_s=0.996)
