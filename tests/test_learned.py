"""Learned policies: short training runs through the real code paths (small budgets)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import baselines
import otter_gym
from baselines.learned.policy import POLICY_FILES, LearnedPolicy, ResidualLearnedPolicy, save_policy
from experiments.train import TrainConfig, _vecnormalize, make_eval_policy, make_training_env, train

ROOT = Path(__file__).resolve().parents[1]
FAST = dict(timesteps=2048, n_envs=8, checkpoint_every=1024, eval_every=0, progress_bar=False, tensorboard=False)


def _obs_batch(n=16, seed=0):
    env = gym.make(otter_gym.ENV_ID, scenario="compound")
    obs = [env.reset(seed=seed + k)[0] for k in range(n)]
    return np.stack(obs)


def test_cli_training_writes_a_loadable_model(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "train", "--algo", "ppo", "--timesteps", "4096",
                        "--n-envs", "8", "--out", str(out), "--eval-every", "2048", "--eval-episodes", "4",
                        "--checkpoint-every", "2048", "--no-progress-bar"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["timesteps"] == 4096 and cfg["hyperparameters"]["algo"] == "ppo"
    for folder in (out, out / "best"):  # both are loadable, pickle-free policy folders with their config
        assert all((folder / name).is_file() for name in POLICY_FILES), sorted(p.name for p in folder.iterdir())
    assert json.loads((out / "best" / "config.json").read_text())["hyperparameters"]["algo"] == "ppo"
    v = json.loads((out / "best" / "validation.json").read_text())  # selected against the reference
    mean, low, high = v["delta_success_vs_reference"]
    assert v["reference"] == "ppc-ftc" and v["episodes"] == 4 and low <= mean <= high
    assert -1.0 <= mean <= 1.0 and {m for m, _ in v["mixture"]} == {"loe", "stuck", "compound"}
    assert (out / "model.zip").exists() and list((out / "checkpoints").glob("model_*_steps.zip"))  # for --resume
    LearnedPolicy(gym.make(otter_gym.ENV_ID), folder=out / "best")
    env = gym.make(otter_gym.ENV_ID)
    policy = LearnedPolicy(env, folder=out)
    action, _ = policy.predict(_obs_batch())
    assert action.shape == (16, 2) and np.isfinite(action).all() and np.all(np.abs(action) <= 1)


def test_same_seed_same_actions_and_save_load_round_trip(tmp_path):
    obs = _obs_batch()
    a = train(TrainConfig(algo="ppo", seed=3, out=str(tmp_path / "a"), **FAST))
    b = train(TrainConfig(algo="ppo", seed=3, out=str(tmp_path / "b"), **FAST))
    env = gym.make(otter_gym.ENV_ID)
    pa = LearnedPolicy(env, folder=a).predict(obs)[0]
    pb = LearnedPolicy(env, folder=b).predict(obs)[0]
    np.testing.assert_array_equal(pa, pb)
    c = train(TrainConfig(algo="ppo", seed=4, out=str(tmp_path / "c"), **FAST))
    assert not np.array_equal(pa, LearnedPolicy(env, folder=c).predict(obs)[0])


def test_loaded_model_matches_the_in_memory_one(tmp_path):
    from stable_baselines3 import PPO

    hp = {"n_envs": 4, "scenario": "standard", "normalize_obs": True, "normalize_reward": True, "gamma": 0.99}
    venv = make_training_env(hp, seed=0, algo="ppo")
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, seed=0, device="cpu")
    model.learn(512)
    vn = _vecnormalize(venv)
    env = gym.make(otter_gym.ENV_ID)
    obs = _obs_batch()
    before = make_eval_policy("ppo", env, model, vn, 0.1).predict(obs)[0]
    save_policy(tmp_path, model, vn, "ppo")
    (tmp_path / "config.json").write_text("{}")
    after = LearnedPolicy(env, folder=tmp_path).predict(obs)[0]
    np.testing.assert_array_equal(before, after)
    assert not np.allclose(vn.obs_rms.mean, 0)  # the statistics were really learned and used


@pytest.mark.parametrize("missing", ["policy.pt", "policy.json", "normalization.json", "config.json"])
def test_a_partial_policy_folder_is_refused(tmp_path, missing):
    import shutil

    from baselines.learned.policy import model_dir

    for name in POLICY_FILES:
        if name != missing:
            shutil.copy(model_dir("ppo-residual", 0) / name, tmp_path / name)
    with pytest.raises(FileNotFoundError, match=re.escape(missing)):
        ResidualLearnedPolicy(gym.make(otter_gym.ENV_ID), folder=tmp_path)


def test_loading_a_policy_runs_no_code_from_its_files(tmp_path):
    import pickle
    import shutil

    import torch

    from baselines.learned.policy import model_dir

    for name in POLICY_FILES:
        shutil.copy(model_dir("ppo", 0) / name, tmp_path / name)
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with open(tmp_path / "policy.pt", "wb") as f:  # a crafted "weights" file
        pickle.dump({"weights": Payload()}, f)
    with pytest.raises(ValueError, match=r"policy\.pt cannot be read as tensors \(torch\.load with weights_only=True"):
        LearnedPolicy(gym.make(otter_gym.ENV_ID), folder=tmp_path)
    assert not marker.exists()
    # the shipped folders hold no pickle at all besides torch's tensor-only archive
    for algo in ("ppo", "ppo-residual"):
        names = {p.name for p in model_dir(algo, 0).iterdir()}
        assert not names & {"model.zip", "vecnormalize.pkl"}
        torch.load(model_dir(algo, 0) / "policy.pt", weights_only=True)


def test_training_env_raises_on_nan():
    hp = {"n_envs": 2, "scenario": "standard", "normalize_obs": True, "normalize_reward": True, "gamma": 0.99}
    venv = make_training_env(hp, seed=0, algo="ppo")
    venv.reset()
    with pytest.raises(ValueError):
        venv.step(np.full((2, 2), np.nan, dtype=np.float32))


def test_resume_after_kill_continues_the_step_count(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "experiments.cli", "train", "--algo", "ppo", "--n-envs", "8", "--out", str(out),
           "--checkpoint-every", "1024", "--eval-every", "0", "--no-progress-bar", "--no-tensorboard"]  # fmt: skip
    proc = subprocess.Popen([*cmd, "--timesteps", "200000"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    ckpts = out / "checkpoints"
    deadline = time.time() + 300
    while time.time() < deadline and not (ckpts / "model_4096_steps.zip").exists():
        assert proc.poll() is None, "training ended before it could be interrupted"
        time.sleep(0.1)
    time.sleep(0.2)  # checkpoints every 128 batch steps: the kill often lands while one is written
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    from experiments.train import check_checkpoint, checkpoints

    for ckpt in checkpoints(out):  # every visible checkpoint is whole, its statistics beside it
        check_checkpoint(out, ckpt)
    saved = checkpoints(out)[-1][2]
    assert saved >= 4096 and not (out / "model.zip").exists()
    r = subprocess.run([*cmd, "--timesteps", str(saved + 2048), "--resume"], cwd=ROOT, capture_output=True,
                       text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["resumed_from_steps"] == saved
    assert cfg["timesteps"] == saved + 2048


def test_residual_with_zero_residual_is_the_base_policy():
    from otter_gym.evaluation import rollout
    from otter_gym.policies import PPCFTC
    from otter_gym.wrappers import ResidualPolicyWrapper

    env = gym.make(otter_gym.ENV_ID, scenario="compound")
    base_rec = rollout(PPCFTC(env), env, seed=11)
    wrapped = ResidualPolicyWrapper(gym.make(otter_gym.ENV_ID, scenario="compound"), PPCFTC(env), scale=0.1)
    obs, _ = wrapped.reset(seed=11)
    errors = []
    for _ in range(len(base_rec.action)):
        obs, _, te, tr, info = wrapped.step(np.zeros(2))
        errors.append(info["error"])
        if te or tr:
            break
    assert wrapped.observation_space.contains(obs)
    np.testing.assert_array_equal(np.array(errors), base_rec.error[1:len(errors) + 1])


def test_residual_training_run_and_policy(tmp_path):
    out = train(TrainConfig(algo="ppo-residual", seed=0, out=str(tmp_path / "res"), **FAST))
    env = gym.make(otter_gym.ENV_ID)
    policy = ResidualLearnedPolicy(env, folder=out)
    a, _ = policy.predict(_obs_batch())
    assert a.shape == (16, 2) and np.isfinite(a).all()
    from otter_gym.evaluation import evaluate

    res = evaluate(lambda e: ResidualLearnedPolicy(e, folder=out), "loe", episodes=4, seed=7, progress=False)
    assert all(np.isfinite(r["iae_deg_s"]) for r in res)


@pytest.mark.slow  # the CLI test covers the same callback on a smaller budget
def test_validation_callback_writes_best_model(tmp_path):
    cfg = TrainConfig(algo="ppo", seed=0, out=str(tmp_path / "v"), timesteps=2048, n_envs=8, eval_every=1024,
                      eval_episodes=4, progress_bar=False, tensorboard=False)  # fmt: skip
    out = train(cfg)
    v = json.loads((out / "best" / "validation.json").read_text())
    assert 0.0 <= v["success"] <= 1.0 and v["timesteps"] >= 1024


def test_residual_vector_wrapper_same_step_final_observations():
    from gymnasium.vector import AutoresetMode

    from baselines.learned.vec_adapter import Sb3VecEnv
    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.policies import PPCFTC
    from otter_gym.wrappers import ResidualPolicyVectorWrapper

    inner = TwinOtterPitchVectorEnv(4, scenario="standard", autoreset_mode=AutoresetMode.SAME_STEP)
    venv = ResidualPolicyVectorWrapper(inner, PPCFTC(inner))
    sb3 = Sb3VecEnv(venv)
    sb3.set_options({"duration_s": 0.2})
    obs = sb3.reset()
    assert obs.shape == (4, 16)
    finals = 0
    for _ in range(25):
        sb3.step_async(np.zeros((4, 2), dtype=np.float32))
        obs, _, dones, infos = sb3.step_wait()
        for i in np.flatnonzero(dones):
            term = infos[i]["terminal_observation"]
            assert term.shape == (16,) and venv.single_observation_space.contains(term)
            assert infos[i]["TimeLimit.truncated"]
            finals += 1
        assert venv.observation_space.contains(obs)
    assert finals == 4


def test_resume_without_a_checkpoint_and_a_second_run_on_a_finished_folder_are_refused(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="no checkpoint"):
        train(TrainConfig(algo="ppo", seed=0, out=str(out), resume=True, **FAST))
    train(TrainConfig(algo="ppo", seed=0, out=str(out), **FAST))
    with pytest.raises(ValueError, match="finished run"):
        train(TrainConfig(algo="ppo", seed=0, out=str(out), **FAST))


def test_resume_keeps_the_best_model_and_counts_only_the_steps_it_ran(tmp_path):
    out = tmp_path / "run"
    fast = {**FAST, "eval_every": 1024, "eval_episodes": 2}
    train(TrainConfig(algo="ppo", seed=0, out=str(out), **fast))
    best = json.loads((out / "best" / "validation.json").read_text())
    (out / "policy.pt").unlink()  # (a finished folder refuses a new run, not a resume)
    train(TrainConfig(algo="ppo", seed=0, out=str(out), resume=True, **{**fast, "timesteps": 4096}))
    after = json.loads((out / "best" / "validation.json").read_text())
    cfg = json.loads((out / "config.json").read_text())
    assert (after["success"], -after["iae_deg_s"]) >= (best["success"], -best["iae_deg_s"])
    assert after["timesteps"] == best["timesteps"] or after["timesteps"] > cfg["resumed_from_steps"]
    steps_run = cfg["timesteps"] - cfg["resumed_from_steps"]
    assert cfg["fps_this_invocation"] == pytest.approx(steps_run / cfg["wall_time_s_this_invocation"])


def test_evaluate_accepts_a_run_folder(tmp_path, capsys):
    from experiments.evaluate import main as evaluate_main

    run = train(TrainConfig(algo="ppo", seed=1, out=str(tmp_path / "run"), **FAST))
    assert evaluate_main(["--policy", str(run), "--suite", "nominal", "--episodes", "2", "--num-envs", "2",
                          "--out", str(tmp_path / "ev")]) == 0  # fmt: skip
    written = list((tmp_path / "ev").glob("*/episodes.json"))
    assert len(written) == 1 and len(json.loads(written[0].read_text())["results"]["nominal"]) == 2
    (run / "normalization.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"normalization\.json"):
        evaluate_main(["--policy", str(run), "--suite", "nominal", "--episodes", "2", "--out", str(tmp_path / "x")])


def test_training_with_the_default_progress_bar(tmp_path):
    # the README's install must cover SB3's progress bar (tqdm and rich), the default of `otter-gym train`
    out = train(TrainConfig(algo="ppo", seed=2, out=str(tmp_path / "run"), **{**FAST, "progress_bar": True}))
    assert (out / "policy.pt").is_file()


# --- recurrent-ppo ------------------------------------------------------------------------------


def test_recurrent_training_run_save_load_and_state_threading(tmp_path):
    """A short RecurrentPPO run through `otter-gym train`'s code; the pickle-free folder rebuilds
    the LSTM policy exactly, the state is kept per entry, returned by predict and taken back."""
    from baselines.learned import RecurrentLearnedPolicy, model_class

    out = train(TrainConfig(algo="recurrent-ppo", seed=0, out=str(tmp_path / "r"), **FAST))
    spec = json.loads((out / "policy.json").read_text())
    assert spec["algo"] == "recurrent-ppo" and spec["recurrent"]["lstm_hidden_size"] == 64
    env = gym.make(otter_gym.ENV_ID)
    loaded = RecurrentLearnedPolicy(env, folder=out)
    live = make_eval_policy("recurrent-ppo", env, model_class("recurrent-ppo").load(out / "model.zip", device="cpu"),
                            None, 0.1)  # fmt: skip
    live.normalize = loaded.normalize
    obs = _obs_batch(4)
    obs[:, otter_gym.observation.ObsIndex.TIME] = 1.0  # mid-episode (time 0 would mean a fresh episode)
    actions, states = [], []
    state = None
    for k in range(3):  # the same observations again: a policy with memory answers differently
        a, state = loaded.predict(obs, state=state, episode_start=np.full(4, k == 0))
        b, _ = live.predict(obs, episode_start=np.full(4, k == 0))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
        actions.append(a)
        states.append(state)
    assert states[0][0].shape == (1, 4, 64)
    assert not np.allclose(actions[0], actions[2])
    # an episode start zeroes the state: the first answer comes back
    a0, _ = loaded.predict(obs, episode_start=np.ones(4, dtype=bool))
    np.testing.assert_allclose(a0, actions[0], atol=1e-6)


def test_rl_zoo3_trains_with_the_shipped_file(tmp_path):
    """`python -m rl_zoo3.train ... --conf-file baselines/configs/rl-zoo3/ppo.yml` runs, and the file
    holds the same hyperparameters as `otter-gym train`'s ppo.yaml."""
    import rl_zoo3  # noqa: F401  (the README's install has the zoo extra: a missing one fails)
    import yaml

    zoo = yaml.safe_load((ROOT / "baselines/configs/rl-zoo3/ppo.yml").read_text())[otter_gym.ENV_ID]
    ours = yaml.safe_load((ROOT / "baselines/configs/ppo.yaml").read_text())
    for key in ("n_envs", "policy", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda",
                "clip_range", "ent_coef", "vf_coef", "max_grad_norm"):  # fmt: skip
        assert zoo[key] == ours[key], key
    assert float(zoo["n_timesteps"]) == ours["n_timesteps"] and zoo["env_kwargs"] == {"scenario": ours["scenario"]}
    r = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", otter_gym.ENV_ID,
                        "--gym-packages", "otter_gym", "--conf-file", str(ROOT / "baselines/configs/rl-zoo3/ppo.yml"),
                        "-n", "8192", "--log-folder", str(tmp_path), "--seed", "0", "--vec-env", "dummy"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert list(tmp_path.glob("ppo/otter_gym-TwinOtterPitch-v0_*/otter_gym-TwinOtterPitch-v0.zip"))


