"""Learned policies (SB3 PPO and SAC, sb3-contrib RecurrentPPO) behind the common ``predict`` interface.

:class:`LearnedPolicy` runs a trained PPO actor on the env's observation, normalised with
the statistics saved beside it; :class:`RecurrentLearnedPolicy` runs a RecurrentPPO (LSTM)
actor, keeping the LSTM state per batch entry (reset at each episode start) and returning it
from ``predict`` as SB3 does.  :class:`ResidualLearnedPolicy` (``ppo-residual``) and its
full-authority subclass :class:`RLFTCPolicy` (``rl-ftc``) run the reference controller
``PPCFTC`` and add the PPO residual exactly as
:class:`otter_gym.wrappers.ResidualPolicyVectorWrapper` did in training.  Any of them trained
with ``history_steps`` rebuilds its command–response history itself.

**Loading runs no code from the files.**  A policy folder holds (:func:`save_policy`):

* ``policy.pt`` — the torch state dict of SB3's ``ActorCriticPolicy`` (SAC: its ``SACPolicy``,
  actor and critics), read with ``torch.load(weights_only=True)`` (tensors only);
* ``policy.json`` — what rebuilds the network: spaces, ``net_arch``, activation (a name from
  a fixed list), ``log_std_init``, the algorithm and its residual scale, and for a recurrent
  policy its LSTM (``lstm_hidden_size``, ``n_lstm_layers``, ``shared_lstm``, ``enable_critic_lstm``),
  for SAC its critics (``n_critics``, ``share_features_extractor``);
* ``normalization.json`` — the observation statistics of ``VecNormalize``;
* ``config.json`` — the run (command, hyperparameters, seeds, versions).

SB3's own ``model.zip`` and ``vecnormalize.pkl`` (pickles) stay in a run folder for
``otter-gym train --resume`` only, which reads them from the run's own folder.  Shipped models
live in ``baselines/models/<algo>/seed<k>/``.  A folder missing any of the files above is
refused with the name of what is missing; nothing falls back to a default.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from otter_gym.observation import N_OBS
from otter_gym.policies.base import Policy
from otter_gym.wrappers import HISTORY_CHANNELS, RESIDUAL_OBSERVATION_NAMES, HistoryBuffer, augment_observation

__all__ = ["LEARNED_ALGOS", "MODELS_DIR", "POLICY_FILES", "LearnedPolicy", "RLFTCPolicy", "RecurrentLearnedPolicy",
           "ResidualLearnedPolicy", "SACLearnedPolicy", "export_run", "load_learned", "model_class", "model_dir",
           "save_policy", "shipped_seeds"]  # fmt: skip

LEARNED_ALGOS = ("ppo", "ppo-residual", "recurrent-ppo", "rl-ftc", "sac")
"""The learned policies ``load_learned`` builds (and ``otter-gym train --algo`` trains)."""

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
POLICY_FILES = ("policy.pt", "policy.json", "normalization.json", "config.json")
"""What a loadable policy folder must hold (see the module docstring)."""
POLICY_FORMAT = 1
_ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "SiLU")


def model_dir(algo: str, seed: int = 0, root: str | Path | None = None) -> Path:
    """Folder of a shipped (or trained) model: ``<root>/<algo>/seed<seed>``."""
    return Path(root or MODELS_DIR) / algo / f"seed{seed}"


def shipped_seeds(algo: str, root: str | Path | None = None) -> list[int]:
    """Training seeds with a model in ``<root>/<algo>/`` (the shipped ones by default)."""
    base = Path(root or MODELS_DIR) / algo
    return sorted(int(p.parent.name[4:]) for p in base.glob("seed*/policy.pt") if p.parent.name[4:].isdigit())


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(data).__name__}")
    return data


def check_policy_folder(folder: Path) -> None:
    """``FileNotFoundError`` naming every file of :data:`POLICY_FILES` that ``folder`` lacks."""
    missing = [name for name in POLICY_FILES if not (folder / name).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{folder} is not a complete policy folder: missing {missing} (a run of `otter-gym train` writes "
            f"{list(POLICY_FILES)}; `baselines.learned.export_run` converts an older run)"
        )


class _Normalizer:
    """The observation part of SB3's VecNormalize, applied to raw observations."""

    def __init__(self, mean, var, clip_obs: float = 10.0, epsilon: float = 1e-8):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.std = np.sqrt(self.var + epsilon)
        self.clip, self.epsilon = float(clip_obs), float(epsilon)

    @classmethod
    def from_vecnormalize(cls, vn) -> _Normalizer | None:
        if vn is None or not vn.norm_obs:
            return None
        return cls(vn.obs_rms.mean, vn.obs_rms.var, vn.clip_obs, vn.epsilon)

    @staticmethod
    def to_dict(vn) -> dict:
        if vn is None or not vn.norm_obs:
            return {"norm_obs": False}
        return {"norm_obs": True, "mean": np.asarray(vn.obs_rms.mean).tolist(),
                "var": np.asarray(vn.obs_rms.var).tolist(), "clip_obs": float(vn.clip_obs),
                "epsilon": float(vn.epsilon)}  # fmt: skip

    @classmethod
    def from_json(cls, path: Path, size: int) -> _Normalizer | None:
        d = _read_json(path)
        if not d.get("norm_obs", False):
            return None
        try:
            norm = cls(d["mean"], d["var"], d["clip_obs"], d["epsilon"])
        except KeyError as exc:
            raise ValueError(f"{path} lacks {exc}; expected norm_obs, mean, var, clip_obs, epsilon") from None
        if norm.mean.shape != (size,) or norm.std.shape != (size,) or not np.isfinite(norm.std).all():
            raise ValueError(f"{path}: mean and var must be {size} finite numbers")
        return norm

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)


