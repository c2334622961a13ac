"""Classical baselines (PID, LQR) and the policy registry ``baselines.make``."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import baselines
import otter_gym  # noqa: F401  (registers the env)
from baselines.lqr import LQR, lqr_design
from baselines.pid import PID
from otter_gym.envs.vector_env import TwinOtterPitchVectorEnv
from otter_gym.evaluation import evaluate, evaluate_records, rollout
from otter_gym.observation import N_OBS, ObsIndex
from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.scoring import score_episode
from otter_gym.units import DEG

PAPER_OFFSETS = PAPER_OFFSETS_DEG
CLASSES = {"pid": PID, "lqr": LQR}


@pytest.fixture(scope="module")
def env():
    e = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper")
    yield e
    e.close()


# -- registry ------------------------------------------------------------------------------------


def test_known_lists_every_served_name():
    assert set(baselines.KNOWN) == {"ppc-ftc", "ppc-classic", "ppc-fixed-bound", "abs-ftc", "pid", "lqr", "indi",
                                    "oracle", "ppo", "ppo-residual", "recurrent-ppo", "rl-ftc", "sac",
                                    "ppc-ftc-monitor"}  # fmt: skip
    avail = baselines.available()
    assert {"pid", "lqr", "oracle"} <= set(avail)
    assert set(avail) <= set(baselines.KNOWN)


def test_unknown_name_raises_keyerror_listing_known(env):
    with pytest.raises(KeyError) as info:
        baselines.make("pidd", env)
    msg = str(info.value)
    assert "pidd" in msg
    for name in baselines.KNOWN:
        assert name in msg
    with pytest.raises(KeyError):
        baselines.registry_entry("nope")


def test_not_yet_implemented_names_say_so(env, monkeypatch, tmp_path):
    from baselines import registry

    monkeypatch.setitem(registry.REGISTRY, "future", "baselines.no_such_module:Nothing")
    monkeypatch.setitem(registry.REGISTRY, "half-done", "baselines.pid:NoSuchClass")
    with pytest.raises(NotImplementedError, match="not implemented"):
        baselines.make("future", env)
    with pytest.raises(NotImplementedError, match="no attribute"):
        baselines.make("half-done", env)
    assert "future" not in baselines.available() and "half-done" not in baselines.available()
    # a learned policy without trained weights says where it looked and how to train one
    from baselines.learned import LearnedPolicy

    with pytest.raises(FileNotFoundError, match="otter-gym train"):
        LearnedPolicy(env, folder=tmp_path / "nothing-here")


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_make_returns_the_class_and_passes_kwargs(env, name):
    pol = baselines.make(name, env)
    assert isinstance(pol, CLASSES[name])
    a, state = pol.predict(env.reset(seed=0)[0])
    assert a.shape == (2,) and state is None
    with pytest.raises(TypeError):
        baselines.make(name, env, no_such_option=1)


@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        (PID, {"kp": -1.0}, "kp"),
        (PID, {"kp": 0.0}, "kp"),
        (PID, {"ki": float("nan")}, "ki"),
        (PID, {"kd": 100.0}, "kd"),
        (PID, {"integral_zone_deg": 0.0}, "integral_zone_deg"),
        (PID, {"accel_feedforward": 1}, "accel_feedforward"),
        (PID, {"design_alpha_deg": 40.0}, "design_alpha_deg"),
        (LQR, {"max_error_deg": 0.0}, "max_error_deg"),
        (LQR, {"max_deflection_deg": "5"}, "max_deflection_deg"),
        (LQR, {"tracking_time_s": -1.0}, "tracking_time_s"),
        (LQR, {"schedule": "yes"}, "schedule"),
    ],
)
def test_bad_kwargs_raise_valueerror_naming_field(env, cls, kwargs, field):
    with pytest.raises(ValueError, match=field):
        cls(env, **kwargs)


# -- LQR design ----------------------------------------------------------------------------------


def test_lqr_closed_loop_is_stable_and_dare_residual_small(env):
    pol = LQR(env)
    rep = pol.design_report()
    d = pol.design
    z = np.linalg.eigvals(d["Ad"] - d["Bd"] @ d["K"])
    assert np.all(np.abs(z) < 1.0), z
    assert rep["stable"] and rep["stable_servo"]
    assert np.all(np.abs(rep["z_poles_servo"]) < 1.0)
    assert rep["gain_margin_db"] >= 6.0 and rep["phase_margin_deg"] >= 45.0  # with the servo lag
    # DARE residual relative to the size of P
    A, B, P, Q, R = d["Ad"], d["Bd"], d["P"], d["Q"], d["R"]
    res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q
    assert np.abs(res).max() <= 1e-8 * np.abs(P).max()
    assert np.allclose(P, P.T, rtol=0, atol=1e-9 * np.abs(P).max())
    assert np.all(np.linalg.eigvalsh(0.5 * (P + P.T)) > 0)


def test_lqr_gain_matches_riccati_iteration(env):
    """An independent check of the gain: iterate the Riccati difference equation to its fixed point."""
    pol = LQR(env)
    d = pol.design
    A, B, Q, R = d["Ad"], d["Bd"], d["Q"], d["R"]
    P = Q.copy()
    for _ in range(200000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        if np.abs(P_next - P).max() <= 1e-11 * np.abs(P_next).max():
            P = P_next
            break
        P = P_next
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K, d["K"], rtol=1e-5)


def test_lqr_schedule_gains_are_stabilising(env):
    pol = LQR(env, schedule=True)
    p = pol.plant
    for th_deg in (-5.0, 0.0, 4.0, 8.0):
        d = lqr_design(th_deg * DEG, p.params, p.dt, pol.Q, pol.R)
        assert np.all(np.abs(np.linalg.eigvals(d["Acl"])) < 1.0)
    # at the design point the schedule reproduces the unscheduled gain (to interpolation error)
    k_sched = pol.gains(np.array([pol.design_theta]))[0]
    assert np.allclose(k_sched, pol.K, rtol=0.05, atol=1e-3)


def test_pid_design_report_stable_with_margins(env):
    rep = PID(env).design_report()
    assert rep["stable"]
    assert rep["gain_margin_db"] >= 6.0
    assert rep["phase_margin_deg"] >= 45.0


# -- closed-loop runs ----------------------------------------------------------------------------


def _check_actions(records):
    for rec in records:
        a = rec.action
        assert a.size > 0
        assert np.all(np.isfinite(a))
        assert np.all(np.abs(a) <= 1.0)


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_paper_six_offsets_run(name):
    """All six paper offsets run to the end without loss of control, with the steady-state error
    they achieve (PID 0.017°, LQR 0.019° on the paper's sine) and a 50 % margin."""
    for e0 in PAPER_OFFSETS:
        res, recs = evaluate_records(lambda e: baselines.make(name, e), "paper", episodes=1, seed=0, num_envs=1,
                             options={"initial_error_deg": e0}, progress=False)  # fmt: skip
        _check_actions(recs)
        assert recs[0].error[0] == pytest.approx(e0 * DEG, abs=1e-6)
        m = res[0]
        assert m["loss_of_control"] == 0.0, (name, e0, m["loss_reason"])
        assert m["duration_s"] == pytest.approx(20.0)
        assert m["steady_state_error_deg"] < 0.03, (name, e0, m["steady_state_error_deg"])


@pytest.mark.parametrize("name", ["pid", "lqr"])
@pytest.mark.parametrize("suite", ["loe", "stuck", "compound"])
def test_fault_suites_run(name, suite):
    res, recs = evaluate_records(lambda e: baselines.make(name, e), suite, episodes=6, seed=7, num_envs=6,
                         progress=False)  # fmt: skip
    assert len(res) == 6
    _check_actions(recs)
    for m in res:
        assert math.isfinite(m["worst_margin"])


def test_pid_converges_on_nominal_small_error():
    """Constant reference, 1° initial error, nominal plant: measured max |e| over the last
    4 s ≈ 5e-4° (settled in 0.3 s); the 0.01° bound leaves a 20x margin but fails for an
    unstable or limit-cycling loop or a wrong trim feedforward (≈ 0.07° without integrator)."""
    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="nominal")
    opts = {"initial_error_deg": 1.0, "reference": {"kind": "constant", "offset_deg": 1.0}, "faults": [],
            "turbulence": "none", "sensor_noise": False, "theta_trim_deg": 0.5}  # fmt: skip
    rec = rollout(PID(env), env, seed=3, options=opts)
    m = score_episode(rec)
    assert m["loss_of_control"] == 0.0
    assert m["steady_state_error_deg"] < 0.01
    assert m["success"] == 1.0
    env.close()


