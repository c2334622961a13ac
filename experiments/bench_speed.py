"""Speed benchmark: every figure is a ratio against a reference measured in the same run.

Run ``otter-gym bench-speed`` (or ``python -m experiments.bench_speed``).  It measures

1. the full single-env step (faults, envelope, reward, info; through ``gym.make``, so with
   Gymnasium's wrappers) against ``CartPole-v1``'s step through ``gym.make``;
2. the native vector env's throughput over N against Gymnasium's native CartPole vector env
   and ``SyncVectorEnv`` of our single env;
3. a full reset of the native vector env at N = 4096 (``reset()`` of every sub-environment,
   no seeds: what an autoreset costs per row) against CartPole's native vector env;
4. the closed loop (vector env + the reference policy ``PPCFTC``) at N = 4096;
5. the start-up of a fresh process (import, env, ``PPCFTC``'s first action) and of ``otter-gym demo``;
6. optionally (``--ppo``) SB3 PPO training frames per second on this env against ``Pendulum-v1``;
7. optionally (``--kernel-parts``) the step kernel's cost per aircraft, whole and part by part
   (:mod:`experiments.kernel_parts`).

Machines are noisy: each timing is the best of ``--repeats`` runs, and the runs of a figure and
of its reference alternate (ours, reference, ours, reference, ...), so that a slow spell of the
machine slows both rather than one side of a ratio.  Results go to ``results/bench_speed.json``
beside the exact configuration.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import otter_gym
from otter_gym.dynamics import ActuatorParams
from otter_gym.units import DEG


@dataclass
class SpeedConfig:
    """Configuration of the speed benchmark."""

    scenario: str = "standard"
    """Scenario suite used for this env's timings."""
    single_steps: int = 20_000
    """Steps timed for each single-env measurement."""
    vector_sizes: tuple[int, ...] = (1, 64, 512, 4096)
    """Batch sizes N of the vector-env sweep."""
    vector_steps: int = 200
    """Steps timed per vector-env measurement."""
    repeats: int = 5
    """Each timing is the best of this many runs (the vector env's: ``vector_repeats``)."""
    vector_repeats: int = 15
    """Runs of each vector-env timing (each ~0.1 s: on a noisy host more of them catch a quiet spell
    for both sides of a ratio; with 3, the N = 4096 ratio ranged over 0.36–0.53 in three runs in a row)."""
    closed_loop: bool = True
    """Also time the vector env with the reference policy in the loop (N = 4096)."""
    ppo: bool = False
    """Also time SB3 PPO training frames/s against Pendulum-v1 (slow: about a minute)."""
    ppo_steps: int = 16_384
    """PPO timesteps per PPO measurement."""
    kernel_parts: bool = False
    """Also time the step kernel with each part removed (:mod:`experiments.kernel_parts`; about a minute)."""
    reset_scenario: str = "compound"
    """Scenario suite of the full-reset timing (the dearest to draw)."""
    output: str = "results/bench_speed.json"
    """Where to write the figures."""
    results: dict = field(default_factory=dict)


def _best_interleaved(*fns, repeats: int) -> tuple[float, ...]:
    """The least of ``repeats`` runs of each of ``fns`` (for times, the best), taken in turn (a, b, a, b, ...)."""
    runs = [[fn() for fn in fns] for _ in range(repeats)]
    return tuple(min(r[k] for r in runs) for k in range(len(fns)))


def _best(fn, repeats: int) -> float:
    return _best_interleaved(fn, repeats=repeats)[0]


def _time_single(env, action_fn, steps: int) -> float:
    env.reset(seed=0)
    for _ in range(100):
        _, _, term, trunc, _ = env.step(action_fn())
        if term or trunc:
            env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(action_fn())
        if term or trunc:
            env.reset()
    return (time.perf_counter() - t0) / steps


def _time_vector(env, actions, steps: int) -> float:
    env.reset(seed=0)
    for _ in range(10):
        env.step(actions)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return (time.perf_counter() - t0) / steps


