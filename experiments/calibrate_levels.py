"""``otter-gym calibrate-levels``: the run that sets levels 1 and 2, on tuning seeds only (docs/SCORING.md "Levels").

Read top to bottom:

1. **Rejection rates.**  For every suite of every level, ``--draws`` episodes are drawn with the env's own
   generator (seeds ``--seed`` onwards) and the fault sets the generator rejected are counted: a rejected set
   left too little elevator authority, no trim, or a divergence faster than the suite's
   ``max_divergence_rate_s`` (``otter_gym.sampling``).  The rate is rejected sets / all sets drawn.
2. **Success rates.**  Every policy of ``--policies`` flies ``--episodes`` episodes of every suite of the
   levels asked for, on the tuning seeds ``--seed`` onwards (the policies were tuned there; the test seeds
   1 000 000–4 999 999 and every block above 5 000 000 are never touched), batched in the native vector env.
3. **The criterion** the levels are set by (the levels issue): the oracle flies at least 0.99 of every
   suite, and no shipped non-privileged policy more than 0.85 of level 2's compound suite; level 1 lies
   between level 0 and level 2 for ppc-ftc.  The table marks each cell that breaks it.

Every (level, suite, policy) cell is written to ``--out`` as soon as it is measured, and a rerun skips the
cells already there (an interrupted run loses nothing); ``--fresh`` starts over.

Run: ``otter-gym calibrate-levels [--levels 1 2] [--episodes 200] [--seed 100000] [--out calibration.json]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import baselines
from otter_gym.dynamics import ActuatorParams, TwinOtterParams
from otter_gym.evaluation import evaluate
from otter_gym.levels import LEVELS, level_suites

__all__ = ["main", "rejection_rate"]

TUNING_SEED = 100_000
"""The first tuning seed: every policy was tuned from here on (docs/SCORING.md, "Seeds")."""
ORACLE_FLOOR = 0.99
"""The oracle must fly at least this share of every suite (the feasibility rule)."""
HEADROOM_CEILING = 0.85
"""No shipped non-privileged policy may fly more than this share of level 2's compound suite."""
DEFAULT_POLICIES = ("oracle", "ppc-ftc", "ppc-classic", "ppc-fixed-bound", "abs-ftc", "indi", "pid", "lqr", "rl-ftc",
                    "ppo-residual", "ppo")  # fmt: skip


def rejection_rate(level: int, suite: str, draws: int, seed: int) -> float:
    """Rejected fault sets over all fault sets drawn for ``draws`` episodes of ``suite`` at ``level``."""
    scenario = LEVELS[level].suites[suite]
    params, actuator = TwinOtterParams(), ActuatorParams()
    rejected = 0
    for k in range(draws):
        ep = scenario.sample(np.random.default_rng(seed + k), params, actuator)
        rejected += ep.rejected_fault_draws
    return rejected / (rejected + draws)


def _cell_key(level: int, suite: str, policy: str) -> str:
    return f"L{level}/{suite}/{policy}"


def _table(results: dict, levels: list[int], policies: list[str]) -> str:
    """The success rates as a markdown table (a cell breaking the criterion marked ✗)."""
    lines = []
    for level in levels:
        suites = [s for s in level_suites(level) if s not in ("standard", "paper")]
        lines += [f"\n**Level {level}** ({LEVELS[level].summary})\n", "| policy | " + " | ".join(suites) + " |",
                  "|---|" + "---|" * len(suites)]  # fmt: skip
        for policy in policies:
            cells = []
            for suite in suites:
                r = results.get(_cell_key(level, suite, policy))
                if r is None:
                    cells.append("")
                    continue
                bad = (policy == "oracle" and r["success"] < ORACLE_FLOOR) or (
                    level == 2 and suite == "compound" and policy != "oracle" and r["success"] > HEADROOM_CEILING)
                cells.append(f"{r['success']:.3f}{' ✗' if bad else ''}")
            lines.append(f"| {policy} | " + " | ".join(cells) + " |")
        rates = [results.get(f"L{level}/{suite}/rejection") for suite in suites]
        lines.append("| rejected fault sets | " + " | ".join("" if r is None else f"{r:.3f}" for r in rates) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="otter-gym calibrate-levels", description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2], choices=sorted(LEVELS))
    parser.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES), help="registry names")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per suite and policy")
    parser.add_argument("--draws", type=int, default=2000, help="episodes drawn per suite for the rejection rates")
    parser.add_argument("--seed", type=int, default=TUNING_SEED, help="first seed (tuning seeds only)")
    parser.add_argument("--out", type=Path, default=Path("calibration.json"))
    parser.add_argument("--fresh", action="store_true", help="ignore the cells already in --out")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= 100_000 or not 1 <= args.draws <= 1_000_000:
        raise ValueError(f"--episodes must be in [1, 100000] and --draws in [1, 1000000], got {args.episodes}, "
                         f"{args.draws}")  # fmt: skip
    if not 0 <= args.seed < 1_000_000:
        raise ValueError(f"--seed must be a tuning seed in [0, 1000000) (the test blocks start at 1 000 000), "
                         f"got {args.seed}")  # fmt: skip
    for name in args.policies:
        baselines.registry.registry_entry(name)  # an unknown name fails before any work
    results = {} if args.fresh or not args.out.exists() else json.loads(args.out.read_text())["cells"]
    config = {"episodes": args.episodes, "draws": args.draws, "seed": args.seed}

    def save() -> None:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps({"config": config, "cells": results}, indent=1))
        tmp.replace(args.out)  # atomic: an interrupt never leaves a half-written file

    for level in args.levels:
        for suite in (s for s in level_suites(level) if s not in ("standard", "paper")):
            key = f"L{level}/{suite}/rejection"
            if key not in results:
                results[key] = rejection_rate(level, suite, args.draws, args.seed)
                save()
            for name in args.policies:
                key = _cell_key(level, suite, name)
                if key in results:
                    continue
                start = time.perf_counter()
                res = evaluate(lambda env, name=name: baselines.make(name, env), suite, episodes=args.episodes,
                               seed=args.seed, num_envs=min(args.episodes, 512), progress=False,
                               level=level)  # fmt: skip
                results[key] = {"success": float(np.mean([r["success"] for r in res])),
                                "loss_of_control": float(np.mean([r["loss_of_control"] for r in res])),
                                "seconds": time.perf_counter() - start}  # fmt: skip
                save()
                print(f"L{level} {suite:9s} {name:16s} success {results[key]['success']:.3f}", flush=True)
    print(_table(results, args.levels, list(args.policies)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
