"""Gymnasium interoperability: array-converting wrappers, SyncVectorEnv semantics, spec JSON round trip."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode
from numpy.testing import assert_array_equal

import otter_gym
from otter_gym.dynamics import ActuatorParams, TwinOtterParams
from otter_gym.envs import TwinOtterPitchEnv, TwinOtterPitchVectorEnv, fault_dicts, loss_reason
from otter_gym.envs.vector_env import FAULT_COLUMNS, LOSS_REASONS
from otter_gym.faults import KIND_CODE, FaultSpec
from otter_gym.references import ReferenceSpec
from otter_gym.scenarios import MIN_DURATION_S, EnvelopeSpec, LossOfControlLimits, Scenario
from otter_gym.units import DEG

ENV_ID = otter_gym.ENV_ID
N = 3
# sub-env 1 (full nose-up from a pitched-up start) loses control after about 0.5 s, the others
# are truncated at 0.6 s; both faults are active by then
LOSS_OPTS = {
    "duration_s": 0.6, "theta_trim_deg": 0.0, "reference": {"kind": "constant"},
    "initial_state": [77.5, 0.03, 29.0 * DEG, 1.0],
    "faults": [{"segment": 1, "kind": "loe", "onset_s": 0.1, "health": 0.8},
               {"segment": 0, "kind": "stuck", "onset_s": 0.2, "angle_deg": -20.0}],
}  # fmt: skip
LOSS_ACTIONS = np.array([[1.0, 1.0], [-1.0, -1.0], [0.0, 0.0]], dtype=np.float32)


def _walk(info: dict, path: str = ""):
    """(path, key, value) of every entry of a (nested) vector info dict."""
    for key, value in info.items():
        if isinstance(value, dict):
            yield from _walk(value, f"{path}{key}.")
        else:
            yield path, key, value


def _assert_numeric_info(info: dict, n: int) -> None:
    for path, key, value in _walk(info):
        where = path + key
        assert isinstance(value, np.ndarray), (where, type(value))
        assert value.shape[:1] == (n,), (where, value.shape)
        assert value.dtype.kind in "biuf", (where, value.dtype)  # final_obs too (SyncVectorEnv's is an object array)
        if key.startswith("_"):
            assert value.dtype == np.bool_ and value.shape == (n,), where
        else:
            parent = info
            for part in path.split(".")[:-1]:
                parent = parent[part]
            assert "_" + key in parent, f"{where} has no mask"


def _run(venv, steps: int, actions=LOSS_ACTIONS):
    """Reset, then step, yielding every info (and the step results)."""
    _obs, info = venv.reset(seed=0, options=LOSS_OPTS)
    yield None, info
    for _ in range(steps):
        out = venv.step(actions)
        yield out, out[4]


# -- 1. numeric info: array-converting wrappers --------------------------------------------------


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_every_vector_info_value_is_a_numeric_array(mode):
    venv = TwinOtterPitchVectorEnv(N, scenario="nominal", autoreset_mode=mode)
    final_loss, losses, scenario_at_step = {}, set(), False
    for k, (_out, info) in enumerate(_run(venv, 65)):
        _assert_numeric_info(info, N)
        assert info["loss_of_control"].dtype == np.int64 and info["n_faults_active"].dtype == np.int64
        assert info["faults"].shape == (N, 4, len(FAULT_COLUMNS))
        losses |= {LOSS_REASONS[c] for c in info["loss_of_control"]}
        if "final_info" in info:
            assert mode is AutoresetMode.SAME_STEP
            for i in np.flatnonzero(info["_final_info"]):
                final_loss[i] = LOSS_REASONS[info["final_info"]["loss_of_control"][i]]
                assert info["final_info"]["n_faults_active"][i] == 2  # the ended episode's, not the new one's
                assert info["scenario"]["n_faults"][i] == len(venv.episodes[i].faults)  # the new one's
        scenario_at_step |= k > 0 and "scenario" in info
    assert scenario_at_step
    if mode is AutoresetMode.SAME_STEP:
        assert final_loss == {0: None, 1: "pitch angle beyond the credible range", 2: None}
    else:
        assert losses == {None, "pitch angle beyond the credible range"}


def test_final_obs_is_numeric_and_holds_the_rows_sync_vector_env_holds():
    """Native SAME_STEP: ``final_obs`` is an (N, 13) float32 array, 0 where no episode ended, masked like
    SyncVectorEnv's object array of rows and holding the same rows (issue 27, item 14)."""
    kw = {"scenario": "nominal"}
    native = TwinOtterPitchVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    sync = gym.make_vec(ENV_ID, 2, vectorization_mode="sync", vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                        **kw)  # fmt: skip
    opts = {"duration_s": 0.05}
    native.reset(seed=0, options=opts)
    sync.reset(seed=0, options=dict(opts))
    for _ in range(5):
        i1, i2 = native.step(np.zeros((2, 2)))[4], sync.step(np.zeros((2, 2)))[4]
    assert i1["final_obs"].dtype == np.float32 and i1["final_obs"].shape == (2, 13)
    assert i2["final_obs"].dtype == object  # (Gymnasium's own convention, which NumpyToTorch cannot convert)
    assert_array_equal(i1["_final_obs"], i2["_final_obs"])
    for i in range(2):
        assert_array_equal(i1["final_obs"][i], i2["final_obs"][i])
    sync.close()


