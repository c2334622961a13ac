"""Model folders and run folders (issue 27): `--resume` and `export_run` run no code from the folder,
every defect of a policy folder is one ValueError naming the file, and the learned policies refuse
observations that are not numbers and answer an empty batch with an empty one.

The crafted payloads are pickles whose ``__reduce__`` creates a marker file: loading one the way
the old code did (``VecNormalize.load``, SB3's ``BaseAlgorithm.load``) creates it.
"""

from __future__ import annotations

import base64
import json
import os
import pickle
import re
import shlex
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import baselines
import otter_gym
from baselines.learned.policy import POLICY_FILES, model_dir
from experiments.cli import main as cli
from experiments.train import TrainConfig, train

FAST = dict(timesteps=2048, n_envs=8, checkpoint_every=1024, eval_every=0, progress_bar=False, tensorboard=False)
FAST_EVAL = ["--suite", "nominal", "--episodes", "1", "--num-envs", "1"]


class _Payload:
    """Unpickled, it creates ``marker`` (what a real attack would replace by anything else)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A finished 2048-step ppo run (checkpoints at 1024 and 2048 steps); tests work on copies."""
    return train(TrainConfig(algo="ppo", seed=0, out=str(tmp_path_factory.mktemp("trained") / "run"), **FAST))


