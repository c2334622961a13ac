"""What the sensor faults cost each law: its success on what it measures, and on fault-free sensors.

``python -m experiments.sensor_headroom [--level 2] [--laws ppc-ftc indi] [--suites sensor compound]
[--episodes 200] [--out results/sensor_headroom]``

Levels 1 and 2 add sensor faults (gyro bias, drift and freeze, an attitude bias, a transport delay) that
no shipped law monitors (docs/CONTROLLER.md §11).  How much a sensor monitor could give a law is the
difference between flying on what it measures and flying on sensors without faults.  Read top to
bottom:

1. **Episodes**: ``episodes`` of each suite of the level from seed 5 000 000 (the development block
   of ``otter-gym evaluate``; docs/seeds.md), the same for every row.
2. **Rows**: each law on its measurements; the same law on the true state plus white noise of the
   datasheet's σ (:class:`baselines.oracle.TrueSensors`, ``noise=True``): what a perfect monitor
   would leave it; and on the noise-free true state (what the noise costs on top).
3. **Scores**: success rate per suite, and per fault kind (the share of the suite's episodes with
   that kind that succeed).

Results go to ``<out>/sensor_headroom.json`` and ``.md`` with the configuration.  The rows that read the
true state are bounds, not competitors: the env's privileged interface is read by
``baselines/oracle.py`` only.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from dataclasses import asdict, dataclass

import numpy as np

import baselines
from baselines.oracle import TrueSensors, check_law
from otter_gym.evaluation import evaluate
from otter_gym.levels import get_level, level_suites

from .common import atomic_write_json, atomic_write_text, check_out_folder, markdown_table, provenance

DEVELOPMENT_SEED = 5_000_000
"""First seed of the episodes (``otter-gym evaluate``'s default block)."""
SENSORS = {"measured": None, "fault-free sensors": True, "true state, no noise": False}
"""Row suffix → what the law is fed: its measurements (None), or :class:`TrueSensors` with ``noise``."""


@dataclass
class HeadroomConfig:
    level: int = 2
    """The level whose suites are flown (1 or 2: level 0 has no sensor faults)."""
    laws: tuple[str, ...] = ("ppc-ftc", "indi")
    """Registry names of the non-privileged laws."""
    suites: tuple[str, ...] = ("sensor", "compound")
    """Suites of the level."""
    episodes: int = 200
    """Episodes per suite (seeds from DEVELOPMENT_SEED)."""
    out: str = "results/sensor_headroom"
    """Output folder."""


def check_config(cfg: HeadroomConfig) -> None:
    """``ValueError``/``KeyError`` naming what is wrong before anything is flown."""
    get_level(cfg.level)
    if cfg.level == 0:
        raise ValueError("level 0 has no sensor faults: give --level 1 or 2")
    for s in cfg.suites:
        if s not in level_suites(cfg.level):
            raise KeyError(f"unknown suite {s!r} at level {cfg.level}; known: {list(level_suites(cfg.level))}")
    for law in cfg.laws:
        check_law(law)
    if isinstance(cfg.episodes, bool) or not isinstance(cfg.episodes, int) or cfg.episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {cfg.episodes!r}")
    check_out_folder(cfg.out)


def success_by_kind(results: list[dict]) -> dict[str, list[float]]:
    """Fault kind → [success rate, episodes] over the episodes that have that kind (each counted once)."""
    groups: dict[str, list[float]] = defaultdict(list)
    for r in results:
        for kind in {f["kind"] for f in r["episode"]["faults"]}:
            groups[kind].append(float(r["success"]))
    return {k: [float(np.mean(v)), len(v)] for k, v in sorted(groups.items())}


def _policy(law: str, noise: bool | None):
    if noise is None:
        return lambda env: baselines.make(law, env)
    return lambda env: TrueSensors(env, law=law, noise=noise)


def run(cfg: HeadroomConfig) -> list[dict]:
    check_config(cfg)
    rows = []
    for law in cfg.laws:
        for fed, noise in SENSORS.items():
            row = {"law": law, "fed": fed, "suites": {}}
            for suite in cfg.suites:
                t0 = time.perf_counter()
                res = evaluate(_policy(law, noise), suite, cfg.episodes, DEVELOPMENT_SEED,
                               num_envs=min(cfg.episodes, 512), progress=False, level=cfg.level)  # fmt: skip
                row["suites"][suite] = {"success": float(np.mean([r["success"] for r in res])),
                                        "by_kind": success_by_kind(res)}  # fmt: skip
                print(f"{law}, {fed}, {suite}: {row['suites'][suite]['success']:.3f} "
                      f"({time.perf_counter() - t0:.1f} s)", flush=True)  # fmt: skip
            rows.append(row)
    return rows


def tables(cfg: HeadroomConfig, rows: list[dict]) -> str:
    """The success table, then one table per suite by fault kind."""
    success = [[r["law"], r["fed"], *(r["suites"][s]["success"] for s in cfg.suites)] for r in rows]
    out = [markdown_table(["law", "fed", *cfg.suites], success)]
    for s in cfg.suites:
        kinds = sorted({k for r in rows for k in r["suites"][s]["by_kind"]})
        head = ["law", "fed", *(f"{k} ({rows[0]['suites'][s]['by_kind'].get(k, [0, 0])[1]})" for k in kinds)]
        body = [[r["law"], r["fed"], *(r["suites"][s]["by_kind"].get(k, [float("nan")])[0] for k in kinds)]
                for r in rows]  # fmt: skip
        out.append(f"{s} (level {cfg.level}), success by fault kind (episodes with the kind):\n\n"
                   + markdown_table(head, body))  # fmt: skip
    return "\n\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.sensor_headroom", description=__doc__.split("\n\n")[0])
    ap.add_argument("--level", type=int, default=HeadroomConfig.level, help="level 1 or 2 (%(default)s)")
    ap.add_argument("--laws", nargs="+", default=list(HeadroomConfig.laws), help="registry names (%(default)s)")
    ap.add_argument("--suites", nargs="+", default=list(HeadroomConfig.suites), help="the level's suites (%(default)s)")
    ap.add_argument("--episodes", type=int, default=HeadroomConfig.episodes, help="episodes per suite (%(default)s)")
    ap.add_argument("--out", default=HeadroomConfig.out, help="output folder (default: %(default)s)")
    args = ap.parse_args(argv)
    cfg = HeadroomConfig(level=args.level, laws=tuple(args.laws), suites=tuple(args.suites), episodes=args.episodes,
                         out=args.out)  # fmt: skip
    check_config(cfg)
    rows = run(cfg)
    md = tables(cfg, rows)
    print(md)
    atomic_write_text(f"{cfg.out}/sensor_headroom.md", md + "\n")
    atomic_write_json(f"{cfg.out}/sensor_headroom.json", {"config": asdict(cfg), "first_seed": DEVELOPMENT_SEED,
                                                          **provenance(), "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
