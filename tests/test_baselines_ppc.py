"""Tests of the adaptive baselines: ppc-classic, ppc-fixed-bound, abs-ftc (baselines/)."""

from __future__ import annotations

import ast
import dataclasses
import math
import pathlib
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from _batching import assert_batch_equals_single

import baselines
import otter_gym  # noqa: F401  (registers the env)
from baselines.abs_ftc import AdaptiveBacksteppingFTC, AdaptiveBacksteppingFTCConfig
from baselines.ppc_classic import PPCClassic, PPCClassicConfig, classic_virtual_control
from baselines.ppc_fixed_bound import PPCFixedBound, PPCFixedBoundConfig, fixed_bound_virtual_control, rate_function
from otter_gym.evaluation import evaluate_records, rollout
from otter_gym.policies import PPCFTC
from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.scoring import score_episode
from otter_gym.units import DEG

PAPER_OFFSETS = PAPER_OFFSETS_DEG
NAMES = {"ppc-classic": PPCClassic, "ppc-fixed-bound": PPCFixedBound, "abs-ftc": AdaptiveBacksteppingFTC}


@pytest.fixture(scope="module")
def paper_env():
    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper")
    yield env
    env.close()


def _check_records(recs):
    for rec in recs:
        assert np.all(np.isfinite(rec.action))
        assert np.all(np.abs(rec.action) <= 1.0)
        assert np.all(np.isfinite(rec.error))


# --- registry and structure -------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(NAMES))
def test_registry_builds_the_class(name, paper_env):
    pol = baselines.make(name, paper_env)
    assert type(pol) is NAMES[name]
    assert name in baselines.available()


