"""``otter-gym benchmark``: every policy × every scenario suite → tables and plots.

Read top to bottom:

1. :class:`BenchmarkConfig` says what runs (policies, suites, episodes, the published seeds).
2. :func:`plan_jobs` cuts the work into independent jobs: (policy, suite, block of episodes).
3. :func:`run_job` scores one job through the batched vector env and writes its per-episode
   metrics atomically (temporary file, then rename) under ``<out>/jobs/``; a job whose file
   exists with the same configuration is not run again, so an interrupted benchmark resumes
   where it stopped and never leaves a half-written file.
4. :func:`run_jobs` executes the missing jobs on local processes (``--workers``) or on a Ray
   cluster (``--backend ray``).
5. :func:`aggregate` builds the tables (mean and 95 % confidence interval per policy × suite;
   markdown, CSV and the raw per-episode JSON) and :func:`make_plots` the figures.

The published seeds: episode ``k`` of suite ``s`` uses seed ``TEST_SEEDS[s] + k``; they are
disjoint from the seeds used for training and validation of the learned policies.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from otter_gym.scoring import BINARY_METRICS, confidence_interval, metric_bounds

from .common import atomic_write_json, atomic_write_text, csv_text, markdown_table, provenance, symlog_error_axis

DEG = math.pi / 180.0

SUITES = ("paper", "nominal", "loe", "stuck", "compound")
TEST_SEEDS = {"paper": 0, "nominal": 1_000_000, "loe": 2_000_000, "stuck": 3_000_000, "compound": 4_000_000}
"""First seed of each suite's test episodes (published; disjoint from training/validation)."""
PAPER_OFFSETS_DEG = (-15.0, -7.0, -3.0, 2.0, 5.0, 8.0)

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
    version: int = 1
    """Bump to invalidate cached jobs when the scoring changes."""
    extra: dict = field(default_factory=dict)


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
        blob = json.dumps([asdict(self), cfg.version], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def policy_variants(name: str) -> list[str]:
    """``["ppo@0", "ppo@1", ...]`` for a learned policy (one per shipped training seed), else ``[name]``."""
    import baselines

    obj = baselines.resolve(name.split("@")[0])
    if "@" in name or not hasattr(obj, "algo"):
        return [name]
    from baselines.learned import shipped_seeds

    return [f"{name}@{k}" for k in shipped_seeds(obj.algo)]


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
                jobs.append(Job(policy, suite, TEST_SEEDS[suite] + start, n))
    return jobs


def job_path(cfg: BenchmarkConfig, job: Job) -> Path:
    return Path(cfg.out) / "jobs" / f"{job.key}.json"


def load_job(cfg: BenchmarkConfig, job: Job) -> list[dict] | None:
    """The cached results of ``job``, or None if missing, unreadable or from another config."""
    path = job_path(cfg, job)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if data.get("fingerprint") != job.fingerprint(cfg):
        return None
    return data["results"]


def run_job(job: Job, cfg: BenchmarkConfig) -> str:
    """Score one job and write it atomically; returns the file written."""
    from otter_gym.evaluation import evaluate

    t0 = time.perf_counter()
    results = evaluate(lambda env: make_policy(job.policy, env), job.suite, job.episodes, job.first_seed,
                       num_envs=job.episodes, options=dict(job.options) or None, progress=False)  # fmt: skip
    for r in results:
        r.update(dict(job.options))
    path = atomic_write_json(job_path(cfg, job), {
        "job": asdict(job), "fingerprint": job.fingerprint(cfg), "seconds": time.perf_counter() - t0,
        "results": results})  # fmt: skip
    return str(path)


WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
"""Each worker computes on one thread: the parallelism is across jobs.  (Two workers whose torch
and numba thread pools spin-wait on each other's cores ran a one-episode job 30× slower.)"""


def _worker_init() -> None:
    os.environ.update(WORKER_ENV)


def run_jobs(cfg: BenchmarkConfig, jobs: list[Job], progress: bool = True) -> list[Job]:
    """Run the jobs whose cached result is missing; returns the jobs that were run."""
    from tqdm.auto import tqdm

    todo = [j for j in jobs if load_job(cfg, j) is None]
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
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")  # fresh interpreters: NUMBA_NUM_THREADS takes effect
        with ProcessPoolExecutor(cfg.workers, mp_context=ctx, initializer=_worker_init) as pool:
            futures = [pool.submit(run_job, j, cfg) for j in todo]
            try:
                for f in as_completed(futures):
                    f.result()
                    bar.update(1)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    else:
        raise ValueError(f"backend must be 'local' or 'ray', got {cfg.backend!r}")
    bar.close()
    return todo


def _finite_mean(values) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def aggregate(cfg: BenchmarkConfig, jobs: list[Job]) -> dict:
    """Per policy × suite: mean and 95 % CI of every metric, plus the raw episodes.

    A learned policy's training seeds (``ppo@0``, ``ppo@1``, ...) are pooled under its name:
    the mean is over all their episodes, the interval is the Student-t interval of the
    per-seed means (so it shows the spread over training seeds), and ``per_seed`` keeps each
    seed's own mean.
    """
    raw: dict[str, dict[str, list[dict]]] = {}
    for j in jobs:
        res = load_job(cfg, j)
        if res is None:
            raise RuntimeError(f"job {j.key} has no result; run the benchmark to completion first")
        name, _, seed = j.policy.partition("@")
        for r in res:
            r.setdefault("training_seed", int(seed) if seed else None)
        raw.setdefault(name, {}).setdefault(j.suite, []).extend(res)
    summary: dict = {}
    for policy, suites in raw.items():
        for suite, res in suites.items():
            seeds = sorted({r["training_seed"] for r in res if r["training_seed"] is not None})
            cell: dict = {"episodes": len(res), "training_seeds": seeds}
            for metric, _ in TABLE_METRICS:
                vals = [math.nan if r[metric] is None else r[metric] for r in res]
                if seeds:
                    per_seed = [_finite_mean([v for v, r in zip(vals, res) if r["training_seed"] == s]) for s in seeds]
                    pooled = _finite_mean(vals)
                    _, lo, hi = confidence_interval(per_seed, bounds=metric_bounds(metric))
                    cell[metric] = (pooled, lo, hi)
                    cell.setdefault("per_seed", {})[metric] = per_seed
                else:
                    cell[metric] = confidence_interval(vals, binary=metric in BINARY_METRICS,
                                                       bounds=metric_bounds(metric))
            summary.setdefault(policy, {})[suite] = cell
    return {"summary": summary, "raw": raw}


HEADLINE_FAULT_METRICS = (("iae_deg_s", "IAE [° s]"), ("post_fault_peak_deg", "post-fault peak [°]"),
                          ("chatter_seg1_rad", "chatter [rad]"))  # fmt: skip


def _cell(c: tuple[float, float, float], digits: int = 3) -> str:
    mean, lo, hi = c
    return "—" if math.isnan(mean) else f"{mean:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]"


def headline_tables(cfg: BenchmarkConfig, agg: dict) -> str:
    """Success rate per policy × suite, then IAE, post-fault peak and chatter on the fault suites."""
    summ = agg["summary"]
    suites = [s for s in cfg.suites if any(s in summ[p] for p in summ)]
    rows = [[p] + [_cell(summ[p][s]["success"]) if s in summ[p] else "—" for s in suites] for p in summ]
    md = "Success rate (no step outside the envelope, no loss of control), mean [95 % CI]:\n\n"
    md += markdown_table(["policy", *suites], rows)
    fault_suites = [s for s in suites if s in ("loe", "stuck", "compound")]
    if fault_suites:
        header = ["policy"] + [f"{s}: {label}" for s in fault_suites for _, label in HEADLINE_FAULT_METRICS]
        rows = [[p] + [_cell(summ[p][s][m]) if s in summ[p] else "—" for s in fault_suites
                       for m, _ in HEADLINE_FAULT_METRICS] for p in summ]  # fmt: skip
        md += "\n\nOn the fault suites (lower is better), mean [95 % CI]:\n\n" + markdown_table(header, rows)
    return md


def tables(cfg: BenchmarkConfig, agg: dict) -> tuple[str, str]:
    header = ["policy", "suite", "episodes"] + [label for _, label in TABLE_METRICS]
    rows_md, rows_csv = [], []
    for policy, suites in agg["summary"].items():
        for suite in cfg.suites:
            if suite not in suites:
                continue
            cell = suites[suite]
            md = [policy, suite, cell["episodes"]]
            cs = [policy, suite, cell["episodes"]]
            for metric, _ in TABLE_METRICS:
                md.append(_cell(cell[metric]))
                cs.append(f"{cell[metric][0]:.6g}")
            rows_md.append(md)
            rows_csv.append(cs)
    md = markdown_table(header, rows_md)
    seeded = [(p, s, c) for p, suites in agg["summary"].items() for s, c in suites.items() if c["training_seeds"]]
    if seeded:
        seeds = sorted({k for _, _, c in seeded for k in c["training_seeds"]})
        rows = [[p, s] + [f"{dict(zip(c['training_seeds'], c['per_seed']['success']))[k]:.3g}"
                          if k in c["training_seeds"] else "—" for k in seeds] for p, s, c in seeded]  # fmt: skip
        md += "\n\nLearned policies, success rate per training seed:\n\n" + markdown_table(
            ["policy", "suite"] + [f"seed {k}" for k in seeds], rows)
    return md, csv_text(header, rows_csv)


def make_plots(cfg: BenchmarkConfig, agg: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(cfg.out)
    policies = list(agg["summary"])
    suites = [s for s in cfg.suites if any(s in agg["summary"][p] for p in policies)]
    paths = []
    # success and violation share per suite
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(suites))
    for k, p in enumerate(policies):
        for ax, metric in zip(axes, ("success", "violation_fraction"), strict=True):
            cells = [agg["summary"][p].get(s, {}).get(metric, (np.nan, np.nan, np.nan)) for s in suites]
            means = np.array([c[0] for c in cells])
            errs = np.array([[c[0] - c[1] for c in cells], [c[2] - c[0] for c in cells]])
            ax.bar(x + k * width, means, width, yerr=np.nan_to_num(errs), capsize=2, label=p)
    for ax, title in zip(axes, ("success rate (95 % CI)", "share of steps outside the envelope"), strict=True):
        ax.set_xticks(x + width * (len(policies) - 1) / 2, suites)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(policies), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    paths.append(out / "success_violation.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # distributions of IAE and post-fault peak on the fault suites
    fault_suites = [s for s in suites if s in ("loe", "stuck", "compound")]
    if fault_suites:
        fig, axes = plt.subplots(2, len(fault_suites), figsize=(4 * len(fault_suites), 6), squeeze=False)
        for c, s in enumerate(fault_suites):
            for r, metric in enumerate(("iae_deg_s", "post_fault_peak_deg")):
                data = []
                for p in policies:
                    vals = np.array([e[metric] for e in agg["raw"][p].get(s, [])], dtype=float)
                    data.append(vals[np.isfinite(vals)])
                ax = axes[r, c]
                ax.boxplot(data, tick_labels=policies, showfliers=True)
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
    for ax, (suite, seed, opts) in zip(axes[0], cases, strict=True):
        env = gym.make(otter_gym.ENV_ID, scenario=suite)
        rec = None
        for p in policies:
            rec = rollout(baselines.make(p, env), env, seed=seed, options=opts)
            ax.plot(rec.time, rec.error / DEG, lw=1, label=p)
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
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(cfg.out) / "trajectories.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


README_START = "<!-- benchmark:start -->"
README_END = "<!-- benchmark:end -->"


def readme_table(path: Path) -> str:
    """The text between the benchmark markers of a README."""
    text = path.read_text()
    if README_START not in text or README_END not in text:
        raise ValueError(f"{path} has no {README_START} ... {README_END} block")
    return text.split(README_START, 1)[1].split(README_END, 1)[0].strip()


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
    ap.add_argument("--suites", nargs="*", default=list(SUITES))
    ap.add_argument("--episodes", type=int, default=BenchmarkConfig.episodes)
    ap.add_argument("--block", type=int, default=BenchmarkConfig.block)
    ap.add_argument("--workers", type=int, default=BenchmarkConfig.workers)
    ap.add_argument("--backend", choices=("local", "ray"), default="local")
    ap.add_argument("--ray-address", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--quick", action="store_true", help="a smoke run: 8 episodes per suite, no PPO, under a minute")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--readme", default=None, help="also replace the table between the benchmark markers of this file")
    args = ap.parse_args(argv)
    policies = tuple(args.policies) if args.policies else tuple(baselines.available())
    for p in policies:
        baselines.registry_entry(p)
    for s in args.suites:
        if s not in SUITES:
            raise KeyError(f"unknown suite {s!r}; known: {list(SUITES)}")
    cfg = BenchmarkConfig(policies=policies, suites=tuple(args.suites), episodes=args.episodes, block=args.block,
                          workers=args.workers, backend=args.backend, ray_address=args.ray_address,
                          out=args.out or "results/benchmark", plots=not args.no_plots)  # fmt: skip
    if args.quick:
        cfg.episodes, cfg.block = 8, 8
        cfg.policies = tuple(p for p in policies if not p.startswith("ppo")) if not args.policies else policies
        cfg.out = args.out or "results/benchmark-quick"
    if cfg.episodes < 1 or cfg.block < 1:
        raise ValueError("--episodes and --block must be >= 1")
    jobs = plan_jobs(cfg, cfg.policies)
    t0 = time.perf_counter()
    ran = run_jobs(cfg, jobs)
    agg = aggregate(cfg, jobs)
    md, csv = tables(cfg, agg)
    out = Path(cfg.out)
    cmd = "otter-gym benchmark " + " ".join(argv if argv is not None else os.sys.argv[1:])
    n_seeds = max((len(c["training_seeds"]) for s in agg["summary"].values() for c in s.values()), default=0)
    header = (f"Generated by `{cmd.strip()}`; {cfg.episodes} episodes per suite (paper: its six initial errors), "
              f"seeds {TEST_SEEDS}; mean [95 % CI] (Wilson for rates, Student-t otherwise; learned policies: all "
              f"episodes of their {n_seeds} training seeds, interval over the seeds' means). Scored envelope: "
              "initial side |e(0)|/0.8 (other side 2°) held 0.5 s, then fixed-time convergence to ±0.5° within 8 s; "
              "at each fault onset back to ±2°, converging within 6 s (SCORING.md, README).\n\n")  # fmt: skip
    atomic_write_text(out / "results.md", header + headline_tables(cfg, agg) + "\n\nAll metrics:\n\n" + md + "\n")
    atomic_write_text(out / "results.csv", csv)
    atomic_write_json(out / "results.json", {"config": asdict(cfg), **provenance(), "summary": agg["summary"],
                                             "raw": agg["raw"]})  # fmt: skip
    headline = headline_tables(cfg, agg)
    print(header + headline + "\n\nAll metrics:\n\n" + md)
    if args.readme:
        full = f"<details><summary>All metrics, every policy and suite</summary>\n\n{md}\n\n</details>"
        update_readme(Path(args.readme), header + headline + "\n\n" + full)
        print(f"updated the benchmark table in {args.readme}")
    print(f"\n{len(ran)} of {len(jobs)} jobs computed in {time.perf_counter() - t0:.1f} s (the rest from cache)")
    if cfg.plots:
        for p in make_plots(cfg, agg):
            print(f"figure: {p}")
    print(f"tables: {out / 'results.md'}, {out / 'results.csv'}, raw: {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
