"""Speed benchmark that checks itself: every figure a ratio against a reference, each side timed in a fresh process.

Run ``otter-gym bench-speed`` (or ``python -m experiments.bench_speed``).  It measures

1. the full single-env step (faults, envelope, reward, info; through ``gym.make``, so with
   Gymnasium's wrappers) against ``CartPole-v1``'s step through ``gym.make``;
2. the native vector env's throughput over N (trim-hold and fixed random actions, full and light
   info) against Gymnasium's native CartPole vector env, and ``SyncVectorEnv`` of our single env;
3. a full reset of the native vector env at N = 4096 (``reset()`` of every sub-environment,
   no seeds: what an autoreset costs per row) against CartPole's native vector env;
4. the closed loop (vector env + the reference policy ``PPCFTC``) at N = 4096;
5. the start-up of a fresh process (import, env, ``PPCFTC``'s first action) and of ``otter-gym demo``;
6. optionally (``--ppo``) SB3 PPO training frames per second on this env against ``Pendulum-v1``;
7. optionally (``--kernel-parts``) the step kernel's cost per aircraft, whole and part by part
   (:mod:`experiments.kernel_parts`).

``--env TwinOtter-v0`` times the whole aircraft the same way (1–4: its trim-hold is each row's own trim, its
closed loop ``baselines.make("ppc-ftc", env)``, its full reset at N = 512; no light info, start-up, PPO or
kernel parts) and writes ``results/bench_speed_TwinOtter-v0.json``.

How it measures, and why:

- **Each side in its own fresh process.**  A round is one process timing all of our figures and
  one timing all the references (the order alternating from round to round, so that a drift of
  the machine hits both sides).  Timing ours and the reference in one process let numba's OpenMP
  workers, which spin-wait after every parallel call, take the CPU from the reference (or the
  reference's work delay ours), and the figures then depended on the order of the timings: on a
  2-vCPU Intel host this gave 0.13x CartPole's rate where the env timed alone gave 0.42x.
- **The spread is reported.**  Each process takes ``--repeats`` samples of each figure; a figure
  is the median of all its samples, shown with their min-max, and a ratio is the median of the
  rounds' ratios (each the ratio of the round's medians), shown with their min-max.
- **It checks itself.**  A ratio whose rounds stray more than ``--tolerance`` (15 %) from its
  median, or a figure that contradicts another of the same run (the closed loop faster than the
  env alone, random actions with their autoresets faster than trim-hold, ``light_info`` slower
  than the full info, CartPole's vector env slower per env at a larger N, ``SyncVectorEnv`` faster
  per env than the single env), is measured again in fresh rounds; if it persists it is marked
  *suspect* in the table (column "check") and in a warning, not printed as a plain result.
- **The host is named**: the CPU model, cores and logical CPUs, the vector ISA and LLVM's target,
  numba's version, its threading layer (asked after a parallel call in the measuring process) and
  thread count, the OpenMP wait policy, and the CPU time other processes took during the run.

Results go to ``results/bench_speed.json`` beside the exact configuration and every sample.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

Samples = dict[str, list[list[float]]]
"""Sample key -> one list of samples per round (a round is one fresh process per side)."""


PITCH_ENV = "otter_gym/TwinOtterPitch-v0"
WHOLE_AIRCRAFT_ENV = "otter_gym/TwinOtter-v0"
ENVS = {"TwinOtterPitch-v0": PITCH_ENV, "TwinOtter-v0": WHOLE_AIRCRAFT_ENV}
"""What ``--env`` takes, and the env id each name stands for."""
DEFAULT_SCENARIO = {PITCH_ENV: "standard", WHOLE_AIRCRAFT_ENV: "compound"}
"""Each env's suite to time unless ``--scenario`` says otherwise (the whole aircraft's dearest: two faults)."""
WHOLE_AIRCRAFT_OUTPUT = "results/bench_speed_TwinOtter-v0.json"
"""Where ``--env TwinOtter-v0`` writes its figures unless ``--output`` says otherwise."""
WHOLE_AIRCRAFT_RESET_N = 512
"""N of the whole aircraft's full-reset timing (a reset draws each row in Python, about 0.3 ms a row)."""


@dataclass
class SpeedConfig:
    """Configuration of the speed benchmark."""

    env: str = PITCH_ENV
    """The env timed (:data:`ENVS`)."""
    scenario: str = "standard"
    """Scenario suite used for this env's timings."""
    single_steps: int = 5_000
    """Steps timed for each single-env sample."""
    vector_sizes: tuple[int, ...] = (1, 64, 512, 4096)
    """Batch sizes N of the vector-env sweep (the largest also for light_info, the reset and the closed loop)."""
    vector_steps: int = 50
    """Steps timed per vector-env sample (at least 10 000 / N, so that a small N's sample is not a few ms)."""
    rounds: int = 5
    """Rounds: each a fresh process timing our figures and one timing the references."""
    repeats: int = 11
    """Samples of each figure in each process, taken in turn with its reference's (many short samples: on a
    noisy host the median of 11 pairs of 50 steps held within a few per cent from round to round, of 3 pairs
    of 200 steps not; the start-up figures take at most 5)."""
    tolerance: float = 0.15
    """A ratio's rounds may stray this far from its median; also the margin of the contradiction rules."""
    reruns: int = 1
    """Times a suspect figure is measured again (in ``rounds`` fresh rounds) before it is marked suspect."""
    layout: str = "paired"
    """How each round measures (:data:`LAYOUTS`)."""
    wait_policy: str = "inherit"
    """OMP_WAIT_POLICY of the measuring processes: inherit (this process's), passive or active."""
    closed_loop: bool = True
    """Also time the vector env with the reference policy in the loop (at the largest N)."""
    start_up: bool = True
    """Also time a fresh process's start-up and ``otter-gym demo``."""
    ppo: bool = False
    """Also time SB3 PPO training frames/s against Pendulum-v1 (slow: about a minute)."""
    ppo_steps: int = 16_384
    """PPO timesteps per PPO sample."""
    kernel_parts: bool = False
    """Also time the step kernel with each part removed (:mod:`experiments.kernel_parts`; about a minute)."""
    reset_scenario: str = "compound"
    """Scenario suite of the full-reset timing (the dearest to draw)."""
    output: str = "results/bench_speed.json"
    """Where to write the figures."""
    results: dict = field(default_factory=dict)


