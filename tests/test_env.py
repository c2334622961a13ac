"""The Gymnasium environment: API conformance, determinism, vector == single, bad input."""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from numpy.testing import assert_array_equal

import otter_gym
from otter_gym.dynamics import ActuatorParams
from otter_gym.envs import TwinOtterPitchEnv, TwinOtterPitchVectorEnv, loss_reason
from otter_gym.envs import kernel as K
from otter_gym.envs.vector_env import LOSS_REASONS
from otter_gym.scenarios import SUITES
from otter_gym.units import DEG

ENV_ID = otter_gym.ENV_ID
TRIM_HOLD = ActuatorParams().to_action(-1.37 * DEG)  # about the trim deflection of the paper case

FAULTY = {
    "faults": [
        {"segment": 0, "kind": "loe", "onset_s": 0.5, "health": 0.4},
        {"segment": 1, "kind": "stuck", "onset_s": 1.0, "angle_deg": None},
    ],
    "turbulence": "severe",
    "sensor_noise": True,
}


def _record(env, actions, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        o, r, te, tr, inf = env.step(a)
        out.append((o, r, te, tr, inf))
        if te or tr:
            o, inf = env.reset()
            out.append((o, 0.0, False, False, inf))
    return out


def _assert_same_info(a, b):
    for key in ("state", "time", "reference", "error", "bound_lower", "bound_upper", "cost", "elevator",
                "faults", "loss_of_control"):  # fmt: skip
        if isinstance(a[key], np.ndarray):
            assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


# -- API conformance -----------------------------------------------------------------------------


def test_gymnasium_check_env_is_silent():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, scenario="compound", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_sb3_check_env_is_silent():  # the README's install includes SB3: a missing one fails, not skips
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(TwinOtterPitchEnv(scenario="standard"), warn=True)


def test_passive_checker_silent_through_make():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(ENV_ID)
        env.reset(seed=1)
        for _ in range(20):
            env.step(env.action_space.sample())
        env.close()


def test_render_frames_close_twice_and_pickle():
    env = gym.make(ENV_ID, scenario="paper", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(TRIM_HOLD * np.ones(2))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    env.close()
    env.close()

    e1 = TwinOtterPitchEnv(scenario="compound")
    e1.reset(seed=5, options=FAULTY)
    for _ in range(30):
        e1.step(np.array([0.1, -0.2]))
    e2 = pickle.loads(pickle.dumps(e1))
    for _ in range(200):
        a = np.array([-0.1, 0.05])
        r1, r2 = e1.step(a), e2.step(a)
        assert_array_equal(r1[0], r2[0])
        assert r1[1:4] == r2[1:4]
        _assert_same_info(r1[4], r2[4])


def test_spaces_and_observation_names():
    env = gym.make(ENV_ID)
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    names = env.unwrapped.observation_names
    assert len(names) == env.observation_space.shape[0]
    assert not any("fault" in n or "health" in n for n in names)
    _obs, info = env.reset(seed=0)
    assert set(info) >= {"state", "time", "reference", "error", "bound_lower", "bound_upper", "cost", "elevator",
                         "faults", "loss_of_control"}  # fmt: skip


# -- determinism ------------------------------------------------------------------------------------


def test_same_seed_same_episode_with_faults_and_turbulence():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.2, (500, 2))
    a = _record(TwinOtterPitchEnv(scenario="compound"), actions, seed=42, options=FAULTY)
    b = _record(TwinOtterPitchEnv(scenario="compound"), actions, seed=42, options=FAULTY)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert_array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
        _assert_same_info(x[4], y[4])
    c = _record(TwinOtterPitchEnv(scenario="compound"), actions, seed=43, options=FAULTY)
    assert not np.array_equal(a[100][0], c[100][0])


@pytest.mark.parametrize("scenario", ["standard", "compound"])
def test_vector_env_equals_sync_vector_of_single_envs(scenario):
    n, steps = 6, 160
    opts = {"duration_s": 0.5}  # episodes end and autoreset several times within the run
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=scenario)
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", scenario=scenario)
    o1, _i1 = native.reset(seed=7, options=opts)
    o2, _i2 = sync.reset(seed=7, options=dict(opts))
    assert_array_equal(o1, o2)
    rng = np.random.default_rng(1)
    resets = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        r1, r2 = native.step(a), sync.step(a)
        assert_array_equal(r1[0], r2[0])
        for k in (1, 2, 3):
            assert_array_equal(r1[k], r2[k])
        for key in ("state", "time", "reference", "error", "bound_lower", "bound_upper", "cost", "elevator",
                    "loss_of_control", "faults", "n_faults_active"):  # (one info schema: the same numbers)
            assert_array_equal(r1[4][key], r2[4][key], err_msg=key)
            assert r1[4][key].dtype == r2[4][key].dtype, key
        resets += int(r1[2].sum() + r1[3].sum())
    assert resets >= n  # autoreset was exercised
    native.close()
    sync.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("light_info", [False, True])