def test_every_vector_info_array_converts_to_torch():
    import torch  # the README's install has it: a missing one fails, it does not skip
    venv = TwinOtterPitchVectorEnv(N, scenario="nominal")
    for _out, info in _run(venv, 65):
        for path, key, value in _walk(info):
            t = torch.from_dlpack(value)  # strided views too
            assert tuple(t.shape) == value.shape, path + key


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_numpy_to_torch_wrapper_on_the_vector_env(mode):
    import array_api_compat  # noqa: F401  (gymnasium's NumpyToTorch needs it; the test extra installs it)
    import torch  # the README's install has it: a missing one fails, it does not skip
    from gymnasium.wrappers.vector import NumpyToTorch

    env = NumpyToTorch(TwinOtterPitchVectorEnv(N, scenario="compound", autoreset_mode=mode))
    obs, info = env.reset(seed=0)
    assert isinstance(obs, torch.Tensor) and obs.shape == (N, 13)
    assert isinstance(info["scenario"]["initial_error_deg"], torch.Tensor)
    # NumpyToTorch turns reset options into numpy arrays (and cannot convert strings): the
    # options that make episodes end go to the env itself
    env.unwrapped.reset(seed=0, options=LOSS_OPTS)
    # past every episode's end, in both modes (SAME_STEP: the final obs and info convert too)
    ended = autoresets = 0
    for _ in range(65):
        obs, reward, term, trunc, info = env.step(torch.as_tensor(LOSS_ACTIONS))
        assert isinstance(obs, torch.Tensor) and isinstance(reward, torch.Tensor)
        assert isinstance(info["loss_of_control"], torch.Tensor) and isinstance(info["faults"], torch.Tensor)
        ended += int(term.sum() + trunc.sum())
        if "scenario" in info:
            assert isinstance(info["scenario"]["n_faults"], torch.Tensor)
            autoresets += int(info["_scenario"].sum())
        if "final_obs" in info:
            assert isinstance(info["final_obs"], torch.Tensor) and info["final_obs"].shape == (N, 13)
            assert isinstance(info["final_info"]["loss_of_control"], torch.Tensor)
    assert ended == autoresets == N
    env.close()


