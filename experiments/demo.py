"""``otter-gym demo``: the reference policy on the paper scenario, six initial errors.

Runs the policy (default ``ppc-ftc``, the paper's controller) on the ``paper`` suite for the
paper's six initial pitch offsets, prints the metrics table and saves it (markdown, CSV)
with two figures and the exact configuration to ``--out`` (default ``results/demo``).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import otter_gym
from otter_gym.evaluation import rollout
from otter_gym.scenarios import PAPER_OFFSETS_DEG, get_scenario
from otter_gym.scoring import score_episode
from otter_gym.units import DEG

from .common import atomic_write_json, atomic_write_text, csv_text, markdown_table, provenance, symlog_error_axis

TABLE_COLUMNS = (
    ("success", "success"),
    ("worst_margin", "worst margin"),
    ("steady_state_error_deg", "steady-state |e| [°]"),
    ("settling_time_s", "settling [s]"),
    ("post_fault_peak_deg", "post-fault peak [°]"),
    ("iae_deg_s", "IAE [° s]"),
    ("saturation_fraction", "saturated"),
    ("chatter_seg1_rad", "TV seg1 [rad]"),
    ("loss_reason", "loss of control"),
)


@dataclass
class DemoConfig:
    """What ``otter-gym demo`` runs."""

    policy: str = "ppc-ftc"
    """Registry name of the policy (``baselines.make``)."""
    preset: str | None = None
    """Tuning preset passed to the policy (``"paper"`` for the paper's own values), if any."""
    scenario: str = "paper"
    """Scenario suite; the offsets override its initial error."""
    offsets_deg: tuple[float, ...] = PAPER_OFFSETS_DEG
    """Initial tracking errors e(0) = θ(0) − θr(0) [deg]."""
    seed: int = 0
    """Seed of every episode (the paper scenario is deterministic apart from e(0))."""
    out: str = "results/demo"
    """Output folder."""


def make_policy(name: str, env, preset: str | None = None):
    import baselines

    kwargs = {"preset": preset} if preset else {}
    return baselines.make(name, env, **kwargs)


def run_offsets(cfg: DemoConfig):
    """One rollout per offset; returns (records, metrics)."""
    env = gym.make(otter_gym.ENV_ID, scenario=cfg.scenario)
    policy = make_policy(cfg.policy, env, cfg.preset)
    records, metrics = [], []
    for e0 in cfg.offsets_deg:
        rec = rollout(policy, env, seed=cfg.seed, options={"initial_error_deg": e0})
        records.append(rec)
        m = score_episode(rec)
        m["initial_error_deg"] = e0
        metrics.append(m)
    env.close()
    return records, metrics


def metrics_table(metrics: list[dict]) -> tuple[str, str]:
    header = ["e(0) [°]"] + [label for _, label in TABLE_COLUMNS]
    rows = [[m["initial_error_deg"]] + [m[k] for k, _ in TABLE_COLUMNS] for m in metrics]
    return markdown_table(header, rows), csv_text(header, rows)


def plot_errors(records, offsets, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for ax, rec, e0 in zip(axes.ravel(), records, offsets, strict=False):
        t = rec.time
        ax.fill_between(t, rec.bound_lower / DEG, rec.bound_upper / DEG, color="tab:green", alpha=0.2,
                        label="scored envelope")  # fmt: skip
        ax.plot(t, rec.error / DEG, "k", lw=1.1, label="e = θ − θr")
        for tf in rec.fault_onsets:
            ax.axvline(tf, color="darkred", ls=":", lw=1, label="fault onset")
        symlog_error_axis(ax)
        ax.set_title(f"e(0) = {e0:+g}°", fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("error [deg] (symlog)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking(records, offsets, path: Path, title: str, actuator) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(records)))
    for rec, e0, c in zip(records, offsets, colors, strict=False):
        theta = rec.extras["state"][:, 2]
        a1.plot(rec.time, theta / DEG, color=c, lw=1, label=f"e(0) = {e0:+g}°")
        a2.plot(rec.time[1:], rec.deflection_cmd[:, 0] / DEG, color=c, lw=1)
    theta_r = records[0].extras["state"][:, 2] - records[0].error
    a1.plot(records[0].time, theta_r / DEG, "r--", lw=1.5, label="θr")
    a1.set_ylabel("pitch θ [deg]")
    a1.legend(fontsize=7, ncol=4)
    lo, hi = actuator.min_deflection_rad / DEG, actuator.max_deflection_rad / DEG
    a2.axhline(lo, color="gray", ls="--", lw=0.8, label=f"travel limits {lo:+.0f}° / {hi:+.0f}°")
    a2.axhline(hi, color="gray", ls="--", lw=0.8)
    a2.legend(fontsize=7, loc="lower right")
    a2.set_ylabel("commanded elevator [deg]")
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="otter-gym demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default=DemoConfig.policy,
                    help="a registry name (baselines.KNOWN) or a run folder (default: %(default)s)")
    ap.add_argument("--preset", default=None, help="policy preset, e.g. 'paper'")
    ap.add_argument("--out", default=DemoConfig.out,
                    help="output folder: metrics table, figures, config.json of the run (default: %(default)s)")
    ap.add_argument("--no-plots", action="store_true", help="print and write the table only, no figures")
    args = ap.parse_args(argv)
    cfg = DemoConfig(policy=args.policy, preset=args.preset, out=args.out)
    records, metrics = run_offsets(cfg)
    md, csv = metrics_table(metrics)
    label = cfg.policy + (f" (preset {cfg.preset})" if cfg.preset else "")
    out = Path(cfg.out)
    envelope = get_scenario(cfg.scenario).envelope.describe()
    print(f"{label} on the '{cfg.scenario}' scenario; scored envelope: {envelope}\n")
    print(md)
    atomic_write_text(out / "metrics.md", md + "\n")
    atomic_write_text(out / "metrics.csv", csv)
    atomic_write_json(out / "config.json", {"config": asdict(cfg), **provenance(),
                                            "episodes": [r.extras["episode"].describe() for r in records]})  # fmt: skip
    if not args.no_plots:
        from otter_gym.dynamics import ActuatorParams

        title = f"{label}: tracking error in the scored envelope"
        p1 = plot_errors(records, cfg.offsets_deg, out / "errors.png", title)
        p2 = plot_tracking(records, cfg.offsets_deg, out / "tracking.png", f"{label}: pitch tracking and elevator",
                           ActuatorParams())  # fmt: skip
        print(f"\nfigures: {p1}, {p2}")
    print(f"table: {out / 'metrics.md'}, {out / 'metrics.csv'}; run: {out / 'config.json'} (config, versions, "
          "the episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