def test_batch_flags_say_what_the_info_columns_say(mode, light_info):
    """The batch's contiguous per-aircraft flags, which the vector env reads instead of the strided
    info columns (fault onsets, loss-of-control codes), agree with those columns in every row after
    every step, autoresets included; a terminated episode's final info keeps its code."""
    n = 32
    env = TwinOtterPitchVectorEnv(num_envs=n, scenario="compound", autoreset_mode=mode, light_info=light_info)
    env.reset(seed=3)
    batch = env._batch
    # odd rows hold a fixed random action (they lose control within a second or so, and autoreset)
    held = np.random.default_rng(0).uniform(-1, 1, (n, 2))
    a = np.where((np.arange(n) % 2 == 1)[:, None], held, TRIM_HOLD)
    onsets = losses = 0
    for _ in range(500):
        _, _, term, trunc, info = env.step(a)
        last = env._last_info
        assert_array_equal(batch.loss, last[:, K.O_LOSS])
        assert_array_equal(batch.onset, last[:, K.O_FAULT_EVENT] != 0.0)
        assert_array_equal(info["loss_of_control"], last[:, K.O_LOSS])
        if mode is AutoresetMode.SAME_STEP and (term | trunc).any():
            final = info["final_info"]["loss_of_control"]
            assert (final[term] > 0).all() and (final[trunc] == 0).all()
            assert (info["loss_of_control"][term | trunc] == 0).all()  # the new episodes' first infos
        onsets += int(batch.onset.sum())
        losses += int(term.sum())
    assert onsets > 0 and losses > 0  # both flags were exercised, and autoresets after a loss


def test_same_step_autoreset_equals_sync_vector_env():
    from gymnasium.vector import AutoresetMode

    n = 4
    opts = {"duration_s": 0.3}
    native = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario="standard",
                          autoreset_mode=AutoresetMode.SAME_STEP)  # fmt: skip
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", scenario="standard",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})  # fmt: skip
    assert_array_equal(native.reset(seed=3, options=opts)[0], sync.reset(seed=3, options=dict(opts))[0])
    rng = np.random.default_rng(2)
    finals = 0
    for _ in range(100):
        a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        r1, r2 = native.step(a), sync.step(a)
        for k in range(4):
            assert_array_equal(r1[k], r2[k])
        if "final_obs" in r2[4]:
            finals += 1
            assert_array_equal(r1[4]["_final_obs"], r2[4]["_final_obs"])
            for i in np.flatnonzero(r2[4]["_final_obs"]):
                assert_array_equal(r1[4]["final_obs"][i], r2[4]["final_obs"][i])
                assert r1[4]["final_info"]["error"][i] == r2[4]["final_info"]["error"][i]
    assert finals >= 1  # (later episodes use the scenario duration: autoreset passes no options)


def test_vector_env_reset_mask_and_seed_list():
    v = TwinOtterPitchVectorEnv(num_envs=3, scenario="nominal")
    o, _ = v.reset(seed=[1, 2, 3])
    single = TwinOtterPitchEnv(scenario="nominal")
    assert_array_equal(o[1], single.reset(seed=2)[0])
    o1, *_, info1 = v.step(np.zeros((3, 2)))
    o2, info = v.reset(seed=[None, 9, None], options={"reset_mask": np.array([False, True, False])})
    assert_array_equal(o2[1], single.reset(seed=9)[0])
    assert info["_scenario"].tolist() == [False, True, False] and "episode" not in info
    # the other rows keep their last observation and info, as SyncVectorEnv does
    assert_array_equal(o2[[0, 2]], o1[[0, 2]])
    assert_array_equal(info["time"][[0, 2]], info1["time"][[0, 2]])
    assert np.isfinite(o2).all() and v.single_observation_space.contains(o2[0])


def test_vector_env_equals_single_envs_across_autoresets_with_noise():
    """Short noisy episodes: each autoreset draws the next episode right after the noise the last
    one used, in the native env as in SyncVectorEnv's single envs."""
    from otter_gym.scenarios import Scenario

    # the shortest episode a scenario may have, with its faults inside it
    sc = Scenario(name="noisy", duration_s=1.0, sensor_noise=True, turbulence=("light",), fault_count=(1, 2),
                  fault_kinds=("loe", "stuck"), fault_onset_s=(0.2, 0.8))  # fmt: skip
    native = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", scenario=sc)
    sync = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", scenario=sc)
    assert_array_equal(native.reset(seed=5)[0], sync.reset(seed=5)[0])
    a = np.full((2, 2), TRIM_HOLD, dtype=np.float32)
    ends = 0
    for _ in range(3 * 101):
        r1, r2 = native.step(a), sync.step(a)
        assert_array_equal(r1[0], r2[0])
        assert_array_equal(r1[1], r2[1])
        ends += int(r1[3].sum())
    assert ends >= 6  # several episodes each


# -- the scored envelope ---------------------------------------------------------------------------


def _bounds(env, actions, options):
    env.reset(seed=0, options=options)
    rows = []
    for a in actions:
        _, _, te, tr, info = env.step(a)
        rows.append((info["time"], info["bound_lower"], info["bound_upper"]))
        if te or tr:
            break
    return np.array(rows)


def test_envelope_initial_widths_and_fixed_time_convergence():
    env = TwinOtterPitchEnv(scenario="nominal")
    for e0 in (-15.0, 2.0, 0.0):
        _, info = env.reset(seed=0, options={"initial_error_deg": e0})
        side, other = max(abs(e0) / 0.8, 0.5), 2.0
        up, lo = (side, other) if e0 >= 0 else (other, side)
        assert math.isclose(info["bound_upper"] / DEG, up, rel_tol=1e-9)
        assert math.isclose(-info["bound_lower"] / DEG, lo, rel_tol=1e-9)
    b = _bounds(env, np.tile(TRIM_HOLD, (1000, 2)), {"initial_error_deg": -25.0})
    held = b[b[:, 0] <= 0.5 + 1e-9]
    np.testing.assert_allclose(held[:, 1], -25.0 / 0.8 * DEG, rtol=1e-12)  # the initial hold
    after = b[b[:, 0] >= 8.0]
    np.testing.assert_allclose(after[:, 2], 0.5 * DEG, rtol=1e-12)
    np.testing.assert_allclose(after[:, 1], -0.5 * DEG, rtol=1e-12)
    assert np.all(np.diff(b[:, 2]) <= 1e-15) and np.all(np.diff(b[:, 1]) >= -1e-15)  # monotone without faults


