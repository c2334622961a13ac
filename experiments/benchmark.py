"""``otter-gym benchmark``: every policy × every scenario suite → tables and plots.

Read top to bottom:

1. :class:`BenchmarkConfig` says what runs (policies, suites, episodes, the published seeds).
2. :func:`plan_jobs` cuts the work into independent jobs: (policy, suite, block of episodes).
3. :func:`run_job` scores one job through the batched vector env and writes its per-episode
   metrics atomically (temporary file, then rename) under ``<out>/jobs/``, with a checksum of
   the results and the job's fingerprint (configuration, code version of ``otter_gym`` and
   ``baselines``, a learned policy's model files).  A job whose file passes :func:`check_job`
   is not run again, so an interrupted benchmark resumes where it stopped and never leaves a
   half-written file; a file that fails (edited, corrupted, from other code or another model)
   is recomputed with a :class:`StaleJobWarning` naming it.
4. :func:`run_jobs` executes the missing jobs on local processes (``--workers``) or on a Ray
   cluster (``--backend ray``).  Local workers die with the benchmark (``PR_SET_PDEATHSIG`` on
   Linux, a watch on the parent's pid elsewhere); SIGTERM stops the workers at once.  One
   benchmark at a time per ``--out``: :func:`out_lock`.
5. :func:`aggregate` builds the tables (mean and 95 % confidence interval per policy × suite,
   and each policy's paired difference from ``ppc-ftc`` on the same episodes; markdown, CSV
   and the raw per-episode JSON) and :func:`make_plots` the figures.

Intervals (``docs/SCORING.md``): over episodes, Wilson for rates and Student-t
otherwise; a learned policy's (several training seeds) is a hierarchical bootstrap over seeds
and episodes (:func:`otter_gym.scoring.hierarchical_bootstrap`); the difference from the
reference is paired by episode seed (:func:`otter_gym.scoring.paired_difference`).  A
privileged policy (class attribute ``privileged = True``: the oracle) is the bound row, listed
first and labelled as such everywhere (:func:`policy_label`).

The published seeds: episode ``k`` of suite ``s`` uses seed ``TEST_SEEDS[s] + k``; they are
disjoint from the seeds used for training and validation of the learned policies.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.scoring import (
    BINARY_METRICS,
    METRICS,
    N_BOOT,
    UNIT_INTERVAL_METRICS,
    confidence_interval,
    hierarchical_bootstrap,
    metric_bounds,
    paired_difference,
)
from otter_gym.units import DEG

from .common import (
    atomic_write_json,
    atomic_write_text,
    canonical_json,
    check_out_folder,
    csv_text,
    markdown_table,
    provenance,
    symlog_error_axis,
)

SUITES = ("paper", "nominal", "loe", "stuck", "compound")
TEST_SEEDS = {"paper": 0, "nominal": 1_000_000, "loe": 2_000_000, "stuck": 3_000_000, "compound": 4_000_000}
"""First seed of each suite's test episodes (published; disjoint from training/validation)."""

TABLE_METRICS = (
    ("success", "success rate"),
    ("violation_fraction", "violation share"),
    ("worst_margin", "worst margin"),
    ("iae_deg_s", "IAE [° s]"),
    ("steady_state_error_deg", "steady |e| [°]"),
    ("post_fault_peak_deg", "post-fault peak [°]"),
    ("chatter_seg1_rad", "chatter seg1 [rad]"),
    ("saturation_fraction", "saturated share"),
    ("loss_of_control", "loss of control"),
)

REFERENCE = "ppc-ftc"
"""The policy every other is compared with, pairwise on the same episodes."""
FAULT_SUITES = ("loe", "stuck", "compound")
DIFF_METRICS = (("success", "success rate", "success"), ("iae_deg_s", "IAE [° s]", "IAE"),
                ("post_fault_peak_deg", "post-fault peak [°]", "peak"))  # fmt: skip
"""(metric, column label, short label of its Δ column): the paired differences from :data:`REFERENCE`."""


@dataclass
class BenchmarkConfig:
    """What the benchmark runs.  Saved next to the results."""

    policies: tuple[str, ...] = ()
    """Registry names; empty means every policy ``baselines.available()`` lists."""
    suites: tuple[str, ...] = SUITES
    """Scenario suites (the ``paper`` suite runs its six initial errors once each)."""
    episodes: int = 200
    """Episodes per policy and suite (not for ``paper``)."""
    block: int = 100
    """Episodes per job: the unit of parallelism, caching and resumption."""
    workers: int = 2
    """Local worker processes (each runs the env kernel single-threaded)."""
    backend: str = "local"
    """``local`` (processes on this machine) or ``ray``."""
    ray_address: str | None = None
    """``ray.init(address=...)``; None starts a local Ray instance."""
    out: str = "results/benchmark"
    """Output folder: ``jobs/`` cache, tables, raw JSON, figures."""
    plots: bool = True
    """Write the figures."""
    version: int = 2
    """Bump to invalidate cached jobs when the scoring or the physics changes (2: physical faults,
    post-fault hold of the scored envelope, fault-blind observations)."""
    seed_offset: int = 0
    """Added to every suite's first test seed (not the paper suite's): a fresh block of episodes,
    e.g. to check a tuning on episodes nobody has looked at.  0 gives the published tables."""
    extra: dict = field(default_factory=dict)

    def first_seed(self, suite: str) -> int:
        """The seed of episode 0 of ``suite`` (:data:`TEST_SEEDS` shifted by :attr:`seed_offset`)."""
        return TEST_SEEDS[suite] + (0 if suite == "paper" else self.seed_offset)