def test_command_history_single_and_vector_agree_and_hold_the_measured_response():
    """The single-env and vector wrappers give the same features, across an autoreset; the
    newest entry is the applied command and (q_k − q_{k−1})/dt; an episode starts from its trim."""
    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.observation import ObsIndex
    from otter_gym.wrappers import CommandHistory, CommandHistoryVector

    n, steps, opts = 3, 4, {"duration_s": 0.1}  # 10-step episodes: the autoreset is inside the run
    vec = CommandHistoryVector(TwinOtterPitchVectorEnv(num_envs=n, scenario="compound"), steps=steps)
    singles = [CommandHistory(gym.make(otter_gym.ENV_ID, scenario="compound"), steps=steps) for _ in range(n)]
    obs_v, _ = vec.reset(seed=11, options=opts)
    obs_s = [env.reset(seed=11 + i, options=opts)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    assert obs_v.shape == (n, 13 + 3 * steps) and vec.observation_space.shape == (n, 13 + 3 * steps)
    hist = obs_v[:, 13:].reshape(n, steps, 3)
    np.testing.assert_array_equal(hist[:, :, 0], np.repeat(obs_v[:, ObsIndex.LAST_ACTION_1, None], steps, axis=1))
    assert (hist[:, :, 2] == 0).all()
    rng = np.random.default_rng(0)
    ended = np.zeros(n, dtype=bool)
    for _ in range(25):
        a = rng.uniform(-0.3, 0.1, (n, 2)).astype(np.float32)
        prev = obs_v
        obs_v, _, term, trunc, _ = vec.step(a)
        for i, env in enumerate(singles):
            if ended[i]:  # NEXT_STEP: this step started sub-env i's next episode (drawn without options)
                o = env.reset()[0]
            else:
                o, *_ = env.step(a[i])
            np.testing.assert_array_equal(obs_v[i], o)
            if not ended[i]:
                newest = obs_v[i, -3:]
                np.testing.assert_allclose(newest[:2], np.clip(a[i], -1, 1), rtol=1e-6)
                dq = (np.float64(obs_v[i, ObsIndex.Q]) - np.float64(prev[i, ObsIndex.Q])) / 0.01
                assert newest[2] == pytest.approx(np.clip(dq, -20, 20), rel=1e-5, abs=1e-4)
        ended = term | trunc


@pytest.mark.parametrize("algo", ["ppo", "rl-ftc"])
def test_history_training_writes_a_policy_that_rebuilds_its_features(tmp_path, algo):
    """``history_steps`` in the hyperparameters trains on CommandHistoryVector observations (for
    rl-ftc over the residual wrapper on PPCFTC); the saved policy rebuilds the same features
    itself: its actions on the plain env equal the trained network's on the wrapped env, step for
    step, across episode ends."""
    import yaml

    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.policies import PPCFTC
    from otter_gym.wrappers import CommandHistoryVector, ResidualPolicyVectorWrapper

    hp = yaml.safe_load((ROOT / f"baselines/configs/{algo}.yaml").read_text()) | {"history_steps": 4}
    path = tmp_path / "history.yaml"
    path.write_text(yaml.safe_dump(hp))
    out = train(TrainConfig(algo=algo, seed=0, out=str(tmp_path / "h"), hyperparameters=str(path), **FAST))
    policy = baselines.make(algo, gym.make(otter_gym.ENV_ID), folder=out)
    assert policy.history_steps == 4 and json.loads((out / "policy.json").read_text())["history_steps"] == 4
    opts = {"duration_s": 0.2}  # two episode ends in the 45 steps
    plain = TwinOtterPitchVectorEnv(num_envs=4, scenario="stuck")
    inner = TwinOtterPitchVectorEnv(num_envs=4, scenario="stuck")
    residual = algo == "rl-ftc"
    wrapped = CommandHistoryVector(ResidualPolicyVectorWrapper(inner, PPCFTC(inner), scale=hp["residual_scale"])
                                   if residual else inner, steps=4)  # fmt: skip
    obs, _ = plain.reset(seed=3, options=opts)
    feats, _ = wrapped.reset(seed=3, options=opts)
    assert feats.shape == (4, len(wrapped.observation_names)) == (4, (16 if residual else 13) + 12)
    for _ in range(45):
        a, _ = policy.predict(obs)
        b, _ = policy.model.predict(policy.normalize(feats), deterministic=True)
        obs, *_ = plain.step(a)
        feats, _, _, _, info = wrapped.step(b)
        expected = info["applied_action"] if residual else np.clip(b, -1, 1)
        np.testing.assert_allclose(a, expected, atol=1e-6)  # (float32 action against float64)
    with pytest.raises(ValueError, match="history_steps must be an integer"):
        path.write_text(yaml.safe_dump(hp | {"history_steps": -1}))
        train(TrainConfig(algo=algo, seed=0, out=str(tmp_path / "bad"), hyperparameters=str(path), **FAST))


def test_command_history_same_step_final_observations_carry_the_ended_history():
    """SAME_STEP autoreset: ``final_obs`` is the ended episode's last observation with its history
    (what NEXT_STEP returns at that step), and the returned row starts the next episode fresh."""
    from gymnasium.vector import AutoresetMode

    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.wrappers import CommandHistoryVector

    opts = {"duration_s": 0.1}
    nxt = CommandHistoryVector(TwinOtterPitchVectorEnv(num_envs=2, scenario="stuck"), steps=3)
    same = CommandHistoryVector(TwinOtterPitchVectorEnv(num_envs=2, scenario="stuck",
                                                        autoreset_mode=AutoresetMode.SAME_STEP), steps=3)  # fmt: skip
    nxt.reset(seed=4, options=opts)
    same.reset(seed=4, options=opts)
    a = np.full((2, 2), -0.1, dtype=np.float32)
    for _ in range(9):
        nxt.step(a)
        same.step(a)
    o_next = nxt.step(a)[0]
    o_same, _, term, trunc, info = same.step(a)
    assert (term | trunc).all() and info["_final_obs"].all()
    for i in range(2):
        np.testing.assert_array_equal(info["final_obs"][i], o_next[i])
    first, *_ = nxt.step(a)  # NEXT_STEP's reset step: the same new episodes
    np.testing.assert_array_equal(o_same, first)


def _small_rl_ftc_hyperparameters(tmp_path, **changes) -> Path:
    """The shipped rl-ftc.yaml with its optional DAgger phase on, on a test's budget."""
    import yaml

    hp = yaml.safe_load((ROOT / "baselines/configs/rl-ftc.yaml").read_text())
    hp.update(distill_envs=16, bc_steps=200, dagger_iterations=2, dagger_steps=200, fit_steps=300, fit_batch_size=256,
              **changes)  # fmt: skip
    path = tmp_path / "rl-ftc-small.yaml"
    path.write_text(yaml.safe_dump(hp))
    return path


def test_distillation_learns_the_oracle_from_the_observation_history(tmp_path):
    """The distilled residual predicts the privileged oracle's correction of ppc-ftc on states it
    has not seen, from the observation, the reference's action and their history alone: R² > 0.5
    on this small budget (measured 0.80)."""
    import torch
    import yaml
    from stable_baselines3.common.policies import ActorCriticPolicy

    from experiments.distill import _rollout, distill
    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.observation import N_OBS
    from otter_gym.policies import PPCFTC
    from otter_gym.wrappers import CommandHistoryVector, ResidualPolicyVectorWrapper

    hp = yaml.safe_load(_small_rl_ftc_hyperparameters(tmp_path, history_steps=16).read_text())
    plant = TwinOtterPitchVectorEnv(16, scenario="standard")
    probe = CommandHistoryVector(ResidualPolicyVectorWrapper(plant, PPCFTC(plant), scale=hp["residual_scale"]),
                                 steps=hp["history_steps"])  # fmt: skip
    policy = ActorCriticPolicy(probe.single_observation_space, probe.single_action_space, lambda _: 1e-3,
                               net_arch=hp["policy_kwargs"]["net_arch"])  # fmt: skip
    norm = distill(policy, hp, seed=0, log=lambda _: None)
    oracle = baselines.make("oracle", plant)

    def oracle_residual(x):
        return (oracle.predict(x[:, :N_OBS])[0] - x[:, N_OBS:N_OBS + 2]) / hp["residual_scale"]

    x, _ = probe.reset(seed=77_000)  # episodes the distillation never saw
    X, Y, _ = _rollout(probe, x, None, oracle_residual, 300, 1.0, np.random.default_rng(0))
    with torch.no_grad():
        latent = policy.mlp_extractor.forward_actor(policy.extract_features(torch.as_tensor(norm(X))))
        pred = np.clip(policy.action_net(latent).numpy(), -1, 1)
    r2 = 1.0 - np.mean((pred - Y) ** 2) / np.mean((Y - Y.mean(axis=0)) ** 2)
    assert r2 > 0.5, r2


def test_rl_ftc_training_run_writes_a_loadable_student(tmp_path):
    """The optional DAgger phase, then PPO: a policy folder ``baselines.make`` loads as the
    full-authority residual (the shipped file's scale and history)."""
    import yaml

    out = train(TrainConfig(algo="rl-ftc", seed=0, out=str(tmp_path / "rl"),
                            hyperparameters=str(_small_rl_ftc_hyperparameters(tmp_path)), **FAST))  # fmt: skip
    env = gym.make(otter_gym.ENV_ID, scenario="stuck")
    policy = baselines.make("rl-ftc", env, folder=out)
    shipped = yaml.safe_load((ROOT / "baselines/configs/rl-ftc.yaml").read_text())
    assert (policy.history_steps, policy.scale) == (shipped["history_steps"], shipped["residual_scale"])
    obs, _ = env.reset(seed=0)
    a, _ = policy.predict(obs)
    assert a.shape == (2,) and np.isfinite(a).all()


def _small_sac_yaml(tmp_path) -> Path:
    """The shipped sac.yaml with a buffer and a warm-up that fit a test's budget."""
    import yaml

    hp = yaml.safe_load((ROOT / "baselines/configs/sac.yaml").read_text())
    hp.update(buffer_size=5000, learning_starts=256, n_envs=8, history_steps=4)
    path = tmp_path / "sac.yaml"
    path.write_text(yaml.safe_dump(hp))
    return path


def test_sac_training_run_resume_and_pickle_free_reload(tmp_path):
    """`otter-gym train --algo sac` on a small budget: it updates, checkpoints, resumes (with an empty
    replay buffer, waiting learning_starts again), and its pickle-free folder rebuilds the actor exactly."""
    from baselines.learned import SACLearnedPolicy, model_class

    hp = str(_small_sac_yaml(tmp_path))
    fast = {**FAST, "timesteps": 1024, "checkpoint_every": 512}
    out = train(TrainConfig(algo="sac", seed=0, out=str(tmp_path / "s"), hyperparameters=hp, **fast))
    spec = json.loads((out / "policy.json").read_text())
    assert spec["algo"] == "sac" and spec["off_policy"] == {"n_critics": 2, "share_features_extractor": False}
    model = model_class("sac").load(out / "model.zip", device="cpu")
    assert model.num_timesteps == 1024 and model._n_updates > 0  # it learned, not only collected
    env = gym.make(otter_gym.ENV_ID)
    loaded = SACLearnedPolicy(env, folder=out)
    live = make_eval_policy("sac", env, model, None, 0.1, history=4)
    live.normalize = loaded.normalize
    obs = _obs_batch(4)
    np.testing.assert_array_equal(loaded.predict(obs)[0], live.predict(obs)[0])
    with pytest.raises(FileNotFoundError, match=r"no shipped sac model of training seed 7.*--algo sac --seed 7"):
        SACLearnedPolicy(env, seed=7)
    resumed = train(TrainConfig(algo="sac", seed=0, out=str(out), hyperparameters=hp, resume=True,
                                **{**fast, "timesteps": 1536}))  # fmt: skip
    assert json.loads((resumed / "config.json").read_text())["resumed_from_steps"] == 1024
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "baselines/configs/sac.yaml").read_text().replace("buffer_size", "buffer"))
    with pytest.raises(ValueError, match=r"lacks the required key.*buffer_size"):
        train(TrainConfig(algo="sac", out=str(tmp_path / "bad"), hyperparameters=str(bad), **FAST))