def test_numpy_to_torch_on_make_vec_native_same_step_through_an_episode_s_end():
    """Issue 27, item 14: the step that ends an episode (here at the 1 s of the shortest scenario, in the
    issue at step 1 999) failed with DLPack's BufferError on the object arrays of the final info."""
    import array_api_compat  # noqa: F401  (gymnasium's NumpyToTorch needs it; the test extra installs it)
    import torch
    from gymnasium.wrappers.vector import NumpyToTorch

    kw = {"num_envs": 2, "vectorization_mode": "vector_entry_point", "autoreset_mode": AutoresetMode.SAME_STEP,
          "scenario": Scenario(name="short", duration_s=MIN_DURATION_S)}  # fmt: skip
    torch_env, plain = NumpyToTorch(gym.make_vec(ENV_ID, **kw)), gym.make_vec(ENV_ID, **kw)
    torch_env.reset(seed=3)
    plain.reset(seed=3)
    action = np.zeros((2, 2), dtype=np.float32)
    finals = 0
    for _ in range(round(MIN_DURATION_S / plain.unwrapped.dt) + 5):
        t_out, out = torch_env.step(torch.as_tensor(action)), plain.step(action)
        info_t, info = t_out[4], out[4]
        if "final_obs" in info:
            finals += 1
            assert info["final_obs"].dtype == np.float32 and info["_final_obs"].all()
            assert isinstance(info_t["final_obs"], torch.Tensor) and isinstance(info_t["_final_obs"], torch.Tensor)
            assert_array_equal(info_t["final_obs"].numpy(), info["final_obs"])
            for path, key, value in _walk(info["final_info"]):  # every entry numeric, converted, the same
                assert_array_equal(info_t["final_info"][key].numpy(), value, err_msg=path + key)
            assert bool(info["final_info"]["_time"].all()) and (info["final_info"]["time"] >= MIN_DURATION_S).all()
            assert (info["time"] == 0.0).all()  # the returned step is the new episodes' first
    assert finals == 1
    torch_env.close()
    plain.close()


def test_numeric_info_decodes_to_the_readable_forms():
    """loss_reason, fault_dicts and describe() give back the readable forms, from the native and the
    sync vector env's infos alike (issue 28, item 4: the single env's info is numeric too)."""
    native = TwinOtterPitchVectorEnv(N, scenario="compound")
    sync = gym.make_vec(ENV_ID, N, vectorization_mode="sync", scenario="compound")
    r1, r2 = native.reset(seed=4, options=LOSS_OPTS), sync.reset(seed=4, options=dict(LOSS_OPTS))
    for i in range(N):
        single = sync.envs[i].unwrapped
        described = single.describe()
        assert native.describe(i) == native.episodes[i].describe() == described == single.episode.describe()
        for sc in (r1[1]["scenario"], r2[1]["scenario"]):
            assert sc["initial_error_deg"][i] == described["initial_error_deg"]
            assert sc["theta_trim_deg"][i] == described["theta_trim_deg"]
            assert sc["n_faults"][i] == len(described["faults"])
            # all of the episode's faults, in onset order
            assert fault_dicts(sc["faults"][i]) == sorted(described["faults"], key=lambda f: f["onset_s"])
    kind_name = {code: name for name, code in KIND_CODE.items()}
    ends = 0
    for _ in range(62):
        i1, i2 = native.step(LOSS_ACTIONS)[4], sync.step(LOSS_ACTIONS)[4]
        assert_array_equal(i1["loss_of_control"], i2["loss_of_control"])
        assert_array_equal(i1["n_faults_active"], i2["n_faults_active"])
        for i in range(N):
            readable = native.active_faults(i)
            assert fault_dicts(i1["faults"][i]) == fault_dicts(i2["faults"][i]) == readable
            assert sync.envs[i].unwrapped.active_faults() == readable
            n_active = i1["n_faults_active"][i]
            assert len(readable) == n_active
            for row, d in zip(i1["faults"][i], readable):  # the columns, read apart from fault_dicts
                cols = dict(zip(FAULT_COLUMNS, row))
                got = (int(cols["segment"]), kind_name[int(cols["kind"])], cols["onset_s"])
                assert got == (d["segment"], d["kind"], d["onset_s"])
                if d["kind"] == "loe":
                    assert (cols["health"], cols["ramp_s"]) == (d["health"], d.get("ramp_s", 0.0))
                if d["kind"] == "stuck":
                    angle = None if np.isnan(cols["angle_deg"]) else cols["angle_deg"]
                    assert angle == d["angle_deg"]
            assert not i1["faults"][i, n_active:].any()  # unused rows are zero
        ends += int(i1["loss_of_control"].astype(bool).sum())
        reasons = {loss_reason(c) for c in i2["loss_of_control"]}
        assert reasons <= {None, "pitch angle beyond the credible range"}
    assert ends == 1
    with pytest.raises(ValueError, match="index"):
        native.describe(N)
    with pytest.raises(ValueError, match="loss-of-control code"):
        loss_reason(len(LOSS_REASONS))
    with pytest.raises(ValueError, match="one aircraft's fault rows"):
        fault_dicts(i1["faults"])  # (the batch: index it by sub-environment first)
    sync.close()