@dataclass(frozen=True)
class Job:
    """One unit of work: a block of episodes of one suite for one policy."""

    policy: str
    suite: str
    first_seed: int
    episodes: int
    options: tuple[tuple[str, float], ...] = ()
    """Reset options for every episode of the job (the paper's initial error)."""

    @property
    def key(self) -> str:
        opt = "".join(f"_{k}{v:+g}" for k, v in self.options)
        return f"{self.policy}/{self.suite}/seed{self.first_seed}_n{self.episodes}{opt}"

    def fingerprint(self, cfg: BenchmarkConfig) -> str:
        """What the cached result depends on: the job, ``cfg.version``, the code
        (:func:`code_version`) and a learned policy's model files (:func:`model_version`)."""
        blob = json.dumps([asdict(self), cfg.version, code_version(), model_version(self.policy)], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _code_roots() -> list[Path]:
    import baselines
    import otter_gym

    return [Path(otter_gym.__file__).resolve().parent, Path(baselines.__file__).resolve().parent]


_CODE_VERSION: str | None = None


def code_version() -> str:
    """The package version and a hash of every ``*.py`` under ``otter_gym/`` and ``baselines/``
    (computed once per process): a cached job from other code is not reused."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        import otter_gym

        h = hashlib.sha256(otter_gym.__version__.encode())
        for root in _code_roots():
            for path in sorted(root.rglob("*.py")):
                h.update(f"\0{root.name}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(path.read_bytes())
        _CODE_VERSION = f"{otter_gym.__version__}+{h.hexdigest()[:16]}"
    return _CODE_VERSION


_MODEL_HASHES: dict[tuple, str] = {}


def model_version(spec: str) -> str | None:
    """A hash of the model files a learned policy (``ppo@1``) loads; None for the others.

    Cached on the files' sizes and modification times, so a retrained model changes it."""
    import baselines

    name, _, seed = spec.partition("@")
    algo = getattr(baselines.resolve(name), "algo", None)
    if algo is None:
        return None
    from baselines.learned import POLICY_FILES, model_dir

    folder = model_dir(algo, int(seed) if seed else 0)
    files = [folder / f for f in POLICY_FILES]
    stamp = tuple((str(f), st.st_size, st.st_mtime_ns) if (st := _stat(f)) else (str(f), None) for f in files)
    if stamp not in _MODEL_HASHES:
        h = hashlib.sha256()
        for f in files:
            h.update(f"\0{f.name}\0".encode())
            h.update(f.read_bytes() if f.is_file() else b"<missing>")
        _MODEL_HASHES[stamp] = h.hexdigest()[:16]
    return _MODEL_HASHES[stamp]


def _stat(path: Path):
    try:
        return path.stat()
    except OSError:
        return None


def policy_variants(name: str) -> list[str]:
    """``["ppo@0", "ppo@1", ...]`` for a learned policy (one per shipped training seed), else ``[name]``."""
    import baselines

    obj = baselines.resolve(name.split("@")[0])
    if "@" in name or not hasattr(obj, "algo"):
        return [name]
    from baselines.learned import shipped_seeds

    return [f"{name}@{k}" for k in shipped_seeds(obj.algo)]


def is_privileged(name: str) -> bool:
    """True for a policy that reads what the others must not (``privileged = True``: the oracle)."""
    import baselines

    return bool(getattr(baselines.resolve(name.split("@")[0]), "privileged", False))


def policy_label(name: str) -> str:
    """The name shown in tables and legends: a privileged policy is marked as the bound row."""
    return f"{name} (privileged bound)" if is_privileged(name) else name


def order_policies(names: Iterable[str]) -> list[str]:
    """Privileged policies (the bound rows) first, then the others in the given order."""
    names = list(names)
    return [p for p in names if is_privileged(p)] + [p for p in names if not is_privileged(p)]


def make_policy(spec: str, env):
    """``baselines.make`` for ``name`` or ``name@seed`` (a learned policy's training seed)."""
    import baselines

    name, _, seed = spec.partition("@")
    return baselines.make(name, env, seed=int(seed)) if seed else baselines.make(name, env)


def plan_jobs(cfg: BenchmarkConfig, policies: Iterable[str]) -> list[Job]:
    jobs = []
    for policy in (v for p in policies for v in policy_variants(p)):
        for suite in cfg.suites:
            if suite == "paper":
                jobs += [Job(policy, suite, TEST_SEEDS[suite], 1, (("initial_error_deg", e0),))
                         for e0 in PAPER_OFFSETS_DEG]  # fmt: skip
                continue
            for start in range(0, cfg.episodes, cfg.block):
                n = min(cfg.block, cfg.episodes - start)
                jobs.append(Job(policy, suite, cfg.first_seed(suite) + start, n))
    return jobs


def job_path(cfg: BenchmarkConfig, job: Job) -> Path:
    return Path(cfg.out) / "jobs" / f"{job.key}.json"


JOB_FILE_KEYS = ("job", "fingerprint", "checksum", "results")
"""What a job file holds (and ``seconds``, the time it took)."""
FINITE_METRICS = ("success", "loss_of_control", "violation_fraction", "saturation_fraction", "worst_margin",
                  "iae_deg_s", "rmse_deg", "duration_s")  # fmt: skip
"""Metrics that are finite in every episode (the state is never non-finite, see the kernel); the
others may be infinite (``first_violation_s``: none) or NaN (``post_fault_peak_deg``: no fault)."""


class StaleJobWarning(UserWarning):
    """A cached job file was not used (it fails :func:`check_job`) and is recomputed."""


def results_checksum(results: list[dict]) -> str:
    """sha256 of the canonical JSON of a job's results (:func:`~experiments.common.canonical_json`)."""
    return hashlib.sha256(canonical_json(results).encode()).hexdigest()


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_results(job: Job, results) -> str | None:
    """Why ``results`` are not a valid result of ``job`` (None if they are): one dict per episode
    with every metric of :data:`~otter_gym.scoring.METRICS` (finite where
    :data:`FINITE_METRICS` says, 0/1 rates, shares in [0, 1]), the job's reset options, and the
    seeds of the job's block, each once."""
    if not isinstance(results, list):
        return f"its results are a JSON {type(results).__name__}, not a list of episodes"
    if len(results) != job.episodes:
        return f"it holds {len(results)} episodes, the job has {job.episodes}"
    for k, r in enumerate(results):
        if not isinstance(r, dict):
            return f"episode {k} is a JSON {type(r).__name__}, not an object"
        missing = [m for m in (*METRICS, "seed", *(o for o, _ in job.options)) if m not in r]
        if missing:
            return f"episode {k} lacks {missing}"
        for m in METRICS:
            v = r[m]
            if not _is_number(v):
                return f"episode {k}: {m} is {v!r}, not a number"
            if m in FINITE_METRICS and not math.isfinite(v):
                return f"episode {k}: {m} is {v!r}, must be finite"
            if m in BINARY_METRICS and v not in (0, 1):
                return f"episode {k}: {m} is {v!r}, must be 0 or 1"
            if m in UNIT_INTERVAL_METRICS and not 0.0 <= v <= 1.0:
                return f"episode {k}: {m} is {v!r}, must be in [0, 1]"
        for o, value in job.options:
            if r[o] != value:
                return f"episode {k}: {o} is {r[o]!r}, the job's is {value!r}"
    seeds = [r["seed"] for r in results]
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        return "an episode seed is not an integer"
    expected = list(range(job.first_seed, job.first_seed + job.episodes))
    if len(set(seeds)) != len(seeds):
        return f"episode seeds repeat: {sorted(s for s in set(seeds) if seeds.count(s) > 1)}"
    if sorted(seeds) != expected:
        return f"its seeds are not the job's block {job.first_seed}..{expected[-1]}"
    return None


def check_job(cfg: BenchmarkConfig, job: Job, data) -> str | None:
    """Why the parsed job file ``data`` must not be used for ``job`` (None if it can): not an
    object with :data:`JOB_FILE_KEYS`, another job, another fingerprint (configuration, code,
    model), results that do not match their checksum, or results that fail :func:`check_results`."""
    if not isinstance(data, dict):
        return f"it is a JSON {type(data).__name__}, not an object"
    missing = [k for k in JOB_FILE_KEYS if k not in data]
    if missing:
        return f"it lacks {missing} (written by an older version?)"
    if data["job"] != json.loads(canonical_json(asdict(job))):
        return f"it is for another job: {data['job']!r}"
    expected = job.fingerprint(cfg)
    if data["fingerprint"] != expected:
        return (f"it was computed with another configuration, code version or model (fingerprint "
                f"{data['fingerprint']!r}, now {expected!r})")  # fmt: skip
    if data["checksum"] != results_checksum(data["results"]):
        return "its results do not match their checksum (edited or corrupted)"
    return check_results(job, data["results"])


def _read_job(cfg: BenchmarkConfig, job: Job) -> tuple[list[dict] | None, str | None]:
    """``(results, None)``, or ``(None, why)`` when the file is missing (``why`` None) or fails."""
    path = job_path(cfg, job)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None, None
    except (OSError, UnicodeDecodeError) as exc:
        return None, f"unreadable ({exc})"
    try:
        data = json.loads(text)
    except ValueError as exc:
        return None, f"not valid JSON ({exc})"
    why = check_job(cfg, job, data)
    return (None, why) if why else (data["results"], None)


def load_job(cfg: BenchmarkConfig, job: Job, warn: bool = False) -> list[dict] | None:
    """The cached results of ``job``, or None if its file is missing or fails :func:`check_job`
    (with ``warn``, a :class:`StaleJobWarning` naming the file and why)."""
    results, why = _read_job(cfg, job)
    if why and warn:
        warnings.warn(f"{job_path(cfg, job)}: {why}; recomputing it", StaleJobWarning, stacklevel=2)
    return results


def write_job(cfg: BenchmarkConfig, job: Job, results: list[dict], seconds: float | None = None) -> Path:
    """Write ``job``'s results atomically with its fingerprint and their checksum."""
    results = json.loads(canonical_json(results))  # what reading the file back gives
    return atomic_write_json(job_path(cfg, job), {
        "job": asdict(job), "fingerprint": job.fingerprint(cfg), "seconds": seconds,
        "checksum": results_checksum(results), "results": results})  # fmt: skip


def run_job(job: Job, cfg: BenchmarkConfig) -> str:
    """Score one job and write it atomically; returns the file written."""
    from otter_gym.evaluation import evaluate

    t0 = time.perf_counter()
    results = evaluate(lambda env: make_policy(job.policy, env), job.suite, job.episodes, job.first_seed,
                       num_envs=job.episodes, options=dict(job.options) or None, progress=False)  # fmt: skip
    for r in results:
        r.update(dict(job.options))
    why = check_results(job, json.loads(canonical_json(results)))
    if why:  # it would never be accepted from the cache: a scoring bug, say so now
        raise RuntimeError(f"job {job.key}: the computed results fail the job-file check: {why}")
    return str(write_job(cfg, job, results, time.perf_counter() - t0))


WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
"""Each worker computes on one thread: the parallelism is across jobs.  (Two workers whose torch
and numba thread pools spin-wait on each other's cores ran a one-episode job 30× slower.)"""


PARENT_POLL_S = 0.5
"""How often a worker checks that the benchmark that started it is still alive."""


def _worker_init(parent_pid: int | None = None) -> None:
    """Set up a worker: one thread, and death with ``parent_pid`` (:func:`die_with_parent`)."""
    os.environ.update(WORKER_ENV)
    if parent_pid is not None:
        die_with_parent(parent_pid)


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` (its parent) ends, even by SIGKILL.

    On Linux the kernel sends SIGTERM (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread
    polls ``os.getppid()`` (a child whose parent died is adopted by another process).  A parent
    that died before this ran is caught by the first check.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # no prctl: the watch below still works
            pass
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="otter-gym-parent-watch", daemon=True).start()


class Terminated(SystemExit):
    """Raised in the benchmark's main thread on SIGTERM: the workers are stopped, then it exits 128 + 15."""


_SIGTERM_DEFERRED: dict[str, bool] = {"deferring": False, "pending": False}
"""While the pool starts its workers a SIGTERM is held back: raised in the middle of writing a
spawned worker's start-up data, it left that worker reading a closed pipe (an EOFError traceback
on stderr, and a worker the pool did not know yet to stop)."""


def _on_sigterm(signum, frame):
    if _SIGTERM_DEFERRED["deferring"]:
        _SIGTERM_DEFERRED["pending"] = True
        return
    raise Terminated(128 + signum)


def _stop_workers(pool) -> None:
    """Cancel the queued jobs and end the running ones now (they are recomputed on the next run)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(5.0)
        if p.is_alive():
            p.kill()
            p.join(1.0)
    if manager is not None:
        manager.join(5.0)  # it sees the workers gone and closes the queues


def _run_pool(cfg: BenchmarkConfig, todo: list[Job], bar) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # fresh interpreters: NUMBA_NUM_THREADS takes effect
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        pool = ProcessPoolExecutor(cfg.workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),))
        futures = []
        try:
            _SIGTERM_DEFERRED.update(deferring=in_main, pending=False)
            try:
                futures = [pool.submit(run_job, j, cfg) for j in todo]  # (the first submit starts the workers)
            finally:
                _SIGTERM_DEFERRED["deferring"] = False
            if _SIGTERM_DEFERRED["pending"]:
                raise Terminated(128 + signal.SIGTERM)
            for f in as_completed(futures):
                f.result()
                bar.update(1)
        except Exception:  # a job failed: the others still running finish and are kept
            for f in futures:
                f.cancel()
            pool.shutdown(wait=True)
            raise
        except BaseException as exc:  # Ctrl-C, SIGTERM: stop now
            _stop_workers(pool)
            if isinstance(exc, Terminated):
                print(f"\notter-gym benchmark: terminated (SIGTERM); workers stopped; finished jobs are kept in "
                      f"{Path(cfg.out) / 'jobs'}", file=sys.stderr)  # fmt: skip
            raise
        pool.shutdown(wait=True)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


LOCK_NAME = ".benchmark.lock"
"""The lock file in ``--out`` held while a benchmark runs there (:func:`out_lock`)."""
_HELD_LOCKS: dict[str, int] = {}


@contextlib.contextmanager
def out_lock(out: str | Path) -> Iterator[None]:
    """Hold ``<out>/.benchmark.lock`` (``fcntl.flock``, not blocking) while the block runs;
    ``ValueError`` if another benchmark holds it.  Re-entrant within a process; the kernel
    releases it when the process ends, however it ends.  (No locking where ``fcntl`` is missing.)"""
    path = Path(out) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    if key in _HELD_LOCKS:
        _HELD_LOCKS[key] += 1
        try:
            yield
        finally:
            _HELD_LOCKS[key] -= 1
        return
    try:
        import fcntl
    except ImportError:
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 64).decode(errors="replace").strip()
            raise ValueError(f"another benchmark is running on {out} (it holds {path}"
                             + (f", pid {holder}" if holder else "")
                             + "); wait for it to finish or give another --out") from None  # fmt: skip
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _HELD_LOCKS[key] = 1
        try:
            yield
        finally:
            del _HELD_LOCKS[key]
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def run_jobs(cfg: BenchmarkConfig, jobs: list[Job], progress: bool = True) -> list[Job]:
    """Run the jobs whose cached result is missing or fails :func:`check_job` (warning which);
    returns the jobs that were run.  Holds :func:`out_lock` on ``cfg.out`` meanwhile."""
    with out_lock(cfg.out):
        return _run_jobs(cfg, jobs, progress)


def _run_jobs(cfg: BenchmarkConfig, jobs: list[Job], progress: bool) -> list[Job]:
    from tqdm.auto import tqdm

    todo = [j for j in jobs if load_job(cfg, j, warn=True) is None]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="benchmark jobs", disable=not progress)
    if not todo:
        bar.close()
        return []
    if cfg.backend == "ray":
        import ray

        ray.init(address=cfg.ray_address, ignore_reinit_error=True, include_dashboard=False,
                 runtime_env={"env_vars": WORKER_ENV})  # fmt: skip
        remote = ray.remote(num_cpus=1)(run_job)
        pending = {remote.remote(j, cfg): j for j in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ray.get(done[0])
            pending.pop(done[0])
            bar.update(1)
    elif cfg.backend == "local" and cfg.workers <= 1:
        for j in todo:
            run_job(j, cfg)
            bar.update(1)
    elif cfg.backend == "local":
        _run_pool(cfg, todo, bar)
    else:
        raise ValueError(f"backend must be 'local' or 'ray', got {cfg.backend!r}")
    bar.close()
    return todo


def _finite_mean(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def _value(r: dict, metric: str) -> float:
    return math.nan if r.get(metric) is None else float(r[metric])


def episode_key(r: dict) -> tuple:
    """What identifies an episode across policies: its seed (and the paper suite's initial error)."""
    return (r["seed"], r.get("initial_error_deg"))


def _by_seed(res: list[dict]) -> dict[int | None, list[dict]]:
    out: dict[int | None, list[dict]] = {}
    for r in res:
        out.setdefault(r["training_seed"], []).append(r)
    return out


def _seed_matrix(res: list[dict], metric: str) -> tuple[np.ndarray, list[tuple]]:
    """``(values, keys)``: the metric per training seed (rows) and episode (columns, ``keys``)."""
    groups = list(_by_seed(res).values())
    keys = [episode_key(r) for r in groups[0]]
    rows = []
    for g in groups:
        vals = {episode_key(r): _value(r, metric) for r in g}
        if set(vals) != set(keys) or len(vals) != len(g):
            raise ValueError("the training seeds of a learned policy were not scored on the same episodes")
        rows.append([vals[k] for k in keys])
    return np.array(rows, dtype=np.float64), keys


def _widen_to_wilson(c: tuple[float, float, float], n: int) -> tuple[float, float, float]:
    """A rate's bootstrap interval, widened to at least the Wilson interval of ``n`` episodes.

    A bootstrap cannot widen a sample without variation: a learned policy that succeeds on
    every episode of every seed would get [1, 1].  Its rate is not better known than that of
    a policy flown once on the same ``n`` episodes, whose Wilson interval is the floor.
    """
    mean, lo, hi = c
    if math.isnan(mean) or n < 1:
        return c
    k = round(mean * n)
    _, wlo, whi = confidence_interval([1.0] * k + [0.0] * (n - k), binary=True)
    return (mean, min(lo, wlo), max(hi, whi))


def aggregate(cfg: BenchmarkConfig, jobs: list[Job]) -> dict:
    """Per policy × suite: mean and 95 % CI of every metric, the paired differences from
    :data:`REFERENCE`, plus the raw episodes.

    A policy with one set of episodes gets :func:`~otter_gym.scoring.confidence_interval`
    over them (Wilson for rates, Student-t otherwise).  A learned policy's training seeds
    (``ppo@0``, ``ppo@1``, ...) are pooled under its name: the mean is over all their
    episodes and the interval a hierarchical bootstrap (seeds, then episodes within each
    seed: :func:`~otter_gym.scoring.hierarchical_bootstrap`); ``per_seed`` keeps each seed's
    own mean; a rate's interval is widened to at least the Wilson interval over one seed's
    episodes (:func:`_widen_to_wilson`).  ``vs_reference`` holds, for the metrics of :data:`DIFF_METRICS`, the mean
    difference from the reference on the same episodes with its paired-bootstrap interval
    (:func:`~otter_gym.scoring.paired_difference`; the reference itself has none).  Policies
    are ordered by :func:`order_policies` (the privileged bound rows first).
    """
    raw: dict[str, dict[str, list[dict]]] = {}
    for j in jobs:
        res, why = _read_job(cfg, j)
        if res is None:
            raise RuntimeError(f"job {j.key} has no usable result ({why or 'no file'}: {job_path(cfg, j)}); "
                               "run the benchmark to completion first")  # fmt: skip
        name, _, seed = j.policy.partition("@")
        for r in res:
            r.setdefault("training_seed", int(seed) if seed else None)
        raw.setdefault(name, {}).setdefault(j.suite, []).extend(res)
    raw = {p: raw[p] for p in order_policies(raw)}
    summary: dict = {}
    for policy, suites in raw.items():
        for suite, res in suites.items():
            seeds = sorted({r["training_seed"] for r in res if r["training_seed"] is not None})
            cell: dict = {"episodes": len(res), "training_seeds": seeds}
            groups = _by_seed(res)
            for metric, _ in TABLE_METRICS:
                if seeds:
                    per_seed = [[_value(r, metric) for r in groups[s]] for s in seeds]
                    cell[metric] = hierarchical_bootstrap(per_seed, bounds=metric_bounds(metric))
                    if metric in BINARY_METRICS:
                        cell[metric] = _widen_to_wilson(cell[metric], min(len(v) for v in per_seed))
                    cell.setdefault("per_seed", {})[metric] = [_finite_mean(v) for v in per_seed]
                else:
                    cell[metric] = confidence_interval([_value(r, metric) for r in res],
                                                       binary=metric in BINARY_METRICS, bounds=metric_bounds(metric))
            ref = raw.get(REFERENCE, {}).get(suite)
            if ref is not None and policy != REFERENCE:
                cell["vs_reference"] = {}
                for metric, _, _ in DIFF_METRICS:
                    a, keys_a = _seed_matrix(res, metric)
                    b, keys_b = _seed_matrix(ref, metric)
                    cell["vs_reference"][metric] = paired_difference(a, b, keys_a, keys_b)
            summary.setdefault(policy, {})[suite] = cell
    return {"summary": summary, "raw": raw, "reference": REFERENCE,
            "privileged": [p for p in raw if is_privileged(p)]}  # fmt: skip


def _cell(c: tuple[float, float, float], digits: int = 3) -> str:
    mean, lo, hi = c
    return "—" if math.isnan(mean) else f"{mean:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def _signed(x: float, decimals: int) -> str:
    text = f"{x:+.{decimals}f}"
    if float(text) == 0.0:
        text = f"{0.0:+.{decimals}f}"  # no "-0.000"
    return text.replace("-", "\N{MINUS SIGN}")


def diff_cell(c: tuple[float, float, float] | None) -> str:
    """A paired difference as ``+0.010 [−0.005, +0.025]``: signed, the same decimals for all three
    numbers, enough for two significant digits of the interval's width (of the largest number if
    the interval has none); ``—`` when there is none."""
    if c is None or math.isnan(c[0]):
        return "—"
    finite = [v for v in c if math.isfinite(v)]
    width = max(finite) - min(finite)
    top = max(abs(v) for v in finite)
    if width > 0:
        decimals = 1 - math.floor(math.log10(width))
    else:
        decimals = 3 if top == 0 else 2 - math.floor(math.log10(top))
    decimals = min(6, max(0, decimals))
    lo, hi = (_signed(v, decimals) if math.isfinite(v) else "—" for v in c[1:])
    return f"{_signed(c[0], decimals)} [{lo}, {hi}]"


def headline_tables(cfg: BenchmarkConfig, agg: dict) -> str:
    """Success rate per policy × suite; then, per fault suite, success, IAE, post-fault peak and
    chatter with each policy's paired difference from :data:`REFERENCE` on the same episodes."""
    summ = agg["summary"]
    suites = [s for s in cfg.suites if any(s in summ[p] for p in summ)]
    rows = [[policy_label(p)] + [_cell(summ[p][s]["success"]) if s in summ[p] else "—" for s in suites]
            for p in summ]  # fmt: skip
    md = "Success rate (no step outside the envelope, no loss of control), mean [95 % CI]:\n\n"
    md += markdown_table(["policy", *suites], rows)
    paired = REFERENCE in summ
    for s in (s for s in suites if s in FAULT_SUITES):
        header, rows = ["policy"], []
        for _, label, short in DIFF_METRICS:
            header += [label] + ([f"Δ {short} vs {REFERENCE}"] if paired else [])
        header.append("chatter seg1 [rad]")
        for p in summ:
            if s not in summ[p]:
                continue
            cell = summ[p][s]
            row = [policy_label(p)]
            for metric, _, _ in DIFF_METRICS:
                row.append(_cell(cell[metric]))
                if paired:
                    row.append(diff_cell(cell.get("vs_reference", {}).get(metric)))
            row.append(_cell(cell["chatter_seg1_rad"]))
            rows.append(row)
        what = (f"; Δ: mean difference from {REFERENCE} on the same episodes [95 % CI, paired bootstrap] "
                "(higher success and lower IAE and peak are better)" if paired else "")  # fmt: skip
        md += (f"\n\nSuite `{s}` ({cfg.episodes} episodes, the same for every policy and training seed), "
               f"mean [95 % CI]{what}:\n\n"
               + markdown_table(header, rows))  # fmt: skip
    return md


def tables(cfg: BenchmarkConfig, agg: dict) -> tuple[str, str]:
    """Every metric of every policy × suite: markdown (mean [95 % CI]) and CSV (means, plus the
    paired differences from :data:`REFERENCE` with their intervals)."""
    header = ["policy", "suite", "episodes"] + [label for _, label in TABLE_METRICS]
    diff_header = [f"Δ {short} vs {REFERENCE}{end}" for _, _, short in DIFF_METRICS for end in ("", " low", " high")]
    csv_header = ["policy", "privileged", "suite", "episodes", *header[3:], *diff_header]
    rows_md, rows_csv = [], []
    for policy, suites in agg["summary"].items():
        for suite in cfg.suites:
            if suite not in suites:
                continue
            cell = suites[suite]
            md = [policy_label(policy), suite, cell["episodes"]]
            cs = [policy, int(is_privileged(policy)), suite, cell["episodes"]]
            for metric, _ in TABLE_METRICS:
                md.append(_cell(cell[metric]))
                cs.append(f"{cell[metric][0]:.6g}")
            diffs = cell.get("vs_reference", {})
            cs += [f"{v:.6g}" if m in diffs else "" for m, _, _ in DIFF_METRICS for v in diffs.get(m, (0, 0, 0))]
            rows_md.append(md)
            rows_csv.append(cs)
    md = markdown_table(header, rows_md)
    seeded = [(p, s, c) for p, suites in agg["summary"].items() for s, c in suites.items() if c["training_seeds"]]
    if seeded:
        seeds = sorted({k for _, _, c in seeded for k in c["training_seeds"]})
        rows = [[policy_label(p), s] + [f"{dict(zip(c['training_seeds'], c['per_seed']['success']))[k]:.3g}"
                          if k in c["training_seeds"] else "—" for k in seeds] for p, s, c in seeded]  # fmt: skip
        md += "\n\nLearned policies, success rate per training seed:\n\n" + markdown_table(
            ["policy", "suite"] + [f"seed {k}" for k in seeds], rows)
    return md, csv_text(csv_header, rows_csv)


def policy_colors(policies: list[str]) -> dict[str, tuple]:
    """One colour per policy, the same in every figure (tab20: ten hues, light and dark)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    order = [2 * i for i in range(10)] + [2 * i + 1 for i in range(10)]  # the dark shades first
    return {p: cmap(order[k % 20]) for k, p in enumerate(policies)}


def make_plots(cfg: BenchmarkConfig, agg: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(cfg.out)
    policies = list(agg["summary"])
    suites = [s for s in cfg.suites if any(s in agg["summary"][p] for p in policies)]
    paths = []
    colors = policy_colors(policies)
    # success and violation share per suite
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(suites))
    for k, p in enumerate(policies):
        for ax, metric in zip(axes, ("success", "violation_fraction"), strict=True):
            cells = [agg["summary"][p].get(s, {}).get(metric, (np.nan, np.nan, np.nan)) for s in suites]
            means = np.array([c[0] for c in cells])
            errs = np.array([[c[0] - c[1] for c in cells], [c[2] - c[0] for c in cells]])
            ax.bar(x + k * width, means, width, yerr=np.nan_to_num(errs), capsize=2, label=policy_label(p),
                   color=colors[p])  # fmt: skip
    for ax, title in zip(axes, ("success rate (95 % CI)", "share of steps outside the envelope"), strict=True):
        ax.set_xticks(x + width * (len(policies) - 1) / 2, suites)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    ncol = min(len(policies), 7)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    rows = -(-len(policies) // ncol)
    fig.tight_layout(rect=(0, 0.05 * rows + 0.02, 1, 1))
    paths.append(out / "success_violation.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # distributions of IAE and post-fault peak on the fault suites
    fault_suites = [s for s in suites if s in FAULT_SUITES]
    if fault_suites:
        fig, axes = plt.subplots(2, len(fault_suites), figsize=(4 * len(fault_suites), 6), squeeze=False)
        for c, s in enumerate(fault_suites):
            for r, metric in enumerate(("iae_deg_s", "post_fault_peak_deg")):
                data = []
                for p in policies:
                    vals = np.array([e[metric] for e in agg["raw"][p].get(s, [])], dtype=float)
                    data.append(vals[np.isfinite(vals)])
                ax = axes[r, c]
                ax.boxplot(data, tick_labels=[policy_label(p) for p in policies], showfliers=True)
                ax.set_yscale("log")
                ax.set_title(f"{s}: {metric}", fontsize=9)
                ax.tick_params(axis="x", rotation=45, labelsize=7)
                ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / "distributions.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    paths.append(plot_trajectories(cfg, policies))
    return paths


def plot_trajectories(cfg: BenchmarkConfig, policies: list[str]) -> Path:
    """Error in the envelope for one compound test episode and one paper case, per policy."""
    import gymnasium as gym
    import matplotlib.pyplot as plt

    import baselines
    import otter_gym
    from otter_gym.evaluation import rollout

    cases = [("paper", TEST_SEEDS["paper"], {"initial_error_deg": -15.0}),
             ("compound", TEST_SEEDS["compound"], None)]  # fmt: skip
    fig, axes = plt.subplots(1, len(cases), figsize=(12, 4), squeeze=False)
    colors = policy_colors(policies)
    for ax, (suite, seed, opts) in zip(axes[0], cases, strict=True):
        env = gym.make(otter_gym.ENV_ID, scenario=suite)
        rec = None
        for p in policies:
            rec = rollout(baselines.make(p, env), env, seed=seed, options=opts)
            ax.plot(rec.time, rec.error / DEG, lw=1, label=policy_label(p), color=colors[p])
        ax.fill_between(rec.time, rec.bound_lower / DEG, rec.bound_upper / DEG, color="tab:green", alpha=0.15,
                        label="scored envelope")  # fmt: skip
        for tf in rec.fault_onsets:
            ax.axvline(tf, color="darkred", ls=":", lw=1)
        symlog_error_axis(ax)
        ax.set_title(f"{suite}, seed {seed}" + (f", {opts}" if opts else ""), fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("e [deg] (symlog)")
        ax.grid(alpha=0.3)
        env.close()
    axes[0, 0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(cfg.out) / "trajectories.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def envelope_statement(suites: Iterable[str]) -> str:
    """The scored envelope of the suites in words, from their :class:`~otter_gym.scenarios.EnvelopeSpec`
    (once if they share it, else per suite)."""
    from otter_gym.scenarios import get_scenario

    groups: dict = {}
    for s in suites:
        groups.setdefault(get_scenario(s).envelope, []).append(s)
    if len(groups) == 1:
        return f"Scored envelope (every suite): {next(iter(groups)).describe()}."
    return "Scored envelopes: " + "; ".join(f"{', '.join(ss)}: {env.describe()}" for env, ss in groups.items()) + "."


def benchmark_header(cfg: BenchmarkConfig, agg: dict, cmd: str) -> str:
    """What the tables are: the command, the episodes and seeds, the intervals, the envelope."""
    summ = agg["summary"]
    learned = {p: sorted({k for c in suites.values() for k in c["training_seeds"]}) for p, suites in summ.items()}
    learned = {p: k for p, k in learned.items() if k}
    seeds = {s: cfg.first_seed(s) for s in cfg.suites}
    text = (f"Generated by `{cmd.strip()}`; {cfg.episodes} episodes per suite (paper: its six initial errors), "
            f"seeds {seeds}. Mean [95 % CI] over the episodes: Wilson score interval for rates, Student-t "
            "otherwise")  # fmt: skip
    if learned:
        who = ", ".join(f"{p}: {len(k)} training seed{'s' * (len(k) != 1)}" for p, k in learned.items())
        text += (f"; learned policies ({who}): mean over all episodes of all their training seeds, interval from a "
                 "hierarchical bootstrap (resample the training seeds, then the episodes within each; percentile "
                 f"interval of {N_BOOT} resamples; for rates at least the Wilson interval of one seed's episodes)")
    text += "."
    if REFERENCE in summ:
        text += (f" Δ vs {REFERENCE}: paired difference on the same episodes (matched by seed), percentile bootstrap "
                 f"of the mean difference over episodes ({N_BOOT} resamples"
                 + ("; learned policies: training seeds resampled too" if learned else "")
                 + "); an episode where either value is undefined (no fault: no post-fault peak) is left out; "
                 "a Δ success of +0.000 [+0.000, +0.000] means no episode that one of the two failed and the other "
                 "did not, not that the rates are known exactly (see their own intervals).")
    bound = [p for p in summ if is_privileged(p)]
    if bound:
        text += (f" {', '.join(bound)} (privileged bound): reads the true faults, coefficients and surface positions, "
                 "so its row is what a controller can achieve on these episodes, not a competitor.")  # fmt: skip
    return text + " " + envelope_statement(cfg.suites) + "\n\n"


README_START = "<!-- benchmark:start -->"
README_END = "<!-- benchmark:end -->"


def readme_table(path: Path) -> str:
    """The text between the benchmark markers of a README."""
    text = path.read_text()
    if README_START not in text or README_END not in text:
        raise ValueError(f"{path} has no {README_START} ... {README_END} block")
    return text.split(README_START, 1)[1].split(README_END, 1)[0].strip()


def check_readme(path: Path) -> None:
    """``ValueError`` unless ``path`` is a file with the benchmark markers (checked before any job runs)."""
    if not path.is_file():
        raise ValueError(f"--readme {path}: no such file")
    readme_table(path)


def update_readme(path: Path, table: str) -> None:
    text = path.read_text()
    readme_table(path)  # validates the markers
    head, rest = text.split(README_START, 1)
    tail = rest.split(README_END, 1)[1]
    atomic_write_text(path, f"{head}{README_START}\n{table.strip()}\n{README_END}{tail}")


def main(argv: list[str] | None = None) -> int:
    import baselines

    ap = argparse.ArgumentParser(prog="otter-gym benchmark", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policies", nargs="*", default=None, help=f"default: all available of {baselines.KNOWN}")
    ap.add_argument("--suites", nargs="*", default=list(SUITES), help=f"scenario suites (default: all of {SUITES})")
    ap.add_argument("--episodes", type=int, default=None,
                    help=f"per policy and suite (default {BenchmarkConfig.episodes})")  # fmt: skip
    ap.add_argument("--block", type=int, default=BenchmarkConfig.block,
                    help="episodes per job: the unit of parallelism, caching and resumption (default: %(default)s)")
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="added to every suite's first test seed except the paper suite's: a fresh block of "
                         "episodes (default 0: the published test seeds; not with --readme)")  # fmt: skip
    ap.add_argument("--workers", type=int, default=BenchmarkConfig.workers,
                    help="local worker processes (default: %(default)s)")
    ap.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="run jobs in local processes or on Ray (default: %(default)s)")
    ap.add_argument("--ray-address", default=None, help="ray.init(address=...); default: start a local Ray")
    ap.add_argument("--out", default=None,
                    help="output folder: jobs/ cache, tables, JSON, figures (default: results/benchmark; "
                         "--quick: results/benchmark-quick)")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke run: 8 episodes per suite, no learned policies, under a minute")
    ap.add_argument("--no-plots", action="store_true", help="tables only, no figures")
    ap.add_argument("--readme", default=None, help="also replace the table between the benchmark markers of this file")
    args = ap.parse_args(argv)
    policies = tuple(args.policies) if args.policies else tuple(baselines.available())
    for p in policies:
        baselines.registry_entry(p)
    for s in args.suites:
        if s not in SUITES:
            raise KeyError(f"unknown suite {s!r}; known: {list(SUITES)}")
    for flag, names in (("--policies", policies), ("--suites", args.suites)):
        twice = sorted({n for n in names if list(names).count(n) > 1})
        if twice:  # a name given twice would count its episodes twice and narrow the intervals
            raise ValueError(f"{flag} names {twice} more than once; give each once")
    for flag, value in (("--episodes", args.episodes), ("--block", args.block), ("--workers", args.workers)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if args.quick and args.episodes is not None:
        raise ValueError("--quick runs 8 episodes per suite; give --quick or --episodes, not both")
    if args.seed_offset < 0:
        raise ValueError(f"--seed-offset must be >= 0, got {args.seed_offset}")
    if args.seed_offset and args.readme is not None:
        raise ValueError("--readme writes the published tables (seed offset 0): give --seed-offset or --readme, "
                         "not both")
    check_out_folder(args.out)
    if args.readme is not None:
        check_readme(Path(args.readme))  # before any job runs, not after
    cfg = BenchmarkConfig(policies=policies, suites=tuple(args.suites),
                          episodes=args.episodes or BenchmarkConfig.episodes, block=args.block,
                          workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                          out=args.out or "results/benchmark", plots=not args.no_plots,
                          seed_offset=args.seed_offset)  # fmt: skip
    if args.quick:
        cfg.episodes, cfg.block = 8, 8
        from baselines.learned.policy import LEARNED_ALGOS  # (imports no torch)

        cfg.policies = tuple(p for p in policies if p not in LEARNED_ALGOS) if not args.policies else policies
        cfg.out = args.out or "results/benchmark-quick"
    with out_lock(cfg.out):  # one benchmark at a time on a folder, until its tables and figures are written
        return _run_and_report(cfg, argv, args.readme)


def _run_and_report(cfg: BenchmarkConfig, argv: list[str] | None, readme: str | None) -> int:
    jobs = plan_jobs(cfg, cfg.policies)
    t0 = time.perf_counter()
    ran = run_jobs(cfg, jobs)
    agg = aggregate(cfg, jobs)
    md, csv = tables(cfg, agg)
    out = Path(cfg.out)
    cmd = "otter-gym benchmark " + " ".join(argv if argv is not None else os.sys.argv[1:])
    header = benchmark_header(cfg, agg, cmd)
    atomic_write_text(out / "results.md", header + headline_tables(cfg, agg) + "\n\nAll metrics:\n\n" + md + "\n")
    atomic_write_text(out / "results.csv", csv)
    atomic_write_json(out / "results.json", {"config": asdict(cfg), **provenance(), "summary": agg["summary"],
                                             "raw": agg["raw"]})  # fmt: skip
    headline = headline_tables(cfg, agg)
    print(header + headline + "\n\nAll metrics:\n\n" + md)
    if readme:
        full = f"<details><summary>All metrics, every policy and suite</summary>\n\n{md}\n\n</details>"
        update_readme(Path(readme), header + headline + "\n\n" + full)
        print(f"updated the benchmark table in {readme}")
    print(f"\n{len(ran)} of {len(jobs)} jobs computed in {time.perf_counter() - t0:.1f} s (the rest from cache)")
    if cfg.plots:
        for p in make_plots(cfg, agg):
            print(f"figure: {p}")
    print(f"tables: {out / 'results.md'}, {out / 'results.csv'}, raw: {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
