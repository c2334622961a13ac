"""The three-axis PID flies the whole aircraft (baselines.sixdof_pid)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from baselines.sixdof_pid import SixDofPID
from otter_gym.envs.sixdof_env import DURATION_S, TwinOtterEnv, TwinOtterVectorEnv
from otter_gym.units import DEG


def test_the_pid_flies_every_episode_and_tracks_both_angles():
    n = 16
    env = TwinOtterVectorEnv(n)
    obs, _ = env.reset(seed=300000)
    policy = SixDofPID(env)
    worst = np.zeros(3)
    for k in range(round(DURATION_S / 0.01)):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated.any(), info["loss_of_control"]
        if k * 0.01 >= 10.0:  # after the initial transient: within a few times the envelopes' final widths
            worst = np.maximum(worst, [np.abs(info["error_theta"]).max(), np.abs(info["error_phi"]).max(),
                                       np.abs(info["beta"]).max()])  # fmt: skip
    assert truncated.all()
    assert worst[0] < 2.0 * DEG and worst[1] < 3.0 * DEG and worst[2] < 3.0 * DEG, worst / DEG


def test_single_and_vector_predictions_agree_and_a_wrong_env_is_refused():
    env = TwinOtterEnv()
    obs, _ = env.reset(seed=1)
    one, _ = SixDofPID(env).predict(obs)
    vec = TwinOtterVectorEnv(1)
    batch_obs, _ = vec.reset(seed=1)
    assert np.array_equal(batch_obs[0], obs)
    assert np.array_equal(SixDofPID(vec).predict(batch_obs)[0][0], one)
    import gymnasium as gym

    with pytest.raises(ValueError, match="TwinOtter-v0"):
        SixDofPID(gym.make("CartPole-v1"))


def test_sixdof_evaluate_writes_every_suite_it_flew(tmp_path):
    import json

    from experiments.sixdof_evaluate import main

    out = tmp_path / "r.json"
    assert main(["--episodes", "2", "--suites", "nominal", "engine_out", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["config"] == {"policies": ["pid"], "episodes": 2, "seed": 200000, "level": 0}
    assert set(r["policies"]["pid"]) == {"nominal", "engine_out"}
    for suite in r["policies"]["pid"].values():
        assert len(suite["success"]) == len(suite["steps_outside"]) == 2 and not any(suite["loss_of_control"])
    with pytest.raises(SystemExit):
        main(["--episodes", "0"])


def test_sixdof_flight_draws_one_episode_of_each_policy(tmp_path):
    from experiments.sixdof_flight import fly, main

    out, gif = tmp_path / "f.png", tmp_path / "f.gif"
    assert main(["--policies", "pid", "--level", "0", "--scenario", "engine_out", "--seed", "300001",
                 "--out", str(out), "--video", str(gif), "--video-every", "300"]) == 0  # fmt: skip
    assert out.stat().st_size > 10_000
    from PIL import Image

    with Image.open(gif) as im:  # a frame at the start and every 3 s: 11, each 3 s long (real time)
        assert im.n_frames == 11 and im.size == (560, 240) and im.info["duration"] == 3000
    with pytest.raises(SystemExit):
        main(["--video", str(tmp_path / "f.mp4")])
    f = fly("pid", 0, "engine_out", 300001)
    assert f["t"].size == 3000 and np.isfinite(f["surfaces"]).all() and not f["lost"]
    assert f["onsets"].size == 1 and 5.0 <= f["onsets"][0] <= 20.0  # one engine failure, no surface fault
