"""``otter-gym train --algo ppc-ftc-monitor``: the learned sensor monitor in front of ``ppc-ftc``, by regression.

The policy is :class:`baselines.learned.monitor.SensorMonitorPPCFTC`; this trains its network.  Read top
to bottom:

1. **Data.**  Each round flies ``aircraft`` aircraft of each suite in ``suites`` (the level's) for one
   episode, in the native vector env, seeds :data:`MONITOR_SEED` ``+ 1 000 000·K + 10 000·round +
   1 000·suite + i`` for training seed K (a block of their own; docs/seeds.md).  A round's aircraft
   are flown by ``ppc-ftc``, each with probability ``truth_fraction[round]`` on the true state the env
   reports (``info["state"]``: the trajectories of a perfect monitor) and otherwise through the network
   being trained (its own mistakes, as in DAgger).  Every step is labelled with the true state minus the
   measured one, in the network's units (m/s, °, °, °/s).  The labels are smoothed over ±``label_half_width``
   steps: the white sensor noise leaves them and the faults' errors stay, so the network learns the
   faults and leaves the noise to ``ppc-ftc``'s own filter.  A step after the monitor has lost its
   aircraft (|e| > 2° after 5 s) teaches nothing and is left out.
2. **Fit.**  ``iterations[round]`` Adam steps, each on ``batch_size`` whole episodes of all the data so
   far: backpropagation through the GRU over each episode, mean squared error weighted per output by
   ``loss_weights`` (θ most: the envelope is on θ).
3. **Validation.**  After each round the policy flies the level's validation episodes (those
   ``otter-gym train`` selects on: its fault suites, seeds from 500 000), paired against ``ppc-ftc`` on
   the same episodes; ``validation_curve.json`` gets a point (its ``timesteps`` are the environment steps
   flown so far), and the best round so far is kept in ``best/``.
4. **Interruption.**  Each round's network is written to ``rounds/round<r>.pt`` when it is fitted.
   ``--resume`` rebuilds the data of the finished rounds by flying them again with their saved networks
   (every draw is seeded), then goes on with the next round.

The run folder then holds ``policy.pt`` and ``config.json`` (hyperparameters, seeds, wall time): what
:class:`~baselines.learned.monitor.SensorMonitorPPCFTC` loads with ``folder=``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .common import atomic_path, atomic_write_json

MONITOR_SEED = 950_000_000
"""First seed of the monitor's training aircraft (docs/seeds.md)."""
LOST_ERROR_RAD = 2.0 * np.pi / 180
LOST_AFTER_S = 5.0
"""A monitor-flown aircraft with |e| above LOST_ERROR_RAD after LOST_AFTER_S has been lost: its later steps are
left out of the data."""
KEYS = ("algo", "suites", "aircraft", "rounds", "truth_fraction", "iterations", "batch_size", "learning_rate",
        "loss_weights", "label_half_width", "hidden_size", "head_size")  # fmt: skip
"""The keys of ``baselines/configs/ppc-ftc-monitor.yaml``, all required."""