def test_rl_zoo3_sac_file_matches_the_shipped_settings():
    import yaml

    zoo = yaml.safe_load((ROOT / "baselines/configs/rl-zoo3/sac.yml").read_text())[otter_gym.ENV_ID]
    ours = yaml.safe_load((ROOT / "baselines/configs/sac.yaml").read_text())
    for key in ("n_envs", "policy", "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
                "train_freq", "gradient_steps", "ent_coef"):  # fmt: skip
        assert zoo[key] == ours[key], key
    assert float(zoo["n_timesteps"]) == ours["n_timesteps"] and zoo["env_kwargs"] == {"scenario": ours["scenario"]}


def test_training_at_a_level_trains_and_validates_on_that_level(tmp_path):
    from experiments.train import load_hyperparameters, validation_suite
    from otter_gym.levels import LEVELS

    cfg = TrainConfig(algo="ppo", seed=0, out=str(tmp_path / "l2"), timesteps=2048, n_envs=8, eval_every=1024,
                      eval_episodes=4, progress_bar=False, tensorboard=False, level=2)  # fmt: skip
    venv = make_training_env(load_hyperparameters(cfg), 0, "ppo", level=2)
    inner = venv
    while hasattr(inner, "venv"):
        inner = inner.venv
    assert inner.level == 2 and inner.scenario.envelope == LEVELS[2].envelope
    suite = validation_suite(2)
    assert suite.envelope == LEVELS[2].envelope and {s.name for s, _ in suite.mixture} >= {"damage", "sensor"}
    out = train(cfg)
    v = json.loads((out / "best" / "validation.json").read_text())
    assert v["level"] == 2 and json.loads((out / "config.json").read_text())["config"]["level"] == 2
    with pytest.raises(ValueError, match="level must be one of"):
        train(TrainConfig(algo="ppo", out=str(tmp_path / "bad"), level=3, **FAST))


