"""``otter_gym/TwinOtter-v0`` (the whole aircraft): Gymnasium's checks, vector = SyncVectorEnv bit for
bit, determinism, bad input."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("jsbsim")

import otter_gym  # noqa: F401  (registers the ids)
from otter_gym.dynamics import PARALLEL_THRESHOLD
from otter_gym.envs.sixdof_env import DT, DURATION_S, N_ACTIONS, TwinOtterEnv, TwinOtterVectorEnv


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_env_checker_is_silent(render_mode):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("otter_gym/TwinOtter-v0", render_mode=render_mode).unwrapped)


def test_native_vector_env_equals_sync_vector_env_bit_for_bit():
    """Three rows, random actions with the elevators pulled hard up (so that episodes end in a loss of control
    and reset), 300 steps."""
    n = 3
    native = gym.make_vec("otter_gym/TwinOtter-v0", num_envs=n, vectorization_mode="vector_entry_point")
    sync = gym.vector.SyncVectorEnv([lambda: TwinOtterEnv() for _ in range(n)])
    obs_a, info_a = native.reset(seed=11)
    obs_b, info_b = sync.reset(seed=11)
    assert np.array_equal(obs_a, obs_b)
    for key, value in info_b.items():
        assert np.array_equal(info_a[key], value), key
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(300):
        action = rng.uniform(-1, 1, (n, N_ACTIONS)).astype(np.float32)
        action[:, :2] = rng.uniform(-1.0, -0.6, (n, 2))
        out_a = native.step(action)
        out_b = sync.step(action)
        for a, b in zip(out_a[:4], out_b[:4]):
            assert np.array_equal(a, b)
        for key, value in out_b[4].items():
            assert np.array_equal(out_a[4][key], value), key
            assert out_a[4][key].dtype == value.dtype, key
        ended += int(np.sum(out_a[2] | out_a[3]))
    assert ended > 0  # the autoreset was exercised


def test_same_seed_same_flight_and_trim_hold_flies_the_whole_episode():
    env = TwinOtterVectorEnv(2)
    again = TwinOtterVectorEnv(2)
    obs, _ = env.reset(seed=5)
    assert np.array_equal(obs, again.reset(seed=5)[0])
    hold = np.stack([env._action_of(i) for i in range(2)])
    for _ in range(round(DURATION_S / 0.01)):
        out = env.step(hold)
        assert np.array_equal(out[0], again.step(hold)[0])
        assert not out[2].any() and np.all(np.isfinite(out[0]))
    assert out[3].all()  # truncated at 30 s, never a loss of control


def test_bad_input_is_named():
    env = TwinOtterEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env._vec.step(np.zeros((1, N_ACTIONS)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(N_ACTIONS, np.nan))
    with pytest.raises(KeyError, match="options"):
        env.reset(options={"turbulence": "light"})
    with pytest.raises(ValueError, match="num_envs"):
        TwinOtterVectorEnv(0)


def test_parallel_vector_env_equals_sync_vector_env():
    """PARALLEL_THRESHOLD rows: the transition on numba's threads, the same numbers as one env a row."""
    n = PARALLEL_THRESHOLD
    native = TwinOtterVectorEnv(n, scenario="compound")
    assert native.batch.parallel
    sync = gym.vector.SyncVectorEnv([lambda: TwinOtterEnv(scenario="compound") for _ in range(n)])
    assert np.array_equal(native.reset(seed=3)[0], sync.reset(seed=3)[0])
    rng = np.random.default_rng(1)
    for _ in range(30):
        action = rng.uniform(-1, 1, (n, N_ACTIONS))  # float64: the fast path
        out_a, out_b = native.step(action), sync.step(action)
        for a, b in zip(out_a[:4], out_b[:4]):
            assert np.array_equal(a, b)
        for key, value in out_b[4].items():
            assert np.array_equal(out_a[4][key], value), key


def test_a_non_finite_action_moves_no_row():
    env = TwinOtterVectorEnv(4)
    env.reset(seed=2)
    before = env.batch.state.copy(), env._steps.copy(), env._last.copy()
    actions = np.zeros((4, N_ACTIONS))
    actions[2, 5] = np.inf
    with pytest.raises(ValueError, match=r"actions \(shape \(4, 7\)\) must be finite"):
        env.step(actions)
    for a, b in zip(before, (env.batch.state, env._steps, env._last)):
        assert np.array_equal(a, b)
    # also in the step after an episode ended, where the row would start its next one: nothing changes
    env._autoreset[1], env._ended = True, 1
    rng_state = env._rngs[1].bit_generator.state
    with pytest.raises(ValueError, match="finite"):
        env.step(actions)
    assert env._rngs[1].bit_generator.state == rng_state and env._ended == 1
    single = TwinOtterEnv()
    single.reset(seed=0)
    with pytest.raises(ValueError, match=r"action \(shape \(7,\)\) must be finite"):
        single.step(np.array([0, 0, 0, 0, 0, np.nan, 0], dtype=np.float32))