def check_hyperparameters(hp: dict, level: int, where: str) -> dict:
    """``hp`` if every key of :data:`KEYS` is there and valid for ``level``; else ``ValueError``/``KeyError``."""
    from otter_gym.levels import level_scenario

    missing = [k for k in KEYS if k not in hp]
    if missing:
        raise ValueError(f"{where}: missing hyperparameters {missing} (needed: {list(KEYS)})")
    unknown = sorted(set(hp) - set(KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown hyperparameters {unknown} (known: {list(KEYS)})")
    if level == 0:
        raise ValueError("ppc-ftc-monitor trains at a level with sensor faults: --level 1 or 2")
    if not isinstance(hp["suites"], list) or not hp["suites"]:
        raise ValueError(f"{where}: suites must be a non-empty list of level {level}'s suites, got {hp['suites']!r}")
    for s in hp["suites"]:
        level_scenario(s, level)  # KeyError naming the level's suites

    def integer(key: str, low: int, high: int) -> None:
        v = hp[key]
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
            raise ValueError(f"{where}: {key} must be an integer in [{low}, {high}], got {v!r}")

    for key, low, high in (("aircraft", 1, 4096), ("rounds", 1, 20), ("batch_size", 1, 4096),
                           ("label_half_width", 0, 100), ("hidden_size", 1, 1024), ("head_size", 1, 1024)):  # fmt: skip
        integer(key, low, high)
    for key, size, low, high in (("truth_fraction", hp["rounds"], 0.0, 1.0), ("iterations", hp["rounds"], 0, 10**6),
                                 ("loss_weights", 4, 0.0, 1e6)):  # fmt: skip
        v = hp[key]
        if not isinstance(v, list) or len(v) != size or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and low <= x <= high for x in v):  # fmt: skip
            raise ValueError(f"{where}: {key} must be a list of {size} numbers in [{low:g}, {high:g}], got {v!r}")
    lr = hp["learning_rate"]
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr <= 1:
        raise ValueError(f"{where}: learning_rate must be a number in (0, 1], got {lr!r}")
    return hp


def smooth_labels(labels: np.ndarray, mask: np.ndarray, half_width: int) -> np.ndarray:
    """Centred moving average of ``labels`` ``(T, n, k)`` over ±``half_width`` steps, over the steps ``mask``
    ``(T, n)`` keeps only (an episode's ends average over fewer steps)."""
    w = mask[..., None].astype(np.float64)
    zero = np.zeros((1, *labels.shape[1:]))
    total = np.concatenate([zero, np.cumsum(labels * w, axis=0)])
    count = np.concatenate([zero[..., :1], np.cumsum(w, axis=0)])
    t = np.arange(labels.shape[0])
    lo, hi = np.clip(t - half_width, 0, None), np.clip(t + half_width + 1, None, labels.shape[0])
    return ((total[hi] - total[lo]) / np.maximum(count[hi] - count[lo], 1.0)).astype(np.float32)


def _flight_policy(env, net, on_truth: np.ndarray):
    """:class:`~baselines.learned.monitor.SensorMonitorPPCFTC` as it flies, but for the rows ``on_truth``, which
    ``ppc-ftc`` flies on the true state of ``policy.truth`` (set before each step): the correction that removes
    the whole measurement error."""
    from baselines.learned.monitor import CORRECTION_SCALE, MEASURED, SensorMonitorPPCFTC

    class FlightPolicy(SensorMonitorPPCFTC):
        truth: np.ndarray

        def correction(self, obs):
            y = super().correction(obs)
            if on_truth.any():
                y[on_truth] = ((self.truth - obs[:, MEASURED]) / CORRECTION_SCALE)[on_truth]
            return y

    return FlightPolicy(env, net=net)


def fly_round(net, scenario: str, aircraft: int, seed: int, truth_fraction: float, level: int, half_width: int):
    """One episode of ``aircraft`` aircraft of ``scenario``: (inputs ``(n, T, k)``, labels ``(n, T, 4)``,
    kept steps ``(n, T)``); see the module docstring, step 1."""
    from baselines.learned.monitor import CORRECTION_SCALE, MEASURED, N_INPUTS
    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.observation import ObsIndex

    env = TwinOtterPitchVectorEnv(num_envs=aircraft, scenario=scenario, level=level)
    obs, info = env.reset(seed=seed)
    on_truth = np.random.default_rng(seed).uniform(size=aircraft) < truth_fraction
    policy = _flight_policy(env, net, on_truth)
    steps = max(round(ep.duration_s / env.dt) for ep in env.episodes)
    inputs = np.zeros((steps, aircraft, N_INPUTS), np.float32)
    labels = np.zeros((steps, aircraft, 4), np.float32)
    keep = np.zeros((steps, aircraft), np.bool_)
    alive = np.ones(aircraft, np.bool_)
    for k in range(steps):
        obs = np.asarray(obs, np.float64)
        policy.truth = np.asarray(info["state"], np.float64)
        action = np.asarray(policy.predict(obs)[0], np.float64)
        inputs[k], labels[k], keep[k] = policy.last_inputs, (policy.truth - obs[:, MEASURED]) / CORRECTION_SCALE, alive
        error = policy.truth[:, 2] - obs[:, ObsIndex.THETA_REF]
        lost = ~on_truth & (k * env.dt > LOST_AFTER_S) & (np.abs(error) > LOST_ERROR_RAD)
        obs, _, term, trunc, info = env.step(action)
        alive &= ~(term | trunc | lost)
        if not alive.any():
            break
    env.close()
    smoothed = smooth_labels(labels, keep, half_width)
    return inputs.transpose(1, 0, 2), smoothed.transpose(1, 0, 2), keep.T


def fit(net, data: list[tuple], hp: dict, iterations: int, seed: int) -> float:
    """``iterations`` Adam steps on whole episodes of ``data`` (module docstring, step 2); the last loss."""
    import torch

    x = torch.from_numpy(np.concatenate([d[0] for d in data]))
    y = torch.from_numpy(np.concatenate([d[1] for d in data]))
    m = torch.from_numpy(np.concatenate([d[2] for d in data]).astype(np.float32))
    weights = torch.tensor(hp["loss_weights"], dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=hp["learning_rate"])
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(iterations, 1))
    gen = torch.Generator().manual_seed(seed)
    loss = torch.tensor(float("nan"))
    net.train()
    for _ in range(iterations):
        idx = torch.randint(0, x.shape[0], (hp["batch_size"],), generator=gen)
        out, _ = net(x[idx])
        loss = ((((out - y[idx]) ** 2) * weights).sum(-1) * m[idx]).sum() / m[idx].sum().clamp(min=1.0)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        schedule.step()
    net.eval()
    return loss.item()