def _full_deflection_margin(envelope, e0):
    """Worst margin while full deflection toward the reference drives |e| down to |e0|/2."""
    from otter_gym.scenarios import Scenario

    env = TwinOtterPitchEnv(scenario=Scenario(name="feasibility", envelope=envelope))
    worst = 0.0
    for trim in (-0.5, 2.0):
        env.reset(seed=0, options={"initial_error_deg": e0, "theta_trim_deg": trim,
                                   "reference": {"kind": "constant"}})  # fmt: skip
        a = np.full(2, -1.0 if e0 < 0 else 1.0)
        for _ in range(200):
            info = env.step(a)[4]
            e = info["error"]
            if abs(e) < 0.5 * abs(e0) * DEG:
                break
            worst = max(worst, e / info["bound_upper"] if e >= 0 else e / info["bound_lower"])
    return worst


@pytest.mark.parametrize("e0", [-30.0, -20.0, -15.0, 15.0, 20.0, 30.0])
def test_initial_envelope_is_physically_feasible(e0):
    from otter_gym.scenarios import EnvelopeSpec

    assert _full_deflection_margin(EnvelopeSpec(), e0) < 1.0
    if abs(e0) >= 15:  # without the initial hold it is not (why EnvelopeSpec.initial_hold_s exists)
        assert _full_deflection_margin(EnvelopeSpec(initial_hold_s=0.0), e0) > 1.0


def test_envelope_widens_at_fault_and_is_policy_independent():
    opts = {"initial_error_deg": 1.0, "faults": [{"segment": 0, "kind": "loe", "onset_s": 10.0, "health": 0.5}]}
    env = TwinOtterPitchEnv(scenario="nominal")
    b1 = _bounds(env, np.tile(TRIM_HOLD, (2000, 2)), opts)
    rng = np.random.default_rng(0)
    b2 = _bounds(env, TRIM_HOLD + rng.uniform(-0.02, 0.02, (2000, 2)), opts)
    n = min(len(b1), len(b2))
    assert_array_equal(b1[:n], b2[:n])  # the envelope depends on the scenario only
    t = b1[:, 0]
    at = b1[np.isclose(t, 10.0)][0]
    assert at[2] >= 2.0 * DEG - 1e-12 and -at[1] >= 2.0 * DEG - 1e-12
    settled = b1[t >= 16.0]
    np.testing.assert_allclose(settled[:, 2], 0.5 * DEG, rtol=1e-12)


# -- faults act as specified ----------------------------------------------------------------------


RATE_PER_STEP = ActuatorParams().rate_limit_rad_s * 0.01  # the default dt


def _applied(env, options, steps, action=None):
    """(time, applied segment 1, applied segment 2, active faults) after each step."""
    env.reset(seed=0, options=options)
    rows = []
    for k in range(steps):
        a = np.full(2, TRIM_HOLD + 0.05 * math.sin(0.2 * k)) if action is None else action
        info = env.step(a)[4]
        rows.append((info["time"], *info["elevator"], info["n_faults_active"]))
    return np.array(rows)


def test_fault_kinds_on_applied_deflection():
    env = TwinOtterPitchEnv(scenario="nominal")
    rows = _applied(env, {"initial_error_deg": 0.0, "faults": [
        {"segment": 0, "kind": "stuck", "onset_s": 0.5, "angle_deg": None},
        {"segment": 1, "kind": "float", "onset_s": 1.0}]}, 200)  # fmt: skip
    stuck = rows[rows[:, 0] > 0.5 + 1e-9, 1]
    assert np.ptp(stuck) == 0.0 and np.ptp(rows[rows[:, 0] <= 0.5, 1]) > 0  # held where it was at onset
    floated = rows[rows[:, 0] > 1.0 + 1e-9, 2]
    assert floated[-1] == 0.0 and np.all(np.diff(np.abs(floated)) <= 0.0)  # floats to the trail and stays
    assert rows[-1, 3] == 2 and rows[0, 3] == 0

    env.reset(seed=0, options={"initial_error_deg": 0.0, "faults": [
        {"segment": 0, "kind": "loe", "onset_s": 0.0, "health": 0.3}]})  # fmt: skip
    _, _, _, _, info = env.step(np.array([TRIM_HOLD, TRIM_HOLD]))
    assert math.isclose(info["elevator"][0], 0.3 * info["elevator"][1], rel_tol=1e-12)


@pytest.mark.parametrize("substeps", [1, 4])
@pytest.mark.parametrize(("fault", "target_deg"), [
    ({"segment": 0, "kind": "stuck", "onset_s": 1.0, "angle_deg": 11.0}, 11.0),
    ({"segment": 1, "kind": "stuck", "onset_s": 1.0, "angle_deg": -20.0}, -20.0),
    ({"segment": 0, "kind": "float", "onset_s": 1.0}, 0.0),
])  # fmt: skip
def test_runaway_and_float_move_at_the_rate_limit(fault, target_deg, substeps):
    env = TwinOtterPitchEnv(scenario="nominal", substeps=substeps)
    hold = ActuatorParams().to_action(-8.0 * DEG)  # start away from every target
    rows = _applied(env, {"initial_error_deg": 0.0, "faults": [fault]}, 250, action=np.full(2, hold))
    seg = 1 + fault["segment"]
    after = rows[rows[:, 0] >= 1.0 - 1e-9]
    steps = np.abs(np.diff(after[:, seg]))
    assert steps.max() <= RATE_PER_STEP * (1 + 1e-9)  # never faster than the actuator
    # the first substep with the fault captures the surface where it is, the others move it
    assert math.isclose(steps[0], RATE_PER_STEP * (substeps - 1) / substeps, abs_tol=1e-15)
    moving = steps[1: int(abs(target_deg + 8.0) * DEG / RATE_PER_STEP)]
    np.testing.assert_allclose(moving, RATE_PER_STEP, rtol=1e-9)  # ... then it runs at the rate limit
    assert math.isclose(after[-1, seg], target_deg * DEG, abs_tol=1e-12)
    other = rows[:, 3 - seg]
    assert np.ptp(other[-100:]) == 0.0  # the healthy segment keeps following its command