def test_fault_dicts_give_every_kind_s_dict_form():
    """fault_dicts of the packed rows is FaultSpec.to_dict for every kind of every level (the angles,
    in degrees in the rows, come back to the last bit)."""
    env = gym.make(ENV_ID, scenario="compound", level=2)
    seen = set()
    for seed in range(40):
        _, info = env.reset(seed=seed)
        described = env.unwrapped.describe()["faults"]
        assert fault_dicts(info["scenario"]["faults"]) == sorted(described, key=lambda f: f["onset_s"])
        seen.update(f["kind"] for f in described)
    assert len(seen) >= 8


SHORT = Scenario(name="short", duration_s=MIN_DURATION_S)
SHORT_STEPS = round(MIN_DURATION_S / 0.01)  # its episodes' length at the default dt
VECTOR_PATHS = ["vector_entry_point", "sync", "async"]


def _schema(info: dict) -> dict[str, tuple]:
    """Each (nested) key of a vector info and its value's dtype and shape."""
    return {path + key: (value.dtype, value.shape) for path, key, value in _walk(info)}


@pytest.mark.parametrize("vectorization_mode", VECTOR_PATHS)
def test_numpy_to_torch_and_episode_statistics_on_every_vector_path(vectorization_mode):
    """Issue 28, item 4: NumpyToTorch over RecordEpisodeStatistics on the native, sync and async vector
    envs, through an episode's end and the autoreset after it (the sync path raised DLPack's
    BufferError on the single env's strings, None and fault dicts)."""
    import array_api_compat  # noqa: F401  (gymnasium's NumpyToTorch needs it; the test extra installs it)
    import torch
    from gymnasium.wrappers.vector import NumpyToTorch, RecordEpisodeStatistics

    # (RecordEpisodeStatistics inside: it adds up numpy rewards, and NumpyToTorch converts its "episode")
    env = NumpyToTorch(RecordEpisodeStatistics(gym.make_vec(ENV_ID, 2, vectorization_mode=vectorization_mode,
                                                            scenario=SHORT)))  # fmt: skip
    try:
        obs, info = env.reset(seed=0)
        assert isinstance(obs, torch.Tensor)
        infos = [info]
        action = torch.zeros((2, 2))
        lengths, autoresets = [], 0
        for k in range(SHORT_STEPS + 2):  # past the end and the autoreset after it
            obs, reward, _, _, info = env.step(action)
            assert isinstance(obs, torch.Tensor) and isinstance(reward, torch.Tensor)
            infos.append(info)
            if "episode" in info:
                lengths += info["episode"]["l"][info["_episode"]].tolist()
            if k and "scenario" in info:
                autoresets += int(info["_scenario"].sum())
        for info in infos:
            for path, key, value in _walk(info):
                assert isinstance(value, torch.Tensor), (path + key, type(value))
        assert lengths == [SHORT_STEPS] * 2 and autoresets == 2
        assert bool((info["loss_of_control"] == 0).all())
        assert info["faults"].shape == (2, 4, len(FAULT_COLUMNS)) and info["n_faults_active"].dtype == torch.int64
        assert infos[0]["scenario"]["faults"].dtype == torch.float64
    finally:
        env.close()