def train_monitor(cfg, hp: dict) -> Path:
    """Run (or with ``cfg.resume`` continue) one training run of the monitor; returns the run folder.
    ``cfg`` is :class:`experiments.train.TrainConfig` (its algo ``ppc-ftc-monitor``)."""
    import torch

    import baselines
    from baselines.learned.monitor import MonitorNet, SensorMonitorPPCFTC
    from otter_gym.evaluation import evaluate
    from otter_gym.scoring import paired_difference

    from .train import VALIDATION_SEED, _run_record, validation_suite

    check_hyperparameters(hp, cfg.level, "hyperparameters")
    out = Path(cfg.out or f"runs/{cfg.algo}/level{cfg.level}/seed{cfg.seed}")
    rounds_dir = out / "rounds"
    done = sorted(int(p.stem[5:]) for p in rounds_dir.glob("round*.pt") if p.stem[5:].isdigit()) if cfg.resume else []
    if not cfg.resume and (out / "policy.pt").exists():
        raise ValueError(f"{out} already holds a finished run; choose another --out, or --resume to continue it")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.torch_threads)
    net = MonitorNet(hp["hidden_size"], hp["head_size"])
    rounds_dir.mkdir(parents=True, exist_ok=True)
    curve_path = out / "validation_curve.json"
    curve = json.loads(curve_path.read_text()) if cfg.resume and curve_path.exists() else []
    best = max((c["delta_success_vs_reference"][0] for c in curve), default=-np.inf)
    suite = validation_suite(cfg.level)
    reference = None
    data: list[tuple] = []
    steps = 0
    t0 = time.perf_counter()
    for r in range(hp["rounds"]):
        for j, scenario in enumerate(hp["suites"]):  # (a finished round's: flown with the network it was flown with)
            seed = MONITOR_SEED + 1_000_000 * cfg.seed + 10_000 * r + 1_000 * j
            d = fly_round(net, scenario, hp["aircraft"], seed, hp["truth_fraction"][r], cfg.level,
                          hp["label_half_width"])  # fmt: skip
            data.append(d)
            steps += int(d[2].sum())
        if r in done:
            net.load_state_dict(torch.load(rounds_dir / f"round{r}.pt", weights_only=True))
            print(f"round {r}: resumed from {rounds_dir / f'round{r}.pt'}", flush=True)
            continue
        loss = fit(net, data, hp, hp["iterations"][r], cfg.seed * 1000 + r)
        with atomic_path(rounds_dir / f"round{r}.pt") as tmp:
            torch.save(net.state_dict(), tmp)
        res = evaluate(lambda env: SensorMonitorPPCFTC(env, net=net), suite, cfg.eval_episodes, VALIDATION_SEED,
                       num_envs=min(cfg.eval_episodes, 512), progress=False, level=cfg.level)  # fmt: skip
        if reference is None:
            ref = evaluate(lambda env: baselines.make("ppc-ftc", env), suite, cfg.eval_episodes, VALIDATION_SEED,
                           num_envs=min(cfg.eval_episodes, 512), progress=False, level=cfg.level)  # fmt: skip
            reference = np.array([x["success"] for x in ref])
        mine = np.array([x["success"] for x in res])
        delta = paired_difference(mine, reference)
        point = {"timesteps": steps, "round": r, "loss": loss, "success": float(mine.mean()),
                 "iae_deg_s": float(np.mean([x["iae_deg_s"] for x in res])),
                 "delta_success_vs_reference": list(delta),
                 "chatter_seg1_rad": float(np.mean([x["chatter_seg1_rad"] for x in res]))}  # fmt: skip
        curve.append(point)
        atomic_write_json(curve_path, curve)
        print(f"round {r}: loss {loss:.4f}, validation success {point['success']:.3f} (ppc-ftc "
              f"{reference.mean():.3f}), {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
        record = _run_record(cfg, hp, steps, wall_time_s_this_invocation=time.perf_counter() - t0)
        if delta[0] > best:
            best = delta[0]
            _save(out / "best", net, record)
            atomic_write_json(out / "best" / "validation.json", {**point, "reference": "ppc-ftc",
                              "episodes": cfg.eval_episodes, "first_seed": VALIDATION_SEED, "level": cfg.level})
    _save(out, net, _run_record(cfg, hp, steps, wall_time_s_this_invocation=time.perf_counter() - t0))
    return out


def _save(folder: Path, net, record: dict) -> None:
    """``policy.pt`` (the state dict) and ``config.json``, each written whole or not at all."""
    import torch

    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "policy.pt") as tmp:
        torch.save(net.state_dict(), tmp)
    atomic_write_json(folder / "config.json", record)