def test_pid_integrator_removes_trim_mismatch():
    """With Cm4 20 % weaker and Cm3 tripled (unknown to the policy) the trim feedforward is
    wrong; measured steady-state |e|: 0.0015° with the integrator, 0.069° with ki = 0."""
    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="nominal")
    opts = {"initial_error_deg": 0.0, "reference": {"kind": "constant", "offset_deg": 3.0}, "faults": [],
            "turbulence": "none", "sensor_noise": False, "theta_trim_deg": 0.0,
            "parameter_scale": {"Cm3": 3.0, "Cm4": 0.8}}  # fmt: skip
    with_i = score_episode(rollout(PID(env), env, seed=1, options=opts))["steady_state_error_deg"]
    without = score_episode(rollout(PID(env, ki=0.0), env, seed=1, options=opts))["steady_state_error_deg"]
    assert with_i < 0.01
    assert without > 5 * with_i
    env.close()


# -- batching and per-episode state -----------------------------------------------------------


def _batch_of_observations(n=5, steps=40, seed=11, options=None):
    venv = TwinOtterPitchVectorEnv(num_envs=n, scenario="compound")
    obs, _ = venv.reset(seed=seed, options=options)
    rng = np.random.default_rng(0)
    out = [obs.astype(np.float64)]
    for _ in range(steps):
        obs, *_ = venv.step(rng.uniform(-0.3, 0.3, size=(n, 2)))
        out.append(obs.astype(np.float64))
    venv.close()
    return np.stack(out)  # (steps+1, n, 13)


