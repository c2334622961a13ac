"""``otter-gym fault-figures``: one figure per fault kind of levels 1 and 2 — an episode, the oracle and ppc-ftc
in the level's envelope.

Read top to bottom: for each kind of :data:`FAULTS` (every kind beyond level 0, at a size the level draws), one
level-2 ``nominal`` episode (seed :data:`SEED`, constant reference, e(0) = 2°, light turbulence and sensor noise)
gets that fault at :data:`ONSET_S` through ``reset(options=...)``; the privileged oracle and the reference
``ppc-ftc`` fly it, and the figure shows their true tracking error (symmetric-log axis) inside the scored
envelope, the onset marked.  Written to ``--out`` (default ``docs/figures``) as ``fault_<kind>.png``, and all
kinds in one grid, ``fault_kinds.png``.

Run: ``otter-gym fault-figures [--out docs/figures] [--level 2]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ONSET_S = 4.0
SEED = 7
DURATION_S = 12.0
FAULTS: dict[str, dict] = {
    "range": {"segment": 0, "half_range_deg": 1.0},
    "oscillation": {"segment": 0, "amplitude_deg": 1.5, "frequency_hz": 1.0},
    "inversion": {"segment": 0},
    "degraded": {"segment": 0, "rate_limit_deg_s": 12.0, "time_constant_s": 0.08},
    "cg_shift": {"shift_mac": 0.22, "ramp_s": 2.0},
    "tail_damage": {"health": 0.45},
    "gyro_bias": {"bias_deg_s": 0.8},
    "gyro_drift": {"drift_deg_s2": 0.08},
    "gyro_freeze": {},
    "attitude_bias": {"bias_deg": 0.4},
    "delay": {"delay_s": 0.08},
}
"""Each kind beyond level 0 at a size level 2 draws (otter_gym/levels.py)."""
POLICIES = (("oracle", "oracle (privileged)", "k"), ("ppc-ftc", "ppc-ftc (reference)", "tab:blue"))


def fly(name: str, kind: str, level: int) -> dict[str, np.ndarray]:
    """One episode of ``name`` with the fault ``kind``: time, true error, scored bounds [rad], whether it succeeded."""
    import gymnasium as gym

    import baselines
    import otter_gym

    env = gym.make(otter_gym.ENV_ID, scenario="nominal", level=level)
    policy = baselines.make(name, env)
    options = {"faults": [{"kind": kind, "onset_s": ONSET_S, **FAULTS[kind]}], "turbulence": "light",
               "sensor_noise": True, "reference": {"kind": "constant", "offset_deg": 0.0}, "initial_error_deg": 2.0,
               "duration_s": DURATION_S}  # fmt: skip
    obs, info = env.reset(seed=SEED, options=options)
    rows = [(info["time"], info["error"], info["bound_lower"], info["bound_upper"], info["cost"])]
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        rows.append((info["time"], info["error"], info["bound_lower"], info["bound_upper"], info["cost"]))
        done = term or trunc
    t, e, lo, up, cost = (np.array(c) for c in zip(*rows, strict=True))
    return {"time": t, "error": e, "lower": lo, "upper": up, "success": not term and cost.max() == 0.0}


def draw(ax, kind: str, runs: dict[str, dict]) -> None:
    """One kind's panel: each policy's error in degrees and the scored envelope."""
    from otter_gym.units import DEG

    from .common import symlog_error_axis

    first = next(iter(runs.values()))
    ax.fill_between(first["time"], first["lower"] / DEG, first["upper"] / DEG, color="0.88", label="scored envelope")
    for name, label, color in POLICIES:
        r = runs[name]
        ax.plot(r["time"], r["error"] / DEG, color=color, lw=1.0,
                label=f"{label}: {'inside' if r['success'] else 'outside'}")  # fmt: skip
    ax.axvline(ONSET_S, color="tab:red", lw=0.8, ls="--")
    symlog_error_axis(ax)
    sizes = ", ".join(f"{k} {v:g}" for k, v in FAULTS[kind].items())
    ax.set_title(f"{kind} at t = {ONSET_S:g} s" + (f": {sizes}" if sizes else ""), fontsize=9)
    ax.legend(fontsize=7, loc="upper right")


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from otter_gym.levels import LEVELS

    from .common import check_out_folder

    parser = argparse.ArgumentParser(prog="otter-gym fault-figures", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/figures", help="folder of the figures (default docs/figures)")
    parser.add_argument("--level", type=int, default=2, choices=[n for n in LEVELS if n > 0])
    parser.add_argument("--kinds", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    args = parser.parse_args(argv)
    check_out_folder(args.out)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = {kind: {name: fly(name, kind, args.level) for name, _, _ in POLICIES} for kind in args.kinds}
    for kind, by_policy in runs.items():
        fig, ax = plt.subplots(figsize=(6.4, 3.0), layout="constrained")
        draw(ax, kind, by_policy)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("e = θ − θr [deg]")
        fig.savefig(out / f"fault_{kind}.png", dpi=110)
        plt.close(fig)
    cols = 3
    rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(15, 3.0 * rows), layout="constrained", squeeze=False)
    for ax, (kind, by_policy) in zip(axes.flat, runs.items(), strict=False):
        draw(ax, kind, by_policy)
    for ax in axes.flat[len(runs):]:
        ax.set_visible(False)
    fig.suptitle(f"Level {args.level} ({LEVELS[args.level].summary}): one fault at t = {ONSET_S:g} s, error in the "
                 "scored envelope")  # fmt: skip
    fig.savefig(out / "fault_kinds.png", dpi=90)
    plt.close(fig)
    for kind, by_policy in runs.items():
        print(f"{kind:14s} " + "  ".join(f"{name}: {'inside' if r['success'] else 'outside'}"
                                         for name, r in by_policy.items()))  # fmt: skip
    print(f"figures written to {out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
