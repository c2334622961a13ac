"""``ppc-ftc-monitor``: ``ppc-ftc`` flying on measurements a learned sensor monitor has corrected.

Levels 1 and 2 add sensor faults no analytical law here monitors (gyro bias, drift and freeze, an
attitude bias, a delay; docs/CONTROLLER.md §11), and with fault-free sensors ``ppc-ftc`` would fly
every episode of level 2's ``sensor`` suite (``experiments/sensor_headroom.py``).  This policy puts a
learned monitor in front of it:

1. **Inputs** (:func:`monitor_features`, :data:`MONITOR_INPUT_NAMES`): per step, what every controller
   has. These are the measured ``V, α, θ, q``, their change since the last step, whether the gyro
   repeated its reading exactly (a frozen gyro's output carries no noise), the last command and the time.
2. **The network** (:class:`MonitorNet`): a GRU over the episode so far (memory of an onset) and a small
   head on its state and the inputs, giving the error the sensors add to each of ``V, α, θ, q`` (in
   m/s, °, °, °/s: :data:`CORRECTION_SCALE`).
3. **The law**: :class:`otter_gym.policies.PPCFTC`, designed at the env's envelope as always, given the
   observation with those errors removed (and the tracking error recomputed from the corrected θ).

It is trained by regression, not by reinforcement: ``otter-gym train --algo ppc-ftc-monitor --level 2``
(``experiments/train_monitor.py``) flies aircraft and fits the network to what the env reports as the
true state (``info["state"]``), labels the controller never sees when it flies.  It never reads the
faults or the privileged interface.

A model folder holds ``policy.pt`` (the network's state dict, read with ``torch.load(weights_only=True)``)
and ``config.json`` (the run, with the network's sizes under ``hyperparameters``); shipped models live in
``baselines/models/ppc-ftc-monitor/level<L>/seed<k>/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from otter_gym.observation import OBS_HIGH, OBS_LOW, ObsIndex
from otter_gym.policies import PPCFTC
from otter_gym.policies.base import Policy
from otter_gym.units import DEG

from .policy import _load_module_state, _read_json, _read_tensors, env_level, model_dir, shipped_levels, shipped_seeds

__all__ = ["ALGO", "CORRECTION_SCALE", "MONITOR_INPUT_NAMES", "MonitorNet", "SensorMonitorPPCFTC", "apply_correction",
           "monitor_features"]  # fmt: skip

ALGO = "ppc-ftc-monitor"
MEASURED = (ObsIndex.V, ObsIndex.ALPHA, ObsIndex.THETA, ObsIndex.Q)
"""The observation's measured columns the monitor corrects, in the order of its outputs."""
CORRECTION_SCALE = np.array([1.0, DEG, DEG, DEG])
"""SI size of one unit of the network's outputs: 1 m/s, 1°, 1°, 1°/s (the true minus the measured value)."""
MONITOR_INPUT_NAMES = ("theta_deg/10", "q_deg_s/10", "alpha_deg/10", "(V_mps-60)/10", "theta_rate_deg_s/10",
                       "q_change_deg_s", "q_repeated", "last_action_1", "last_action_2",
                       "(theta_rate-q)_deg_s/10", "time_s/20")  # fmt: skip
"""The monitor's inputs per step (each scaled to order 1 as its name says)."""
N_INPUTS = len(MONITOR_INPUT_NAMES)
_MAX_WIDTH = 1024
_FALLBACK_WARNED: set[int] = set()


def monitor_features(obs: NDArray[np.float64], previous: NDArray[np.float64], dt: float) -> NDArray[np.float32]:
    """The monitor's inputs (:data:`MONITOR_INPUT_NAMES`) for observations ``obs`` ``(n, 13)`` whose previous
    observations are ``previous`` (the same rows: an episode's first observation is its own previous)."""
    theta, q = obs[:, ObsIndex.THETA] / DEG, obs[:, ObsIndex.Q] / DEG
    theta_rate = (obs[:, ObsIndex.THETA] - previous[:, ObsIndex.THETA]) / DEG / dt
    return np.stack([theta / 10, q / 10, obs[:, ObsIndex.ALPHA] / DEG / 10, (obs[:, ObsIndex.V] - 60.0) / 10,
                     theta_rate / 10, q - previous[:, ObsIndex.Q] / DEG,
                     (obs[:, ObsIndex.Q] == previous[:, ObsIndex.Q]).astype(np.float64),
                     obs[:, ObsIndex.LAST_ACTION_1], obs[:, ObsIndex.LAST_ACTION_2], (theta_rate - q) / 10,
                     obs[:, ObsIndex.TIME] / 20], axis=1).astype(np.float32)  # fmt: skip