@pytest.mark.parametrize("scenario", ["loe", "stuck", "float", "compound"])
def test_fault_suites_native_equals_sync_and_faults_are_drawn(scenario):
    n = 3
    native = TwinOtterVectorEnv(n, scenario=scenario)
    sync = gym.vector.SyncVectorEnv([lambda: TwinOtterEnv(scenario=scenario) for _ in range(n)])
    obs_a, _ = native.reset(seed=21)
    obs_b, _ = sync.reset(seed=21)
    assert np.array_equal(obs_a, obs_b)
    kinds = native.batch.faults[:, :, 1]  # F_KIND
    assert np.all((kinds != 0).sum(axis=1) == (2 if scenario == "compound" else 1))
    hold = np.stack([native._action_of(i) for i in range(n)]).astype(np.float32)
    assert native.batch.faults[:, :, 2].min() < 21.0  # F_ONSET: a fault begins within the 21 s flown
    for _ in range(2100):  # past every onset (drawn in 5-20 s)
        out_a, out_b = native.step(hold), sync.step(hold)
        for a, b in zip(out_a[:4], out_b[:4]):
            assert np.array_equal(a, b)


def test_reset_option_faults():
    env = TwinOtterVectorEnv(1)
    env.reset(seed=0, options={"faults": [{"surface": "aileron_left", "kind": "float", "onset_s": 1.0}]})
    assert env.batch.faults[0, 0, 1] != 0 and env.batch.faults[0, 0, 0] == 2  # F_KIND, F_SEGMENT
    with pytest.raises(KeyError, match="surface"):
        env.reset(options={"faults": [{"segment": 0, "kind": "float", "onset_s": 1.0}]})
    with pytest.raises(ValueError, match="fault surface"):
        env.reset(options={"faults": [{"surface": "flap", "kind": "float", "onset_s": 1.0}]})
    with pytest.raises(ValueError, match="fault kind"):
        env.reset(options={"faults": [{"surface": "rudder", "kind": "gyro_bias", "onset_s": 1.0}]})
    with pytest.raises(ValueError, match="scenario"):
        TwinOtterVectorEnv(1, scenario="icing")


def test_engine_out():
    """An engine failure: that engine's power goes to 0 from its onset, the aircraft yaws toward it; the option
    form and the engine_out suite (native = SyncVectorEnv) both give it."""
    env = TwinOtterVectorEnv(1)
    env.reset(seed=0, options={"faults": [{"kind": "engine_out", "engine": "left", "onset_s": 1.0}]})
    assert env.batch.engine_failures[0, 0] == 1.0 and np.isinf(env.batch.engine_failures[0, 1])
    hold = env._action_of(0)[None, :].astype(np.float32)
    for _ in range(300):
        _, _, terminated, _, _ = env.step(hold)
        assert not terminated.any()
    assert env.batch.engines[0, 0, 6] == 1.0 and env.batch.engines[0, 1, 6] == 0.0  # E_FAILED
    assert env.batch.state[0, 12] < 0.0  # r: the dead left engine yaws the nose left
    with pytest.raises(ValueError, match="engine"):
        env.reset(options={"faults": [{"kind": "engine_out", "engine": "centre", "onset_s": 1.0}]})
    with pytest.raises(KeyError, match="engine_out"):
        env.reset(options={"faults": [{"kind": "engine_out", "engine": "left", "health": 0.5}]})
    n = 3
    native = TwinOtterVectorEnv(n, scenario="engine_out")
    sync = gym.vector.SyncVectorEnv([lambda: TwinOtterEnv(scenario="engine_out") for _ in range(n)])
    native.reset(seed=4)
    sync.reset(seed=4)
    assert np.all(np.isfinite(native.batch.engine_failures).sum(axis=1) == 1)
    hold = np.stack([native._action_of(i) for i in range(n)]).astype(np.float32)
    for _ in range(2100):  # past every onset (drawn in 5-20 s)
        for a, b in zip(native.step(hold)[:4], sync.step(hold)[:4]):
            assert np.array_equal(a, b)
    assert np.all(native.batch.engines[:, :, 6].sum(axis=1) == 1)  # E_FAILED: one engine each, failed