@pytest.mark.parametrize("light_info", [False, True])
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_sync_and_native_vector_envs_give_the_same_info_keys_and_dtypes(mode, light_info):
    """One info schema: SyncVectorEnv's stack of single-env infos has the native vector env's keys,
    dtypes and shapes, at reset, every step and the autoreset (final_info too), and the same numbers."""
    kw = {"scenario": SHORT, "light_info": light_info}
    native = gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw)
    sync = gym.make_vec(ENV_ID, 2, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kw)
    opts = {"faults": [{"segment": 1, "kind": "loe", "onset_s": 0.1, "health": 0.8}]}  # (a fault row in use)
    pairs = [(native.reset(seed=1, options=opts)[1], sync.reset(seed=1, options=dict(opts))[1])]
    action = np.zeros((2, 2), dtype=np.float32)
    for _ in range(SHORT_STEPS + 2):  # past the end and the autoreset after it
        pairs.append((native.step(action)[4], sync.step(action)[4]))
    sync.close()
    assert sum("scenario" in a for a, _ in pairs) == 2  # the reset and the autoreset
    assert sum("final_info" in a for a, _ in pairs) == (1 if mode is AutoresetMode.SAME_STEP else 0)
    assert light_info or pairs[SHORT_STEPS - 1][0]["n_faults_active"].tolist() == [1, 1]  # (before the end)
    for k, (a, b) in enumerate(pairs):
        if "final_obs" in b:  # (SyncVectorEnv's is Gymnasium's object array of rows; its final_info is numeric)
            assert_array_equal(a["_final_obs"], b.pop("_final_obs"))
            assert all(np.array_equal(a["final_obs"][i], row) for i, row in enumerate(b.pop("final_obs")))
            a = {key: value for key, value in a.items() if key not in ("final_obs", "_final_obs")}
        assert _schema(a) == _schema(b), k
        _assert_numeric_info(b, 2)
        for path, key, value in _walk(a):
            got = b
            for part in (path + key).split("."):
                got = got[part]
            assert_array_equal(value, got, err_msg=f"step {k}: {path}{key}")


class _FixedActions:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return LOSS_ACTIONS[: len(obs)], None


def test_evaluate_reports_the_loss_reason_as_text():
    from otter_gym.evaluation import evaluate

    res = evaluate(_FixedActions(), "nominal", episodes=N, num_envs=N, options=LOSS_OPTS, progress=False)
    assert [r["loss_reason"] for r in res] == [None, "pitch angle beyond the credible range", None]
    assert [r["loss_of_control"] for r in res] == [0.0, 1.0, 0.0]


# -- 2. SyncVectorEnv semantics --------------------------------------------------------------------


def test_np_random_seed_like_sync_vector_env():
    native = gym.make_vec(ENV_ID, N, vectorization_mode="vector_entry_point", scenario="nominal")
    sync = gym.make_vec(ENV_ID, N, vectorization_mode="sync", scenario="nominal")
    fresh = native.unwrapped.np_random_seed
    assert isinstance(fresh, tuple) and len(fresh) == N and all(isinstance(s, int) for s in fresh)
    for env in (native, sync):
        env.reset(seed=11)
    assert native.np_random_seed == sync.np_random_seed == (11, 12, 13)
    for env in (native, sync):
        env.reset()  # no seed: the generators and their seeds are kept
    assert native.np_random_seed == sync.np_random_seed == (11, 12, 13)
    mask = np.array([False, True, False])
    for env in (native, sync):
        env.reset(seed=[None, 7, 99], options={"reset_mask": mask.copy()})  # unmasked seeds are ignored
    assert native.np_random_seed == sync.np_random_seed == (11, 7, 13)
    for env in (native, sync):
        env.reset(seed=[5, None, 6])
    assert native.np_random_seed == sync.np_random_seed == (5, 7, 6)
    assert all(isinstance(g, np.random.Generator) for g in native.unwrapped.np_random)
    sync.close()