def bench_single(cfg: SpeedConfig) -> dict:
    hold = ActuatorParams().to_action(-1.5 * DEG) * np.ones(2, dtype=np.float32)
    ours = gym.make(otter_gym.ENV_ID, scenario=cfg.scenario)
    cart = gym.make("CartPole-v1")
    t_ours, t_cart = _best_interleaved(lambda: _time_single(ours, lambda: hold, cfg.single_steps),
                                       lambda: _time_single(cart, lambda: 1, cfg.single_steps), repeats=cfg.repeats)
    return {"otter_step_us": t_ours * 1e6, "cartpole_step_us": t_cart * 1e6,
            "ratio_otter_over_cartpole": t_ours / t_cart}  # fmt: skip


def bench_vector(cfg: SpeedConfig) -> dict:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    out = {}
    hold = float(ActuatorParams().to_action(-1.5 * DEG))
    for n in cfg.vector_sizes:
        v = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=cfg.scenario)
        random_actions = np.random.default_rng(0).uniform(-1, 1, (n, 2))
        cp = CartPoleVectorEnv(num_envs=n)
        t, t_rand, t_cp = _best_interleaved(
            lambda v=v, n=n: _time_vector(v, np.full((n, 2), hold), cfg.vector_steps),
            lambda v=v, a=random_actions: _time_vector(v, a, cfg.vector_steps),
            lambda cp=cp, n=n: _time_vector(cp, np.ones(n, dtype=np.int64), cfg.vector_steps),
            repeats=cfg.vector_repeats)
        out[n] = {
            "otter_msteps_per_s": n / t / 1e6,
            "otter_random_actions_msteps_per_s": n / t_rand / 1e6,
            "cartpole_native_msteps_per_s": n / t_cp / 1e6,
            "ratio_otter_over_cartpole_native": t_cp / t,
        }
        v.close()
    # the training path's info (light_info=True) at the largest N: same actions, same references
    n = max(cfg.vector_sizes)
    v = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=cfg.scenario,
                     light_info=True)  # fmt: skip
    random_actions = np.random.default_rng(0).uniform(-1, 1, (n, 2))
    cp = CartPoleVectorEnv(num_envs=n)
    t, t_rand, t_cp = _best_interleaved(
        lambda: _time_vector(v, np.full((n, 2), hold), cfg.vector_steps),
        lambda: _time_vector(v, random_actions, cfg.vector_steps),
        lambda: _time_vector(cp, np.ones(n, dtype=np.int64), cfg.vector_steps), repeats=cfg.vector_repeats)
    out["light_info"] = {"num_envs": n, "otter_msteps_per_s": n / t / 1e6,
                         "otter_random_actions_msteps_per_s": n / t_rand / 1e6,
                         "cartpole_native_msteps_per_s": n / t_cp / 1e6, "ratio_otter_over_cartpole_native": t_cp / t}
    v.close()
    sync = gym.make_vec(otter_gym.ENV_ID, num_envs=64, vectorization_mode="sync", scenario=cfg.scenario)
    t_sync = _best(lambda: _time_vector(sync, np.full((64, 2), hold, dtype=np.float32), 50), cfg.vector_repeats)
    out["sync_vector_64_msteps_per_s"] = 64 / t_sync / 1e6
    return out


def bench_reset(cfg: SpeedConfig, n: int = 4096) -> dict:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    ours = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                        scenario=cfg.reset_scenario)  # fmt: skip
    cart = CartPoleVectorEnv(num_envs=n)
    ours.reset(seed=0)
    cart.reset(seed=0)

    def once(env) -> float:
        t0 = time.perf_counter()
        env.reset()
        return time.perf_counter() - t0

    t_ours, t_cart = _best_interleaved(lambda: once(ours), lambda: once(cart), repeats=cfg.repeats)
    return {"num_envs": n, "scenario": cfg.reset_scenario, "otter_reset_us_per_env": t_ours / n * 1e6,
            "cartpole_native_reset_us_per_env": t_cart / n * 1e6, "ratio_otter_over_cartpole": t_ours / t_cart}


