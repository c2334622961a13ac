"""``otter-gym learning-curves``: validation success against environment steps, one figure per level.

Read top to bottom:

1. **Find the runs.** Every folder under the given roots that holds a ``validation_curve.json`` and a
   ``config.json`` (what ``otter-gym train`` writes into a run folder and its ``best/``; the shipped
   ``baselines/models/<algo>/[level<L>/]seed<k>/`` keep the curve of the run they came from).  Each gives
   an algorithm, a level, a training seed and, per scoring, the environment steps and the validation
   success on the level's validation episodes (:func:`experiments.train.validation_suite`, seeds from
   :data:`experiments.train.VALIDATION_SEED`).  The same curve found twice (a run and the model copied
   from it) counts once.
2. **The lines to beat.** The analytical policies and the privileged oracle fly the same validation
   episodes once per level and episode count (:data:`REFERENCES`); their success rates are cached in
   ``<out>/learning_curves.json`` under the code version of the env and the policies
   (:func:`experiments.benchmark.code_version`), so a rerun only plots.
3. **Plot.** Per algorithm the median over its training seeds and the band from the lowest to the highest
   seed (the curves interpolated onto the shortest run's scorings), the references as horizontal lines,
   and on the right axis the same success as a normalised score (pid = 0, oracle = 100, as the
   benchmark's headline table normalises).  Learners from scratch and corrections of ``ppc-ftc``
   (:data:`ON_REFERENCE`) get a panel each, each fitted to its curves.  ``<out>/learning_curves_level<L>.png``.

Run: ``otter-gym learning-curves [ROOT ...] [--levels 0 1 2] [--out docs/figures]`` (roots default to
those of :data:`DEFAULT_ROOTS` that exist: ``baselines/models``, ``docs/figures/runs`` (the curves of the runs
behind the committed figures whose models do not ship) and ``runs``).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REFERENCES = ("oracle", "ppc-ftc", "indi", "abs-ftc", "pid", "lqr", "ppc-fixed-bound", "ppc-classic")
"""The policies drawn as horizontal lines (the oracle is the privileged bound, pid the score's zero)."""
DEFAULT_ROOTS = ("baselines/models", "docs/figures/runs", "runs")
"""Where the runs are looked for by default: the shipped models, the curves of the runs behind the figures in
docs/figures that ship no model, and your own runs."""
CACHE_FILE = "learning_curves.json"
CACHE_FORMAT = 1


@dataclass(frozen=True)
class Curve:
    """One training run's validation scorings."""

    algo: str
    level: int
    seed: int
    episodes: int
    """Validation episodes per scoring."""
    steps: np.ndarray
    """Environment steps at each scoring."""
    success: np.ndarray
    """Validation success rate at each scoring."""
    folder: Path
    hyperparameters: dict
    """The run's hyperparameters (its ``config.json``): runs of one algorithm with other ones are drawn apart."""


def _read(folder: Path) -> Curve | None:
    """The curve of a run folder, or None when its files are not a run's (the caller names it)."""
    # a run still training has written its best model's config.json, not yet its own
    config = folder / "config.json" if (folder / "config.json").exists() else folder / "best" / "config.json"
    try:
        points = json.loads((folder / "validation_curve.json").read_text())
        record = json.loads(config.read_text())
    except (OSError, ValueError):
        return None
    run = record.get("config") if isinstance(record, dict) else None
    if not isinstance(points, list) or not points or not isinstance(run, dict) or "algo" not in run:
        return None
    try:
        steps = np.array([float(p["timesteps"]) for p in points])
        success = np.array([float(p["success"]) for p in points])
        level, seed, episodes = int(run.get("level", 0)), int(run.get("seed", 0)), int(run.get("eval_episodes", 64))
    except (KeyError, TypeError, ValueError):
        return None
    if not (np.all(np.isfinite(steps)) and np.all((success >= 0) & (success <= 1))):
        return None
    order = np.argsort(steps, kind="stable")
    hp = record.get("hyperparameters")
    return Curve(str(run["algo"]), level, seed, episodes, steps[order], success[order], folder,
                 hp if isinstance(hp, dict) else {})  # fmt: skip


def find_curves(roots: list[Path], log=print) -> list[Curve]:
    """Every run's curve under ``roots`` (each distinct curve once: a shipped model and the run it was copied
    from are one run)."""
    seen: set[tuple] = set()
    out = []
    for root in roots:
        for path in sorted(root.rglob("validation_curve.json")):
            curve = _read(path.parent)
            if curve is None:
                log(f"skipped {path.parent}: not a run folder of `otter-gym train` (its curve or config.json "
                    "does not read)")  # fmt: skip
                continue
            key = (curve.algo, curve.level, curve.seed, curve.episodes, tuple(curve.steps), tuple(curve.success),
                   json.dumps(curve.hyperparameters, sort_keys=True, default=str))  # fmt: skip
            if key not in seen:
                seen.add(key)
                out.append(curve)
    return out


def reference_success(level: int, episodes: int, cache: dict, log=print) -> dict[str, float]:
    """Each of :data:`REFERENCES`' validation success at ``level`` on ``episodes`` episodes (cached in ``cache``)."""
    import baselines
    from experiments.benchmark import code_version
    from experiments.train import VALIDATION_SEED, validation_suite
    from otter_gym.evaluation import evaluate

    key = f"L{level}/n{episodes}/{code_version()}"  # the policies' code too: they are what is flown
    got = cache.setdefault("references", {}).setdefault(key, {})
    for name in REFERENCES:
        if name in got:
            continue
        log(f"level {level}: {name} on {episodes} validation episodes")
        res = evaluate(lambda env, name=name: baselines.make(name, env), validation_suite(level), episodes,
                       VALIDATION_SEED, num_envs=min(episodes, 512), progress=False, level=level)  # fmt: skip
        got[name] = float(np.mean([r["success"] for r in res]))
    return got


def band(curves: list[Curve]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps, median, lowest and highest success over ``curves``, on the scorings of the one that ends first."""
    grid = min((c.steps for c in curves), key=lambda s: s[-1])
    ys = np.array([np.interp(grid, c.steps, c.success) for c in curves])
    return grid, np.median(ys, axis=0), ys.min(axis=0), ys.max(axis=0)


def _label(curve: Curve, defaults: dict) -> str:
    """The algorithm, and the hyperparameters in which its run differs from the shipped file (none: the shipped
    recipe)."""
    hp = curve.hyperparameters
    base = defaults.get(curve.algo)
    if base is None:
        import yaml

        from experiments.train import CONFIG_DIR

        try:
            base = yaml.safe_load((CONFIG_DIR / f"{curve.algo}.yaml").read_text()) or {}
        except OSError:
            base = {}
        defaults[curve.algo] = base
    changed = []
    for k in sorted(hp):
        if k == "n_timesteps" or base.get(k) == hp[k]:
            continue
        if isinstance(hp[k], dict) and isinstance(base.get(k), dict):  # e.g. policy_kwargs: the entries that differ
            changed += [f"{j} {v}" for j, v in sorted(hp[k].items()) if base[k].get(j) != v]
        else:
            changed.append(f"{k} {hp[k]}")
    return curve.algo + (f" ({', '.join(changed)})" if changed else "")


ON_REFERENCE = ("ppo-residual", "rl-ftc", "ppc-ftc-monitor")
"""Algorithms that correct ``ppc-ftc``, its action or (``ppc-ftc-monitor``) its measurements: drawn in a panel of
their own, as their curves start at its line."""


ZOOM_BELOW_REFERENCE = 0.2
"""In the panel of the corrections of ``ppc-ftc``, the axis spans the curves within this much of its line
(a run far below it, such as a failed distillation, is drawn at the axis' floor and labelled so)."""


def _panel(ax, groups: dict[str, list[Curve]], refs: dict[str, float], color_of: dict[str, object],
           zoom: bool = False) -> None:  # fmt: skip
    """The curves of ``groups`` (label -> runs), the references as lines, the axis fitted to both (``zoom``:
    to the curves near ``ppc-ftc``'s line and that line only; what lies beyond is labelled so)."""
    import matplotlib.pyplot as plt

    bands = {label: band(cs) for label, cs in groups.items()}
    ref = refs.get("ppc-ftc")
    near = [b for b in bands.values() if not zoom or ref is None or b[3].max() >= ref - ZOOM_BELOW_REFERENCE]
    values = [float(v) for b in near for v in (b[2].min(), b[3].max())]
    if zoom and ref is not None:
        floor, top = max(0.0, min([*values, ref]) - 0.02), min(1.0, max([*values, ref]) + 0.02)
    else:
        floor = max(0.0, min([*values, refs.get("pid", 1.0), refs.get("ppc-ftc", 1.0)]) - 0.05)
        top = 1.0 + 0.1 * (1.0 - floor) / 4
    for label, (steps, mid, lo, hi) in sorted(bands.items()):
        color = color_of[label]
        cs = groups[label]
        seeds = f"{len(cs)} seed{'s' * (len(cs) != 1)}" + (", median and min–max" if len(cs) > 1 else "")
        below = " (below the axis)" if hi.max() < floor else ""
        ax.plot(steps / 1e6, np.maximum(mid, floor), color=color, lw=1.8, marker="o", ms=3,
                label=f"{label}: {seeds}{below}", alpha=0.4 if below else 1)  # fmt: skip
        if len(cs) > 1:
            ax.fill_between(steps / 1e6, np.clip(lo, floor, top), np.clip(hi, floor, top), color=color, alpha=0.2,
                            lw=0)  # fmt: skip
    lines = {"oracle": ("k", "-", 1.4), "ppc-ftc": ("tab:blue", "--", 1.4)}
    others = plt.get_cmap("Dark2")
    for j, (name, value) in enumerate(sorted(refs.items(), key=lambda kv: -kv[1])):
        color, ls, lw = lines.get(name, (others(j % 8), ":", 1.1))
        outside = " (below the axis)" if value < floor else " (above the axis)" if value > top else ""
        label = f"{name}{' (privileged)' if name == 'oracle' else ''} {value:.3f}{outside}"
        ax.axhline(min(max(value, floor), top), color=color, ls=ls, lw=lw, label=label, alpha=0.3 if outside else 1)
    ax.set_ylim(floor, top)
    ax.set_xlim(left=0)
    pid, oracle = refs.get("pid"), refs.get("oracle")
    if pid is not None and oracle is not None and oracle > pid:
        span = oracle - pid
        sec = ax.secondary_yaxis("right", functions=(lambda s: 100 * (s - pid) / span, lambda n: pid + n * span / 100))
        sec.set_ylabel("the same as a normalised score (pid 0, oracle 100)")
    ax.set_xlabel("environment steps [millions]")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    ax.grid(alpha=0.3)


def split_panels(groups: dict[str, list[Curve]]) -> list[tuple[str, dict[str, list[Curve]]]]:
    """``(title, groups)`` per panel: the learners from scratch, then the corrections of ``ppc-ftc``
    (:data:`ON_REFERENCE`); a kind with no curve gets no panel."""
    kinds: dict[str, dict[str, list[Curve]]] = {"from scratch": {}, "a correction of ppc-ftc": {}}
    for label, cs in groups.items():
        kinds["a correction of ppc-ftc" if cs[0].algo in ON_REFERENCE else "from scratch"][label] = cs
    return [(title, g) for title, g in kinds.items() if g]


def plot_level(level: int, curves: list[Curve], refs: dict[str, float], episodes: int, path: Path) -> None:
    """One level's figure (see the module docstring): learners from scratch and corrections of ``ppc-ftc``
    side by side when both are there, each panel's axis fitted to its own curves (the corrections move within
    a few hundredths of the reference, the learners from scratch over the whole range)."""
    import matplotlib.pyplot as plt

    from otter_gym.levels import LEVELS

    groups: dict[str, list[Curve]] = {}
    defaults: dict = {}
    for c in curves:
        groups.setdefault(_label(c, defaults), []).append(c)
    palette = plt.get_cmap("tab10")
    color_of = {label: palette(i % 10) for i, label in enumerate(sorted(groups))}
    panels = split_panels(groups)
    fig, axes = plt.subplots(1, len(panels), figsize=(8.5 * len(panels), 6.4), layout="constrained", squeeze=False)
    for ax, (title, g) in zip(axes[0], panels):
        _panel(ax, g, refs, color_of, zoom=title == "a correction of ppc-ftc")
        if len(panels) > 1:
            ax.set_title(title, fontsize=9)
    axes[0][0].set_ylabel(f"validation success ({episodes} episodes)")
    fig.suptitle(f"Level {level}: {LEVELS[level].summary}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")

    from otter_gym.levels import LEVELS

    from .common import atomic_write_json, check_out_folder

    parser = argparse.ArgumentParser(prog="otter-gym learning-curves", description=__doc__.split("\n\n")[0])
    parser.add_argument("roots", nargs="*", default=None,
                        help=f"folders searched for run folders (default: those of {list(DEFAULT_ROOTS)} that exist)")
    parser.add_argument("--levels", type=int, nargs="+", default=sorted(LEVELS), choices=sorted(LEVELS))
    parser.add_argument("--out", default="docs/figures",
                        help="folder of the figures and the cache (default: %(default)s)")  # fmt: skip
    args = parser.parse_args(argv)
    roots = [Path(r) for r in args.roots] if args.roots else [Path(r) for r in DEFAULT_ROOTS if Path(r).is_dir()]
    if not roots:
        parser.error(f"none of the default roots {list(DEFAULT_ROOTS)} is a folder here; name the folders to search")
    missing = [str(r) for r in roots if not r.is_dir()]
    if missing:
        parser.error(f"not a folder: {', '.join(missing)}")
    try:
        check_out_folder(args.out)
    except ValueError as exc:
        parser.error(str(exc))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    curves = find_curves(roots)
    cache_path = out / CACHE_FILE
    try:
        cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    except ValueError:
        cache = {}
    if cache.get("format") != CACHE_FORMAT:
        cache = {"format": CACHE_FORMAT}
    written = 0
    for level in args.levels:
        mine = [c for c in curves if c.level == level]
        if not mine:
            print(f"level {level}: no runs under {', '.join(map(str, roots))} (train one with `otter-gym train "
                  f"--level {level}`)")  # fmt: skip
            continue
        episodes = Counter(c.episodes for c in mine).most_common(1)[0][0]
        refs = reference_success(level, episodes, cache)
        atomic_write_json(cache_path, cache)  # finished references survive an interrupted run
        path = out / f"learning_curves_level{level}.png"
        plot_level(level, mine, refs, episodes, path)
        written += 1
        runs = Counter(c.algo for c in mine)
        print(f"level {level}: {', '.join(f'{a} {n}' for a, n in sorted(runs.items()))} run(s) -> {path}")
        cache.setdefault("curves", {})[f"L{level}"] = [
            {"algo": c.algo, "seed": c.seed, "episodes": c.episodes, "folder": str(c.folder),
             "final_success": float(c.success[-1]), "best_success": float(c.success.max())} for c in mine]  # fmt: skip
        atomic_write_json(cache_path, cache)
    return 0 if written else 1


if __name__ == "__main__":
    raise SystemExit(main())