def _sb3_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("stable_baselines3") is not None


def _require_sb3() -> None:
    if not _sb3_installed():
        raise ImportError(
            "learned policies need Stable-Baselines3 and PyTorch: install a CPU-only torch first "
            "(pip install torch==2.13.0 here), then pip install -e '.[rl]'"
        )


def save_policy(folder: str | Path, model, vecnormalize, algo: str, residual_scale: float | None = None,
                history_steps: int = 0) -> Path:
    """Write the pickle-free policy files (``policy.pt``, ``policy.json``, ``normalization.json``);
    ``history_steps`` > 0: the policy was trained on :class:`otter_gym.wrappers.CommandHistoryVector`
    observations and rebuilds them when loaded."""
    import torch

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pol = model.policy
    act = type(pol.activation_fn).__name__ if isinstance(pol.activation_fn, torch.nn.Module) else \
        pol.activation_fn.__name__  # fmt: skip
    obs, act_space = pol.observation_space, pol.action_space
    off_policy = hasattr(pol, "critic_target")  # SB3's SACPolicy: actor, critics and their targets
    if off_policy and pol.actor_kwargs.get("use_sde"):
        raise ValueError("saving a SAC policy trained with use_sde is not supported (its noise layers are not "
                         "rebuilt); train without it")  # fmt: skip
    log_std_init = pol.actor_kwargs["log_std_init"] if off_policy else pol.log_std_init
    spec = {"format": POLICY_FORMAT, "algo": algo, "residual_scale": residual_scale,
            "observation_low": obs.low.tolist(), "observation_high": obs.high.tolist(),
            "action_low": act_space.low.tolist(), "action_high": act_space.high.tolist(),
            "net_arch": pol.net_arch, "activation": act, "log_std_init": float(log_std_init),
            "history_steps": int(history_steps)}  # fmt: skip
    if off_policy:
        spec["off_policy"] = {"n_critics": int(pol.critic_kwargs["n_critics"]),
                              "share_features_extractor": bool(pol.share_features_extractor)}  # fmt: skip
    if hasattr(pol, "lstm_actor"):  # sb3-contrib's RecurrentActorCriticPolicy
        spec["recurrent"] = {"lstm_hidden_size": int(pol.lstm_output_dim),
                             "n_lstm_layers": int(pol.lstm_actor.num_layers), "shared_lstm": bool(pol.shared_lstm),
                             "enable_critic_lstm": bool(pol.enable_critic_lstm)}  # fmt: skip
    # Written under hidden names first, then renamed: a run killed while saving (its best model is
    # saved during training) leaves the previous policy whole, never new weights beside old statistics.
    # (experiments.common.atomic_path does this for one file; baselines may not import experiments)
    tmp = {name: folder / f".{name}.{os.getpid()}.tmp" for name in ("policy.pt", "policy.json", "normalization.json")}
    try:
        torch.save(pol.state_dict(), tmp["policy.pt"])
        tmp["policy.json"].write_text(json.dumps(spec, indent=2) + "\n")
        tmp["normalization.json"].write_text(json.dumps(_Normalizer.to_dict(vecnormalize)) + "\n")
        for name, path in tmp.items():
            os.replace(path, folder / name)
    finally:  # a write that failed (a full disk) leaves no hidden files behind
        for path in tmp.values():
            path.unlink(missing_ok=True)
    return folder