_WARM_START = """
import time
t0 = time.perf_counter()
import gymnasium as gym, otter_gym
from otter_gym.policies import PPCFTC
env = gym.make(otter_gym.ENV_ID, scenario="compound")
obs, _ = env.reset(seed=0)
PPCFTC(env).predict(obs)
print(time.perf_counter() - t0)
"""


def bench_start_up(cfg: SpeedConfig) -> dict:
    """Seconds of a fresh process: import + env + reset + PPCFTC's first action; ``otter-gym demo``.
    The first run warms numba's on-disk cache if needed; the best of the next ``repeats`` counts."""
    import os
    import subprocess
    import sys

    def warm() -> float:
        out = subprocess.run([sys.executable, "-c", _WARM_START], capture_output=True, text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])

    def demo() -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.cli", "demo"], capture_output=True, check=True,
                       env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
        return time.perf_counter() - t0

    warm()
    return {"import_env_ppcftc_predict_s": _best(warm, cfg.repeats), "demo_s": _best(demo, cfg.repeats)}


def bench_closed_loop(cfg: SpeedConfig, n: int = 4096) -> dict:
    try:
        from otter_gym.policies import PPCFTC
    except ImportError:
        return {"skipped": "otter_gym.policies.PPCFTC not available"}
    v = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=cfg.scenario)
    policy = PPCFTC(v)

    def run() -> float:
        obs, _ = v.reset(seed=0)
        for _ in range(10):
            obs, *_ = v.step(policy.predict(obs)[0])
        t0 = time.perf_counter()
        for _ in range(cfg.vector_steps):
            obs, *_ = v.step(policy.predict(obs)[0])
        return (time.perf_counter() - t0) / cfg.vector_steps

    t = _best(run, cfg.vector_repeats)
    return {"num_envs": n, "closed_loop_msteps_per_s": n / t / 1e6}


def bench_ppo(cfg: SpeedConfig) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)

    def fps(venv) -> float:
        model = PPO("MlpPolicy", venv, n_steps=256, batch_size=512, n_epochs=4, seed=0, device="cpu", verbose=0)
        model.learn(2048)
        t0 = time.perf_counter()
        model.learn(cfg.ppo_steps, reset_num_timesteps=False)
        return cfg.ppo_steps / (time.perf_counter() - t0)

    def native():
        from gymnasium.vector import AutoresetMode

        from baselines.learned.vec_adapter import Sb3VecEnv
        from otter_gym.envs import TwinOtterPitchVectorEnv

        return Sb3VecEnv(TwinOtterPitchVectorEnv(8, scenario=cfg.scenario, autoreset_mode=AutoresetMode.SAME_STEP))

    # same SB3 settings and the same DummyVecEnv of 8 single envs for both; then our native batch
    def dummy(light: bool):
        return make_vec_env(otter_gym.ENV_ID, n_envs=8, seed=0, env_kwargs={"scenario": cfg.scenario,
                                                                          "light_info": light})  # fmt: skip

    def stepping(venv, action_dim: int, steps: int = 2000) -> float:
        """Seconds per frame of the DummyVecEnv alone (random actions, no learning)."""
        venv.reset()
        act = np.zeros((venv.num_envs, action_dim), dtype=np.float32)
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(act)
        return (time.perf_counter() - t0) / (steps * venv.num_envs)

    step_ours, step_pend = _best_interleaved(lambda: stepping(dummy(True), 2),
                                             lambda: stepping(make_vec_env("Pendulum-v1", n_envs=8, seed=0), 1),
                                             repeats=cfg.repeats)  # fmt: skip
    # frames/s: the best is the largest, so time the reciprocal
    inv = _best_interleaved(lambda: 1 / fps(dummy(True)), lambda: 1 / fps(dummy(False)),
                            lambda: 1 / fps(make_vec_env("Pendulum-v1", n_envs=8, seed=0)), lambda: 1 / fps(native()),
                            repeats=cfg.repeats)  # fmt: skip
    ours, ours_full, pend, ours_native = (1 / x for x in inv)
    return {"otter_fps": ours, "pendulum_fps": pend, "ratio_otter_over_pendulum": ours / pend,
            "otter_full_info_fps": ours_full, "ratio_full_info_over_pendulum": ours_full / pend,
            "otter_native_vector_fps": ours_native, "ratio_native_over_pendulum": ours_native / pend,
            "dummy_step_us_per_frame": step_ours * 1e6, "pendulum_dummy_step_us_per_frame": step_pend * 1e6,
            "ratio_dummy_step_rate_over_pendulum": step_pend / step_ours}  # fmt: skip