def apply_correction(obs: NDArray[np.float64], correction: NDArray[np.float64]) -> NDArray[np.float64]:
    """``obs`` with the network's ``correction`` ``(n, 4)`` (its units) added to the measured V, α, θ, q, the
    tracking error moved with θ, clipped into the observation space as the env clips."""
    fed = obs.copy()
    fed[:, MEASURED] += correction * CORRECTION_SCALE
    fed[:, ObsIndex.ERROR] += correction[:, 2] * CORRECTION_SCALE[2]  # (e = θ − θr: it moves with θ)
    return np.clip(fed, OBS_LOW, OBS_HIGH)


def _torch_module():
    try:
        import torch
    except ImportError:
        raise ImportError("ppc-ftc-monitor needs PyTorch: install a CPU-only torch (pip install torch==2.13.0 "
                          "here), then pip install -e '.[rl]'") from None  # fmt: skip
    return torch


def MonitorNet(hidden: int = 64, head: int = 64):
    """The monitor network: ``GRU(N_INPUTS → hidden)``, then ``tanh(Linear(hidden + N_INPUTS → head))`` and
    ``Linear(head → 4)``.  ``forward(x (n, T, N_INPUTS), h (1, n, hidden) or None) -> (y (n, T, 4), h)``."""
    torch = _torch_module()

    class _MonitorNet(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.hidden = hidden
            self.gru = torch.nn.GRU(N_INPUTS, hidden, batch_first=True)
            self.head = torch.nn.Sequential(torch.nn.Linear(hidden + N_INPUTS, head), torch.nn.Tanh(),
                                            torch.nn.Linear(head, 4))  # fmt: skip

        def forward(self, x, h=None):
            y, h = self.gru(x, h)
            return self.head(torch.cat([y, x], -1)), h

    return _MonitorNet()


def _size(hp: dict, key: str, where: Path) -> int:
    v = hp.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= _MAX_WIDTH:
        raise ValueError(f"{where}: hyperparameters.{key} must be an integer in [1, {_MAX_WIDTH}], got {v!r}")
    return v


def load_monitor(folder: str | Path):
    """The monitor network of a model folder (``policy.pt`` + ``config.json``), checked: ``FileNotFoundError``
    naming a missing file, ``ValueError`` naming what is wrong with one."""
    folder = Path(folder)
    for name in ("policy.pt", "config.json"):
        if not (folder / name).is_file():
            raise FileNotFoundError(f"{folder / name} does not exist: a ppc-ftc-monitor folder holds policy.pt and "
                                    "config.json (written by otter-gym train --algo ppc-ftc-monitor)")  # fmt: skip
    cfg = _read_json(folder / "config.json", "the config.json otter-gym train --algo ppc-ftc-monitor writes")
    hp = cfg.get("hyperparameters")
    if not isinstance(hp, dict) or hp.get("algo") != ALGO:
        got = hp.get("algo") if isinstance(hp, dict) else hp
        raise ValueError(f"{folder / 'config.json'}: hyperparameters.algo must be {ALGO!r}, got {got!r}")
    net = MonitorNet(_size(hp, "hidden_size", folder / "config.json"), _size(hp, "head_size", folder / "config.json"))
    what = f"the monitor network config.json describes (hidden {hp['hidden_size']}, head {hp['head_size']})"
    state = _read_tensors(folder / "policy.pt", str(folder / "policy.pt"), f"the weights of {what}")
    _load_module_state(net, state, str(folder / "policy.pt"), what)
    net.eval()
    return net, cfg


class SensorMonitorPPCFTC(Policy):
    """``ppc-ftc`` on measurements corrected by a learned sensor monitor (see the module docstring).

    ``SensorMonitorPPCFTC(env, seed=k)`` loads the shipped model of training seed ``k`` trained at the env's
    level (``level=`` picks another level with a shipped model); ``folder=`` loads a run folder of
    ``otter-gym train --algo ppc-ftc-monitor``; ``net=`` flies a live network (in training).

    Example
    -------
    >>> import gymnasium as gym, otter_gym, baselines
    >>> env = gym.make(otter_gym.ENV_ID, scenario="sensor", level=2)
    >>> obs, _ = env.reset(seed=3)
    >>> policy = baselines.make("ppc-ftc-monitor", env)
    >>> policy.trained_level, policy.predict(obs)[0].shape
    (2, (2,))
    """

    algo = ALGO
    stateful = True

    @classmethod
    def is_available(cls) -> bool:
        """True when PyTorch is installed and a model ships (``baselines.available()``)."""
        import importlib.util

        return importlib.util.find_spec("torch") is not None and any(level > 0 for level in shipped_levels(cls.algo))

    def __init__(self, env: Any, seed: int = 0, folder: str | Path | None = None, net=None, level: int | None = None):
        super().__init__(env)
        torch = _torch_module()
        if level is not None and (folder is not None or net is not None):
            raise ValueError(f"level={level!r} picks a shipped {ALGO} model; with folder= or net= that model flies "
                             "whatever its level: pass level= or folder=/net=, not both")  # fmt: skip
        self.trained_level: int | None = None
        """The level of the shipped model it flies (None for a run folder or a live network)."""
        if net is None and folder is None:
            lv = self._pick_level(env, level)
            if not (model_dir(ALGO, seed, level=int(lv)) / "policy.pt").is_file():
                raise FileNotFoundError(f"no shipped {ALGO} model of training seed {seed} at level {lv} (shipped "
                                        f"seeds: {shipped_seeds(ALGO, level=int(lv))})")  # fmt: skip
            self.trained_level = int(lv)
            folder = model_dir(ALGO, seed, level=int(lv))
        if net is None:
            net, self.config = load_monitor(folder)
        self.folder = Path(folder) if folder is not None else None
        self.net = net
        self._torch = torch
        self.law = PPCFTC(env)
        """The law it feeds (``ppc-ftc`` at the env's envelope)."""

    @staticmethod
    def _pick_level(env: Any, level: int | None) -> int:
        """``level`` if given (a model of it must ship), else the env's level when a model of it ships, else
        the shipped level nearest to it (warned once per level): a model of level 2 flies a level-0 env."""
        levels = [k for k in shipped_levels(ALGO) if k]
        if not levels:
            raise FileNotFoundError(f"no {ALGO} model ships; train one with `otter-gym train --algo {ALGO} --level 2`"
                                    " and load it with folder=")  # fmt: skip
        if level is not None:
            if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or int(level) not in levels:
                raise ValueError(f"level must be one of the levels with a shipped {ALGO} model, {levels}, "
                                 f"got {level!r}")  # fmt: skip
            return int(level)
        wanted = env_level(env)
        picked = min(levels, key=lambda k: (abs(k - wanted), k))
        if picked != wanted and wanted not in _FALLBACK_WARNED:
            import warnings

            from .policy import _stacklevel_outside_baselines

            _FALLBACK_WARNED.add(wanted)
            warnings.warn(f"no {ALGO} model trained at level {wanted} ships: flying the level-{picked} one (this "
                          "warning is shown once per process)", UserWarning,
                          stacklevel=_stacklevel_outside_baselines())  # fmt: skip
        return picked

    def _reset_state(self, n: int) -> None:
        self._previous = np.zeros((n, len(OBS_LOW)))
        self._hidden = self._torch.zeros(1, n, self.net.hidden)
        self._starts = np.ones(n, dtype=np.bool_)

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        self._previous[mask] = obs[mask]  # the first observation is its own previous: no change yet
        self._hidden[:, self._torch.from_numpy(mask)] = 0.0
        self._starts[mask] = True

    def correction(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """One step of the monitor: the error the sensors add to each measured V, α, θ, q (its units,
        :data:`CORRECTION_SCALE`), advancing its state.  (``predict`` calls it; exposed for diagnostics.)"""
        x = monitor_features(obs, self._previous, self.plant.dt)
        self.last_inputs = x  # (the training records them: experiments/train_monitor.py)
        self._previous = obs.copy()
        with self._torch.no_grad():
            y, self._hidden = self.net(self._torch.from_numpy(x)[:, None, :], self._hidden)
        return y[:, 0].numpy().astype(np.float64)

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        fed = apply_correction(obs, self.correction(obs))
        action = self.law.predict(fed, episode_start=self._starts)[0]
        self._starts[:] = False
        return np.asarray(action, dtype=np.float64)