def test_shared_core_module_imports_no_fault_scenario_or_env_code():
    from otter_gym.policies import adaptive_core

    tree = ast.parse(pathlib.Path(adaptive_core.__file__).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert not any(bad in (node.module or "") for bad in ("faults", "scenarios", "envs")), node.module
    code = ("import sys, otter_gym.policies.adaptive_core, otter_gym.policies.ppc_ftc; "
            "print([m for m in sys.modules if m.startswith(('otter_gym.faults', 'otter_gym.scenarios', "
            "'otter_gym.envs'))])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", sorted(NAMES))
def test_adaptive_parts_are_the_reference_ones(name, paper_env):
    """Same projection box, initial estimates and second-step parameters as PPCFTC (barrier mode;
    abs-ftc has its own k2)."""
    ref = PPCFTC(paper_env)
    pol = baselines.make(name, paper_env, z2_barrier=True, k2=ref.config.k2)
    np.testing.assert_array_equal(pol.theta_box, ref.theta_box)
    np.testing.assert_array_equal(pol.theta_hat0, ref.theta_hat0)
    assert pol._kc.tolist() == ref._kc.tolist()


@pytest.mark.parametrize("cls, field, value", [
    (PPCClassicConfig, "p0_rad", -0.1), (PPCClassicConfig, "p_inf_rad", 1.0), (PPCClassicConfig, "decay_rate", 0.0),
    (PPCClassicConfig, "k1", float("nan")), (PPCFixedBoundConfig, "alpha_upper", 1.0),
    (PPCFixedBoundConfig, "settle_s", 0.0), (PPCFixedBoundConfig, "rate_max", -1.0),
    (PPCFixedBoundConfig, "gamma_theta", (1.0, 2.0)), (AdaptiveBacksteppingFTCConfig, "varpi0_init", 0.5),
    (AdaptiveBacksteppingFTCConfig, "z2_barrier", 1), (AdaptiveBacksteppingFTCConfig, "guard_eps", 0.7),
])  # fmt: skip
def test_bad_config_values_raise_value_error_naming_the_field(cls, field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(cls(), **{field: value})


def test_policy_rejects_a_foreign_config(paper_env):
    with pytest.raises(ValueError, match="PPCClassicConfig"):
        PPCClassic(paper_env, config=PPCFixedBoundConfig())


# --- exact derivative of the virtual controls ----------------------------------------------------


def _signals(t):
    thr_d, thr_dd = 0.01 * np.cos(0.5 * t), -0.005 * np.sin(0.5 * t)
    e = 0.2 * np.exp(-0.7 * t) * np.cos(1.3 * t) + 0.003
    e_d = 0.2 * np.exp(-0.7 * t) * (-0.7 * np.cos(1.3 * t) - 1.3 * np.sin(1.3 * t))
    return e, thr_d, thr_dd, thr_d + e_d


def test_classic_alpha1_dot_matches_finite_differences():
    def a1(t):
        e, thd, thdd, q = _signals(t)
        dp = 40 * 5.7 * DEG * np.exp(-t)  # p scaled so that |e/p| < 1 along the trajectory
        p = dp + 40 * 0.3 * DEG
        return classic_virtual_control(e / p, thd, thdd, q, p, -dp, dp, 2.0)

    t, h = np.linspace(0.05, 7.0, 400), 1e-6
    fd = (a1(t + h)[2] - a1(t - h)[2]) / (2 * h)
    ad = a1(t)[3]
    np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())


def test_fixed_bound_alpha1_dot_matches_finite_differences():
    T, p_inf, r_max = 5.0, 1.0 * DEG, 2.0

    def a1(t):
        e, thd, thdd, q = _signals(t)
        ka, kd, rs, rsd = (np.array(v) for v in zip(*[rate_function(float(x), T, p_inf, r_max) for x in t]))
        delta = np.where(e >= 0, 0.32, 0.28)
        return fixed_bound_virtual_control(e, thd, thdd, q, ka, kd, rs, rsd, delta, 2.0)

    t, h = np.linspace(0.05, 7.0, 400), 1e-6
    e = _signals(t)[0]
    smooth = (np.sign(_signals(t - 1e-3)[0]) == np.sign(e)) & (np.sign(_signals(t + 1e-3)[0]) == np.sign(e))
    smooth &= np.abs(t - T) > 1e-3
    fd = (a1(t + h)[2] - a1(t - h)[2]) / (2 * h)
    ad = a1(t)[3]
    np.testing.assert_allclose(ad[smooth], fd[smooth], rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    # rate function: κ(0) = 0, κ(T) = 1/p∞, κ̇ consistent with κ
    assert rate_function(0.0, T, p_inf, r_max)[0] == 0.0
    assert rate_function(T, T, p_inf, r_max)[0] == pytest.approx(1 / p_inf)
    for x in (0.4, 2.0, 4.5):
        kp, km = rate_function(x + h, T, p_inf, r_max)[0], rate_function(x - h, T, p_inf, r_max)[0]
        assert rate_function(x, T, p_inf, r_max)[1] == pytest.approx((kp - km) / (2 * h), rel=1e-6)


# --- every baseline on the paper offsets and on the fault suites --------------------------------


@pytest.mark.parametrize("name", sorted(NAMES))
def test_runs_paper_offsets_and_fault_suites(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # ppc-classic's infeasible-start notice
        for e0 in PAPER_OFFSETS:
            res, recs = evaluate_records(lambda env: baselines.make(name, env), "paper", episodes=1, seed=0, num_envs=1,
                                 options={"initial_error_deg": e0}, progress=False)  # fmt: skip
            _check_records(recs)
            assert np.isfinite(res[0]["worst_margin"])
        for suite in ("loe", "stuck", "compound"):
            res, recs = evaluate_records(lambda env: baselines.make(name, env), suite, episodes=6, seed=20_000,
                                 num_envs=6, progress=False)  # fmt: skip
            _check_records(recs)
            assert len(res) == 6


def test_pp_baselines_succeed_from_the_small_paper_offsets(paper_env):
    for cls in (PPCFixedBound, PPCClassic):
        for e0 in (-3.0, 5.0):
            pol = cls(paper_env)
            m = score_episode(rollout(pol, paper_env, seed=0, options={"initial_error_deg": e0}))
            assert m["success"] == 1.0 and m["loss_of_control"] == 0.0
            assert m["steady_state_error_deg"] < 0.05
            assert pol.excursions_e[0] == 0


# --- ppc-classic: the initial-error restriction ----------------------------------------------------


@pytest.fixture(autouse=True)
def _fresh_infeasible_start_warning(monkeypatch):
    """PPCClassic warns once per process; each test starts as a fresh process would."""
    import baselines.ppc_classic as classic

    monkeypatch.setattr(classic, "_WARNED", [False])


def test_classic_warns_once_per_process(paper_env):
    obs, _ = paper_env.reset(seed=0, options={"initial_error_deg": -15.0})
    with pytest.warns(UserWarning, match="once per process"):
        PPCClassic(paper_env).predict(obs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        second = PPCClassic(paper_env)
        second.predict(obs)  # a second policy (another benchmark job) stays quiet
    assert second.infeasible_start[0]  # the flag still says so


@pytest.mark.parametrize("e0", [-15.0, -7.0, 8.0])
def test_classic_flags_infeasible_start(paper_env, e0):
    pol = PPCClassic(paper_env)
    assert abs(e0) * DEG >= pol.config.p0_rad
    obs, _ = paper_env.reset(seed=0, options={"initial_error_deg": e0})
    with pytest.warns(UserWarning, match="outside the performance bound"):
        a0, _ = pol.predict(obs, episode_start=np.array([True]))
    assert pol.infeasible_start[0] and pol.status[0] == "infeasible-start"
    actions = [a0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no further warning of any kind during the episode
        for _ in range(300):
            obs, _, term, trunc, _ = paper_env.step(actions[-1])
            assert np.all(np.isfinite(obs))
            if term or trunc:
                break
            actions.append(pol.predict(obs)[0])
    actions = np.array(actions)
    assert np.all(np.isfinite(actions))
    # the documented fallback: the action observed at the episode start (the trim), held
    np.testing.assert_array_equal(actions, np.broadcast_to(actions[0], actions.shape))
    assert all(np.all(np.isfinite(v)) for v in pol.diagnostics.values() if v.size)


@pytest.mark.parametrize("e0", [-3.0, 2.0, 5.0])
def test_classic_feasible_start_converges_inside_its_bound(paper_env, e0):
    pol = PPCClassic(paper_env)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = rollout(pol, paper_env, seed=0, options={"initial_error_deg": e0})
    m = score_episode(rec)
    assert not pol.infeasible_start[0] and pol.status[0] == "ok"
    assert m["success"] == 1.0 and m["steady_state_error_deg"] < 0.05
    # inside its own bound p(t) at every step
    p = pol.performance(rec.time)
    assert np.all(np.abs(rec.error) < p)


def test_classic_flags_only_the_infeasible_entries_of_a_batch():
    from otter_gym.envs import TwinOtterPitchVectorEnv

    venv = TwinOtterPitchVectorEnv(num_envs=32, scenario="nominal")
    pol = PPCClassic(venv)
    obs, _ = venv.reset(seed=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a, _ = pol.predict(obs)
    e0 = obs[:, 7]
    expect = np.abs(e0) >= pol.config.p0_rad
    assert expect.any() and (~expect).any()
    np.testing.assert_array_equal(pol.infeasible_start, expect)
    assert sum(issubclass(w.category, UserWarning) for w in caught) == 1
    assert np.all(np.isfinite(a))


# --- ppc-fixed-bound: the bound cannot relax -------------------------------------------------------


def test_fixed_bound_is_infinite_at_start_and_never_relaxes(paper_env):
    pol = PPCFixedBound(paper_env)
    obs, _ = paper_env.reset(seed=0, options={"initial_error_deg": -15.0})
    lo_hist, up_hist = [], []
    start = True
    while True:
        a, _ = pol.predict(obs, episode_start=np.array([start]))
        if start:
            lo0, up0 = pol.bounds_at(0.0)
            assert np.isinf(lo0[0]) and np.isinf(up0[0])
        start = False
        lo, up = pol.own_bounds()
        lo_hist.append(lo[0])
        up_hist.append(up[0])
        obs, _, term, trunc, info = paper_env.step(a)
        assert info["error"] < up[0] and info["error"] > lo[0]  # inside its own bound
        if term or trunc:
            break
    up_hist, lo_hist = np.array(up_hist), np.array(lo_hist)
    assert np.all(np.diff(up_hist) <= 0) and np.all(np.diff(lo_hist) >= 0)  # no relaxation, fault or not
    c = pol.config
    assert up_hist[-1] == pytest.approx(c.alpha_upper * c.p_inf_rad / math.sqrt(1 - c.alpha_upper**2))


def test_abs_ftc_has_no_bound_and_its_cross_term_is_linear(paper_env):
    """abs-ftc's first step is plain backstepping: z1 = e, so its cross term is c·e and an error
    far outside any prescribed bound changes the command smoothly, never through a guard clamp."""
    pol = AdaptiveBacksteppingFTC(paper_env)
    assert pol.config.z2_barrier is False
    commands = []
    for e0 in (1.0, 10.0, 20.0):
        obs, _ = paper_env.reset(seed=0, options={"initial_error_deg": e0})
        pol.predict(obs, episode_start=np.array([True]))
        d = pol.diagnostics
        assert d["z1"][0] == pytest.approx(obs[7]) and d["gamma1"][0] == 1.0  # z1 = e, γ1 = 1
        commands.append(d["u"][0])
        assert pol.excursions_e[0] == 0
    lo, up = pol.own_bounds()
    assert np.isinf(lo).all() and np.isinf(up).all()
    assert commands[0] < commands[1] < commands[2]  # nose above θr: more trailing edge down, monotone in e


# --- the envelope as an input (docs/CONTROLLER.md §10) ---------------------------------------------

LEVEL0_ACTIONS_SHA256 = {
    # actions of 8 aircraft, compound, seed 7, 800 steps, as float32 bytes: recorded from the code before the
    # envelope became an input; level 0's actions never change (docs/SCORING.md, "Levels")
    "ppc-classic": "19a3025e1c45d83e4a4e3e3483031060f9be463cf20817af63a61620d1c86c07",
    "ppc-fixed-bound": "ea04f98afcb4d1d455a08dd0ca1f636f4df82921df3eb4e737d05a3bdd0c8fd8",
}


@pytest.mark.parametrize("name", sorted(LEVEL0_ACTIONS_SHA256))
def test_level0_actions_are_todays_to_the_bit(name):
    import hashlib

    env = gym.make_vec("otter_gym/TwinOtterPitch-v0", num_envs=8, vectorization_mode="vector_entry_point",
                       scenario="compound")  # fmt: skip
    pol = baselines.make(name, env)
    h = hashlib.sha256()
    obs, _ = env.reset(seed=7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # ppc-classic's infeasible starts
        for _ in range(800):
            action, _ = pol.predict(obs)
            h.update(np.ascontiguousarray(action, dtype=np.float32).tobytes())
            obs, *_ = env.step(action)
    env.close()
    assert h.hexdigest() == LEVEL0_ACTIONS_SHA256[name]


@pytest.mark.parametrize("cls, today", [
    (PPCClassic, {"p0_rad": 6.0 * DEG, "p_inf_rad": 0.3 * DEG, "decay_rate": 1.0, "lyapunov_weight": 8.6e-4}),
    (PPCFixedBound, {"p_inf_rad": 1.0 * DEG, "settle_s": 5.0, "alpha_upper": 0.32, "alpha_lower": 0.28,
                     "rate_max": 2.0, "lyapunov_weight": 3.0e-5}),
])  # fmt: skip
def test_level0_design_is_todays_default_to_the_bit(cls, today, paper_env):
    pol = cls(paper_env)
    assert {f: getattr(pol.design, f) for f in today} == today
    assert dataclasses.replace(pol.design, envelope_scaled=True) == pol.config == cls.CONFIG()
    assert pol._k.tolist() == cls(paper_env, envelope_scaled=False)._k.tolist()


def test_level2s_own_final_bounds_are_inside_its_half_width():
    """At level 2 (±0.15°) p∞ is 0.3× level 0's: ppc-classic's bound ends at ±0.09°, ppc-fixed-bound's at
    +0.101°/−0.088° (level 0's numbers: ±0.3° and +0.338°/−0.292°, outside ±0.15°); c is 0.09× level 0's."""
    env2 = gym.make("otter_gym/TwinOtterPitch-v0", level=2)
    w = 0.15 * DEG
    classic = PPCClassic(env2)
    assert classic.performance(60.0) == pytest.approx(0.09 * DEG) and classic.performance(60.0) < w
    fixed = PPCFixedBound(env2)
    lo, up = fixed.bounds_at(60.0)
    assert up[0] == pytest.approx(0.32 * 0.3 * DEG / math.sqrt(1 - 0.32**2)) and -w < lo[0] < 0 < up[0] < w
    for pol, c0 in ((classic, 8.6e-4), (fixed, 3.0e-5)):
        assert pol.design.lyapunov_weight == pytest.approx(0.09 * c0) and pol.config == pol.CONFIG()
        assert pol._k[1] == pol.design.lyapunov_weight  # K_C
    as_given = PPCClassic(env2, envelope_scaled=False)
    assert as_given.design is as_given.config and as_given.performance(60.0) == pytest.approx(0.3 * DEG)


# --- batching ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(NAMES))
def test_batch_equals_single_episodes(name):
    """One batched policy on the vector env (parallel kernel) == single policies on single envs."""
    picks = (0, 41, 259)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        batch, singles = assert_batch_equals_single(lambda env: baselines.make(name, env), n=260, seed=77,
                                                    steps=150, picks=picks)  # fmt: skip
    for pol, i in zip(singles, picks):
        np.testing.assert_array_equal(pol.theta_hat[0], batch.theta_hat[i])
        np.testing.assert_array_equal(pol.varpi_hat[0], batch.varpi_hat[i])