def test_rgb_array_frames_step_by_step_equal_a_full_redraw_and_show_the_attitude():
    """The whole aircraft's frames: the strips continued frame by frame give the pixels of a full redraw; the
    horizon banks with φ as a pilot sees it; a bad render_mode is refused by name."""
    from otter_gym.envs.rendering import AttitudeRenderer

    env = TwinOtterEnv(scenario="engine_out", render_mode="rgb_array")
    obs, _ = env.reset(seed=4)
    hold = obs[-N_ACTIONS:].copy()
    hold[2:4] += (0.15, -0.15)  # left aileron down, right up: a roll to the right
    for k in range(400):
        obs, _, term, trunc, _ = env.step(hold)
        frame = env.render()
        if k % 100 == 99 or term or trunc:
            onsets = [f for f in env._vec.batch.faults[0, :, 2] if np.isfinite(f) and f > 0]  # F_ONSET
            onsets += [t for t in env._vec.batch.engine_failures[0] if np.isfinite(t)]
            fresh = AttitudeRenderer().draw(np.asarray(env._history), onsets, DURATION_S, object())
            assert np.array_equal(frame, fresh)
        if term or trunc:
            break
    assert frame.shape == (240, 560, 3) and frame.dtype == np.uint8
    phi = float(obs[7])
    assert phi > 0.2  # banked right: the horizon's right end rises, so the left half of the indicator shows more sky
    sky = np.all(frame[:, :240] == (188, 215, 239), axis=2)
    assert sky[:, :120].sum() > 1.5 * sky[:, 120:].sum()
    with pytest.raises(ValueError, match="render_mode"):
        TwinOtterEnv(render_mode="human")
    with pytest.warns(UserWarning, match="render_mode"):
        assert TwinOtterEnv().render() is None


def test_same_step_autoreset_flies_the_next_step_episodes_one_call_sooner():
    from gymnasium.vector import AutoresetMode

    steps = round(DURATION_S / DT)
    nxt = TwinOtterVectorEnv(3, scenario="nominal")  # (held at its trim, no aircraft is lost before 30 s)
    same = TwinOtterVectorEnv(3, scenario="nominal", autoreset_mode="SameStep")
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    a_obs, _ = nxt.reset(seed=40)
    b_obs, _ = same.reset(seed=40)
    for _ in range(steps - 1):  # each holds its trim (the last action, the observation's last columns)
        hold = a_obs[:, -N_ACTIONS:].astype(np.float64)
        a_obs, a_r, *_ = nxt.step(hold)
        b_obs, b_r, *_ = same.step(hold)
        np.testing.assert_array_equal(a_obs, b_obs)
        np.testing.assert_array_equal(a_r, b_r)
    a_obs, _, _, a_trunc, a_info = nxt.step(hold)  # every episode ends at 30 s
    b_obs, _, _, b_trunc, b_info = same.step(hold)
    assert a_trunc.all() and b_trunc.all() and b_info["_final_obs"].all()
    np.testing.assert_array_equal(b_info["final_obs"], a_obs)
    np.testing.assert_array_equal(b_info["final_info"]["cost"], a_info["cost"])
    a_obs, *_ = nxt.step(hold)  # the next step's reset
    np.testing.assert_array_equal(b_obs, a_obs)
    for _ in range(5):
        hold = a_obs[:, -N_ACTIONS:].astype(np.float64)
        a_obs = nxt.step(hold)[0]
        np.testing.assert_array_equal(same.step(hold)[0], a_obs)
    with pytest.raises(ValueError, match="autoreset_mode"):
        TwinOtterVectorEnv(1, autoreset_mode="disabled")


@pytest.mark.parametrize("scenario, level", [("compound", 0), ("engine_out", 2)])
def test_the_envelopes_read_from_the_level_tables_are_the_ones_computed(scenario, level):
    """The side of each envelope away from e(0) comes from a table of the level's decay (sixdof_env._side_decay):
    the observation and info are bit for bit the ones with every side computed (the tables' keys made unusable),
    through the decay, the fault onsets and after."""
    from otter_gym.envs import sixdof_env as se

    env = TwinOtterVectorEnv(40, scenario=scenario, level=level)
    obs, _ = env.reset(seed=321)
    actions = np.array(obs[:, -N_ACTIONS:], dtype=np.float64)
    unusable = np.full_like(env._decay_keys, np.nan)
    b = env.batch
    for k in range(700):
        env.step(actions)
        if k % 50 == 0:
            out = []
            for keys in (env._decay_keys, unusable):
                o = np.empty((40, se.N_OBS), np.float32)
                info = np.empty((40, len(se.INFO_COLUMNS)))
                code = np.empty(40, np.int64)
                se._observe_serial(b.state, env._steps, env._ref_rows, env._env_c, b.faults, b.engine_failures,
                                   b.coefficient_faults, env._h0, env._last, b.lost, env._limits, se.DT,
                                   env._beta_bound, env._decay, keys, o, info, code)  # fmt: skip
                out.append((o, info))
            assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1]), k
    keys = env._decay_keys
    on_table = [(env._env_c[:, c, 2:4] == keys[c, 0]).any(axis=1).mean() for c in range(2)]  # (C_PHASE0_UP, _LO)
    assert min(on_table) == 1.0  # every row reads one side of each envelope from its table