@pytest.mark.parametrize("level", [0, 2])
def test_distillation_collects_its_labels_at_the_training_level(tmp_path, monkeypatch, level):
    """``distill(..., level=L)`` flies level L's episodes (``otter-gym train --level L`` passes it on):
    the plant it builds is that level's."""
    import yaml

    import otter_gym.envs
    from experiments.distill import distill

    built = []

    class Probe(otter_gym.envs.TwinOtterPitchVectorEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self.level)
            raise _StopHere

    class _StopHere(Exception):
        pass

    monkeypatch.setattr(otter_gym.envs, "TwinOtterPitchVectorEnv", Probe)
    hp = yaml.safe_load(_small_rl_ftc_hyperparameters(tmp_path, history_steps=16).read_text())
    with pytest.raises(_StopHere):
        distill(None, hp, seed=0, log=lambda _: None, level=level)
    assert built == [level]


def test_the_tight_levels_rl_ftc_file_is_the_shipped_recipe_with_less_exploration_noise():
    """``baselines/configs/rl-ftc-tight.yaml`` (levels 1 and 2) differs from ``rl-ftc.yaml`` in the
    exploration noise, a third of it, and in its selection rule alone, and passes the training's own checks."""
    import yaml

    from experiments.train import load_hyperparameters

    shipped = yaml.safe_load((ROOT / "baselines/configs/rl-ftc.yaml").read_text())
    tight = yaml.safe_load((ROOT / "baselines/configs/rl-ftc-tight.yaml").read_text())
    assert tight.pop("selection") == "confident_improvement" and "selection" not in shipped
    assert {k: v for k, v in tight.items() if k != "policy_kwargs"} == {k: v for k, v in shipped.items()
                                                                        if k != "policy_kwargs"}  # fmt: skip
    kw, kw0 = tight["policy_kwargs"], shipped["policy_kwargs"]
    assert {k: v for k, v in kw.items() if k != "log_std_init"} == {k: v for k, v in kw0.items() if k != "log_std_init"}
    assert np.isclose(np.exp(kw["log_std_init"] - kw0["log_std_init"]), 1 / 3, rtol=0.01)
    cfg = TrainConfig(algo="rl-ftc", hyperparameters=str(ROOT / "baselines/configs/rl-ftc-tight.yaml"))
    assert load_hyperparameters(cfg)["policy_kwargs"]["log_std_init"] == kw["log_std_init"]