def run(cfg: SpeedConfig) -> dict:
    res = {"single": bench_single(cfg), "vector": bench_vector(cfg), "reset": bench_reset(cfg),
           "start_up": bench_start_up(cfg)}  # fmt: skip
    if cfg.closed_loop:
        res["closed_loop"] = bench_closed_loop(cfg)
    if cfg.ppo:
        res["ppo"] = bench_ppo(cfg)
        # how much of the DummyVecEnv PPO loop our env's steps take (the rest is SB3 and torch)
        res["ppo"]["env_share_of_dummy_loop"] = res["ppo"]["otter_fps"] * res["single"]["otter_step_us"] * 1e-6
    if cfg.kernel_parts:
        from experiments.kernel_parts import time_parts

        res["kernel_parts"] = time_parts(cfg.scenario, n=max(cfg.vector_sizes), repeats=max(cfg.repeats, 5))
    res["machine"] = {"python": platform.python_version(), "processor": platform.processor(),
                      "numpy": np.__version__, "gymnasium": gym.__version__}  # fmt: skip
    cfg.results = res
    return res


def report(res: dict) -> str:
    s = res["single"]
    lines = [
        "| measurement | this env | reference (same run) | ratio |",
        "|---|---|---|---|",
        f"| single-env step, µs (gym.make, scenario wrappers) | {s['otter_step_us']:.1f} | CartPole-v1 "
        f"{s['cartpole_step_us']:.1f} | {s['ratio_otter_over_cartpole']:.2f}× CartPole's time |",
    ]
    for n, v in res["vector"].items():
        if isinstance(n, int):
            lines.append(
                f"| vector env N={n}, M steps/s (trim-hold / random actions) | {v['otter_msteps_per_s']:.2f} / "
                f"{v['otter_random_actions_msteps_per_s']:.2f} | CartPole native "
                f"{v['cartpole_native_msteps_per_s']:.2f} | "
                f"{v['ratio_otter_over_cartpole_native']:.2f}× CartPole's rate |"
            )
    li = res["vector"]["light_info"]
    lines.append(f"| the same, N={li['num_envs']}, light_info=True (the training path) | "
                 f"{li['otter_msteps_per_s']:.2f} / {li['otter_random_actions_msteps_per_s']:.2f} | | "
                 f"{li['ratio_otter_over_cartpole_native']:.2f}× CartPole's rate |")  # fmt: skip
    for key, v in (("full info", res["vector"][li["num_envs"]]), ("light_info", li)):
        lines.append(f"| random actions against trim-hold, N={li['num_envs']}, {key} | "
                     f"{v['otter_random_actions_msteps_per_s'] / v['otter_msteps_per_s']:.2f}× | | |")
    sync = res["vector"]["sync_vector_64_msteps_per_s"]
    lines.append(f"| SyncVectorEnv of our env, N=64, M steps/s | {sync:.3f} | | |")
    r = res["reset"]
    lines.append(f"| full reset, N={r['num_envs']} {r['scenario']} episodes, µs per sub-environment | "
                 f"{r['otter_reset_us_per_env']:.1f} | CartPole native {r['cartpole_native_reset_us_per_env']:.2f} | "
                 f"{r['ratio_otter_over_cartpole']:.0f}× CartPole's time |")  # fmt: skip
    su = res["start_up"]
    lines.append("| a fresh process: import, env, reset, `PPCFTC` first action, s | "
                 f"{su['import_env_ppcftc_predict_s']:.2f} | | |")
    lines.append(f"| `otter-gym demo`, s | {su['demo_s']:.2f} | | |")
    cl = res.get("closed_loop", {})
    if "closed_loop_msteps_per_s" in cl:
        lines.append(f"| closed loop vector env + PPCFTC, N={cl['num_envs']}, M steps/s | "
                     f"{cl['closed_loop_msteps_per_s']:.2f} | | |")  # fmt: skip
    if "ppo" in res:
        p = res["ppo"]
        lines.append(f"| SB3 PPO training, frames/s (DummyVecEnv × 8, light_info) | {p['otter_fps']:.0f} | "
                     f"Pendulum-v1 {p['pendulum_fps']:.0f} | {p['ratio_otter_over_pendulum']:.2f}× Pendulum's rate |")
        lines.append(f"| the same with the full info | {p['otter_full_info_fps']:.0f} | | "
                     f"{p['ratio_full_info_over_pendulum']:.2f}× Pendulum's rate |")  # fmt: skip
        lines.append(f"| share of that PPO loop spent in our env's steps | {p['env_share_of_dummy_loop']:.1%} | | |")
        lines.append(f"| the DummyVecEnv × 8 (light_info) stepping alone, µs per frame | "
                     f"{p['dummy_step_us_per_frame']:.1f} | Pendulum-v1 {p['pendulum_dummy_step_us_per_frame']:.1f} | "
                     f"{p['ratio_dummy_step_rate_over_pendulum']:.2f}× Pendulum's rate |")  # fmt: skip
        lines.append(f"| SB3 PPO training, frames/s (native vector env × 8) | {p['otter_native_vector_fps']:.0f} | "
                     f"Pendulum-v1 {p['pendulum_fps']:.0f} | {p['ratio_native_over_pendulum']:.2f}× Pendulum's rate |")
    if "kernel_parts" in res:
        from experiments.kernel_parts import report as parts_report

        lines.append(parts_report(res["kernel_parts"]))
    return "\n".join(lines)


