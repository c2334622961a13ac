"""``otter-gym evaluate``: score one policy on scenario suites, batched, with fixed seeds.

Episode ``k`` of a suite uses seed ``seed + k`` (the same episode ``env.reset(seed=seed + k)``
gives), so the numbers are reproducible and comparable across policies.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path, PurePath

from otter_gym.evaluation import evaluate
from otter_gym.scenarios import SUITES
from otter_gym.scoring import summarize

from .benchmark import TABLE_METRICS
from .common import atomic_write_json, atomic_write_text, check_out_folder, csv_text, markdown_table, provenance

SUITE_GROUPS = {
    "faults": ("loe", "stuck", "compound"),
    "all": ("paper", "nominal", "loe", "stuck", "compound"),
}
"""Names that stand for several suites on the command line (level 0)."""
LEVEL_SUITE_GROUPS = {
    "faults": ("loe", "stuck", "compound", "damage", "sensor"),
    "all": ("nominal", "loe", "stuck", "compound", "damage", "sensor"),
}
"""The same at levels 1 and 2 (their suites; ``standard``, the training mix, is in neither)."""

SUMMARY_METRICS = tuple(m for m, _ in TABLE_METRICS)
"""The benchmark's columns, with its labels (the tables' names)."""


@dataclass
class EvaluateConfig:
    """What ``otter-gym evaluate`` runs."""

    policy: str = "ppc-ftc"
    """Registry name (``baselines.make``), a run folder of ``otter-gym train``, or an import path
    ``mypackage.mymodule:MyPolicy`` of your own policy class or factory ``f(env) -> policy``."""
    suite: str = "faults"
    """A suite name, or a group: 'faults' (the fault suites) or 'all' (:data:`SUITE_GROUPS`,
    :data:`LEVEL_SUITE_GROUPS`)."""
    episodes: int = 200
    """Episodes per suite."""
    seed: int = 5_000_000
    """Seed of the first episode; episode k uses seed + k (default: a block no tuning, training,
    validation or benchmark run uses; see docs/seeds.md)."""
    num_envs: int = 512
    """Batch size of the vector env."""
    out: str = "results/evaluate"
    """Output folder (per-episode JSON, summary markdown and CSV)."""
    level: int = 0
    """The benchmark level (:data:`otter_gym.levels.LEVELS`): its suites and its envelope."""


def resolve_suites(name: str, level: int = 0) -> tuple[str, ...]:
    """The suites ``name`` stands for at ``level`` (``KeyError`` listing that level's suites and groups)."""
    from otter_gym.levels import level_suites

    groups = LEVEL_SUITE_GROUPS if level else SUITE_GROUPS
    if name in groups:
        return groups[name]
    known = level_suites(level) if level else tuple(SUITES)
    if name not in known:
        raise KeyError(f"unknown suite {name!r} at level {level}; known: {sorted(known)} and groups {sorted(groups)}")
    return (name,)


def failure_breakdown(results: list[dict], settle_s: float = 8.0, fault_window_s: float = 6.0) -> str:
    """Why episodes failed: by first cause, by |e(0)| and by fault kinds (markdown)."""
    from collections import Counter

    fails = [r for r in results if not r["success"]]
    if not fails:
        return "no failures"
    cause: Counter = Counter()
    by_e0: Counter = Counter()
    total_e0: Counter = Counter()
    by_kind: Counter = Counter()
    total_kind: Counter = Counter()
    for r in results:
        ep = r["episode"]
        e0_bin = min(int(abs(ep["initial_error_deg"]) // 5) * 5, 25)
        kinds = "+".join(sorted(f["kind"] for f in ep["faults"])) or "none"
        total_e0[e0_bin] += 1
        total_kind[kinds] += 1
        if r["success"]:
            continue
        by_e0[e0_bin] += 1
        by_kind[kinds] += 1
        t = r["first_violation_s"]
        onsets = [f["onset_s"] for f in ep["faults"]]
        if r["loss_of_control"] and not t < float("inf"):
            cause["loss of control (no violation before)"] += 1
        elif any(0 <= t - tf <= fault_window_s for tf in onsets):
            cause["violation within 6 s of a fault onset"] += 1
        elif t <= settle_s and all(t < tf for tf in onsets):
            cause["violation in the initial transient (t <= 8 s, before any fault)"] += 1
        else:
            cause["violation at another time (noise, turbulence, drift)"] += 1
    lines = [f"{len(fails)} of {len(results)} episodes failed.", "", "| first cause | episodes |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in cause.most_common()]
    lines += ["", "| abs e(0) [deg] | failed / total |", "|---|---|"]
    lines += [f"| {b}-{b + 5} | {by_e0[b]} / {total_e0[b]} |" for b in sorted(total_e0)]
    lines += ["", "| fault kinds | failed / total |", "|---|---|"]
    lines += [f"| {k} | {by_kind[k]} / {total_kind[k]} |" for k in sorted(total_kind, key=lambda k: -total_kind[k])]
    return "\n".join(lines)


def folder_label(resolved: PurePath) -> str:
    """The results' subfolder for a policy folder: its last (up to) three names joined by ``-``,
    never its root (``/-tmp-run`` would make ``Path(out) / label`` a path outside ``--out``)."""
    return "-".join(resolved.parts[1:][-3:] if resolved.anchor else resolved.parts[-3:])


def policy_factory(policy: str, level: int = 0):
    """``(make_policy(env), label)`` for a registry name, a run folder of ``otter-gym train`` or an
    import path ``mypackage.mymodule:MyPolicy`` (docs/own-policy.md).

    A folder is recognised by its ``policy.json`` (the algorithm it names picks the loader);
    an incomplete folder is refused with the names of the missing files, and the policy is
    loaded once here, so that any defect of its files is one ``ValueError`` naming the file
    (``error:`` from the command line) before any work.  Your own policy is built once here too,
    on an env of ``level``, and checked for ``predict``.  An SB3 ``model.zip`` is refused with the
    factory that loads it: SB3's loader unpickles, which only your own code should decide to do.
    """
    import baselines

    if baselines.is_import_path(policy):
        import gymnasium as gym

        import otter_gym

        baselines.make(policy, gym.make(otter_gym.ENV_ID, **({"level": level} if level else {})))
        return (lambda env: baselines.make(policy, env)), policy.replace(":", "-")
    if policy.endswith(".zip") and Path(policy).is_file():
        raise ValueError(f"--policy {policy}: an SB3 model.zip runs pickled code when it is loaded, so otter-gym "
                         "does not load one itself; load it in a factory of your own, e.g. in mymodel.py: "
                         f"`from stable_baselines3 import PPO` / `def make(env): return PPO.load({policy!r})`, "
                         "then --policy mymodel:make (docs/own-policy.md)")  # fmt: skip
    folder = Path(policy)
    if folder.is_dir():
        import gymnasium as gym

        import otter_gym
        from baselines.learned.policy import check_policy_folder, read_policy_spec

        if (folder / "policy.pt").is_file() and not (folder / "policy.json").exists() and _is_monitor_run(folder):
            algo = "ppc-ftc-monitor"  # (its folder: policy.pt and config.json; baselines/learned/monitor.py)
        else:
            check_policy_folder(folder)
            algo = read_policy_spec(folder)["algo"]
        baselines.registry_entry(algo)
        baselines.make(algo, gym.make(otter_gym.ENV_ID, **({"level": level} if level else {})), folder=folder)
        label = folder_label(folder.resolve()) or algo
        return (lambda env: baselines.make(algo, env, folder=folder)), label
    if "/" in policy or policy.startswith("."):
        raise ValueError(f"--policy {policy}: no such folder (a registry name, a folder of `otter-gym train`, or "
                         "an import path package.module:Name)")  # fmt: skip
    baselines.registry_entry(policy)
    return (lambda env: baselines.make(policy, env)), policy


def _is_monitor_run(folder: Path) -> bool:
    """True for a run folder of ``otter-gym train --algo ppc-ftc-monitor`` (its config.json says so)."""
    try:
        record = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return False
    hp = record.get("hyperparameters") if isinstance(record, dict) else None
    return isinstance(hp, dict) and hp.get("algo") == "ppc-ftc-monitor"


def results_record(cfg: EvaluateConfig, results: dict[str, list[dict]]) -> dict:
    """What ``episodes.json`` holds (format :data:`experiments.compare.RESULTS_FORMAT`): the policy, the level,
    the seeds, a hash of the env's code (two files with the same one flew the same episodes for the same
    seeds), the run's config and provenance, and per suite every episode's metrics with its seed."""
    from .benchmark import env_code_version
    from .compare import RESULTS_FORMAT

    return {"format": RESULTS_FORMAT, "policy": cfg.policy, "level": cfg.level, "env_code": env_code_version(),
            "first_seed": cfg.seed, "episodes": cfg.episodes, "config": asdict(cfg), **provenance(),
            "results": results}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    import baselines

    ap = argparse.ArgumentParser(prog="otter-gym evaluate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default=EvaluateConfig.policy,
                    help=f"a registry name, one of {list(baselines.KNOWN)}, a run folder written by "
                         "`otter-gym train` (e.g. runs/ppo-residual/seed0 or its best/), or your own policy as an "
                         "import path package.module:Name (a class or a factory f(env) -> policy; imported from "
                         "the current folder too; docs/own-policy.md)")  # fmt: skip
    groups = ", ".join(f"{g} = {'+'.join(m)}" for g, m in SUITE_GROUPS.items())
    level_groups = ", ".join(f"{g} = {'+'.join(m)}" for g, m in LEVEL_SUITE_GROUPS.items())
    ap.add_argument("--suite", default=EvaluateConfig.suite,
                    help=f"a suite, one of {sorted(SUITES)}, or a group ({groups}); at levels 1 and 2 their "
                         f"suites and groups ({level_groups}) (default: %(default)s)")
    ap.add_argument("--level", type=int, default=EvaluateConfig.level,
                    help="the benchmark level: 0, 1 or 2 (docs/SCORING.md, \"Levels\") (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=EvaluateConfig.episodes,
                    help="episodes per suite (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=EvaluateConfig.seed,
                    help="episode k uses seed SEED + k; the default block is disjoint from the benchmark's test "
                         "seeds (default: %(default)s)")
    ap.add_argument("--num-envs", type=int, default=EvaluateConfig.num_envs,
                    help="aircraft simulated at once in the vector env (default: %(default)s)")
    ap.add_argument("--out", default=EvaluateConfig.out,
                    help="folder for summary.md, summary.csv and episodes.json (default: %(default)s)")  # fmt: skip
    args = ap.parse_args(argv)
    from otter_gym.levels import get_level

    cfg = EvaluateConfig(args.policy, args.suite, args.episodes, args.seed, args.num_envs, args.out, args.level)
    envelope = get_level(cfg.level).envelope  # ValueError naming the levels there are
    for flag, value in (("--episodes", cfg.episodes), ("--num-envs", cfg.num_envs)):
        if value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if cfg.seed < 0:
        raise ValueError(f"--seed must be >= 0 (episode k uses seed + k), got {cfg.seed}")
    check_out_folder(cfg.out)
    suites = resolve_suites(cfg.suite, cfg.level)
    make_policy, label = policy_factory(cfg.policy, cfg.level)  # unknown names, bad folders fail here, before work
    check_out_folder(Path(cfg.out) / label)
    rows, raw, analyses = [], {}, []
    for suite in suites:
        res = evaluate(make_policy, suite, cfg.episodes, cfg.seed, cfg.num_envs, level=cfg.level)
        raw[suite] = res
        analyses.append(f"### {suite}\n\n{failure_breakdown(res, fault_window_s=envelope.fault_settle_s)}\n")
        summ = summarize(res)
        rows.append([suite] + [f"{summ[m][0]:.3g} [{summ[m][1]:.3g}, {summ[m][2]:.3g}]" for m in SUMMARY_METRICS])
    header = ["suite"] + [label for _, label in TABLE_METRICS]
    md = markdown_table(header, rows)
    print(f"{cfg.policy}, level {cfg.level}: {cfg.episodes} episodes per suite, seeds {cfg.seed}.."
          f"{cfg.seed + cfg.episodes - 1}; mean [95 % CI] (Wilson for rates, Student-t otherwise)\n")
    print(md)
    out = Path(cfg.out) / label
    print("\n" + "\n".join(analyses))
    atomic_write_text(out / "summary.md", md + "\n\n## Failures\n\n" + "\n".join(analyses))
    atomic_write_text(out / "summary.csv", csv_text(header, rows))
    atomic_write_json(out / "episodes.json", results_record(cfg, raw))
    print(f"\nwritten {out}/summary.md, summary.csv, episodes.json (compare two with `otter-gym compare A B`)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