def test_all_false_reset_mask_is_refused_like_sync_vector_env():
    native = TwinOtterPitchVectorEnv(N, scenario="nominal")
    sync = gym.make_vec(ENV_ID, N, vectorization_mode="sync", scenario="nominal")
    for env in (native, sync):
        env.reset(seed=0)
        env.step(np.zeros((N, 2)))
        with pytest.raises(ValueError, match="at least one True"):
            env.reset(options={"reset_mask": np.zeros(N, dtype=np.bool_)})
    sync.close()


# -- 3. spec JSON round trip with dataclass arguments ------------------------------------------------


SCENARIO = Scenario(
    name="custom", duration_s=5.0, initial_error_choices_deg=(-4.0, 3.0),
    fixed_reference=ReferenceSpec("sine", 0.01, ((1.0 * DEG, 0.5, 0.3),)),
    fixed_faults=(FaultSpec(0, "loe", 1.0, 0.6, ramp_s=0.5), FaultSpec(1, "stuck", 2.0, angle_rad=None)),
    envelope=EnvelopeSpec(settle_s=6.0), turbulence=("light",), sensor_noise=True,
)  # fmt: skip
ROUND_TRIP_KWARGS = {
    "params": {"params": dataclasses.replace(TwinOtterParams(), Cm4=-1.7, d=(0.55, 0.45))},
    "actuator": {"actuator": ActuatorParams(rate_limit_rad_s=30.0 * DEG, servo_time_constant_s=0.03)},
    "limits": {"limits": LossOfControlLimits(max_abs_pitch_deg=10.0), "scenario": "compound"},
    "scenario": {"scenario": SCENARIO},
    # (12 s: the entries' faults begin by 10 s, inside the mixture's episodes)
    "mixture": {"scenario": Scenario(name="mix", mixture=(("loe", 0.5), ("stuck", 0.5)), duration_s=12.0)},
}


def _trajectory(env):
    obs = [env.reset(seed=0)[0]]
    for _ in range(10):
        obs.append(env.step(np.zeros(2, dtype=np.float32))[0])
    return np.array(obs)


@pytest.mark.parametrize("kind", list(ROUND_TRIP_KWARGS))
def test_spec_json_round_trip(kind):
    env = gym.make(ENV_ID, **ROUND_TRIP_KWARGS[kind])
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert_array_equal(_trajectory(env), _trajectory(again))
    for attr in ("params", "actuator", "scenario"):
        assert getattr(again.unwrapped, attr) == getattr(env.unwrapped, attr), attr
    assert again.unwrapped.config.limits == env.unwrapped.config.limits
    assert again.spec.to_json() == env.spec.to_json()


def test_dict_arguments_build_the_same_vector_env():
    kw = {"params": TwinOtterParams(Cm4=-1.7), "actuator": ActuatorParams(servo_time_constant_s=0.03),
          "limits": LossOfControlLimits(max_abs_pitch_deg=30.0), "scenario": SCENARIO}  # fmt: skip
    a = gym.make_vec(ENV_ID, 2, vectorization_mode="vector_entry_point", **kw)
    b = TwinOtterPitchVectorEnv(2, **{k: dataclasses.asdict(v) for k, v in kw.items()})
    assert_array_equal(a.reset(seed=1)[0], b.reset(seed=1)[0])
    assert b.scenario == SCENARIO and b.params == kw["params"]


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"params": {"mass": 4000.0}}, r"unknown field.*mass.*TwinOtterParams"),
    ({"actuator": {"rate_limit": 1.0}}, r"unknown field.*rate_limit.*ActuatorParams"),
    ({"limits": {"max_pitch_deg": 30.0}}, r"unknown field.*max_pitch_deg.*LossOfControlLimits"),
    ({"scenario": {"name": "x", "envelope": {"width": 1.0}}}, r"scenario\.envelope.*unknown field.*width"),
    ({"scenario": {"name": "x", "fixed_faults": [{"segment": 0, "kind": "loe", "onset": 1.0}]}},
     r"fixed_faults\[0\].*unknown field.*onset"),
    ({"scenario": {"duration_s": 5.0}}, r"cannot build Scenario.*'name'"),
    ({"scenario": {"name": "x", "theta_trim_deg": 1.0}}, r"scenario\.theta_trim_deg must be a list"),
    ({"params": {"m": -1.0}}, r"TwinOtterParams\.m"),
    ({"limits": 3}, r"limits must be a LossOfControlLimits"),
    ({"params": "default"}, r"params must be a TwinOtterParams"),
])  # fmt: skip
def test_bad_dict_arguments_are_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TwinOtterPitchEnv(**kwargs)