# -- what is measured ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Figure:
    """One row of the table: our sample key and, for a ratio, the reference's."""

    key: str
    label: str
    unit: str
    ours: str
    reference: str | None = None
    reference_label: str = ""
    ratio_text: str = ""
    """How the ratio reads, e.g. "CartPole's rate" (ours/reference of the unit: a rate or a time)."""
    vector: bool = False
    """A vector-env ratio (the ones the done-when of issue 31 is about)."""


def _vector_steps(cfg: SpeedConfig, n: int) -> int:
    return max(cfg.vector_steps, 10_000 // n)


def plan(cfg: SpeedConfig) -> tuple[list[Figure], dict[str, dict]]:
    """The figures and the jobs behind them (sample key -> job).

    A job's ``side`` is ``ours`` or ``reference``; its ``group`` names the jobs whose samples are
    taken in turn (a figure's and its reference's: one N of the vector env with CartPole at that N).
    """
    big = max(cfg.vector_sizes)
    jobs: dict[str, dict] = {}
    whole = cfg.env == WHOLE_AIRCRAFT_ENV

    def job(key: str, side: str, group: str, **spec: Any) -> str:
        jobs[key] = {"side": side, "group": group, "env_id": cfg.env, **spec}
        return key

    figs = [Figure("single", "single-env step (gym.make, scenario wrappers)", "µs",
                   job("ours_single", "ours", "single", kind="single", env="ours", scenario=cfg.scenario,
                       steps=cfg.single_steps),
                   job("cartpole_single", "reference", "single", kind="single", env="cartpole", steps=cfg.single_steps),
                   "CartPole-v1", "CartPole's time")]  # fmt: skip
    variants = [(n, actions, False) for n in cfg.vector_sizes for actions in ("hold", "random")]
    if not whole:  # (the whole aircraft has no light_info)
        variants += [(big, "hold", True), (big, "random", True)]
    for n, actions, light in variants:
        group, steps = f"N={n}", _vector_steps(cfg, n)
        key = job(f"ours_{actions}{'_light' if light else ''}_{n}", "ours", group, kind="vector", env="ours", n=n,
                  actions=actions, light=light, scenario=cfg.scenario, steps=steps)  # fmt: skip
        ref = job(f"cartpole_{n}", "reference", group, kind="vector", env="cartpole", n=n, steps=steps)
        what = "trim-hold" if actions == "hold" else "a fixed random action per row"
        figs.append(Figure(key[5:], f"vector env N={n}, {what}{', light_info' if light else ''}", "M steps/s", key,
                           ref, "CartPole native", "CartPole's rate", vector=True))  # fmt: skip
    figs.append(Figure("sync_64", "SyncVectorEnv of the single env, N=64", "M steps/s",
                       job("ours_sync_64", "ours", "single", kind="sync", n=64, scenario=cfg.scenario, steps=50)))
    n_reset = min(big, WHOLE_AIRCRAFT_RESET_N) if whole else big
    figs.append(Figure(f"reset_{n_reset}", f"full reset, N={n_reset} {cfg.reset_scenario} episodes, per "
                       "sub-environment", "µs",
                       job(f"ours_reset_{n_reset}", "ours", "reset", kind="reset", env="ours", n=n_reset,
                           scenario=cfg.reset_scenario),
                       job(f"cartpole_reset_{n_reset}", "reference", "reset", kind="reset", env="cartpole",
                           n=n_reset),
                       "CartPole native", "CartPole's time"))  # fmt: skip
    if cfg.closed_loop:  # sampled in turn with the open loop at that N (the pair one of the checks compares)
        law = "ppc-ftc (baselines.make)" if whole else "PPCFTC"
        figs.append(Figure(f"closed_loop_{big}", f"closed loop: vector env + {law}, N={big}", "M steps/s",
                           job(f"ours_closed_loop_{big}", "ours", f"N={big}", kind="closed_loop", n=big,
                               scenario=cfg.scenario, steps=_vector_steps(cfg, big))))  # fmt: skip
    return figs, jobs


# -- the measuring process (``--child``: a job list on stdin, the samples as JSON on stdout) -------------------


def _interleaved(*fns: Callable[[], float], repeats: int) -> list[list[float]]:
    """``repeats`` runs of each of ``fns``, taken in turn (a, b, a, b, ...): all runs, per function."""
    runs = [[fn() for fn in fns] for _ in range(repeats)]
    return [[r[k] for r in runs] for k in range(len(fns))]


def _hold_action() -> float:
    from otter_gym.dynamics import ActuatorParams
    from otter_gym.units import DEG

    return float(ActuatorParams().to_action(-1.5 * DEG))


def _time_single(env, hold: Callable[[Any], Any], steps: int) -> float:
    """Seconds per step of a single env (after 100 steps of warm-up), resetting where an episode ends;
    ``hold(obs)`` gives the action an episode holds from its first observation."""
    obs, _ = env.reset(seed=0)
    action = hold(obs)
    for k in range(steps + 100):
        if k == 100:
            t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            obs, _ = env.reset()
            action = hold(obs)
    return (time.perf_counter() - t0) / steps


def _time_vector(env, actions: np.ndarray | Callable[[Any], np.ndarray], steps: int) -> float:
    """Seconds per step of a vector env (after 10 steps of warm-up); ``actions``, or a function of the first
    observation giving them."""
    obs, _ = env.reset(seed=0)
    if callable(actions):
        actions = actions(obs)
    for _ in range(10):
        env.step(actions)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return (time.perf_counter() - t0) / steps


def _make_vector(job: dict):
    import gymnasium as gym

    if job["env"] == "cartpole":
        from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

        return CartPoleVectorEnv(num_envs=job["n"])
    import otter_gym  # noqa: F401  (registers the ids)

    if job.get("env_id", PITCH_ENV) == WHOLE_AIRCRAFT_ENV:
        return gym.make_vec(job["env_id"], num_envs=job["n"], vectorization_mode="vector_entry_point",
                            scenario=job["scenario"])  # fmt: skip
    return gym.make_vec(job["env_id"], num_envs=job["n"], vectorization_mode="vector_entry_point",
                        scenario=job["scenario"], light_info=job.get("light", False))  # fmt: skip


def _sample_fn(job: dict) -> tuple[Callable[[], float], Callable[[], None]]:
    """A function taking one sample of ``job`` in the job's unit (M steps/s or µs), and one closing its env."""
    import gymnasium as gym

    kind = job["kind"]
    whole = job.get("env_id", PITCH_ENV) == WHOLE_AIRCRAFT_ENV
    n_actions = 2
    if whole:  # each row's trim (its own drawn airspeed's): the observation's last action, after a reset
        from otter_gym.envs.sixdof_env import N_ACTIONS

        n_actions = N_ACTIONS

        def hold(obs):
            return np.array(obs[..., -N_ACTIONS:], dtype=np.float64)
    else:
        def hold(obs):
            return np.full((*obs.shape[:-1], 2), _hold_action())
    if kind == "single":
        import otter_gym

        if job["env"] == "cartpole":
            env, single_hold = gym.make("CartPole-v1"), (lambda obs: 1)
        else:
            env = gym.make(job["env_id"], scenario=job["scenario"])
            single_hold = (lambda obs: hold(obs).astype(np.float32))  # noqa: E731
        return (lambda: _time_single(env, single_hold, job["steps"]) * 1e6), env.close
    if kind == "vector":
        n = job["n"]
        env = _make_vector(job)
        if job["env"] == "cartpole":
            actions: Any = np.ones(n, dtype=np.int64)
        elif job["actions"] == "random":
            actions = np.random.default_rng(0).uniform(-1, 1, (n, n_actions))
        else:
            actions = hold
        return (lambda: n / _time_vector(env, actions, job["steps"]) / 1e6), env.close
    if kind == "sync":
        import otter_gym  # noqa: F401  (registers the ids)

        n = job["n"]
        env = gym.make_vec(job["env_id"], num_envs=n, vectorization_mode="sync", scenario=job["scenario"])
        return (lambda: n / _time_vector(env, lambda obs: hold(obs).astype(np.float32), job["steps"]) / 1e6), env.close
    if kind == "reset":
        env = _make_vector(job)
        env.reset(seed=0)

        def once() -> float:
            t0 = time.perf_counter()
            env.reset()
            return (time.perf_counter() - t0) / job["n"] * 1e6

        return once, env.close
    if kind == "closed_loop":
        n = job["n"]
        env = _make_vector({**job, "env": "ours"})
        if whole:
            import baselines

            policy = baselines.make("ppc-ftc", env)
        else:
            from otter_gym.policies import PPCFTC

            policy = PPCFTC(env)

        def run() -> float:
            obs, _ = env.reset(seed=0)
            for _ in range(10):
                obs, *_ = env.step(policy.predict(obs)[0])
            t0 = time.perf_counter()
            for _ in range(job["steps"]):
                obs, *_ = env.step(policy.predict(obs)[0])
            return n / ((time.perf_counter() - t0) / job["steps"]) / 1e6

        return run, env.close
    raise ValueError(f"unknown job kind {kind!r}")


def _other_threads_running() -> int:
    """How many threads of this process other than the calling one are running (Linux: /proc; else 0)."""
    me = threading.get_native_id()
    running = 0
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return 0
    for tid in tids:
        if int(tid) == me:
            continue
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:  # the thread ended
            continue
        running += stat[stat.rindex(")") + 2] == "R"  # the state follows the command name in parentheses
    return running


def quiesce(timeout_s: float = 0.5) -> float:
    """Wait until no other thread of this process runs (OpenMP's workers spin for a while after a
    parallel call, on the CPU the next timing needs); the seconds waited (``timeout_s`` at most)."""
    t0 = time.perf_counter()
    while _other_threads_running() and time.perf_counter() - t0 < timeout_s:
        time.sleep(0.0005)
    return time.perf_counter() - t0


def _after_quiet(fn: Callable[[], float], out: dict[str, Any]) -> Callable[[], float]:
    """``fn`` run after :func:`quiesce`, the longest wait kept in ``out["quiesce_max_s"]``."""

    def run() -> float:
        out["quiesce_max_s"] = max(out["quiesce_max_s"], quiesce())
        return fn()

    return run


def run_jobs(jobs: dict[str, dict], repeats: int, quiet: bool = True) -> dict[str, Any]:
    """Run the jobs in this process, group by group: a warm-up sample of each, then ``repeats`` samples
    of each taken in turn (a, b, a, b, ...), every sample after :func:`quiesce` unless not ``quiet``.
    Returns the samples, the longest wait for quiet, and the threading as this process has it."""
    out: dict[str, Any] = {"samples": {}, "quiesce_max_s": 0.0}
    groups: dict[str, list[str]] = {}
    for key, job in jobs.items():
        groups.setdefault(job.get("group", key), []).append(key)
    for keys in groups.values():
        if any(jobs[k]["kind"] == "ppo" for k in keys):
            out["samples"].update(bench_ppo(jobs[keys[0]], repeats))
            continue
        fns = {k: _sample_fn(jobs[k]) for k in keys}
        quieted = {k: _after_quiet(fn, out) if quiet else fn for k, (fn, _) in fns.items()}
        for fn in quieted.values():
            fn()  # warm-up: numba's cached kernels load, OpenMP's threads start, caches fill
        out["samples"].update(zip(keys, _interleaved(*quieted.values(), repeats=repeats)))
        for _, close in fns.values():
            close()
    out["threads"] = _threading_info()
    return out


def _threading_info() -> dict[str, Any]:
    """numba's threading as the measuring process has it (None where numba was not loaded)."""
    info: dict[str, Any] = {k: os.environ.get(k) for k in
                            ("NUMBA_NUM_THREADS", "NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    if "numba" in sys.modules:
        import llvmlite.binding as llvm
        import numba

        try:
            info["threading_layer"] = numba.threading_layer()
        except ValueError:  # no parallel function has run in this process
            info["threading_layer"] = None
        info["num_threads"] = numba.get_num_threads()
        info["llvm_cpu"] = llvm.get_host_cpu_name()
    return info


def _child() -> int:
    """The measuring process: ``{"jobs", "repeats", "quiet"}`` on stdin, :func:`run_jobs`' answer on stdout."""
    spec = json.loads(sys.stdin.read())
    print(json.dumps(run_jobs(spec["jobs"], spec["repeats"], spec.get("quiet", True))))
    return 0


def _spawn(jobs: dict[str, dict], repeats: int, env: dict[str, str], quiet: bool = True) -> dict[str, Any]:
    """:func:`run_jobs` in a fresh Python process with the environment ``env``."""
    spec = {"jobs": jobs, "repeats": repeats, "quiet": quiet}
    proc = subprocess.run([sys.executable, "-m", "experiments.bench_speed", "--child"], capture_output=True,
                          text=True, env=env, input=json.dumps(spec))  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"bench-speed measuring process failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


LAYOUTS = ("paired", "separate", "unquiet")
"""How a round measures: ``paired`` (default) one fresh process for both sides, a figure's samples
and its reference's taken in turn, each after :func:`quiesce`; ``separate`` one fresh process for
our figures and one for the references (the order alternating by round); ``unquiet`` paired without
the wait (how the benchmark measured before issue 31, kept to show what the wait does)."""


def measure_rounds(jobs: dict[str, dict], rounds: int, repeats: int, env: dict[str, str], layout: str = "paired",
                   log: Callable[[str], None] = lambda s: None) -> tuple[Samples, dict[str, Any]]:  # fmt: skip
    """``rounds`` rounds of the ``jobs`` in fresh processes laid out as ``layout`` (:data:`LAYOUTS`)."""
    samples: Samples = {}
    info: dict[str, Any] = {"quiesce_max_s": 0.0}
    for r in range(rounds):
        if layout == "separate":
            sides = [{k: j for k, j in jobs.items() if j["side"] == side} for side in ("ours", "reference")]
            parts = sides if r % 2 == 0 else sides[::-1]
        else:
            parts = [jobs]
        for part in parts:
            if not part:
                continue
            log(f"round {r + 1}/{rounds}: {len(part)} timings in a fresh process ({layout})")
            got = _spawn(part, repeats, env, quiet=layout != "unquiet")
            for key, values in got["samples"].items():
                samples.setdefault(key, []).append(values)
            info["quiesce_max_s"] = max(info["quiesce_max_s"], got["quiesce_max_s"])
            if got["threads"].get("threading_layer") or "threads" not in info:
                info["threads"] = got["threads"]
    return samples, info


# -- summaries and the self-check -------------------------------------------------------------------------------


def summary(values: Iterable[float]) -> dict[str, float]:
    """Median, min and max of ``values`` (and how many)."""
    v = np.asarray(list(values), dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def round_ratios(samples: Samples, ours: str, reference: str, paired: bool = True) -> list[float]:
    """Each round's ratio ours/reference: the median of the ratios of its pairs of samples (taken in
    turn, so a slow spell of the machine hits both of a pair) if ``paired``, else the ratio of the
    round's medians; with a single round, the ratio of each pair (its spread is the pairs')."""
    a, b = samples[ours], samples[reference]
    if len(a) == 1 and len(b) == 1:
        return [x / y for x, y in zip(a[0], b[0])]
    if paired:
        return [float(np.median(np.divide(x, y))) for x, y in zip(a, b)]
    return [float(np.median(x) / np.median(y)) for x, y in zip(a, b)]


def deviation(values: Iterable[float]) -> float:
    """How far the farthest of ``values`` lies from their median, as a fraction of it."""
    v = np.asarray(list(values), dtype=float)
    med = np.median(v)
    return float(np.max(np.abs(v / med - 1.0)))


def _median(samples: Samples, key: str) -> float | None:
    return float(np.median(np.concatenate(samples[key]))) if key in samples else None


def contradictions(samples: Samples, sizes: Iterable[int], tol: float) -> list[tuple[tuple[str, ...], str]]:
    """Figures of one run that cannot all be right: (the sample keys involved, why).

    Each rule is a relation that must hold between two figures of the same run whatever the host
    (margins of ``tol`` where the two may legitimately be close); a broken one means that a timing
    was disturbed, not that the code is fast or slow.
    """
    sizes = sorted(sizes)
    big = sizes[-1]
    med = {key: _median(samples, key) for key in samples}
    out: list[tuple[tuple[str, ...], str]] = []

    def rule(keys: tuple[str, ...], broken: Callable[..., bool], why: str) -> None:
        if all(med.get(k) is not None for k in keys) and broken(*(med[k] for k in keys)):
            out.append((keys, why))

    rule((f"ours_closed_loop_{big}", f"ours_hold_{big}"), lambda c, o: c >= o,
         f"the closed loop with the reference law at N={big} is as fast as the env alone or faster")
    for n in sizes:
        rule((f"ours_random_{n}", f"ours_hold_{n}"), lambda r, h: r > h * (1 + tol),
             f"N={n}: random actions (with their autoresets) faster than trim-hold")
    for actions in ("hold", "random"):
        rule((f"ours_{actions}_light_{big}", f"ours_{actions}_{big}"), lambda li, f: li < f * (1 - tol),
             f"N={big} {actions}: light_info slower than the full info")
    for a, b in itertools.pairwise(sizes):
        rule((f"cartpole_{b}", f"cartpole_{a}"), lambda rb, ra: rb < ra * (1 - tol),
             f"CartPole's vector env slower per env at N={b} than at N={a}")
    rule(("ours_sync_64", "ours_single"), lambda s, t: s > 1.0 / t * (1 + tol),
         "SyncVectorEnv of 64 faster per env than the single env alone")
    return out


def self_check(figs: list[Figure], samples: Samples, sizes: Iterable[int], tol: float,
               paired: bool = True) -> dict[str, list[str]]:  # fmt: skip
    """Figure key -> what is wrong with it (empty where nothing is): its ratio's spread over the rounds,
    and the contradictions it takes part in."""
    sizes = tuple(sizes)
    issues: dict[str, list[str]] = {f.key: [] for f in figs}
    for f in figs:
        if f.reference and f.ours in samples and f.reference in samples:
            d = deviation(round_ratios(samples, f.ours, f.reference, paired))
            if d > tol:
                issues[f.key].append(f"ratio spread: a round {d:.0%} from the median (> {tol:.0%})")
    by_key: dict[str, list[str]] = {}  # sample key -> the figures that show it (as ours or as reference)
    for f in figs:
        for k in (f.ours, f.reference):
            if k:
                by_key.setdefault(k, []).append(f.key)
    for keys, why in contradictions(samples, sizes, tol):
        for k in keys:
            for fig_key in by_key.get(k, []):
                if why not in issues[fig_key]:
                    issues[fig_key].append(why)
    return issues


def _jobs_of(fig_keys: Iterable[str], figs: list[Figure], jobs: dict[str, dict]) -> dict[str, dict]:
    """The jobs behind the figures ``fig_keys``, ours and the references' (what a rerun measures again)."""
    wanted = {k for f in figs if f.key in fig_keys for k in (f.ours, f.reference) if k}
    return {k: j for k, j in jobs.items() if k in wanted}


# -- optional parts: PPO (in its own process) and start-up --------------------------------------------------


def bench_ppo(job: dict, repeats: int) -> dict[str, list[float]]:
    """SB3 PPO frames/s on our env (DummyVecEnv of 8 light/full, native vector env of 8) and on Pendulum-v1,
    and the DummyVecEnv stepping alone, µs per frame; ``repeats`` interleaved samples of each (one process:
    no parallel kernel runs here, N = 8)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import otter_gym

    torch.set_num_threads(1)
    scenario = job["scenario"]

    def fps(venv) -> float:
        model = PPO("MlpPolicy", venv, n_steps=256, batch_size=512, n_epochs=4, seed=0, device="cpu", verbose=0)
        model.learn(2048)
        t0 = time.perf_counter()
        model.learn(job["steps"], reset_num_timesteps=False)
        return job["steps"] / (time.perf_counter() - t0)

    def native():
        from gymnasium.vector import AutoresetMode

        from baselines.learned.vec_adapter import Sb3VecEnv
        from otter_gym.envs import TwinOtterPitchVectorEnv

        return Sb3VecEnv(TwinOtterPitchVectorEnv(8, scenario=scenario, autoreset_mode=AutoresetMode.SAME_STEP))

    def dummy(light: bool):
        return make_vec_env(otter_gym.ENV_ID, n_envs=8, seed=0, env_kwargs={"scenario": scenario, "light_info": light})

    def stepping(venv, action_dim: int, steps: int = 2000) -> float:
        """µs per frame of the DummyVecEnv alone (no learning)."""
        venv.reset()
        act = np.zeros((venv.num_envs, action_dim), dtype=np.float32)
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(act)
        return (time.perf_counter() - t0) / (steps * venv.num_envs) * 1e6

    step_ours, step_pend = _interleaved(lambda: stepping(dummy(True), 2),
                                        lambda: stepping(make_vec_env("Pendulum-v1", n_envs=8, seed=0), 1),
                                        repeats=repeats)  # fmt: skip
    light, full, pend, nat = _interleaved(lambda: fps(dummy(True)), lambda: fps(dummy(False)),
                                          lambda: fps(make_vec_env("Pendulum-v1", n_envs=8, seed=0)),
                                          lambda: fps(native()), repeats=repeats)  # fmt: skip
    return {"ppo_light": light, "ppo_full": full, "ppo_pendulum": pend, "ppo_native": nat,
            "dummy_step": step_ours, "dummy_step_pendulum": step_pend}  # fmt: skip


PPO_FIGURES = [
    Figure("ppo_light", "SB3 PPO training, DummyVecEnv × 8, light_info", "frames/s", "ppo_light", "ppo_pendulum",
           "Pendulum-v1", "Pendulum's rate"),
    Figure("ppo_full", "the same with the full info", "frames/s", "ppo_full", "ppo_pendulum", "Pendulum-v1",
           "Pendulum's rate"),
    Figure("dummy_step", "that DummyVecEnv stepping alone, per frame", "µs", "dummy_step", "dummy_step_pendulum",
           "Pendulum-v1", "Pendulum's time"),
    Figure("ppo_native", "SB3 PPO training, native vector env × 8", "frames/s", "ppo_native", "ppo_pendulum",
           "Pendulum-v1", "Pendulum's rate"),
]  # fmt: skip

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

START_UP_FIGURES = [
    Figure("start_up", "a fresh process: import, env, reset, PPCFTC's first action", "s", "start_up"),
    Figure("demo", "otter-gym demo", "s", "demo"),
]


def bench_start_up(repeats: int, env: dict[str, str]) -> dict[str, list[float]]:
    """Seconds of a fresh process: import + env + reset + PPCFTC's first action; ``otter-gym demo``.
    The first run warms numba's on-disk cache if needed and is not counted."""

    def warm() -> float:
        out = subprocess.run([sys.executable, "-c", _WARM_START], capture_output=True, text=True, check=True, env=env)
        return float(out.stdout.strip().splitlines()[-1])

    def demo() -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.cli", "demo"], capture_output=True, check=True,
                       env={**env, "MPLBACKEND": "Agg"})  # fmt: skip
        return time.perf_counter() - t0

    warm()
    return {"start_up": [warm() for _ in range(repeats)], "demo": [demo() for _ in range(repeats)]}


# -- the host ------------------------------------------------------------------------------------------------------


def host_info() -> dict[str, Any]:
    """The CPU model, cores and logical CPUs, vector ISA and package versions (no numba import here)."""
    from importlib.metadata import PackageNotFoundError, version

    model, flags, cores = None, set(), set()
    phys = core = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                name, _, value = line.partition(":")
                name, value = name.strip(), value.strip()
                if name == "model name" and model is None:
                    model = value
                elif name == "flags" and not flags:
                    flags = set(value.split())
                elif name == "physical id":
                    phys = value
                elif name == "core id":
                    core = value
                    cores.add((phys, core))
    except OSError:  # not Linux
        pass

    def ver(pkg: str) -> str | None:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return None

    isa = next((x for x in ("avx512f", "avx2", "avx", "sse4_2") if x in flags), None)
    return {"cpu": model or platform.processor() or platform.machine(), "logical_cpus": os.cpu_count(),
            "cores": len(cores) or None, "vector_isa": isa, "python": platform.python_version(),
            "numba": ver("numba"), "numpy": ver("numpy"), "gymnasium": ver("gymnasium")}  # fmt: skip


def _cpu_busy_s() -> float | None:
    """Seconds of CPU time all processes have used since boot (/proc/stat: all but idle and iowait)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    guest = sum(fields[8:10]) if len(fields) > 9 else 0  # already counted in user and nice
    return (sum(fields) - idle - guest) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


# -- the run -----------------------------------------------------------------------------------------------------


def _child_env(cfg: SpeedConfig) -> dict[str, str]:
    """The measuring processes' environment: this one's, with the OpenMP wait policy asked for (set
    before the process starts, so before numba loads its threading layer)."""
    env = dict(os.environ)
    if cfg.wait_policy != "inherit":
        env["OMP_WAIT_POLICY"] = cfg.wait_policy.upper()
    return env


def run(cfg: SpeedConfig, log: Callable[[str], None] = lambda s: None) -> dict:
    """Measure, check and rerun; the results (figures, checks, host, every sample) as a dict."""
    t_wall, busy0, own0 = time.perf_counter(), _cpu_busy_s(), _own_cpu_s()
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    env = _child_env(cfg)
    figs, jobs = plan(cfg)
    paired = cfg.layout != "separate"
    samples, info = measure_rounds(jobs, cfg.rounds, cfg.repeats, env, cfg.layout, log)
    reruns: list[dict] = []
    for attempt in range(cfg.reruns):
        issues = self_check(figs, samples, cfg.vector_sizes, cfg.tolerance, paired)
        bad = [k for k, why in issues.items() if why]
        if not bad:
            break
        reruns.append({"attempt": attempt + 1, "figures": bad, "why": {k: issues[k] for k in bad}})
        log(f"rerun {attempt + 1}: {', '.join(bad)}")
        again, again_info = measure_rounds(_jobs_of(bad, figs, jobs), cfg.rounds, cfg.repeats, env, cfg.layout, log)
        samples.update(again)
        info["quiesce_max_s"] = max(info["quiesce_max_s"], again_info["quiesce_max_s"])
    if cfg.ppo:
        log("PPO (one process)")
        got = _spawn({"ppo": {"kind": "ppo", "side": "ours", "scenario": cfg.scenario, "steps": cfg.ppo_steps}},
                     cfg.repeats, env)  # fmt: skip
        samples.update({k: [v] for k, v in got["samples"].items()})
        figs += PPO_FIGURES
    if cfg.start_up:
        log("start-up")
        samples.update({k: [v] for k, v in bench_start_up(min(cfg.repeats, 5), env).items()})
        figs += START_UP_FIGURES
    issues = self_check(figs, samples, cfg.vector_sizes, cfg.tolerance, paired)
    res: dict[str, Any] = {"env": cfg.env, "scenario": cfg.scenario, "figures": {},
                           "host": host_info() | {"threads": info.get("threads", {})},
                           "layout": cfg.layout, "quiesce_max_s": info["quiesce_max_s"], "reruns": reruns}
    for f in figs:
        row: dict[str, Any] = {"label": f.label, "unit": f.unit, "ours": summary(np.concatenate(samples[f.ours])),
                               "vector": f.vector, "suspect": issues[f.key]}  # fmt: skip
        if f.reference:
            ratios = round_ratios(samples, f.ours, f.reference, paired)
            row["reference"] = summary(np.concatenate(samples[f.reference]))
            row["reference_label"], row["ratio_text"] = f.reference_label, f.ratio_text
            row["ratio"] = summary(ratios) | {"rounds": ratios}
        res["figures"][f.key] = row
    if cfg.kernel_parts:
        from experiments.kernel_parts import time_parts

        log("kernel parts (this process, one core)")
        res["kernel_parts"] = time_parts(cfg.scenario, n=max(cfg.vector_sizes), repeats=max(cfg.repeats, 5))
    wall = time.perf_counter() - t_wall
    busy1, own1 = _cpu_busy_s(), _own_cpu_s()
    others = None
    if busy0 is not None and busy1 is not None:
        # CPU time that neither this process nor its children used, as a share of all the CPUs' time
        others = max(0.0, (busy1 - busy0) - (own1 - own0)) / (wall * (os.cpu_count() or 1))
    res["load"] = {"load_average_at_start": load0, "others_cpu_share": others, "wall_s": wall}
    res["samples"] = samples
    cfg.results = res
    return res


# -- the table -----------------------------------------------------------------------------------------------------


def _num(x: float) -> str:
    """Three significant figures or so, without exponents (thousands grouped by a thin space)."""
    if abs(x) >= 1000:
        return f"{x:,.0f}".replace(",", " ")
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    return f"{x:.2f}" if abs(x) >= 0.1 else f"{x:.3f}"


def _spread(s: dict[str, float]) -> str:
    return f"{_num(s['median'])} ({_num(s['min'])}–{_num(s['max'])})"


def host_lines(res: dict) -> list[str]:
    """The host and the threading as the measuring processes had them, and the run's load."""
    h, t, load = res["host"], res["host"].get("threads", {}), res.get("load", {})
    layer = t.get("threading_layer") or "none (no parallel call)"
    lines = [f"host: {h['cpu']}, {h.get('cores') or '?'} cores / {h['logical_cpus']} logical CPUs, "
             f"vector ISA {h.get('vector_isa') or '?'} (LLVM target {t.get('llvm_cpu') or '?'}); Python {h['python']}, "
             f"numpy {h['numpy']}, Gymnasium {h['gymnasium']}",
             f"numba {h['numba']}: threading layer {layer}, {t.get('num_threads', '?')} threads "
             f"(NUMBA_NUM_THREADS={t.get('NUMBA_NUM_THREADS') or 'unset'}, "
             f"NUMBA_THREADING_LAYER={t.get('NUMBA_THREADING_LAYER') or 'unset'}, "
             f"OMP_WAIT_POLICY={t.get('OMP_WAIT_POLICY') or 'unset'}, "
             f"GOMP_SPINCOUNT={t.get('GOMP_SPINCOUNT') or 'unset'})"]  # fmt: skip
    if load.get("others_cpu_share") is not None:
        lines.append(f"load: other processes took {load['others_cpu_share']:.0%} of the CPUs during the run "
                     f"(load average {load.get('load_average_at_start', float('nan')):.2f} at its start), "
                     f"{load['wall_s']:.0f} s")  # fmt: skip
    return lines


def report(res: dict) -> str:
    """The run as Markdown: the host, the table (medians with min–max; ratios over the rounds) and the warnings."""
    lines = [f"env: {res.get('env', PITCH_ENV)}, scenario {res.get('scenario', '?')}", *host_lines(res), "",
             "| measurement | this env: median (min–max) | reference, same run: median (min–max) "
             "| ratio: median (min–max over rounds) "
             "| check |", "|---|---|---|---|---|"]  # fmt: skip
    warnings = []
    for key, f in res["figures"].items():
        ref = ratio = ""
        if "reference" in f:
            ref = f"{f['reference_label']} {_spread(f['reference'])}"
            r = f["ratio"]
            ratio = f"{_num(r['median'])}× {f['ratio_text']} ({_num(r['min'])}–{_num(r['max'])})"
        check = "ok" if not f["suspect"] else "**suspect**: " + "; ".join(f["suspect"])
        if f["suspect"]:
            warnings.append(f"warning: {key} ({f['label']}) is suspect: {'; '.join(f['suspect'])}")
        lines.append(f"| {f['label']}, {f['unit']} | {_spread(f['ours'])} | {ref} | {ratio} | {check} |")
    if "kernel_parts" in res:
        from experiments.kernel_parts import report as parts_report

        lines.append(parts_report(res["kernel_parts"], columns=5))
    others = res.get("load", {}).get("others_cpu_share")
    if others is not None and others > 0.05:
        warnings.append(f"warning: other processes took {others:.0%} of the CPUs: the machine was not idle, "
                        "and the figures (OpenMP's above all) may be off")  # fmt: skip
    for r in res.get("reruns", []):
        lines.append("")
        lines.append(f"rerun {r['attempt']} (fresh rounds) of: " + "; ".join(
            f"{k} ({', '.join(w)})" for k, w in r["why"].items()))  # fmt: skip
    return "\n".join(lines + (["", *warnings] if warnings else []))


# -- the command -----------------------------------------------------------------------------------------------------


def _at_least_one(text: str) -> int:
    """argparse type: an integer >= 1 (a count of repeats)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _fraction(text: str) -> float:
    """argparse type: a number in (0, 1) (a tolerance)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv == ["--child"]:  # a measuring process of a run (see _spawn)
        return _child()
    ap = argparse.ArgumentParser(prog="otter-gym bench-speed", description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", choices=sorted(ENVS), default="TwinOtterPitch-v0",
                    help="the env timed (default: %(default)s)")
    ap.add_argument("--scenario", default=None,
                    help="scenario suite to time (default: standard for the pitch env, compound for TwinOtter-v0)")
    ap.add_argument("--rounds", type=_at_least_one, default=SpeedConfig.rounds,
                    help="rounds, each a fresh process for our figures and one for the references "
                         "(default: %(default)s)")  # fmt: skip
    ap.add_argument("--repeats", type=_at_least_one, default=SpeedConfig.repeats,
                    help="samples of each figure per process (default: %(default)s)")
    ap.add_argument("--vector-steps", type=_at_least_one, default=SpeedConfig.vector_steps,
                    help="steps of each vector-env sample (at least 10 000 / N; default: %(default)s)")
    ap.add_argument("--tolerance", type=_fraction, default=SpeedConfig.tolerance,
                    help="how far a round's ratio may stray from the median before the figure is measured "
                         "again and then marked suspect (default: %(default)s)")  # fmt: skip
    ap.add_argument("--layout", choices=LAYOUTS, default=SpeedConfig.layout,
                    help="paired: both sides in one fresh process a round, in turn, each timing after the "
                         "process's other threads stopped running; separate: a process a side; unquiet: paired "
                         "without that wait (default: %(default)s)")  # fmt: skip
    ap.add_argument("--wait-policy", choices=("inherit", "passive", "active"), default=SpeedConfig.wait_policy,
                    help="OMP_WAIT_POLICY of the measuring processes (default: %(default)s)")
    ap.add_argument("--sizes", type=_at_least_one, nargs="+", default=SpeedConfig.vector_sizes, metavar="N",
                    help="batch sizes of the vector-env sweep (default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="fewer steps, sizes and rounds (a smoke run)")
    ap.add_argument("--ppo", action="store_true", help="also time SB3 PPO against Pendulum-v1")
    ap.add_argument("--kernel-parts", action="store_true",
                    help="also time the step kernel with each part removed (one core; about a minute)")
    ap.add_argument("--no-closed-loop", action="store_true", help="skip the vector env + PPCFTC closed-loop timing")
    ap.add_argument("--no-start-up", action="store_true", help="skip the fresh-process and demo timings")
    ap.add_argument("--output", default=SpeedConfig.output, help="JSON file of the results (default: %(default)s)")
    args = ap.parse_args(argv)
    env_id = ENVS[args.env]
    scenario = args.scenario if args.scenario is not None else DEFAULT_SCENARIO[env_id]
    output = args.output
    if env_id == WHOLE_AIRCRAFT_ENV:
        from otter_gym.envs.sixdof_env import SIXDOF_SCENARIOS

        if scenario not in SIXDOF_SCENARIOS:
            ap.error(f"--scenario: TwinOtter-v0's suites are {list(SIXDOF_SCENARIOS)}, got {scenario!r}")
        if args.ppo or args.kernel_parts:
            ap.error("--ppo and --kernel-parts time the pitch env only (TwinOtterPitch-v0)")
        if output == SpeedConfig.output:
            output = WHOLE_AIRCRAFT_OUTPUT
    cfg = SpeedConfig(env=env_id, scenario=scenario, rounds=args.rounds, repeats=args.repeats, tolerance=args.tolerance,
                      vector_steps=args.vector_steps,
                      layout=args.layout, wait_policy=args.wait_policy, ppo=args.ppo, kernel_parts=args.kernel_parts,
                      closed_loop=not args.no_closed_loop,
                      start_up=not args.no_start_up and env_id == PITCH_ENV,  # (the start-up is the pitch env's)
                      vector_sizes=tuple(sorted(set(args.sizes))), output=output)  # fmt: skip
    if args.quick:
        cfg.single_steps, cfg.vector_sizes, cfg.vector_steps, cfg.rounds, cfg.repeats = 2000, (1, 256), 20, 2, 1
    res = run(cfg, log=lambda s: print(s, file=sys.stderr, flush=True))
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