def _load_actor(folder: Path):
    """SB3's ``ActorCriticPolicy`` rebuilt from ``policy.json`` with the tensors of ``policy.pt``."""
    _require_sb3()
    import torch
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    spec = _read_json(folder / "policy.json")
    if spec.get("format") != POLICY_FORMAT or spec.get("activation") not in _ACTIVATIONS:
        raise ValueError(f"{folder / 'policy.json'}: unsupported format {spec.get('format')!r} or activation "
                         f"{spec.get('activation')!r} (known: format {POLICY_FORMAT}, "
                         f"activations {_ACTIVATIONS})")  # fmt: skip

    def box(low, high):
        return spaces.Box(np.array(spec[low], np.float32), np.array(spec[high], np.float32))

    obs_space, act_space = box("observation_low", "observation_high"), box("action_low", "action_high")
    kwargs = {"net_arch": spec["net_arch"], "activation_fn": getattr(torch.nn, spec["activation"]),
              "log_std_init": spec["log_std_init"], "ortho_init": False}  # fmt: skip
    lstm = spec.get("recurrent")
    off_policy = spec.get("off_policy")
    if off_policy is not None:
        from stable_baselines3.sac.policies import SACPolicy

        keys = ("n_critics", "share_features_extractor")
        if not isinstance(off_policy, dict) or sorted(off_policy) != sorted(keys):
            raise ValueError(f"{folder / 'policy.json'}: 'off_policy' must give exactly {keys}, got {off_policy!r}")
        del kwargs["ortho_init"]  # (an on-policy option)
        policy = SACPolicy(obs_space, act_space, lambda _: 0.0, **kwargs, **off_policy)
    elif lstm is not None:
        try:
            from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
        except ImportError:
            raise ImportError(f"{folder} holds a recurrent policy, which needs sb3-contrib: "
                              "pip install -e '.[rl]'") from None  # fmt: skip
        keys = ("lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm")
        if not isinstance(lstm, dict) or sorted(lstm) != sorted(keys):
            raise ValueError(f"{folder / 'policy.json'}: 'recurrent' must give exactly {keys}, got {lstm!r}")
        policy = RecurrentActorCriticPolicy(obs_space, act_space, lambda _: 0.0, **kwargs, **lstm)
    else:
        policy = ActorCriticPolicy(obs_space, act_space, lambda _: 0.0, **kwargs)
    state = torch.load(folder / "policy.pt", map_location="cpu", weights_only=True)
    policy.load_state_dict(state, strict=True)
    policy.set_training_mode(False)
    return policy, spec


def model_class(algo: str):
    """The SB3 algorithm class that trains ``algo`` (PPO, SAC, or sb3-contrib's RecurrentPPO)."""
    _require_sb3()
    if algo not in LEARNED_ALGOS:
        raise KeyError(f"unknown learned algorithm {algo!r}; known: {list(LEARNED_ALGOS)}")
    if algo == "recurrent-ppo":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError:
            raise ImportError("recurrent-ppo needs sb3-contrib: pip install -e '.[rl]'") from None
        return RecurrentPPO
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    from stable_baselines3 import PPO

    return PPO