def _at_least_one(text: str) -> int:
    """argparse type: an integer >= 1 (a count of repeats)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="otter-gym bench-speed", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=SpeedConfig.scenario, help="scenario suite to time (default: %(default)s)")
    ap.add_argument("--repeats", type=_at_least_one, default=SpeedConfig.repeats,
                    help="timing repeats, the best is kept (default: %(default)s)")
    ap.add_argument("--vector-repeats", type=_at_least_one, default=SpeedConfig.vector_repeats,
                    help="repeats of each (short) vector-env timing (default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="fewer steps and sizes (a smoke run)")
    ap.add_argument("--ppo", action="store_true", help="also time SB3 PPO against Pendulum-v1")
    ap.add_argument("--kernel-parts", action="store_true",
                    help="also time the step kernel with each part removed (one core; about a minute)")
    ap.add_argument("--no-closed-loop", action="store_true", help="skip the vector env + PPCFTC closed-loop timing")
    ap.add_argument("--output", default=SpeedConfig.output, help="JSON file of the results (default: %(default)s)")
    args = ap.parse_args(argv)
    cfg = SpeedConfig(scenario=args.scenario, repeats=args.repeats, vector_repeats=args.vector_repeats, ppo=args.ppo,
                      kernel_parts=args.kernel_parts, closed_loop=not args.no_closed_loop,
                      output=args.output)  # fmt: skip
    if args.quick:
        cfg.single_steps, cfg.vector_sizes, cfg.vector_steps, cfg.repeats, cfg.vector_repeats = 2000, (1, 256), 20, 1, 1
    res = run(cfg)
    print(report(res))
    out = Path(cfg.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"config": asdict(cfg) | {"results": None}, "results": res}, indent=2, default=str))
    tmp.replace(out)
    print(f"\nwritten {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