# --- video ----------------------------------------------------------------------------------------


def test_record_video_of_a_20_s_episode_plays_in_20_s(tmp_path):
    """RecordVideo at the env's render_fps (1/dt): 2 000 frames of a 20 s episode make a 20 s video.
    (How long recording takes is measured by `otter-gym bench-speed`, not asserted here.)"""
    import moviepy  # noqa: F401  (RecordVideo writes with it; the test extra installs it)
    from gymnasium.wrappers import RecordVideo

    from otter_gym.policies import PPCFTC

    env = RecordVideo(gym.make(otter_gym.ENV_ID, scenario="stuck", render_mode="rgb_array"), str(tmp_path),
                      episode_trigger=lambda k: True, disable_logger=True)  # fmt: skip
    assert env.metadata["render_fps"] == 100 == round(1 / env.unwrapped.dt)
    policy = PPCFTC(env)
    obs, _ = env.reset(seed=3)
    steps = 0
    while True:
        obs, _, term, trunc, _ = env.step(policy.predict(obs)[0])
        steps += 1
        if term or trunc:
            break
    env.close()
    assert steps == 2000
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1
    from moviepy import VideoFileClip

    with VideoFileClip(str(videos[0])) as clip:
        assert clip.fps == 100
        assert abs(clip.duration - 20.0) < 0.05  # the simulated time, in real time


def test_vector_env_renders_sub_env_0_since_its_last_reset():
    env = TwinOtterPitchVectorEnv(3, scenario="stuck", render_mode="rgb_array", autoreset_mode=AutoresetMode.NEXT_STEP)
    single = TwinOtterPitchEnv(scenario="stuck", render_mode="rgb_array")
    env.reset(seed=7)
    single.reset(seed=7)  # sub-env 0 of a vector env reset with seed s is the single env reset with s
    for _ in range(40):
        env.step(np.zeros((3, 2)))
        single.step(np.zeros(2))
    assert_array_equal(env.render(), single.render())
    with pytest.raises(ValueError, match="render_mode"):
        TwinOtterPitchVectorEnv(2, render_mode="human")


def test_frames_drawn_step_by_step_equal_a_full_redraw():
    """The fast renderer continues the previous frame's strip; that must give the same pixels."""
    from otter_gym.envs.rendering import RasterRenderer

    env = TwinOtterPitchEnv(scenario="compound", render_mode="rgb_array")
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for k in range(600):
        _, _, term, trunc, _ = env.step(np.clip(rng.normal(-0.1, 0.3, 2), -1, 1))
        frame = env.render()
        if k % 150 == 149 or term or trunc:
            fresh = RasterRenderer(env.actuator).draw(np.asarray(env._history), env.episode)
            assert_array_equal(frame, fresh)
        if term or trunc:
            break
    assert frame.shape == (240, 560, 3) and frame.std() > 0