def test_stuck_at_given_angle():
    env = TwinOtterPitchEnv(scenario="nominal")
    _, info = env.reset(seed=0, options={"faults": [{"segment": 1, "kind": "stuck", "onset_s": 0.0,
                                                     "angle_deg": -5.0}]})  # fmt: skip
    start = info["elevator"][1]  # at onset the surface is where the actuator put it
    n = math.ceil(abs(-5.0 * DEG - start) / RATE_PER_STEP)
    for _ in range(n + 2):  # one step captures, the first may see the actuator move too
        info = env.step(np.zeros(2))[4]
    assert math.isclose(info["elevator"][1], -5.0 * DEG, rel_tol=1e-12)


def _no_effect_pair(make, seed, actions):
    """Observations of the same episodes with and without a health-1.0 loss of effectiveness."""
    out = []
    for faults in ([], [{"segment": 0, "kind": "loe", "onset_s": 4.0, "health": 1.0}]):
        env = make()
        obs = [env.reset(seed=seed, options={"faults": faults})[0]]
        for a in actions:
            obs.append(env.step(a)[0])
        out.append(np.stack(obs))
    return out


@pytest.mark.parametrize("scenario", ["compound", "stuck"])
def test_observation_is_fault_blind_single_env(scenario):
    rng = np.random.default_rng(5)
    for seed in (0, 1, 2):
        actions = TRIM_HOLD + rng.uniform(-0.05, 0.05, size=(700, 2))
        a, b = _no_effect_pair(lambda: TwinOtterPitchEnv(scenario=scenario), seed, actions)
        assert_array_equal(a, b)  # every column, bit for bit, before and after the onset


def test_observation_is_fault_blind_vector_env():
    n = 4
    rng = np.random.default_rng(6)
    actions = TRIM_HOLD + rng.uniform(-0.05, 0.05, size=(700, n, 2))
    a, b = _no_effect_pair(lambda: TwinOtterPitchVectorEnv(num_envs=n, scenario="compound"), 3, actions)
    assert_array_equal(a, b)


def test_scored_envelope_holds_after_each_onset_and_returns_within_settle_time():
    from otter_gym.scenarios import EnvelopeSpec

    spec = EnvelopeSpec()
    onset = 10.0
    env = TwinOtterPitchEnv(scenario="nominal")
    env.reset(seed=0, options={"initial_error_deg": 1.0, "faults": [
        {"segment": 0, "kind": "loe", "onset_s": onset, "health": 0.9}]})  # fmt: skip
    rows = []
    for _ in range(2000):
        obs, *_, info = env.step(np.full(2, TRIM_HOLD))
        rows.append((info["time"], info["bound_lower"], info["bound_upper"], obs[8], obs[9]))
    rows = np.array(rows)
    t = rows[:, 0]
    hold = rows[(t >= onset - 1e-9) & (t <= onset + spec.fault_hold_s + 1e-9)]
    np.testing.assert_allclose(hold[:, 2], spec.fault_half_width_deg * DEG, rtol=1e-12)
    np.testing.assert_allclose(hold[:, 1], -spec.fault_half_width_deg * DEG, rtol=1e-12)
    back = rows[t >= onset + spec.fault_settle_s - 1e-9]
    np.testing.assert_allclose(back[:, 2], spec.final_half_width_deg * DEG, rtol=1e-12)
    shrinking = rows[t >= onset + spec.fault_hold_s]
    assert np.all(np.diff(shrinking[:, 2]) <= 1e-15)
    assert np.all(rows[:, 2] >= rows[:, 4] - 1e-7) and np.all(rows[:, 1] <= rows[:, 3] + 1e-7)  # never tighter
    np.testing.assert_allclose(rows[t >= 8.0, 4], spec.final_half_width_deg * DEG, rtol=1e-6)  # obs: nominal


# -- robustness ---------------------------------------------------------------------------------------


def test_a_million_random_steps_under_extreme_conditions():
    n, steps = 1000, 1000
    v = TwinOtterPitchVectorEnv(num_envs=n, scenario="compound")
    opts = {"turbulence": "severe", "sensor_noise": True, "faults": [
        {"segment": 0, "kind": "float", "onset_s": 0.3},
        {"segment": 1, "kind": "loe", "onset_s": 0.6, "health": 0.05, "ramp_s": 2.0}]}  # fmt: skip
    obs, _ = v.reset(seed=123, options=opts)
    rng = np.random.default_rng(0)
    space = v.single_observation_space
    low, high = space.low, space.high
    ends = 0
    for _ in range(steps):
        obs, rew, term, _trunc, info = v.step(rng.uniform(-3, 3, (n, 2)))  # out of range: clipped
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        assert obs.dtype == np.float32 and np.all(obs >= low) and np.all(obs <= high)
        assert np.isfinite(info["state"]).all()
        ends += int(term.sum())
    assert ends > 0  # random actions do lose control; the env says so instead of producing NaN
    reasons = {LOSS_REASONS[c] for c in info["loss_of_control"] if c}
    assert all(isinstance(r, str) for r in reasons)


def test_loss_of_control_terminates_with_reason():
    env = TwinOtterPitchEnv(scenario="nominal")
    env.reset(seed=0)
    for _ in range(3000):
        _, _, term, trunc, info = env.step(np.array([1.0, 1.0]))  # full nose-down
        if term or trunc:
            break
    assert term and not trunc
    assert info["loss_of_control"] > 0 and "credible" in loss_reason(info["loss_of_control"])