def test_confident_improvement_ships_the_reference_until_a_checkpoint_beats_it(tmp_path):
    """With ``selection: confident_improvement`` (the tight levels' rl-ftc file) a run whose scorings never
    clear ppc-ftc with their interval above 0 keeps ppc-ftc itself in ``best/``: loaded like any
    trained rl-ftc, it flies ppc-ftc's commands, to the bit."""
    from otter_gym.evaluation import rollout
    from otter_gym.policies import PPCFTC

    out = train(TrainConfig(algo="rl-ftc", seed=0, out=str(tmp_path / "ci"), level=1, eval_episodes=8,
                            hyperparameters=str(ROOT / "baselines/configs/rl-ftc-tight.yaml"),
                            **{**FAST, "eval_every": 1024}))  # fmt: skip
    v = json.loads((out / "best" / "validation.json").read_text())
    curve = json.loads((out / "validation_curve.json").read_text())
    assert len(curve) == 2 and all(c["delta_success_vs_reference"][1] <= 0 for c in curve)  # none beat it
    assert (v["candidate"], v["selection"], v["timesteps"], v["delta_success_vs_reference"]) == \
        ("reference", "confident_improvement", 0, [0.0, 0.0, 0.0])  # fmt: skip
    env = gym.make(otter_gym.ENV_ID, scenario="compound", level=1)
    kept = rollout(baselines.make("rl-ftc", env, folder=out / "best"), env, seed=3)
    ref = rollout(PPCFTC(env), env, seed=3)
    np.testing.assert_array_equal(kept.action, ref.action)
    trained = rollout(baselines.make("rl-ftc", env, folder=out), env, seed=3)  # the run's last network
    assert not np.array_equal(trained.action, ref.action)


def test_selection_rules_order_and_refusals(tmp_path):
    """``confident_improvement`` ranks by the interval's lower bound, then the mean, then IAE; it is refused
    for an algorithm with no reference inside, and an unknown rule is refused by name."""
    import yaml

    from experiments.train import load_hyperparameters, selection_key

    assert selection_key("confident_improvement", (0.01, 0.002, 0.02), 5.0) > \
        selection_key("confident_improvement", (0.02, 0.001, 0.04), 1.0)  # fmt: skip
    assert selection_key("best_mean", (0.02, 0.001, 0.04), 1.0) > selection_key("best_mean", (0.01, 0.002, 0.02), 5.0)
    for algo, rule, message in (("ppo", "confident_improvement", "needs a residual algorithm"),
                                ("rl-ftc", "best", "selection must be one of best_mean, confident_improvement")):
        hp = yaml.safe_load((ROOT / f"baselines/configs/{algo}.yaml").read_text())
        path = tmp_path / f"{algo}.yaml"
        path.write_text(yaml.safe_dump({**hp, "selection": rule}))
        with pytest.raises(ValueError, match=message):
            load_hyperparameters(TrainConfig(algo=algo, hyperparameters=str(path)))
