"""``otter-gym reproduce-paper``: the equivalents of Figures 5–11 of Bai et al. (2025).

The paper's Section 5 runs the controller on the Twin Otter with a 30 % loss of
effectiveness of segment 1 from t = 3 s and the reference θr = 1.2° sin(0.5 t) about trim
(our reading of the garbled text, see ``otter_gym/scenarios.py``):

* Figs 5–9 — one run (the paper's first set, θ(0) = 10° read as e(0) = +10°): output
  tracking (5), error inside its boundaries (6), V, α, q (7–9);
* Fig 10 — the six initial offsets {−15, −7, −3, 2, 5, 8}°, with zooms at t = 0 and at the fault;
* Fig 11 — adaptive (the paper's) against fixed (Zhao, Song & Chen 2022) boundaries at the
  fault (:mod:`experiments.fig11`), for the paper's fault and for a segment stuck at +6°.

Figures are PNG files in ``--out`` (default ``results/paper``) with ``metrics.md``,
``metrics.csv`` and ``config.json``.  "Boundaries" are drawn twice: the controller's own
(tighter, what its Lyapunov argument keeps) and the benchmark's scored envelope.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import otter_gym
from otter_gym.envs import loss_reason
from otter_gym.policies import PPCFTC
from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.scoring import EpisodeRecord, score_episode
from otter_gym.units import DEG

from .common import atomic_write_json, atomic_write_text, csv_text, markdown_table, provenance

SIX_OFFSETS_DEG = PAPER_OFFSETS_DEG


@dataclass
class PaperConfig:
    """What ``otter-gym reproduce-paper`` runs."""

    first_case_error_deg: float = 10.0
    """e(0) of the single run of Figs 5–9 (the paper's x3(0) = 10)."""
    offsets_deg: tuple[float, ...] = SIX_OFFSETS_DEG
    """The six initial errors of Fig 10."""
    preset: str = "default"
    """PPCFTC tuning: "default" (SI) or "paper" (the paper's own values, reported as they are)."""
    out: str = "results/paper"
    """Output folder."""


def run_traced(env, policy, e0_deg: float) -> dict:
    """One episode, recording the plant, the scored envelope and the controller's own bounds."""
    obs, info = env.reset(seed=0, options={"initial_error_deg": e0_deg})
    keys = ("time", "error", "reference", "bound_lower", "bound_upper")
    log: dict[str, list] = {k: [info[k]] for k in keys}
    log["state"], log["own_lower"], log["own_upper"], log["action"] = [info["state"]], [], [], []
    start = True
    while True:
        a, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        lo, up = policy.own_bounds()
        log["own_lower"].append(lo[0])
        log["own_upper"].append(up[0])
        obs, _, term, trunc, info = env.step(a)
        log["action"].append(np.asarray(a, dtype=np.float64))
        for k in keys:
            log[k].append(info[k])
        log["state"].append(info["state"])
        if term or trunc:
            break
    out = {k: np.asarray(v) for k, v in log.items()}
    out["loss_of_control"] = loss_reason(info["loss_of_control"])  # (None or the reason, as EpisodeRecord keeps it)
    out["fault_onsets"] = tuple(f.onset_s for f in env.unwrapped.episode.faults)
    out["e0_deg"] = e0_deg
    return out


def to_record(run: dict, env) -> EpisodeRecord:
    ep = env.unwrapped.episode
    return EpisodeRecord(time=run["time"], error=run["error"], bound_lower=run["bound_lower"],
                         bound_upper=run["bound_upper"], action=run["action"],
                         deflection_cmd=env.unwrapped.actuator.to_deflection(run["action"]),
                         final_half_width=ep.envelope.final_half_width_deg * DEG, fault_onsets=run["fault_onsets"],
                         duration_s=ep.duration_s, loss_of_control=run["loss_of_control"])  # fmt: skip


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fault_lines(ax, run):
    for tf in run["fault_onsets"]:
        ax.axvline(tf, color="darkred", ls=":", lw=1)


def figures_5_to_9(run: dict, out: Path) -> list[Path]:
    plt = _plt()
    t = run["time"]
    paths = []
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, run["state"][:, 2] / DEG, "k", label="output θ")
    ax.plot(t, run["reference"] / DEG, "r--", label="reference θr")
    _fault_lines(ax, run)
    ax.set(xlabel="time [s]", ylabel="pitch [deg]", title=f"Fig. 5: output tracking, e(0) = {run['e0_deg']:+g}°")
    ax.legend()
    ax.grid(alpha=0.3)
    paths.append(out / "fig05_tracking.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, lim in ((a1, None), (a2, (2.5, 8.0))):
        tt = t[1:]
        ax.fill_between(t, run["bound_lower"] / DEG, run["bound_upper"] / DEG, color="tab:green", alpha=0.15,
                        label="scored envelope")  # fmt: skip
        ax.plot(tt, run["own_lower"] / DEG, "b--", lw=1, label="controller's own bounds")
        ax.plot(tt, run["own_upper"] / DEG, "b--", lw=1)
        ax.plot(t, run["error"] / DEG, "k", lw=1.2, label="e = θ − θr")
        _fault_lines(ax, run)
        if lim:
            sel = (t >= lim[0]) & (t <= lim[1])  # empty if the run ended (loss of control) before
            span = max(0.6, 1.2 * np.max(np.abs(run["bound_upper"][sel]), initial=0.0) / DEG)
            ax.set_xlim(*lim)
            ax.set_ylim(-span, span)
            ax.set_title("zoom at the fault")
        else:
            ax.set_title(f"Fig. 6: tracking error inside its boundaries, e(0) = {run['e0_deg']:+g}°")
        ax.set(xlabel="time [s]", ylabel="error [deg]")
        ax.grid(alpha=0.3)
    a1.legend(fontsize=8)
    paths.append(out / "fig06_error_bounds.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    for num, col, label, scale in ((7, 0, "airspeed V [m/s]", 1.0), (8, 1, "angle of attack α [deg]", 1 / DEG),
                                   (9, 3, "pitch rate q [deg/s]", 1 / DEG)):  # fmt: skip
        fig, ax = plt.subplots(figsize=(8, 3.2))
        ax.plot(t, run["state"][:, col] * scale, "k")
        _fault_lines(ax, run)
        ax.set(xlabel="time [s]", ylabel=label, title=f"Fig. {num}: {label.split(' [')[0]}")
        ax.grid(alpha=0.3)
        paths.append(out / f"fig{num:02d}_{['airspeed', 'alpha', '', 'pitch_rate'][col]}.png")
        fig.tight_layout()
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def figure_10(runs: list[dict], out: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), gridspec_kw={"width_ratios": (2, 1, 1)})
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(runs)))
    for run, c in zip(runs, colors, strict=True):
        for ax in axes:
            ax.plot(run["time"], run["error"] / DEG, color=c, lw=1.1, label=f"e(0) = {run['e0_deg']:+g}°")
    axes[0].set_title("Fig. 10a: tracking errors for six initial values")
    axes[1].set(xlim=(0, 2.5), title="10b: zoom at t = 0")
    axes[2].set(xlim=(2.8, 5.0), ylim=(-0.1, 0.1), title="10c: zoom at the fault (t = 3 s)")
    for ax in axes:
        _fault_lines(ax, runs[0])
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("error [deg]")
    axes[0].legend(fontsize=8)
    path = out / "fig10_six_initial_values.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="otter-gym reproduce-paper", description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default=PaperConfig.preset, choices=("default", "paper"),
                    help="PPCFTC preset: the SI tuning or the paper's Section 5 values (default: %(default)s)")
    ap.add_argument("--out", default=PaperConfig.out,
                    help="output folder for figures and tables (default: %(default)s)")
    args = ap.parse_args(argv)
    cfg = PaperConfig(preset=args.preset, out=args.out)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    env = gym.make(otter_gym.ENV_ID, scenario="paper")
    policy = PPCFTC(env, preset=cfg.preset)
    first = run_traced(env, policy, cfg.first_case_error_deg)
    six = [run_traced(env, policy, e0) for e0 in cfg.offsets_deg]
    rows = []
    for run in [first, *six]:
        m = score_episode(to_record(run, env))
        own_out = np.mean((run["error"][1:] >= run["own_upper"]) | (run["error"][1:] <= run["own_lower"]))
        rows.append([run["e0_deg"], m["success"], m["worst_margin"], m["steady_state_error_deg"],
                     m["settling_time_s"], m["post_fault_peak_deg"], m["saturation_fraction"], float(own_out),
                     m["loss_reason"]])  # fmt: skip
    header = ["e(0) [°]", "success (scored)", "worst margin", "steady-state |e| [°]", "settling [s]",
              "post-fault peak [°]", "saturated share", "outside own bounds (share)", "loss of control"]  # fmt: skip
    md = markdown_table(header, rows)
    paths = [*figures_5_to_9(first, out), figure_10(six, out)]
    # Fig. 11: fixed (Zhao, Song & Chen 2022) vs adaptive boundaries, at the paper's fault and,
    # because that mild fault leaves both far inside their bounds, at a segment stuck at +6°
    from . import fig11

    for fault in ("paper", "stuck-+6"):
        fig11.main(["--out", str(out), "--fault", fault])
        paths.append(out / ("fig11.png" if fault == "paper" else f"fig11_{fault}.png"))
    title = f"PPCFTC (preset {cfg.preset}) on the paper scenario"
    atomic_write_text(out / "metrics.md", f"{title}\n\n{md}\n")
    atomic_write_text(out / "metrics.csv", csv_text(header, rows))
    atomic_write_json(out / "config.json", {"config": asdict(cfg), **provenance()})
    print(f"{title}\n\n{md}\n")
    for p in paths:
        print(f"figure: {p}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