def _copy_run(run: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(run, out)
    return out


def _rewrite_zip(path: Path, member: str, marker: Path) -> None:
    """Plant the payload in SB3's ``model.zip``: in every cloudpickled entry of ``data``, or as ``member``."""
    with zipfile.ZipFile(path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    blob = pickle.dumps(_Payload(marker))
    if member == "data":
        data = json.loads(members["data"])
        planted = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
        assert {"policy_class", "observation_space", "lr_schedule"} <= set(planted)
        for key in planted:
            data[key][":serialized:"] = base64.b64encode(blob).decode()
        members["data"] = json.dumps(data).encode()
    else:
        members[member] = blob
    with zipfile.ZipFile(path, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)


# --- item 1: resume and export run no code ------------------------------------------------------


def _attempt(action) -> Exception | None:
    """What ``action()`` raises, or None: the marker is checked before what was raised (the old code ran
    the payload, then died of an AttributeError)."""
    try:
        action()
    except Exception as exc:
        return exc
    return None


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")  # (torch, on the planted pickle it refuses)
@pytest.mark.parametrize("member", ["data", "policy.pth"])
def test_resume_runs_no_code_from_a_crafted_checkpoint(run, tmp_path, member):
    out = _copy_run(run, tmp_path)
    (out / "policy.pt").unlink()  # (a finished folder refuses a new run, not a resume)
    marker = tmp_path / "pwned"
    _rewrite_zip(out / "checkpoints" / "model_2048_steps.zip", member, marker)
    error = _attempt(lambda: train(TrainConfig(algo="ppo", seed=0, out=str(out), resume=True, **FAST)))
    assert not marker.exists(), "resuming ran the code planted in the checkpoint"
    if member == "data":  # the cloudpickled entries are never decoded: the model is rebuilt from its hyperparameters
        assert error is None, error
        cfg = json.loads((out / "config.json").read_text())
        assert cfg["resumed_from_steps"] == 2048 and cfg["timesteps"] == 2048  # (0 steps left: loaded and saved)
        # the statistics went through JSON unchanged (no step was taken after the restore)
        saved = json.loads((out / "checkpoints" / "model_vecnormalize_2048_steps.json").read_text())
        assert json.loads((out / "vecnormalize.json").read_text()) == saved
    else:  # torch reads tensors only: a pickle of anything else is refused
        assert isinstance(error, ValueError), error
        assert "model_2048_steps.zip (member 'policy.pth') cannot be read as tensors" in str(error)


def test_resume_refuses_pickled_statistics_and_says_how_to_convert(run, tmp_path):
    out = _copy_run(run, tmp_path)
    (out / "policy.pt").unlink()
    marker = tmp_path / "pwned"
    ckpts = out / "checkpoints"
    (ckpts / "model_vecnormalize_2048_steps.json").unlink(missing_ok=True)  # a run from before issue 27: pickled
    (ckpts / "model_vecnormalize_2048_steps.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    error = _attempt(lambda: train(TrainConfig(algo="ppo", seed=0, out=str(out), resume=True, **FAST)))
    assert not marker.exists(), "resuming unpickled the statistics"
    assert isinstance(error, ValueError), error
    assert re.search(r"model_vecnormalize_2048_steps\.pkl holds the VecNormalize statistics as a pickle.*"
                     r"unpickle_vecnormalize\('.*model_vecnormalize_2048_steps\.pkl'\)", str(error)), error


def test_a_trusted_old_checkpoint_is_converted_and_resumes(run, tmp_path):
    """The conversion the refusal names turns SB3's own pickle back into the same JSON; the run resumes."""
    from baselines.learned import unpickle_vecnormalize
    from experiments.train import _vecnormalize, load_hyperparameters, make_training_env

    out = _copy_run(run, tmp_path)
    (out / "policy.pt").unlink()
    stats = out / "checkpoints" / "model_vecnormalize_2048_steps.json"
    cfg = TrainConfig(algo="ppo", seed=0, out=str(out), resume=True, **{**FAST, "timesteps": 4096})
    vn = _vecnormalize(make_training_env(load_hyperparameters(cfg), 0, "ppo"))
    from baselines.learned import read_vecnormalize, restore_vecnormalize

    restore_vecnormalize(vn, read_vecnormalize(stats), stats)
    vn.save(str(stats.with_suffix(".pkl")))  # what the old code wrote
    before = json.loads(stats.read_text())
    stats.unlink()
    assert unpickle_vecnormalize(stats.with_suffix(".pkl")) == stats
    assert json.loads(stats.read_text()) == before
    train(cfg)
    assert json.loads((out / "config.json").read_text())["resumed_from_steps"] == 2048


@pytest.mark.parametrize("algo", ["ppo", "recurrent-ppo", "sac"])
def test_load_sb3_state_restores_what_sb3_load_does(tmp_path, algo):
    """A model rebuilt from the hyperparameters with the checkpoint's tensors and counters is the model
    SB3's own (unsafe) ``load`` gives: every state dict (networks and optimisers, with their Adam
    moments), the torch variables (SAC's entropy coefficient) and the step counters."""
    import torch
    from stable_baselines3.common.save_util import recursive_getattr

    from baselines.learned import load_sb3_state, model_class
    from experiments.train import build_model, load_hyperparameters, make_training_env

    cfg = TrainConfig(algo=algo, n_envs=2)
    hp = load_hyperparameters(cfg) | {"buffer_size": 100, "n_steps": 8, "batch_size": 16}
    saved = build_model(TrainConfig(algo=algo, seed=1), hp, make_training_env(hp, 1, algo))
    for name in saved._get_torch_save_params()[0]:  # one optimiser step each: the moments are not zero
        opt = recursive_getattr(saved, name)
        if isinstance(opt, torch.optim.Optimizer):
            params = [p for g in opt.param_groups for p in g["params"]]
            opt.zero_grad()
            sum((p * p).sum() for p in params).backward()
            opt.step()
    if algo == "sac":
        saved.log_ent_coef.data.fill_(-0.7)
    saved.num_timesteps, saved._n_updates, saved._episode_num = 4096, 7, 3
    path = tmp_path / "model.zip"
    saved.save(path)
    env = make_training_env(hp, 0, algo)
    mine = build_model(cfg, hp, env)
    load_sb3_state(mine, path)
    reference = model_class(algo).load(path, env=env, device="cpu")  # (our own file: safe to unpickle here)
    assert (mine.num_timesteps, mine._n_updates, mine._episode_num) == (4096, 7, 3)
    for name in mine._get_torch_save_params()[0]:
        a, b = recursive_getattr(mine, name).state_dict(), recursive_getattr(reference, name).state_dict()
        if isinstance(recursive_getattr(mine, name), torch.optim.Optimizer):
            assert a["param_groups"] == b["param_groups"]
            a, b = ({f"{i}.{k}": v for i, s in x["state"].items() for k, v in s.items()} for x in (a, b))
            assert a, "the optimiser's moments were restored"
        assert a.keys() == b.keys()
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    if algo == "sac":
        assert float(mine.log_ent_coef.detach()) == float(reference.log_ent_coef.detach()) == pytest.approx(-0.7)


def test_load_sb3_state_refuses_a_checkpoint_of_another_algorithm(run, tmp_path):
    from baselines.learned import load_sb3_state
    from experiments.train import build_model, load_hyperparameters, make_training_env

    cfg = TrainConfig(algo="recurrent-ppo", n_envs=2)
    hp = load_hyperparameters(cfg)
    model = build_model(cfg, hp, make_training_env(hp, 0, "recurrent-ppo"))
    with pytest.raises(ValueError, match=r"model_2048_steps\.zip \(member 'policy\.pth'\) holds the weights of "
                                         r"another network than the RecurrentPPO policy.*lstm"):
        load_sb3_state(model, run / "checkpoints" / "model_2048_steps.zip")


def test_export_runs_no_code_from_the_run_folder(run, tmp_path):
    from baselines.learned import LearnedPolicy, export_run

    out = _copy_run(run, tmp_path)
    env = gym.make(otter_gym.ENV_ID)
    obs = np.stack([env.reset(seed=k)[0] for k in range(4)])
    expected = LearnedPolicy(env, folder=out).predict(obs)[0]
    marker = tmp_path / "pwned"
    for name in ("policy.pt", "policy.json", "normalization.json"):  # a run that stopped before writing them
        (out / name).unlink()
    _rewrite_zip(out / "model.zip", "data", marker)
    error = _attempt(lambda: export_run(out))
    assert not marker.exists(), "export_run ran the code planted in model.zip"
    assert error is None, error
    np.testing.assert_array_equal(LearnedPolicy(env, folder=out).predict(obs)[0], expected)
    # a run from before issue 27 keeps its statistics pickled: refused, never unpickled
    (out / "vecnormalize.json").unlink(missing_ok=True)
    (out / "vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    error = _attempt(lambda: export_run(out))
    assert not marker.exists(), "export_run unpickled the statistics"
    assert isinstance(error, ValueError), error
    assert re.search(r"vecnormalize\.pkl holds the VecNormalize statistics as a pickle.*unpickle_vecnormalize",
                     str(error)), error


# --- items 6, 7, 8: every defect of a policy folder is one ValueError naming the file -------------


def _shipped_copy(tmp_path: Path, algo: str = "ppo") -> Path:
    folder = tmp_path / f"{algo}-folder"
    folder.mkdir()
    for name in POLICY_FILES:
        shutil.copy(model_dir(algo, 0) / name, folder / name)
    return folder


def _edit_json(path: Path, **changes) -> None:
    data = json.loads(path.read_text())
    for key, value in changes.items():
        *parents, leaf = key.split(".")
        node = data
        for p in parents:
            node = node[p]
        node[leaf] = value
    path.write_text(json.dumps(data))  # (json writes NaN and Infinity as JavaScript does; json.loads reads them)


def _nan_weights(folder: Path) -> None:
    import torch

    state = torch.load(folder / "policy.pt", weights_only=True)
    next(v for k, v in state.items() if k.endswith("weight"))[0, 0] = float("nan")
    torch.save(state, folder / "policy.pt")


DEFECTS = {
    # policy.pt (item 6, 8)
    "empty policy.pt": (lambda f: (f / "policy.pt").write_bytes(b""),
                        r"policy\.pt cannot be read as tensors.*expected the weights of the ppo network"),
    "truncated policy.pt": (lambda f: (f / "policy.pt").write_bytes((f / "policy.pt").read_bytes()[:5000]),
                            r"policy\.pt cannot be read as tensors .*truncated"),
    "garbage policy.pt": (lambda f: (f / "policy.pt").write_text("not a torch file\n" * 50),
                          r"policy\.pt cannot be read as tensors"),
    "policy.pt of another algorithm": (lambda f: shutil.copy(model_dir("recurrent-ppo", 0) / "policy.pt", f),
                                       r"policy\.pt holds the weights of another network than the ppo network .*"
                                       r"net_arch \[128, 128\].*lstm"),
    "NaN weights": (_nan_weights, r"policy\.pt: the tensors \[.*weight.*\] hold NaN or inf; expected finite weights"),
    # policy.json (item 6)
    "edited net_arch": (lambda f: _edit_json(f / "policy.json", net_arch=[64, 64]),
                        r"config\.json says hyperparameters\.policy_kwargs\.net_arch = \[128, 128\], but .*"
                        r"policy\.json holds \[64, 64\]"),
    "edited net_arch, config too": (lambda f: [_edit_json(f / name, **{key: [64, 64]}) for name, key in
                                               (("policy.json", "net_arch"),
                                                ("config.json", "hyperparameters.policy_kwargs.net_arch"))],
                                    r"policy\.pt holds the weights of another network than the ppo network .*"
                                    r"net_arch \[64, 64\].*of other sizes"),
    "recurrent-ppo's policy.json": (lambda f: shutil.copy(model_dir("recurrent-ppo", 0) / "policy.json", f),
                                    r"policy\.json describes a 'recurrent-ppo' policy, not 'ppo'|"
                                    r"config\.json says config\.algo = 'ppo', but .*policy\.json holds "
                                    r"'recurrent-ppo'"),
    "net_arch of strings": (lambda f: _edit_json(f / "policy.json", net_arch=["128"]),
                            r"policy\.json: net_arch must be a list of layer widths"),
    # config.json (item 7)
    "empty config.json": (lambda f: (f / "config.json").write_text(""), r"config\.json is empty; expected the record"),
    "truncated config.json": (lambda f: (f / "config.json").write_text((f / "config.json").read_text()[:300]),
                              r"config\.json is not valid JSON .*truncated or edited"),
    "config.json of another algorithm": (lambda f: _edit_json(f / "config.json", **{"hyperparameters.algo": "sac"}),
                                         r"config\.json says hyperparameters\.algo = 'sac', but .*policy\.json "
                                         r"holds 'ppo'"),
    # normalization.json (item 8)
    "clip_obs NaN": (lambda f: _edit_json(f / "normalization.json", clip_obs=float("nan")),
                     r"normalization\.json: clip_obs must be finite"),
    "mean with NaN": (lambda f: _edit_json(f / "normalization.json", mean=[float("nan")] * 13),
                      r"normalization\.json: mean .* must be finite"),
    "var with inf": (lambda f: _edit_json(f / "normalization.json", var=[float("inf")] * 13),
                     r"normalization\.json: var .* must be finite"),
}


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_a_defective_policy_folder_is_one_value_error_naming_the_file(tmp_path, defect):
    damage, message = DEFECTS[defect]
    folder = _shipped_copy(tmp_path)
    damage(folder)
    with pytest.raises(ValueError, match=message) as caught:
        baselines.make("ppo", gym.make(otter_gym.ENV_ID), folder=folder)
    assert caught.type is ValueError  # (not a JSONDecodeError or another subclass escaping unwrapped)
    assert str(folder) in str(caught.value)


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_evaluate_says_error_for_a_defective_folder(capsys, tmp_path, defect):
    damage, _ = DEFECTS[defect]
    folder = _shipped_copy(tmp_path)
    damage(folder)
    code = cli(["evaluate", "--policy", str(folder), *FAST_EVAL, "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "error:" in err
    line = err.split("error: ", 1)[1].split("\n  (raised at")[0]
    assert str(folder) in line
    assert not (tmp_path / "ev").exists()  # refused before any work


def test_every_shipped_model_passes_the_checks():
    env = gym.make(otter_gym.ENV_ID)
    for algo in ("ppo", "ppo-residual", "recurrent-ppo", "rl-ftc"):
        for seed in baselines.learned.shipped_seeds(algo):
            baselines.make(algo, env, seed=seed)


# --- item 13: observations that are not numbers, and empty batches ------------------------------


@pytest.fixture(scope="module")
def sac_folder(tmp_path_factory) -> Path:
    """An untrained SAC policy folder (no sac model ships): enough to check its predict."""
    from stable_baselines3 import SAC

    from baselines.learned import save_policy
    from experiments.train import _vecnormalize, load_hyperparameters, make_training_env

    hp = load_hyperparameters(TrainConfig(algo="sac", n_envs=2))
    env = make_training_env(hp, 0, "sac")
    folder = tmp_path_factory.mktemp("sac")
    model = SAC("MlpPolicy", env, buffer_size=100, policy_kwargs=hp["policy_kwargs"], device="cpu")
    save_policy(folder, model, _vecnormalize(env), "sac", None, hp["history_steps"])
    (folder / "config.json").write_text(json.dumps({"hyperparameters": hp}))
    return folder


@pytest.mark.parametrize("algo", ["ppo", "ppo-residual", "recurrent-ppo", "rl-ftc", "sac"])
def test_learned_policies_refuse_non_numeric_observations_and_answer_an_empty_batch(algo, request):
    env = gym.make(otter_gym.ENV_ID)
    policy = baselines.make(algo, env, **({"folder": request.getfixturevalue("sac_folder")} if algo == "sac" else {}))
    obs, _ = env.reset(seed=0)
    for bad in (obs.astype(str), np.stack([obs, obs]).astype(str), obs.astype(object), [str(v) for v in obs]):
        with pytest.raises(ValueError, match="observation must be numeric"):
            policy.predict(bad)
    action, _ = policy.predict(np.zeros((0, obs.size), dtype=np.float32))
    assert action.shape == (0, 2) and action.dtype == np.float32
    action, _ = policy.predict(obs)  # and it still acts afterwards
    assert action.shape == (2,) and np.isfinite(action).all()


# -- models trained at a level ----------------------------------------------------------------------


@pytest.fixture
def level2_models(tmp_path, monkeypatch):
    """A models folder with rl-ftc seed 0 at level 0 and, as its level-2 model, a copy of shipped seed 1."""
    import baselines.learned.policy as LP

    shutil.copytree(LP.MODELS_DIR / "rl-ftc" / "seed0", tmp_path / "models" / "rl-ftc" / "seed0")
    shutil.copytree(LP.MODELS_DIR / "rl-ftc" / "seed1", tmp_path / "models" / "rl-ftc" / "level2" / "seed0")
    monkeypatch.setattr(LP, "MODELS_DIR", tmp_path / "models")
    monkeypatch.setattr(LP, "_FALLBACK_WARNED", set())
    return tmp_path / "models"


def test_a_policy_flies_the_model_of_its_envs_level_and_else_level_0_with_a_warning(level2_models):
    import warnings

    import baselines.learned.policy as LP
    from otter_gym.envs import TwinOtterPitchVectorEnv

    assert LP.shipped_levels("rl-ftc") == [0, 2] and LP.shipped_seeds("rl-ftc", level=2) == [0]
    env2 = TwinOtterPitchVectorEnv(8, scenario="compound", level=2)
    obs, _ = env2.reset(seed=5)
    at2 = baselines.make("rl-ftc", env2)
    assert at2.trained_level == 2 and at2.folder == level2_models / "rl-ftc" / "level2" / "seed0"
    same = baselines.make("rl-ftc", env2, folder=LP.MODELS_DIR / "rl-ftc" / "level2" / "seed0")
    level0 = baselines.make("rl-ftc", env2, level=0)
    assert np.array_equal(at2.predict(obs)[0], same.predict(obs)[0])
    assert not np.array_equal(at2.predict(obs)[0], level0.predict(obs)[0])  # another network
    env1 = TwinOtterPitchVectorEnv(8, scenario="compound", level=1)
    with pytest.warns(UserWarning, match="no rl-ftc model trained at level 1 ships: flying the level-0 one") as rec:
        assert baselines.make("rl-ftc", env1).trained_level == 0
    assert [w.filename for w in rec if "no rl-ftc model" in str(w.message)] == [__file__]  # the caller's line
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per process
        assert baselines.make("rl-ftc", env1).trained_level == 0
    with pytest.raises(ValueError, match=r"level must be one of the levels with a shipped rl-ftc model, \[0, 2\]"):
        baselines.make("rl-ftc", env1, level=1)
    with pytest.raises(FileNotFoundError, match=r"seed 3 at level 2 .*--seed 3 --level 2"):
        baselines.make("rl-ftc", env2, seed=3)
    with pytest.raises(ValueError, match="pass level= or folder=/model=, not both"):
        baselines.make("rl-ftc", env2, level=2, folder=level2_models / "rl-ftc" / "level2" / "seed0")


def test_the_level_of_every_kind_of_env():
    from baselines.learned import env_level

    single = gym.make("otter_gym/TwinOtterPitch-v0", level=2)
    sync = gym.make_vec("otter_gym/TwinOtterPitch-v0", num_envs=2, vectorization_mode="sync", level=1)
    native = gym.make_vec("otter_gym/TwinOtterPitch-v0", num_envs=2, vectorization_mode="vector_entry_point", level=2)
    assert [env_level(e) for e in (single, sync, native, gym.make("otter_gym/TwinOtterPitch-v0"))] == [2, 1, 2, 0]
    assert env_level(gym.make("CartPole-v1")) == 0


def test_the_benchmark_runs_each_levels_own_seeds_and_says_which_models(level2_models):
    from experiments import benchmark as B

    assert B.policy_variants("rl-ftc", 2) == ["rl-ftc@0"] and B.policy_variants("rl-ftc", 1) == ["rl-ftc@0"]
    cfg = B.BenchmarkConfig(levels=(0, 1, 2), suites=("loe",), episodes=10, block=10)
    jobs = B.plan_jobs(cfg, ["rl-ftc"])
    assert [(j.policy, j.level) for j in jobs] == [("rl-ftc@0", 0), ("rl-ftc@0", 1), ("rl-ftc@0", 2)]
    # level 1 flies the level-0 model: the same files, the same model version; level 2 its own
    assert B.model_version("rl-ftc@0", 1) == B.model_version("rl-ftc@0", 0) != B.model_version("rl-ftc@0", 2)
    assert B.trained_levels("rl-ftc", (0, 1, 2)) == "trained at level 0 for L0 L1, trained at level 2 for L2"