def test_truncation_at_duration():
    env = TwinOtterPitchEnv(scenario="paper")
    env.reset(seed=0, options={"initial_error_deg": 0.0, "duration_s": 0.3})
    flags = [env.step(np.full(2, TRIM_HOLD))[3] for _ in range(30)]
    assert flags == [False] * 29 + [True]


def test_reward_formula_and_bounds():
    env = TwinOtterPitchEnv(scenario="compound")
    rng = np.random.default_rng(0)
    terminal_rewards = []
    for episode, noise in enumerate((0.3, 0.0)):
        env.reset(seed=4 + episode)
        duration = env.unwrapped.episode.duration_s
        prev = env.unwrapped._batch.state[0, 6:8].copy()  # the trim action the episode starts from
        for _ in range(3000):
            a = np.clip(TRIM_HOLD + rng.normal(0, noise, 2), -1, 1) if noise else np.ones(2)  # 2nd: nose down
            _, r, te, tr, info = env.step(a)
            e, up, lo = info["error"], info["bound_upper"], info["bound_lower"]
            m = abs(e) / (up if e >= 0 else -lo)
            track = 1 - m / 2 if m <= 1 else 0.5 * math.exp(1 - m)
            n_f = round((duration - info["time"]) / env.unwrapped.dt) + 1 if te else 0
            expected = track * (1 - 0.5 * info["cost"]) - 0.1 * np.sum((a - prev) ** 2) / 8 - 1.0 * n_f
            assert math.isclose(r, expected, rel_tol=1e-12, abs_tol=1e-12)
            assert r <= 1.0 and (te or r >= -0.1)
            prev = a
            if te or tr:
                if te:
                    terminal_rewards.append(r)
                break
    assert terminal_rewards and terminal_rewards[-1] < -100  # a crash costs the steps not flown
    with pytest.raises(ValueError, match="reward_weights"):
        TwinOtterPitchEnv(reward_weights=(2.0, 0.1, 1.0))


def test_tracking_reward_has_a_gradient_beyond_the_envelope_and_is_c1_at_its_edge():
    env = TwinOtterPitchEnv()
    env.reset(seed=0, options={"initial_error_deg": 0.0, "faults": []})
    half = env.unwrapped._info[0, K.O_UPPER]
    rewards = []
    for m in (0.5, 0.999, 1.001, 2.0, 4.0):  # put the true θ at m envelope widths, hold the action
        env.reset(seed=0, options={"initial_error_deg": 0.0, "faults": []})
        env.unwrapped._batch.state[0, K.S_THETA] += m * half
        rewards.append(env.step(np.full(2, TRIM_HOLD))[1])
    assert rewards[0] > rewards[1] > rewards[2] > rewards[3] > rewards[4] > 0  # decreasing, never flat
    assert rewards[1] - rewards[2] < 0.3  # no jump at the edge but the violation factor's


def test_safety_cost_wrapper_follows_its_formula():
    from otter_gym.wrappers import SafetyCost

    env = SafetyCost(TwinOtterPitchEnv(scenario="compound"))
    env.reset(seed=5)
    duration, dt = env.unwrapped.episode.duration_s, env.unwrapped.dt
    for _ in range(3000):
        _, _, cost, te, tr, info = env.step(np.ones(2))  # full nose down: leaves the envelope, then crashes
        expected = info["cost"] + (round((duration - info["time"]) / dt) if te else 0)
        assert cost == expected
        if te or tr:
            break
    assert te and cost > 100


# -- bad input: a clear error for every class ----------------------------------------------------------


@pytest.mark.parametrize(
    "action, match",
    [(np.zeros(3), "shape"), (np.zeros((1, 2)), "shape"), (np.array([np.nan, 0.0]), "finite"),
     (np.array([0.0, np.inf]), "finite"), ({"a": 1}, "real numbers"), ("ab", "real numbers"),
     (np.array([1j, 0.0]), "real numbers"), (np.array([True, False]), "real numbers")],
)  # fmt: skip
def test_bad_actions(action, match):
    env = TwinOtterPitchEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_bad_vector_actions():
    v = TwinOtterPitchVectorEnv(num_envs=4)
    v.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        v.step(np.array([[0, 0], [0, np.nan], [0, 0], [0, 0]]))
    with pytest.raises(ValueError, match="finite"):
        v.step(np.array([[0, 0], [0, 0], [-np.inf, 0], [0, 0]]))
    # huge finite actions whose sum overflows are still finite actions: clipped to the stops, no error
    obs, *_ = v.step(np.full((4, 2), 1e308))
    assert np.isfinite(obs).all()
    assert np.all(v.unwrapped._batch.state[:, K.S_PREV1:K.S_PREV2 + 1] == 1.0)
    # the actions are read without a copy: nothing the step returns may be a view of the caller's array
    a = np.zeros((4, 2))
    obs, reward, term, trunc, info = v.step(a)
    returned = [obs, reward, term, trunc, *(x for x in info.values() if isinstance(x, np.ndarray))]
    assert not any(np.shares_memory(a, x) for x in returned)


@pytest.mark.parametrize("n", [3, 300])  # the serial and the parallel kernel
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_refused_vector_action_changes_nothing(n, bad):
    v = TwinOtterPitchVectorEnv(num_envs=n, scenario="compound")
    v.reset(seed=0)
    v.step(np.zeros((n, 2)))
    batch = v.unwrapped._batch
    before = [a.copy() for a in batch._arrays]
    a = np.zeros((n, 2))
    a[n - 1, 1] = bad  # the last row: the kernel must refuse before moving any aircraft
    with pytest.raises(ValueError, match="finite"):
        v.step(a)
    assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(before, batch._arrays))
    # and the next good step is the one the refused step would have been
    o1, r1, *_ = v.step(np.zeros((n, 2)))
    w = TwinOtterPitchVectorEnv(num_envs=n, scenario="compound")
    w.reset(seed=0)
    w.step(np.zeros((n, 2)))
    o2, r2, *_ = w.step(np.zeros((n, 2)))
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


