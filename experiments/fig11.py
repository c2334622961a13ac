"""Paper Fig. 11: the fixed bound (ppc-fixed-bound, after ref. [14]) vs the adjustable bound (ppc-ftc) at a fault.

Runs both controllers on the paper scenario (θr = θ_trim + 1.2° sin 0.5t, 30 % loss of
effectiveness of segment 0 at t = 3 s) from the given initial offsets, and reports per run:

* post-fault peak: max |e| in the 3 s after the onset [deg] (docs/SCORING.md);
* scored violations after the fault: steps at t ≥ t_f outside the scored envelope;
* saturation share: steps with a segment commanded to a travel limit (whole episode, and in
  the 3 s after the onset);
* the controller's OWN bound around the fault: its upper/lower half-width at t_f and the widest
  in [t_f, t_f + 3 s] [deg], the worst ratio e/own-bound after t_f (≥ 1 means the own bound was
  left), and the guard clamps of the own bound (``excursions_e``) and fault detections.

Writes ``fig11.png`` (panel a: fixed bound; panel b: adaptive bound — error, the controller's own
bounds and the scored envelope around the fault), ``table.md`` and ``metrics.json`` to ``--out``
(default ``results/fig11``), and prints the table.  ``--fault`` selects a harsher variant of the
paper's fault (same segment and onset) to see where a fixed bound breaks.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from otter_gym.envs import loss_reason
from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.units import DEG

PAPER_OFFSETS = PAPER_OFFSETS_DEG
ONSET_S = 3.0
WINDOW_S = 3.0
FAULTS = {
    "paper": {"segment": 0, "kind": "loe", "onset_s": ONSET_S, "health": 0.7},
    "loe-0.2": {"segment": 0, "kind": "loe", "onset_s": ONSET_S, "health": 0.2},
    "float": {"segment": 0, "kind": "float", "onset_s": ONSET_S},
    "stuck": {"segment": 0, "kind": "stuck", "onset_s": ONSET_S, "angle_deg": None},
    "stuck-+6": {"segment": 0, "kind": "stuck", "onset_s": ONSET_S, "angle_deg": 6.0},
    "stuck--8": {"segment": 0, "kind": "stuck", "onset_s": ONSET_S, "angle_deg": -8.0},
}
CONTROLLERS = (("ppc-fixed-bound", "(a) fixed bound (after ref. [14])"), ("ppc-ftc", "(b) adaptive bound (PPCFTC)"))


def run_episode(name: str, e0_deg: float, fault: dict, seed: int = 0) -> dict:
    """One paper-scenario episode of ``name``; per-step arrays and the metrics of the module docstring."""
    import gymnasium as gym

    import baselines
    import otter_gym  # noqa: F401
    from otter_gym.scoring import EpisodeRecord, score_episode

    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper")
    pol = baselines.make(name, env)
    obs, info = env.reset(seed=seed, options={"initial_error_deg": e0_deg, "faults": [fault]})
    base = env.unwrapped
    t, e, lo, up, own_lo, own_up, act = [info["time"]], [info["error"]], [info["bound_lower"]], [
        info["bound_upper"]], [-np.inf], [np.inf], []  # fmt: skip
    start = True
    loss = None
    while True:
        a, _ = pol.predict(obs, episode_start=np.array([start]))
        start = False
        olo, oup = pol.own_bounds()  # the controller's own bound for the next step
        obs, _, term, trunc, info = env.step(a)
        act.append(np.asarray(a, dtype=np.float64))
        t.append(info["time"])
        e.append(info["error"])
        lo.append(info["bound_lower"])
        up.append(info["bound_upper"])
        own_lo.append(float(olo[0]))
        own_up.append(float(oup[0]))
        if term or trunc:
            loss = loss_reason(info["loss_of_control"])
            break
    arr = {k: np.asarray(v, dtype=np.float64) for k, v in
           dict(t=t, e=e, lo=lo, up=up, own_lo=own_lo, own_up=own_up).items()}  # fmt: skip
    act = np.asarray(act)
    rec = EpisodeRecord(time=arr["t"], error=arr["e"], bound_lower=arr["lo"], bound_upper=arr["up"], action=act,
                        deflection_cmd=base.actuator.to_deflection(act),
                        final_half_width=base.episode.envelope.final_half_width_deg * DEG,
                        fault_onsets=(fault["onset_s"],), duration_s=base.episode.duration_s,
                        loss_of_control=loss)  # fmt: skip
    m = score_episode(rec)
    env.close()
    tf = fault["onset_s"]
    ts, es = arr["t"][1:], arr["e"][1:]
    after = ts >= tf - 1e-9
    win = after & (ts <= tf + WINDOW_S + 1e-9)
    outside = (es >= arr["up"][1:]) | (es <= arr["lo"][1:])
    sat = (np.abs(act) >= 1.0 - 1e-6).any(axis=1)
    own_up_s, own_lo_s = arr["own_up"][1:], arr["own_lo"][1:]
    own_ratio = np.where(es >= 0, es / own_up_s, es / own_lo_s)
    i_f = int(np.argmax(after))
    return {
        "controller": name, "e0_deg": e0_deg, "fault": fault, "success": m["success"],
        "loss_of_control": loss,
        "post_fault_peak_deg": m["post_fault_peak_deg"],
        "scored_violations_after_fault": int(outside[after].sum()),
        "scored_worst_margin_after_fault": float(
            np.max(np.where(es >= 0, es / arr["up"][1:], es / arr["lo"][1:])[after])),
        "saturation_share": m["saturation_fraction"],
        "saturation_share_post_fault": float(sat[win].mean()),
        "own_upper_at_fault_deg": own_up_s[i_f] / DEG, "own_lower_at_fault_deg": own_lo_s[i_f] / DEG,
        "own_upper_max_post_deg": float(own_up_s[win].max() / DEG),
        "own_lower_min_post_deg": float(own_lo_s[win].min() / DEG),
        "own_worst_ratio_after_fault": float(own_ratio[after].max()),
        "own_excursions": int(pol.excursions_e[0]),
        "fault_detections": int(pol.fault_detections[0]) if hasattr(pol, "fault_detections") else None,
        "steady_state_error_deg": m["steady_state_error_deg"],
        "_arrays": arr,
    }


def table(rows: list[dict]) -> str:
    head = ("| controller | e0 [deg] | success | post-fault peak [deg] | scored viol. after fault (steps) | "
            "saturation share (all / 3 s post-fault) | own bound at t_f [deg] | widest own bound in 3 s [deg] | "
            "worst e/own bound after t_f | own-bound clamps | detections |")  # fmt: skip
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['e0_deg']:+.0f} | {r['success']:.0f} | {r['post_fault_peak_deg']:.4f} | "
            f"{r['scored_violations_after_fault']} | "
            f"{r['saturation_share']:.4f} / {r['saturation_share_post_fault']:.4f} | "
            f"{r['own_lower_at_fault_deg']:+.3f} / {r['own_upper_at_fault_deg']:+.3f} | "
            f"{r['own_lower_min_post_deg']:+.3f} / {r['own_upper_max_post_deg']:+.3f} | "
            f"{r['own_worst_ratio_after_fault']:.3f} | {r['own_excursions']} | "
            f"{'-' if r['fault_detections'] is None else r['fault_detections']} |"
        )
    return "\n".join(lines)


def figure(runs: dict[str, dict], path: Path, fault_name: str, t0: float, t1: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, (name, title) in zip(axes, CONTROLLERS):
        r = runs[name]
        a = r["_arrays"]
        sel = (a["t"] >= t0) & (a["t"] <= t1)
        t = a["t"][sel]
        ax.fill_between(t, a["lo"][sel] / DEG, a["up"][sel] / DEG, color="0.9", label="scored envelope")
        ax.plot(t, a["own_up"][sel] / DEG, "C3--", lw=1.2, label="controller's own bound")
        ax.plot(t, a["own_lo"][sel] / DEG, "C3--", lw=1.2)
        ax.plot(t, a["e"][sel] / DEG, "C0", lw=1.4, label="tracking error e")
        ax.axvline(r["fault"]["onset_s"], color="k", lw=0.8, ls=":", label="fault onset")
        ax.set_title(f"{title}, e0 = {r['e0_deg']:+.0f}°")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    lim = max(1.0, 1.3 * max(np.abs(runs[n]["_arrays"]["own_up"][(runs[n]["_arrays"]["t"] >= t0)
                                                                  & (runs[n]["_arrays"]["t"] <= t1)]).max()
                                 for n, _ in CONTROLLERS) / DEG)  # fmt: skip
    lim = min(max(lim, 1.3 * max(np.abs(runs[n]["_arrays"]["e"][(runs[n]["_arrays"]["t"] >= t0)
                                                             & (runs[n]["_arrays"]["t"] <= t1)]).max()
                                 for n, _ in CONTROLLERS) / DEG), 8.0)  # fmt: skip
    axes[0].set_ylim(-lim, lim)
    for ax, (name, _) in zip(axes, CONTROLLERS):
        a = runs[name]["_arrays"]
        tf = runs[name]["fault"]["onset_s"]
        sel = (a["t"] >= tf - 0.3) & (a["t"] <= tf + WINDOW_S)
        peak = np.abs(a["e"][sel]).max() / DEG
        if peak < 0.15 * lim:  # the error is invisible at the scale of the bounds: magnify it
            ins = ax.inset_axes([0.42, 0.06, 0.55, 0.3])
            ins.plot(a["t"][sel], a["e"][sel] / DEG, "C0", lw=1.0)
            ins.axvline(tf, color="k", lw=0.8, ls=":")
            ins.set_ylim(-1.3 * peak, 1.3 * peak)
            ins.tick_params(labelsize=7)
            ins.set_title(f"e magnified (peak {peak:.3f}°)", fontsize=7)
            ins.grid(alpha=0.3)
    axes[0].set_ylabel("e [deg]")
    axes[1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Fig. 11 equivalent — paper scenario, fault '{fault_name}' on segment 0 at t = {ONSET_S:g} s")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="otter-gym fig11", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/fig11", help="output directory (default results/fig11)")
    ap.add_argument("--e0", type=float, default=2.0, help="initial offset of the figure [deg] (default 2)")
    ap.add_argument("--offsets", type=float, nargs="*", default=list(PAPER_OFFSETS),
                    help="initial offsets of the table [deg] (default: the paper's six)")  # fmt: skip
    ap.add_argument("--fault", choices=sorted(FAULTS), default="paper",
                    help="fault at t = 3 s on segment 0: the paper's (loe 0.7) or a harsher variant")  # fmt: skip
    ap.add_argument("--window", type=float, nargs=2, default=(2.0, 9.0), metavar=("T0", "T1"),
                    help="time window of the figure [s]")  # fmt: skip
    args = ap.parse_args(argv)
    from experiments.common import atomic_write_json, atomic_write_text

    fault = FAULTS[args.fault]
    offsets = list(dict.fromkeys([*args.offsets, args.e0]))
    rows, fig_runs = [], {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for e0 in offsets:
            for name, _ in CONTROLLERS:
                r = run_episode(name, e0, fault)
                if e0 == args.e0:
                    fig_runs[name] = r
                if e0 in args.offsets:
                    rows.append(r)
    out = Path(args.out)
    suffix = "" if args.fault == "paper" else f"_{args.fault}"
    figure(fig_runs, out / f"fig11{suffix}.png", args.fault, *args.window)
    text = (f"Fault '{args.fault}': {fault}; scored envelope = the scenario's (docs/SCORING.md); own bound = the "
            f"controller's internal bound (ppc-ftc: own_bounds(), relaxes on detection; ppc-fixed-bound: "
            f"±α β(t)/sqrt(1-α²), fixed).\n\n" + table(rows))  # fmt: skip
    atomic_write_text(out / f"table{suffix}.md", text + "\n")
    atomic_write_json(out / f"metrics{suffix}.json", [{k: v for k, v in r.items() if k != "_arrays"} for r in rows])
    print(text)
    print(f"\nwrote {out / f'fig11{suffix}.png'}, {out / f'table{suffix}.md'}, {out / f'metrics{suffix}.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
