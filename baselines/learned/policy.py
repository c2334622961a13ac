"""Learned policies (SB3 PPO) behind the common ``predict`` interface.

:class:`LearnedPolicy` runs a trained PPO actor on the env's observation, normalised with
the ``VecNormalize`` statistics saved beside the model.  :class:`ResidualLearnedPolicy` runs
the reference controller ``PPCFTC`` and adds the PPO residual exactly as
:class:`otter_gym.wrappers.ResidualPolicyWrapper` did in training.

Shipped models live in ``baselines/models/<algo>/seed<k>/`` (``model.zip``,
``vecnormalize.pkl``, ``config.json`` with the command, seeds and package version).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np

from otter_gym.observation import check_observation
from otter_gym.policies.base import Policy
from otter_gym.wrappers import augment_observation

__all__ = ["MODELS_DIR", "LearnedPolicy", "ResidualLearnedPolicy", "load_learned", "model_dir", "shipped_seeds"]

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def model_dir(algo: str, seed: int = 0, root: str | Path | None = None) -> Path:
    """Folder of a shipped (or trained) model: ``<root>/<algo>/seed<seed>``."""
    return Path(root or MODELS_DIR) / algo / f"seed{seed}"


def shipped_seeds(algo: str, root: str | Path | None = None) -> list[int]:
    """Training seeds with a model in ``<root>/<algo>/`` (the shipped ones by default)."""
    base = Path(root or MODELS_DIR) / algo
    return sorted(int(p.parent.name[4:]) for p in base.glob("seed*/model.zip") if p.parent.name[4:].isdigit())


class _Normalizer:
    """The observation part of SB3's VecNormalize, applied to raw observations."""

    def __init__(self, mean, var, clip_obs: float, epsilon: float):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
        self.clip = float(clip_obs)

    @classmethod
    def from_vecnormalize(cls, vn) -> _Normalizer | None:
        if vn is None or not vn.norm_obs:
            return None
        return cls(vn.obs_rms.mean, vn.obs_rms.var, vn.clip_obs, vn.epsilon)

    @classmethod
    def load(cls, path: Path) -> _Normalizer | None:
        if not path.exists():
            return None
        with open(path, "rb") as f:
            vn = pickle.load(f)
        return cls.from_vecnormalize(vn)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)


def _sb3_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("stable_baselines3") is not None


def _load_model(folder: Path):
    if not _sb3_installed():
        raise ImportError(
            "learned policies need Stable-Baselines3 and PyTorch: install a CPU-only torch first "
            "(pip install torch==2.13.0 here), then pip install -e '.[rl]'"
        )
    from stable_baselines3 import PPO

    path = folder / "model.zip"
    if not path.exists():
        raise FileNotFoundError(
            f"no trained model at {path}; train one with `otter-gym train --algo {folder.parent.name}` "
            "or use a shipped seed"
        )
    return PPO.load(path, device="cpu")


class LearnedPolicy(Policy):
    """A PPO actor on the raw observation (deterministic: the mean action).

    ``LearnedPolicy(env, seed=k)`` loads the shipped model of training seed ``k``;
    ``folder=`` loads any run folder written by ``otter-gym train``.
    """

    algo = "ppo"

    @classmethod
    def is_available(cls) -> bool:
        """True when Stable-Baselines3 is installed and a shipped model exists (``baselines.available()``)."""
        return _sb3_installed() and bool(shipped_seeds(cls.algo))

    def __init__(self, env, seed: int = 0, folder: str | Path | None = None, model=None, normalizer=None):
        super().__init__(env)
        folder = Path(folder) if folder else model_dir("ppo", seed)
        self.folder = folder
        self.model = model if model is not None else _load_model(folder)
        self.normalize = normalizer if model is not None else _Normalizer.load(folder / "vecnormalize.pkl")

    def _act(self, obs: np.ndarray) -> np.ndarray:
        x = self.normalize(obs) if self.normalize else obs.astype(np.float32)
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float64)


class ResidualLearnedPolicy(Policy):
    """``clip(a_PPCFTC + scale · a_PPO(obs, a_PPCFTC, margin), −1, 1)``."""

    algo = "ppo-residual"
    @classmethod
    def is_available(cls) -> bool:
        return _sb3_installed() and bool(shipped_seeds(cls.algo))

    def __init__(self, env, seed: int = 0, folder: str | Path | None = None, model=None, normalizer=None,
                 scale: float | None = None, base=None):  # fmt: skip
        from otter_gym.policies import PPCFTC

        super().__init__(env)
        folder = Path(folder) if folder else model_dir("ppo-residual", seed)
        self.folder = folder
        self.model = model if model is not None else _load_model(folder)
        self.normalize = normalizer if model is not None else _Normalizer.load(folder / "vecnormalize.pkl")
        if scale is None:
            cfg = folder / "config.json"
            scale = json.loads(cfg.read_text())["hyperparameters"]["residual_scale"] if cfg.exists() else 0.1
        self.scale = float(scale)
        self.base = base if base is not None else PPCFTC(env)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        single = np.ndim(observation) == 1
        obs = check_observation(observation)
        base, _ = self.base.predict(obs, episode_start=episode_start)
        base = np.asarray(base, dtype=np.float64).reshape(-1, 2)
        aug = augment_observation(obs, base)
        x = self.normalize(aug) if self.normalize else aug
        residual, _ = self.model.predict(x, deterministic=True)
        action = np.clip(base + self.scale * np.clip(residual, -1, 1), -1.0, 1.0).astype(np.float32)
        return (action[0] if single else action), None

    def reset(self) -> None:
        self.base.reset()


def load_learned(algo: str, env, seed: int = 0, folder: str | Path | None = None):
    """``baselines.make`` entry point for ``ppo`` and ``ppo-residual``."""
    if algo == "ppo":
        return LearnedPolicy(env, seed=seed, folder=folder)
    if algo == "ppo-residual":
        return ResidualLearnedPolicy(env, seed=seed, folder=folder)
    raise KeyError(f"unknown learned policy {algo!r}; known: ['ppo', 'ppo-residual']")