@pytest.mark.parametrize(
    "options, exc, match",
    [
        ({"initial_stat": [1, 2, 3, 4]}, KeyError, "allowed"),
        ({"faults": [{"segment": 2, "kind": "loe", "onset_s": 1, "health": 0.5}]}, ValueError, "segment"),
        ({"faults": [{"segment": 0, "kind": "loe", "onset_s": 1, "health": 1.5}]}, ValueError, "health"),
        ({"faults": [{"segment": 0, "kind": "stuck", "onset_s": 1, "angle_deg": 40}]}, ValueError, "travel"),
        ({"faults": [{"segment": 0, "kind": "jammed", "onset_s": 1}]}, ValueError, "kind"),
        ({"faults": [{"segment": 0, "kind": "float", "onset_s": -1}]}, ValueError, "onset"),
        ({"faults": [{"segment": 0, "kind": "float", "onset_s": 1, "health": 0.2}]}, KeyError, "allowed"),
        ({"reference": {"kind": "square"}}, ValueError, "kind"),
        ({"reference": {"kind": "sine", "amplitude_deg": 30}}, ValueError, "amplitude"),
        ({"reference": {"kind": "sine", "period": 3}}, KeyError, "allowed"),
        ({"turbulence": "hurricane"}, ValueError, "turbulence"),
        ({"sensor_noise": "yes"}, ValueError, "True or False"),
        ({"parameter_scale": {"Cm9": 1.1}}, KeyError, "Cm9"),
        ({"parameter_scale": {"Cm4": -1}}, ValueError, "Cm4"),
        ({"parameter_scale": {"Cm4": float("nan")}}, ValueError, "finite"),
        ({"initial_error_deg": 45.0}, ValueError, "initial_error_deg"),
        ({"initial_error_deg": float("nan")}, ValueError, "finite"),
        ({"initial_state": [75.0, 0.03, 0.0]}, ValueError, "initial_state"),
        ({"initial_state": [20.0, 0.03, 0.0, 0.0]}, ValueError, r"V \[m/s\] must be in \[50, 95\]"),
        # wrong types: a ValueError naming the option, never a TypeError from inside
        ({"turbulence": ["light"]}, ValueError, "turbulence"),
        ({"turbulence": {}}, ValueError, "turbulence"),
        ({"faults": [{"segment": 0, "kind": np.array(["loe"]), "onset_s": 1, "health": 0.5}]}, ValueError, "kind"),
        ({"faults": [{"segment": np.array([0, 1]), "kind": "float", "onset_s": 1}]}, ValueError, "segment"),
        ({"faults": [{"segment": 0, "kind": "loe", "onset_s": np.float32(1), "health": np.float64(0.5)}]}, None, ""),
        ({"reference": {"kind": "steps", "times_s": {}, "values_deg": []}}, ValueError, "times_s"),
        ({"reference": {"kind": "steps", "times_s": ["1", "3"], "values_deg": [1, 2]}}, ValueError, "times_s"),
        ({"initial_error_deg": "5"}, ValueError, "initial_error_deg"),
        # legal-looking but beyond what the observation can carry (it would clip silently)
        ({"reference": {"kind": "steps", "times_s": [1.0], "values_deg": [8.0], "rise_time_s": 0.05}}, ValueError,
         "322 rad/s²"),
        ({"initial_state": ["75", 0.03, 0.0, 0.0]}, ValueError, "initial_state"),
        ({"initial_state": [75.0, 0.03, 0.0, 0.0], "initial_error_deg": 1.0}, ValueError, "at most one"),
        ({"duration_s": 0.0}, ValueError, "duration_s"),
        ({"icing": {"severity": 0.9}}, ValueError, "severity"),
        # in-range scales whose aircraft has no trim inside the travel / credible region
        ({"parameter_scale": {"Cx4": 1e-6, "Cm1": 3.0, "Cm4": 1e-6, "Cz4": 1e-6}}, ValueError, "beyond the travel"),
        ({"parameter_scale": {"Cx2": 0.2}, "theta_trim_deg": 6.0}, ValueError, "airspeed 48.6"),
        ({"parameter_scale": {"Cm4": 0.2}, "theta_trim_deg": 6.0}, ValueError, "Cm4.*elevator -36.9"),
    ],
)
def test_bad_reset_options(options, exc, match):
    env = TwinOtterPitchEnv()
    if exc is None:  # NumPy scalars are numbers like any other
        env.reset(seed=0, options=options)
        return
    with pytest.raises(exc, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("options", [[], 0, "", ()])
def test_reset_options_that_are_not_a_dict_are_refused(options):
    with pytest.raises(ValueError, match="None or a dict"):
        TwinOtterPitchEnv().reset(seed=0, options=options)


def test_wrong_construction_types_are_value_errors():
    for kw, match in [({"scenario": ["paper"]}, "scenario"), ({"max_duration_s": "5"}, "max_duration_s"),
                      ({"max_duration_s": 2e4}, r"max_duration_s \[s\] must be in \(0, 10000\]"),
                      ({"reward_weights": 3}, "reward_weights"), ({"dt": "0.01"}, "dt")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            TwinOtterPitchEnv(**kw)


def test_bad_construction_arguments():
    with pytest.raises(KeyError, match="known"):
        gym.make(ENV_ID, scenario="hurricane")
    with pytest.raises(ValueError, match="dt"):
        TwinOtterPitchEnv(dt=0.0)
    with pytest.raises(ValueError, match="substeps"):
        TwinOtterPitchEnv(substeps=0)
    with pytest.raises(ValueError, match="render_mode"):
        TwinOtterPitchEnv(render_mode="ascii")
    with pytest.raises(ValueError, match="num_envs"):
        TwinOtterPitchVectorEnv(num_envs=0)


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        TwinOtterPitchEnv().step(np.zeros(2))


def test_step_after_the_episode_ended_is_an_error():
    env = TwinOtterPitchEnv(scenario="nominal")
    env.reset(seed=0, options={"duration_s": 0.05})
    for _ in range(5):
        *_, truncated, _ = env.step(np.zeros(2))
    assert truncated
    with pytest.raises(RuntimeError, match=r"ended.*reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    env.step(np.zeros(2))  # a reset starts a new episode


def test_every_suite_resets_and_steps():
    for name in SUITES:
        env = TwinOtterPitchEnv(scenario=name)
        obs, info = env.reset(seed=3)
        drawn = env.describe()["scenario"]
        mixed = {n for n, _ in SUITES[name].mixture}
        assert drawn in mixed if mixed else drawn == name
        assert "episode" not in info
        obs, *_ = env.step(np.full(2, TRIM_HOLD))
        assert env.observation_space.contains(obs)


@pytest.mark.parametrize("kind", ["single", "sync", "native-next", "native-same"])
def test_gymnasium_episode_statistics_wrappers(kind):
    from gymnasium.vector import AutoresetMode
    from gymnasium.wrappers import RecordEpisodeStatistics
    from gymnasium.wrappers.vector import RecordEpisodeStatistics as VecRecordEpisodeStatistics

    opts = {"duration_s": 0.3}
    if kind == "single":
        env = RecordEpisodeStatistics(gym.make(ENV_ID, scenario="nominal"))
        env.reset(seed=0, options=opts)
        for _ in range(30):
            *_, term, trunc, info = env.step(np.full(2, TRIM_HOLD))
        assert term or trunc
        assert info["episode"]["l"] == 30 and math.isfinite(info["episode"]["r"])
        return
    if kind == "sync":
        venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync", scenario="nominal")
    else:
        mode = AutoresetMode.NEXT_STEP if kind == "native-next" else AutoresetMode.SAME_STEP
        venv = TwinOtterPitchVectorEnv(num_envs=3, scenario="nominal", autoreset_mode=mode)
    env = VecRecordEpisodeStatistics(venv)
    env.reset(seed=0, options=opts)
    lengths = []
    for _ in range(40):
        *_, info = env.step(np.full((3, 2), TRIM_HOLD))
        if "episode" in info:
            lengths += info["episode"]["l"][info["_episode"]].tolist()
    assert lengths and set(lengths) == {30}


@pytest.mark.parametrize(("field", "value", "match"), [
    ("initial_fraction", 1.0, "initial_fraction"), ("fault_hold_s", 6.0, "fault_hold_s"),
    ("fault_hold_s", -0.1, "fault_hold_s"), ("settle_s", 0.0, "settle_s")])  # fmt: skip
def test_bad_envelope_spec(field, value, match):
    from otter_gym.scenarios import EnvelopeSpec

    with pytest.raises(ValueError, match=match):
        EnvelopeSpec(**{field: value})


def _assert_equal_vector_infos(a, b, where="info"):
    assert a.keys() == b.keys(), where
    for key in a:
        if isinstance(a[key], dict):
            _assert_equal_vector_infos(a[key], b[key], f"{where}[{key!r}]")
        elif a[key].dtype == object:  # final_obs: arrays of rows or None
            assert all((x is None and y is None) or np.array_equal(x, y) for x, y in zip(a[key], b[key])), where
        else:
            assert_array_equal(a[key], b[key], err_msg=f"{where}[{key!r}]")


@pytest.mark.parametrize("light", [False, True])
@pytest.mark.parametrize("mode", ["next", "same"])
def test_vector_infos_never_change_once_handed_out_and_recycling_gives_the_same_infos(light, mode):
    """The vector env reuses an info's arrays once nothing else refers to them: an info that is kept
    never changes afterwards, and a caller who drops each info gets the same infos as one who keeps them."""
    from gymnasium.vector import AutoresetMode

    kw = {"num_envs": 16, "scenario": "compound", "light_info": light,
          "autoreset_mode": AutoresetMode.NEXT_STEP if mode == "next" else AutoresetMode.SAME_STEP}  # fmt: skip
    keeper, dropper = TwinOtterPitchVectorEnv(**kw), TwinOtterPitchVectorEnv(**kw)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (16, 2))  # a fixed action per row: frequent losses
    kept, snapshots, autoresets = [keeper.reset(seed=1)[1]], [], 0
    dropper.reset(seed=1)
    snapshots.append(copy.deepcopy(kept[0]))
    for _ in range(500):
        info = keeper.step(actions)[4]
        dropped = dropper.step(actions)[4]
        _assert_equal_vector_infos(info, dropped)
        del dropped
        autoresets += "scenario" in info
        kept.append(info)
        snapshots.append(copy.deepcopy(info))
    for k, (info, snapshot) in enumerate(zip(kept, snapshots)):
        _assert_equal_vector_infos(info, snapshot, f"info {k}")
    assert autoresets >= 10
    with pytest.raises(ValueError, match="read-only"):  # a reused set must come back as it was handed out
        next(i for i in kept[::-1] if "scenario" in i)["scenario"]["duration_s"][0] = 1.0
    # the dropping caller's arrays were reused (a set or two in circulation), the keeping caller's never
    assert len(dropper._scenario_sets._sets) <= 2 and len(keeper._scenario_sets._sets) >= autoresets
    assert light or len(dropper._published_sets._sets) <= 2 < len(keeper._published_sets._sets)


def test_recycled_sets_track_their_stale_rows_and_a_held_set_keeps_a_bounded_record():
    """Each set of info arrays remembers the rows it is out of date in (touched since it was last
    taken); a set a caller keeps is never taken again, and its record collapses to "every row"
    rather than growing with every step."""
    from otter_gym.envs.vector_env import _Recycled

    n = 8
    sets = _Recycled(lambda: (np.zeros(n),), n, new_is_stale=False)
    first, stale = sets.take()
    assert stale.size == 0  # a new set of zeros is up to date
    sets.stale_after(np.array([2]))
    sets.touch(np.array([5]))
    sets.touch(np.array([2]))
    del first  # (holding the tuple does not count; only the arrays do)
    again, stale = sets.take()
    assert set(stale.tolist()) == {2, 5} and len(sets._sets) == 1
    kept = again[0]  # a caller keeps the array: the set is not taken again
    del again
    for k in range(1000):
        sets.touch(np.array([k % 3]))
    other, stale = sets.take()
    assert other[0] is not kept and stale.size == 0
    assert len(sets._stale[0]) == 1 and sorted(sets._stale[0][0].tolist()) == list(range(n))
    del kept, other
    _, stale = sets.take()  # the first set, free again: out of date everywhere
    assert sorted(stale.tolist()) == list(range(n))


def test_light_info_keeps_the_scalars_and_the_trajectory():
    """``light_info=True`` drops the arrays and the fault list from each step's info, keeps the
    scalars with the same values, and changes nothing else (observations, rewards)."""
    full = gym.make(otter_gym.ENV_ID, scenario="compound")
    light = gym.make(otter_gym.ENV_ID, scenario="compound", light_info=True)
    o1, i1 = full.reset(seed=5)
    o2, i2 = light.reset(seed=5)
    # the scenario's scalars alike; its blocks (initial_state, faults, parameter_scale) are left out
    assert set(i1["scenario"]) - set(i2["scenario"]) == {"initial_state", "faults", "parameter_scale"}
    assert all(i2["scenario"][k] == i1["scenario"][k] for k in i2["scenario"])
    a = np.array([-0.1, -0.1], dtype=np.float32)
    for _ in range(50):
        o1, r1, *_, i1 = full.step(a)
        o2, r2, *_, i2 = light.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    scalars = {"time", "reference", "error", "bound_lower", "bound_upper", "cost", "loss_of_control"}
    assert set(i2) == scalars and all(i2[k] == i1[k] for k in scalars)
    assert set(i1) == scalars | {"state", "elevator", "faults", "n_faults_active"}
    venv = TwinOtterPitchVectorEnv(num_envs=3, scenario="compound", light_info=True)
    full_venv = TwinOtterPitchVectorEnv(num_envs=3, scenario="compound")
    scen, full_scen = venv.reset(seed=5)[1]["scenario"], full_venv.reset(seed=5)[1]["scenario"]
    blocks = {"initial_state", "parameter_scale", "faults"}
    assert set(full_scen) - set(scen) == blocks | {"_" + k for k in blocks}
    assert all(np.array_equal(scen[k], full_scen[k]) for k in scen)
    info = venv.step(np.zeros((3, 2)))[-1]
    assert "state" not in info and "faults" not in info and info["error"].shape == (3,)
    full_info = full_venv.step(np.zeros((3, 2)))[-1]  # the full info's fault arrays are read-only snapshots
    assert not full_info["faults"].flags.writeable and not full_info["n_faults_active"].flags.writeable
    with pytest.raises(ValueError, match="light_info must be True or False"):
        gym.make(otter_gym.ENV_ID, light_info="yes")


@pytest.mark.parametrize("scenario", ["standard", "compound"])
def test_the_envelopes_read_from_the_scenarios_table_are_the_ones_computed(scenario):
    """The side of the envelope away from e(0) comes from a table of the scenario's decay
    (PlantBatch.set_envelope_decay): every row's observation and info are bit for bit the ones with every side
    computed (the table's key made unusable), through the decay, the fault onsets and after."""
    env = TwinOtterPitchVectorEnv(64, scenario=scenario)
    env.reset(seed=11)
    b = env._batch
    assert b.decay_key[5] > 1 and b.decay_key[4] == 1.0  # a table, to the boundary's convergence
    hold = np.full((64, 2), float(ActuatorParams().to_action(-1.5 * DEG)))
    on_table = []
    for k in range(600):
        env.step(hold)
        on_table.append(np.mean((b.config[:, K.C_PHASE0_UP] == b.decay_key[0])
                                | (b.config[:, K.C_PHASE0_LO] == b.decay_key[0])))  # fmt: skip
        if k % 40 == 0:
            mask = np.ones(64, dtype=np.bool_)
            out = []
            for key in (b.decay_key, np.full_like(b.decay_key, np.nan)):
                obs, info = np.empty((64, K.N_OBS), np.float32), np.empty((64, K.N_INFO))
                int_state = b.int_state.copy()
                int_state[:, K.I_NOISE_GIVEN] = 1  # (both observations with this step's noise, none drawn)
                K._observe_kernel(mask, b.state, b.config, b.ref_params, b.fault_table.copy(), int_state,
                                  b.noise.copy(), b.generators.pointers, b.history.copy(), K.OBS_LOW, K.OBS_HIGH, obs,
                                  info, b.flags.copy(), b.dt, b.decay, key)  # fmt: skip
                out.append((obs, info))
            assert_array_equal(out[0][0], out[1][0])
            assert_array_equal(out[0][1], out[1][1])
    assert min(on_table) == 1.0  # every row read one side of its envelope from the table