@pytest.mark.parametrize("cls", [PID, LQR])
def test_batch_predict_equals_one_by_one(env, cls):
    seq = _batch_of_observations()
    T, n, _ = seq.shape
    batch = cls(env)
    singles = [cls(env) for _ in range(n)]
    for k in range(T):
        a_b, _ = batch.predict(seq[k], episode_start=np.full(n, k == 0))
        a_s = np.stack([singles[i].predict(seq[k, i], episode_start=np.array([k == 0]))[0] for i in range(n)])
        np.testing.assert_array_equal(a_b, a_s)
    assert a_b.shape == (n, 2) and a_b.dtype == np.float32


@pytest.mark.parametrize("cls", [PID, LQR])
def test_integrator_is_per_entry_and_reset_per_episode(env, cls):
    # errors inside the integral zone, so that the integrator acts
    seq = _batch_of_observations(n=3, steps=60, options={"initial_error_deg": 0.5})
    pol = cls(env)
    for k in range(seq.shape[0]):
        pol.predict(seq[k])
    assert np.any(pol._xi != 0.0)  # the integrator has moved
    # restart entry 1 only: its action equals a fresh policy's, the others keep their state
    obs = seq[-1].copy()
    es = np.array([False, True, False])
    a, _ = pol.predict(obs, episode_start=es)
    fresh_pol = cls(env)
    fresh, _ = fresh_pol.predict(obs[1], episode_start=np.array([True]))
    np.testing.assert_array_equal(a[1], fresh)
    assert pol._xi[1] == fresh_pol._xi[0]  # one step of integration since the reset, like a fresh one
    assert pol._xi[0] != 0.0 or pol._xi[2] != 0.0
    # time_s == 0 in the observation also starts a fresh episode
    obs0 = seq[0].copy()
    assert np.all(obs0[:, ObsIndex.TIME] == 0.0)
    pol2 = cls(env)
    for k in range(seq.shape[0]):
        pol2.predict(seq[k])
    b, _ = pol2.predict(obs0)
    c, _ = cls(env).predict(obs0)
    np.testing.assert_array_equal(b, c)


@pytest.mark.parametrize("cls", [PID, LQR])
def test_same_command_on_both_segments_and_bad_obs(env, cls):
    pol = cls(env)
    obs, _ = env.reset(seed=0, options={"initial_error_deg": -7.0})
    a, _ = pol.predict(obs)
    assert a[0] == a[1]
    assert a[0] < 0.0  # nose low (e < 0) -> trailing edge up (negative) -> nose up
    with pytest.raises(ValueError):
        pol.predict(np.zeros(N_OBS - 1))


# -- INDI ---------------------------------------------------------------------------------------------


def test_indi_batch_equals_single():
    from _batching import assert_batch_equals_single

    assert_batch_equals_single(lambda e: baselines.make("indi", e), n=5, seed=60, steps=300, picks=(0, 4))


def test_indi_flies_the_paper_cases_and_a_runaway_without_knowing_the_fault(env):

    res = evaluate(lambda e: baselines.make("indi", e), "paper", 6, 0, num_envs=6, progress=False)
    assert all(r["success"] == 1.0 for r in res)
    assert max(r["steady_state_error_deg"] for r in res) < 0.05  # 1/10 of the final envelope
    opts = {"initial_error_deg": 2.0, "faults": [{"segment": 0, "kind": "stuck", "onset_s": 4.0, "angle_deg": 8.0}]}
    res = evaluate(lambda e: baselines.make("indi", e), "nominal", 4, 7, num_envs=4, options=opts, progress=False)
    assert all(r["success"] == 1.0 for r in res)


@pytest.mark.parametrize(("kw", "match"), [({"k_q": 0.0}, "k_q"), ({"filter_s": -1.0}, "filter_s"),
                                           ({"invert_lag": "yes"}, "invert_lag")])  # fmt: skip
def test_indi_bad_arguments(env, kw, match):
    with pytest.raises(ValueError, match=match):
        baselines.make("indi", env, **kw)
