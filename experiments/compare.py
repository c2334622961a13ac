"""``otter-gym compare A B``: two results files of ``otter-gym evaluate``, paired on their common episodes.

Read top to bottom:

1. :func:`load_results` reads a results file (``episodes.json`` of ``otter-gym evaluate``, format
   :data:`RESULTS_FORMAT`) and checks what a comparison relies on: the format, the level, the hash of
   the env's code, and per suite a list of per-episode metrics with integer seeds, each seed once.
2. :func:`pair` matches the two files' episodes by (level, suite, seed) and refuses what cannot be
   compared: other env code (the same seed would fly another episode), another level, no common
   episodes, or a common seed whose episode differs (initial error, faults, turbulence): then the
   two runs did not fly the same aircraft and a paired difference would mean nothing.
3. :func:`compare` gives, per suite, each file's success rate and envelope score and the paired
   difference A − B with its 95 % percentile-bootstrap interval
   (:func:`otter_gym.scoring.paired_difference`), as a markdown table.

Example::

    otter-gym evaluate --policy mypackage.mymodule:MyPolicy --suite faults --out results/mine
    otter-gym evaluate --policy ppc-ftc --suite faults --out results/ref
    otter-gym compare results/mine/mypackage.mymodule-MyPolicy/episodes.json results/ref/ppc-ftc/episodes.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from .common import fmt, markdown_table

RESULTS_FORMAT = "otter-gym-results/1"
"""The ``format`` key of a results file: what :func:`load_results` reads."""
COMPARED = (("success", "success"), ("envelope_score", "envelope score"), ("iae_deg_s", "IAE [deg s]"))
"""The per-episode metrics compared (key, label); higher is better for the first two, lower for IAE."""


def load_results(path: str | Path) -> dict[str, Any]:
    """The results file at ``path``, checked; ``ValueError`` naming the file and what is wrong."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file (a results file is the episodes.json that `otter-gym evaluate` "
                         "writes)") from None  # fmt: skip
    except IsADirectoryError:
        found = sorted(str(p) for p in path.rglob("episodes.json"))[:5]
        hint = f"; results files under it: {', '.join(found)}" if found else ""
        raise ValueError(f"{path} is a folder, not a results file{hint}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a JSON results file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != RESULTS_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: format {got!r}, expected {RESULTS_FORMAT!r} (files of `otter-gym evaluate` from "
                         "before the format was set carry no env hash: evaluate again)")  # fmt: skip
    for key in ("policy", "level", "env_code", "results"):
        if key not in data:
            raise ValueError(f"{path}: no {key!r} key; a results file has policy, level, env_code and results")
    if not isinstance(data["results"], dict) or not data["results"]:
        raise ValueError(f"{path}: 'results' must map each suite to its episodes, got {data['results']!r:.80}")
    for suite, episodes in data["results"].items():
        if not isinstance(episodes, list) or not episodes:
            raise ValueError(f"{path}: suite {suite!r} holds no episodes")
        seeds = [e.get("seed") if isinstance(e, dict) else None for e in episodes]
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise ValueError(f"{path}: suite {suite!r}: every episode needs an integer 'seed'")
        if len(set(seeds)) != len(seeds):
            raise ValueError(f"{path}: suite {suite!r}: a seed appears twice")
        for e in episodes:
            missing = [k for k, _ in COMPARED if k not in e]
            if missing:
                raise ValueError(f"{path}: suite {suite!r}, seed {e['seed']}: no {', '.join(missing)}")
    return data


def pair(a: dict, b: dict, name_a: str = "A", name_b: str = "B") -> dict[str, tuple[list[dict], list[dict]]]:
    """Suite → (A's episodes, B's episodes) on the seeds both hold, in seed order (see the module docstring
    for what is refused)."""
    if a["env_code"] != b["env_code"]:
        raise ValueError(f"{name_a} and {name_b} were scored on different env code ({a['env_code']} and "
                         f"{b['env_code']}): the same seed flies another episode; evaluate both on one version")
    if a["level"] != b["level"]:
        raise ValueError(f"{name_a} is level {a['level']} and {name_b} level {b['level']}: compare within a level")
    pairs = {}
    for suite in (s for s in a["results"] if s in b["results"]):
        ea = {e["seed"]: e for e in a["results"][suite]}
        eb = {e["seed"]: e for e in b["results"][suite]}
        common = sorted(set(ea) & set(eb))
        for seed in common:
            if "episode" in ea[seed] and "episode" in eb[seed] and ea[seed]["episode"] != eb[seed]["episode"]:
                raise ValueError(f"suite {suite!r}, seed {seed}: {name_a} and {name_b} flew different episodes "
                                 f"({ea[seed]['episode']} and {eb[seed]['episode']}); were they run with other "
                                 "reset options or scenarios?")  # fmt: skip
        if common:
            pairs[suite] = ([ea[s] for s in common], [eb[s] for s in common])
    if not pairs:
        raise ValueError(f"{name_a} and {name_b} have no episode in common: suites {sorted(a['results'])} and "
                         f"{sorted(b['results'])}; give both the same --suite and --seed")  # fmt: skip
    return pairs


def _value(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def compare(a: dict, b: dict, name_a: str = "A", name_b: str = "B") -> tuple[str, list[dict]]:
    """A markdown table of A, B and the paired A − B per suite and metric, and the same as rows of dicts."""
    from otter_gym.scoring import paired_difference

    rows, table = [], []
    for suite, (ea, eb) in pair(a, b, name_a, name_b).items():
        row = {"suite": suite, "episodes": len(ea)}
        cells = [suite, len(ea)]
        for key, _ in COMPARED:
            va, vb = [_value(e[key]) for e in ea], [_value(e[key]) for e in eb]
            d = paired_difference(va, vb)
            mean_a = math.fsum(v for v in va if math.isfinite(v)) / max(sum(map(math.isfinite, va)), 1)
            mean_b = math.fsum(v for v in vb if math.isfinite(v)) / max(sum(map(math.isfinite, vb)), 1)
            row[key] = {"a": mean_a, "b": mean_b, "delta": list(d)}
            cells += [fmt(mean_a), fmt(mean_b), f"{d[0]:+.3g} [{d[1]:+.3g}, {d[2]:+.3g}]"]
        rows.append(row)
        table.append(cells)
    header = ["suite", "episodes"]
    for _, label in COMPARED:
        header += [f"{label}: {name_a}", name_b, f"Δ {name_a} − {name_b} [95 % CI]"]
    return markdown_table(header, table), rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="otter-gym compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="results file A (episodes.json of `otter-gym evaluate`)")
    ap.add_argument("b", help="results file B, the baseline (Δ = A − B)")
    ap.add_argument("--json", default=None, help="also write the comparison as JSON to this file")
    args = ap.parse_args(argv)
    a, b = load_results(args.a), load_results(args.b)
    name_a, name_b = str(a["policy"]), str(b["policy"])
    if name_a == name_b:
        name_a, name_b = f"{name_a} (A)", f"{name_b} (B)"
    md, rows = compare(a, b, name_a, name_b)
    print(f"level {a['level']}, env code {a['env_code']}; Δ: paired on the same episodes (matched by seed), "
          "percentile bootstrap over episodes\n")
    print(md)
    if args.json:
        from .common import atomic_write_json

        atomic_write_json(args.json, {"a": args.a, "b": args.b, "level": a["level"], "env_code": a["env_code"],
                                      "suites": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