def export_run(folder: str | Path, algo: str | None = None) -> Path:
    """Write the pickle-free files into a run folder from its own SB3 ``model.zip`` and
    ``vecnormalize.pkl`` (for runs made before ``otter-gym train`` wrote them).  This *does*
    unpickle: use it only on folders you trained yourself."""
    _require_sb3()
    from stable_baselines3.common.vec_env import VecNormalize

    folder = Path(folder)
    cfg = _read_json(folder / "config.json") if (folder / "config.json").exists() else \
        _read_json(folder.parent / "config.json")  # fmt: skip
    algo = algo or cfg["hyperparameters"]["algo"]
    model = model_class(algo).load(folder / "model.zip", device="cpu")
    vn_path = folder / "vecnormalize.pkl"
    vn = None
    if vn_path.exists():
        import pickle

        with open(vn_path, "rb") as f:  # VecNormalize.load needs a live env; the statistics do not
            vn = pickle.load(f)
        if not isinstance(vn, VecNormalize):
            raise ValueError(f"{vn_path} does not hold VecNormalize statistics")
    if not (folder / "config.json").exists():
        (folder / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    hp = cfg["hyperparameters"]
    return save_policy(folder, model, vn, algo, hp.get("residual_scale"), int(hp.get("history_steps", 0)))


def _load_folder(folder: Path, algo: str, base_size: int):
    """Actor, normaliser and spec of a policy folder; its input is ``base_size`` entries plus the
    history features its ``policy.json`` names (``history_steps``)."""
    check_policy_folder(folder)
    actor, spec = _load_actor(folder)
    if spec.get("algo") != algo:
        raise ValueError(f"{folder} holds a {spec.get('algo')!r} policy, not {algo!r}")
    size = base_size + len(HISTORY_CHANNELS) * int(spec.get("history_steps", 0))
    if actor.observation_space.shape != (size,):
        raise ValueError(f"{folder}: the policy takes {actor.observation_space.shape} observations, expected ({size},)")
    return actor, _Normalizer.from_json(folder / "normalization.json", size), spec


class LearnedPolicy(Policy):
    """A PPO actor on the raw observation (deterministic: the mean action).

    ``LearnedPolicy(env, seed=k)`` loads the shipped model of training seed ``k``;
    ``folder=`` loads any run folder written by ``otter-gym train``.
    """

    algo = "ppo"
    _base_size = N_OBS
    """Entries of the network's input before any history: the env's observation."""

    @classmethod
    def is_available(cls) -> bool:
        """True when Stable-Baselines3 is installed and a shipped model exists (``baselines.available()``)."""
        return _sb3_installed() and bool(shipped_seeds(cls.algo))

    def __init__(self, env, seed: int = 0, folder: str | Path | None = None, model=None, normalizer=None,
                 history_steps: int | None = None):  # fmt: skip
        super().__init__(env)
        if folder is None and model is None and not (model_dir(self.algo, seed) / "policy.pt").is_file():
            shipped = shipped_seeds(self.algo)
            raise FileNotFoundError(
                f"no shipped {self.algo} model of training seed {seed} (shipped seeds: {shipped or 'none'}); train "
                f"one with `otter-gym train --algo {self.algo} --seed {seed}` and load it with folder='runs/"
                f"{self.algo}/seed{seed}'"
            )
        folder = Path(folder) if folder else model_dir(self.algo, seed)
        self.folder = folder
        self._spec: dict = {}
        if model is not None:  # in training: the live model, its VecNormalize statistics and history
            self.model, self.normalize = model, normalizer
            self.history_steps = int(history_steps or 0)
        else:
            self.model, self.normalize, self._spec = _load_folder(folder, self.algo, self._base_size)
            self.history_steps = int(self._spec.get("history_steps", 0))
        # with history features the policy keeps them per batch entry, as the training wrapper did
        self.stateful = type(self).stateful or self.history_steps > 0
        self._history: HistoryBuffer | None = None
        self._starts: np.ndarray | None = None  # entries whose episode started since the last action

    def _reset_state(self, n: int) -> None:
        self._starts = np.ones(n, dtype=np.bool_)
        if self.history_steps:
            self._history = HistoryBuffer(n, self.history_steps, self.plant.dt)

    def _reset_entries(self, mask: np.ndarray, obs: np.ndarray) -> None:
        self._starts[mask] = True
        if self.history_steps:
            self._history.reset(mask, obs)

    def _features(self, obs: np.ndarray) -> np.ndarray:
        """The network's input before normalisation: ``obs``, with its history if trained with one."""
        if not self.history_steps:
            return obs.astype(np.float32)
        self._history.push(~self._starts, obs)
        return self._history.observe(obs)

    def _network(self, x: np.ndarray) -> np.ndarray:
        """The actor's deterministic output on features ``x``, normalised as in training."""
        x = self.normalize(x) if self.normalize else x
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def _action(self, obs: np.ndarray) -> np.ndarray:
        """The action for ``obs``, with ``self._starts`` marking the entries that just started."""
        return self._network(self._features(obs))

    def _act(self, obs: np.ndarray) -> np.ndarray:
        action = self._action(obs)
        self._starts[:] = False
        return action


class RecurrentLearnedPolicy(LearnedPolicy):
    """A RecurrentPPO (LSTM) actor on the raw observation (deterministic: the mean action).

    The LSTM state is kept per batch entry and zeroed at each episode start (``episode_start``,
    ``time_s == 0``, the first call); ``predict`` returns it as its second value, and a state
    passed back in replaces the kept one (SB3's convention), so both ways of driving it work.
    """

    algo = "recurrent-ppo"
    stateful = True

    def _reset_state(self, n: int) -> None:
        super()._reset_state(n)
        self._lstm = None  # SB3 starts from zeros

    def _set_state(self, state) -> None:
        self._lstm = state

    def _state(self):
        return self._lstm

    def _action(self, obs: np.ndarray) -> np.ndarray:
        x = self._features(obs)
        x = self.normalize(x) if self.normalize else x
        action, self._lstm = self.model.predict(x, state=self._lstm, episode_start=self._starts, deterministic=True)
        return np.asarray(action, dtype=np.float64)


class SACLearnedPolicy(LearnedPolicy):
    """A SAC actor (SB3) on the observation, or on its command–response history if trained with one
    (deterministic: the squashed mean action).  Off-policy, trained from scratch by
    ``otter-gym train --algo sac``."""

    algo = "sac"


class ResidualLearnedPolicy(LearnedPolicy):
    """``clip(a_PPCFTC + scale · clip(r, −1, 1), −1, 1)``, ``r`` the PPO actor on the observation, the
    reference's action and the envelope margin (:func:`otter_gym.wrappers.augment_observation`),
    with their command–response history if trained with one: exactly what
    :class:`otter_gym.wrappers.ResidualPolicyVectorWrapper` (under
    :class:`~otter_gym.wrappers.CommandHistoryVector`) gave the network in training.

    The reference ``PPCFTC`` keeps its adaptive state per batch entry and is told every episode
    start this policy sees.  ``scale`` is read from the model (``policy.json``); ``scale > 1`` is full
    authority: the residual alone can command any action.
    """

    algo = "ppo-residual"
    stateful = True  # the reference inside is told the episode starts
    _base_size = len(RESIDUAL_OBSERVATION_NAMES)

    def __init__(self, env, seed: int = 0, folder: str | Path | None = None, model=None, normalizer=None,
                 scale: float | None = None, history_steps: int | None = None, base=None):  # fmt: skip
        from otter_gym.policies import PPCFTC

        super().__init__(env, seed=seed, folder=folder, model=model, normalizer=normalizer,
                         history_steps=history_steps)  # fmt: skip
        if model is not None:  # in training: the live model's scale
            if scale is None:
                raise ValueError("a residual policy built from a live model needs its residual scale")
        else:
            saved = self._spec.get("residual_scale")
            if isinstance(saved, bool) or not isinstance(saved, (int, float)) or not 0 < saved <= 2:
                raise ValueError(f"{self.folder / 'policy.json'}: residual_scale must be a number in (0, 2], "
                                 f"got {saved!r}")  # fmt: skip
            if scale is not None and float(scale) != float(saved):
                raise ValueError(f"scale={scale} differs from the {saved} the policy in {self.folder} was trained with")
            scale = saved
        self.scale = float(scale)
        self.base = base if base is not None else PPCFTC(env)

    def _action(self, obs: np.ndarray) -> np.ndarray:
        base, _ = self.base.predict(obs, episode_start=self._starts)
        base = np.asarray(base, dtype=np.float64).reshape(-1, 2)
        residual = self._network(self._features(augment_observation(obs, base)))
        return np.clip(base + self.scale * np.clip(residual, -1.0, 1.0), -1.0, 1.0)

    def reset(self) -> None:
        super().reset()
        self.base.reset()


class RLFTCPolicy(ResidualLearnedPolicy):
    """``rl-ftc``: a full-authority correction of ``ppc-ftc`` (``scale`` 2: the learned part alone can
    command any action), trained by ``otter-gym train --algo rl-ftc`` (PPO on a reward that prices
    chatter; optionally first distilled from the privileged oracle, ``experiments/distill.py``, and
    with a command–response history, ``history_steps``; the shipped seeds use neither).  Its memory
    is the reference's filter and fault monitor.  At run time it reads only the observation."""

    algo = "rl-ftc"


def load_learned(algo: str, env, seed: int = 0, folder: str | Path | None = None):
    """``baselines.make`` entry point for the :data:`LEARNED_ALGOS`."""
    if algo == "ppo":
        return LearnedPolicy(env, seed=seed, folder=folder)
    if algo == "ppo-residual":
        return ResidualLearnedPolicy(env, seed=seed, folder=folder)
    if algo == "recurrent-ppo":
        return RecurrentLearnedPolicy(env, seed=seed, folder=folder)
    if algo == "rl-ftc":
        return RLFTCPolicy(env, seed=seed, folder=folder)
    if algo == "sac":
        return SACLearnedPolicy(env, seed=seed, folder=folder)
    raise KeyError(f"unknown learned policy {algo!r}; known: {list(LEARNED_ALGOS)}")
