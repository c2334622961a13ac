"""``ppc-ftc-monitor``: the learned sensor monitor in front of ppc-ftc, its files and its training."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_array_equal

pytest.importorskip("torch")
import torch

import otter_gym
from baselines.learned.monitor import (
    MONITOR_INPUT_NAMES,
    MonitorNet,
    SensorMonitorPPCFTC,
    apply_correction,
    load_monitor,
    monitor_features,
)
from experiments.train_monitor import check_hyperparameters, smooth_labels
from otter_gym.envs import TwinOtterPitchVectorEnv
from otter_gym.observation import ObsIndex
from otter_gym.policies import PPCFTC
from otter_gym.units import DEG

TINY = {"algo": "ppc-ftc-monitor", "suites": ["sensor"], "aircraft": 2, "rounds": 2, "truth_fraction": [1.0, 0.5],
        "iterations": [2, 2], "batch_size": 2, "learning_rate": 2e-3, "loss_weights": [0.1, 1.0, 4.0, 1.0],
        "label_half_width": 5, "hidden_size": 8, "head_size": 4}  # fmt: skip


def _net(zero_output: bool = False, seed: int = 0):
    torch.manual_seed(seed)
    net = MonitorNet(8, 4)
    if zero_output:
        with torch.no_grad():
            net.head[-1].weight.zero_()
            net.head[-1].bias.zero_()
    return net.eval()


def test_the_features_see_a_repeated_gyro_and_start_with_no_change():
    venv = TwinOtterPitchVectorEnv(num_envs=3, scenario="nominal", level=2)
    obs, _ = venv.reset(seed=1)
    obs = obs.astype(np.float64)
    x = monitor_features(obs, obs, venv.dt)
    assert x.shape == (3, len(MONITOR_INPUT_NAMES)) and x.dtype == np.float32
    names = list(MONITOR_INPUT_NAMES)
    assert_array_equal(x[:, names.index("q_repeated")], 1.0)  # an episode's first observation is its own previous
    assert_array_equal(x[:, names.index("theta_rate_deg_s/10")], 0.0)
    later = obs.copy()
    later[:, ObsIndex.THETA] += 0.01 * DEG  # +0.01° in one 0.01 s step: 1°/s
    later[1, ObsIndex.Q] += 0.5 * DEG
    x = monitor_features(later, obs, venv.dt)
    np.testing.assert_allclose(x[:, names.index("theta_rate_deg_s/10")], 0.1, rtol=1e-5)
    assert x[:, names.index("q_repeated")].tolist() == [1.0, 0.0, 1.0]
    assert x[1, names.index("q_change_deg_s")] == pytest.approx(0.5, rel=1e-5)


def test_a_correction_moves_the_measurements_and_the_error_it_implies():
    venv = TwinOtterPitchVectorEnv(num_envs=2, scenario="nominal", level=2)
    obs = venv.reset(seed=2)[0].astype(np.float64)
    assert_array_equal(apply_correction(obs, np.zeros((2, 4))), obs)
    fed = apply_correction(obs, np.array([[0.0, 0.0, 0.5, -2.0], [1.0, 0.0, 0.0, 0.0]]))
    assert fed[0, ObsIndex.THETA] - obs[0, ObsIndex.THETA] == pytest.approx(0.5 * DEG)
    assert fed[0, ObsIndex.ERROR] - obs[0, ObsIndex.ERROR] == pytest.approx(0.5 * DEG)
    assert fed[0, ObsIndex.Q] - obs[0, ObsIndex.Q] == pytest.approx(-2.0 * DEG)
    assert fed[1, ObsIndex.V] - obs[1, ObsIndex.V] == pytest.approx(1.0)
    assert_array_equal(np.delete(fed[1], ObsIndex.V), np.delete(obs[1], ObsIndex.V))


def test_a_monitor_that_corrects_nothing_is_ppc_ftc_to_the_bit():
    venv = TwinOtterPitchVectorEnv(num_envs=4, scenario="sensor", level=2)
    obs, _ = venv.reset(seed=3)
    mine, ref = SensorMonitorPPCFTC(venv, net=_net(zero_output=True)), PPCFTC(venv)
    for _ in range(300):
        a = mine.predict(obs)[0]
        assert_array_equal(a, ref.predict(obs)[0])
        obs = venv.step(a.astype(np.float64))[0]


def test_the_monitor_resets_each_entry_at_its_episode_start():
    # entry 0 restarted mid-batch flies exactly as a fresh policy on its own
    net = _net(seed=4)
    venv = TwinOtterPitchVectorEnv(num_envs=2, scenario="sensor", level=2)
    obs, _ = venv.reset(seed=5)
    pol = SensorMonitorPPCFTC(venv, net=net)
    for _ in range(30):
        obs = venv.step(pol.predict(obs)[0].astype(np.float64))[0]
    obs, _ = venv.reset(seed=5)
    fresh = SensorMonitorPPCFTC(venv, net=net)
    a = pol.predict(obs, episode_start=np.array([True, True]))[0]
    np.testing.assert_allclose(a, fresh.predict(obs)[0], atol=1e-6)


def _write_folder(folder, net, **changes):
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), folder / "policy.pt")
    hp = {**TINY, **changes}
    (folder / "config.json").write_text(json.dumps({"hyperparameters": hp}))
    return folder


def test_a_model_folder_loads_and_every_defect_is_named(tmp_path):
    net = _net(seed=6)
    good = _write_folder(tmp_path / "good", net)
    loaded, _ = load_monitor(good)
    for (k, v), (k2, v2) in zip(net.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    env = gym.make(otter_gym.ENV_ID, scenario="sensor", level=2)
    assert SensorMonitorPPCFTC(env, folder=good).trained_level is None
    with pytest.raises(FileNotFoundError, match=r"config\.json"):
        load_monitor(tmp_path / "nothing")
    with pytest.raises(ValueError, match=r"hyperparameters\.algo must be .ppc-ftc-monitor., got .ppo."):
        load_monitor(_write_folder(tmp_path / "ppo", net, algo="ppo"))
    with pytest.raises(ValueError, match="hidden_size must be an integer"):
        load_monitor(_write_folder(tmp_path / "huge", net, hidden_size=10**9))
    with pytest.raises(ValueError, match="another network"):
        load_monitor(_write_folder(tmp_path / "wide", net, hidden_size=16))
    bad = _write_folder(tmp_path / "nan", net)
    state = net.state_dict()
    state["head.2.bias"] = torch.full_like(state["head.2.bias"], float("nan"))
    torch.save(state, bad / "policy.pt")
    with pytest.raises(ValueError, match="NaN or inf"):
        load_monitor(bad)
    (bad / "policy.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="cannot be read as tensors"):
        load_monitor(bad)
    with pytest.raises(ValueError, match="not both"):
        SensorMonitorPPCFTC(env, folder=good, level=2)


def test_the_hyperparameters_are_checked_before_anything_flies():
    assert check_hyperparameters(dict(TINY), 2, "x") == TINY
    with pytest.raises(ValueError, match="missing hyperparameters"):
        check_hyperparameters({k: v for k, v in TINY.items() if k != "aircraft"}, 2, "x")
    with pytest.raises(ValueError, match="unknown hyperparameters"):
        check_hyperparameters({**TINY, "n_envs": 3}, 2, "x")
    with pytest.raises(ValueError, match="--level 1 or 2"):
        check_hyperparameters(dict(TINY), 0, "x")
    with pytest.raises(KeyError, match="unknown scenario 'paper' at level 2"):
        check_hyperparameters({**TINY, "suites": ["paper"]}, 2, "x")
    with pytest.raises(ValueError, match="truth_fraction must be a list of 2 numbers"):
        check_hyperparameters({**TINY, "truth_fraction": [1.0]}, 2, "x")
    with pytest.raises(ValueError, match="learning_rate"):
        check_hyperparameters({**TINY, "learning_rate": 0.0}, 2, "x")


def test_smoothing_takes_the_noise_out_of_the_labels_and_keeps_a_step():
    rng = np.random.default_rng(0)
    step = np.where(np.arange(400) >= 200, 0.3, 0.0)[:, None, None] * np.ones((1, 2, 4))
    labels = (step + rng.normal(0.0, 0.05, step.shape)).astype(np.float32)
    mask = np.ones((400, 2), np.bool_)
    mask[300:, 1] = False  # the second episode ends at step 300: its last steps average over what it has
    out = smooth_labels(labels, mask, 5)
    assert np.std(out[20:180] - step[20:180]) < 0.4 * np.std(labels[20:180] - step[20:180])  # about 1/sqrt(11)
    np.testing.assert_allclose(out[220:280].mean(), 0.3, atol=0.01)
    assert out[299, 1].mean() == pytest.approx(labels[294:300, 1].mean(axis=0).mean(), rel=1e-5)


def test_training_runs_resumes_and_gives_the_same_network(tmp_path):
    import yaml

    from experiments.train import main

    (tmp_path / "hp.yaml").write_text(yaml.safe_dump(TINY))
    args = ["--algo", "ppc-ftc-monitor", "--level", "2", "--hyperparameters", str(tmp_path / "hp.yaml"),
            "--eval-episodes", "4", "--no-progress-bar"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    curve = json.loads((tmp_path / "a" / "validation_curve.json").read_text())
    assert [c["round"] for c in curve] == [0, 1] and all(0.0 <= c["success"] <= 1.0 for c in curve)
    assert (tmp_path / "a" / "best" / "policy.pt").is_file()
    # an interrupted run: round 1 and the final files gone; --resume flies round 0 again with its network
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    for name in ("policy.pt", "config.json", "rounds/round1.pt"):
        (tmp_path / "b" / name).unlink()
    assert main([*args, "--out", str(tmp_path / "b"), "--resume"]) == 0
    a, _ = load_monitor(tmp_path / "a")
    b, _ = load_monitor(tmp_path / "b")
    for (k, v), (_, w) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(v, w), k
    with pytest.raises(ValueError, match="already holds a finished run"):
        main([*args, "--out", str(tmp_path / "a")])
    with pytest.raises(ValueError, match="not --timesteps"):
        main([*args, "--out", str(tmp_path / "c"), "--timesteps", "100"])


def test_otter_gym_evaluate_takes_a_monitor_run_folder(tmp_path):
    from experiments.evaluate import policy_factory

    folder = _write_folder(tmp_path / "run", _net(seed=8))
    make, label = policy_factory(str(folder), level=2)
    env = gym.make(otter_gym.ENV_ID, scenario="sensor", level=2)
    assert isinstance(make(env), SensorMonitorPPCFTC) and label
    (folder / "config.json").write_text(json.dumps({"hyperparameters": {"algo": "ppo"}}))
    with pytest.raises(FileNotFoundError, match="not a complete policy folder"):
        policy_factory(str(folder), level=2)