def test_cleanrl_ppo_continuous_action_env_stack_and_logging_loop():
    """CleanRL's ppo_continuous_action.py: its make_env wrapper stack in a SyncVectorEnv, and its
    logging of the episodic return (gymnasium 1.x form: infos["episode"] with the "_episode" mask)."""

    def make_env(gamma=0.99):
        def thunk():
            env = gym.make(otter_gym.ENV_ID, scenario="nominal")
            env = gym.wrappers.FlattenObservation(env)
            env = gym.wrappers.RecordEpisodeStatistics(env)
            env = gym.wrappers.ClipAction(env)
            env = gym.wrappers.NormalizeObservation(env)
            env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10), env.observation_space)
            env = gym.wrappers.NormalizeReward(env, gamma=gamma)
            return gym.wrappers.TransformReward(env, lambda reward: np.clip(reward, -10, 10))

        return thunk

    envs = gym.vector.SyncVectorEnv([make_env() for _ in range(2)])
    obs, _ = envs.reset(seed=1, options={"duration_s": 0.2})
    returns = []
    for _ in range(25):
        obs, reward, _, _, infos = envs.step(np.zeros((2, 2), dtype=np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        if "episode" in infos:
            for k in np.flatnonzero(infos["_episode"]):
                returns.append(float(infos["episode"]["r"][k]))
                assert infos["episode"]["l"][k] == 20
    assert len(returns) == 2 and all(math.isfinite(r) and r > 0 for r in returns)


def test_a_custom_mixture_of_custom_scenarios():
    """A mixture may hold Scenarios of its own, not only suite names; the spec round-trips."""
    calm = Scenario(name="calm", initial_error_deg=(-1.0, 1.0))
    jammed = Scenario(name="jammed", fault_count=(1, 1), fault_kinds=("stuck",))
    # (12 s: the entries' faults begin by 10 s, inside the mixture's episodes)
    mix = Scenario(name="my-mix", mixture=((calm, 1.0), (jammed, 3.0), ("loe", 1.0)), duration_s=12.0)
    env = gym.make(otter_gym.ENV_ID, scenario=mix)
    drawn = []
    for s in range(60):
        env.reset(seed=s)
        drawn.append(env.unwrapped.describe()["scenario"])  # (the info's scenario is numbers)
    assert set(drawn) == {"calm", "jammed", "loe"} and drawn.count("jammed") > drawn.count("calm")
    assert all(env.reset(seed=s)[1]["scenario"]["duration_s"] == 12.0 for s in range(3))
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.config.scenario == env.unwrapped.config.scenario
    with pytest.raises(KeyError, match="unknown suite"):
        Scenario(name="bad", mixture=(("no-such-suite", 1.0),))
    with pytest.raises(ValueError, match="weight"):
        Scenario(name="bad", mixture=((calm, 0.0),))


def test_fault_kind_weights_draw_as_repetition_would():
    """Weights (3, 1) draw the kind a list with the first kind three times would, draw for draw
    (the suites' episodes did not change when repetition gave way to weights); bad weights refused."""
    weighted = Scenario(name="w", fault_count=(1, 1), fault_kinds=("stuck", "float"), fault_kind_weights=(3, 1))
    repeated = ("stuck", "stuck", "stuck", "float")
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    drawn = [weighted._draw_fault_kind(rng_a, structural_allowed=True) for _ in range(400)]
    assert drawn == [repeated[int(rng_b.integers(4))] for _ in range(400)]
    assert 0.65 < drawn.count("stuck") / len(drawn) < 0.85
    only_loe = Scenario(name="l", fault_kinds=("loe", "stuck"), fault_kind_weights=(1, 5))
    assert {only_loe._draw_fault_kind(rng_a, structural_allowed=False) for _ in range(50)} == {"loe"}
    again = gym.make(EnvSpec.from_json(gym.make(otter_gym.ENV_ID, scenario=weighted).spec.to_json()))
    assert again.unwrapped.config.scenario == weighted
    with pytest.raises(ValueError, match="repeats a kind"):
        Scenario(name="bad", fault_kinds=("stuck", "stuck"))
    with pytest.raises(ValueError, match="one whole number per fault kind"):
        Scenario(name="bad", fault_kinds=("stuck", "float"), fault_kind_weights=(1,))
    with pytest.raises(ValueError, match="whole numbers >= 1"):
        Scenario(name="bad", fault_kinds=("stuck",), fault_kind_weights=(0.5,))
    with pytest.raises(ValueError, match="must be one of"):
        Scenario(name="bad", fault_kinds=("jam",))
