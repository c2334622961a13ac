"""One whole-aircraft episode flown by every policy, as a figure: the errors in their envelopes, the sideslip, the
surfaces and the throttles.

Run ``otter-gym sixdof-flight`` (or ``python -m experiments.sixdof_flight``; needs ``jsbsim``). Read top to
bottom:

1. One ``otter_gym/TwinOtter-v0`` episode: ``--level``, ``--scenario`` and ``--seed`` (the default is level 1's
   test episode 200 055 of ``engine_out``: the left engine fails at 6.4 s, the left aileron floats from 10.0 s,
   and a 32° turn follows).
2. Each policy of ``--policies`` flies it from the same reset (``baselines.make``); every step's errors, scored
   envelopes, β, surfaces and throttles are kept.
3. One figure (``--out``): θ − θr and φ − φr inside their scored envelopes, β against its bound, the
   ailerons and the rudder, the throttles; one colour per policy, the fault onsets marked.  The title gives each
   policy's steps outside and whether it lost control.
4. With ``--video PATH`` (a ``.gif``), the first policy's flight as the env renders it
   (``render_mode="rgb_array"``: the attitude indicator beside the θ and φ strips), every ``--video-every``-th
   frame, played in real time.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DEFAULT = {"level": 1, "scenario": "engine_out", "seed": 200_055}
POLICIES = ("ppc-ftc", "indi", "pid", "oracle")


def fly(policy: str, level: int, scenario: str, seed: int) -> dict[str, np.ndarray]:
    """The episode's time series under ``policy`` (degrees at the edge: the figure's units)."""
    import gymnasium as gym

    import baselines
    from otter_gym.units import DEG

    env = gym.make("otter_gym/TwinOtter-v0", scenario=scenario, level=level)
    obs, _ = env.reset(seed=seed)
    pilot = baselines.make(policy, env)
    vec = env.unwrapped._vec
    rows: dict[str, list] = {k: [] for k in ("t", "e_theta", "e_phi", "beta", "theta_lo", "theta_hi", "phi_lo",
                                             "phi_hi", "surfaces", "throttle", "cost")}  # fmt: skip
    lost = False
    for _ in range(3000):
        action, _ = pilot.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        rows["t"].append(info["time"])
        rows["e_theta"].append(info["error_theta"] / DEG)
        rows["e_phi"].append(info["error_phi"] / DEG)
        rows["beta"].append(info["beta"] / DEG)
        rows["theta_lo"].append(info["theta_bound_lower"] / DEG)
        rows["theta_hi"].append(info["theta_bound_upper"] / DEG)
        rows["phi_lo"].append(info["phi_bound_lower"] / DEG)
        rows["phi_hi"].append(info["phi_bound_upper"] / DEG)
        rows["surfaces"].append(vec.batch.applied[0] / DEG)
        rows["throttle"].append(vec._throttle[0].copy())
        rows["cost"].append(info["cost"])
        if terminated or truncated:
            lost = bool(terminated)
            break
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["lost"] = np.array(lost)
    out["onsets"] = np.concatenate([vec.batch.faults[0][vec.batch.faults[0][:, 1] != 0.0][:, 2],
                                    vec.batch.engine_failures[0][np.isfinite(vec.batch.engine_failures[0])]])
    out["beta_bound"] = np.array(vec.level.beta_bound_deg)
    return out


def draw(flights: dict[str, dict[str, np.ndarray]], title: str, path: Path) -> None:
    """The figure of :func:`fly`'s flights (module docstring, step 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=True)
    first = next(iter(flights.values()))
    t = first["t"]
    for ax, lo, hi in ((axes[0], "theta_lo", "theta_hi"), (axes[1], "phi_lo", "phi_hi")):
        ax.fill_between(t, first[lo], first[hi], color="0.9", label="scored envelope")
    axes[2].axhspan(-float(first["beta_bound"]), float(first["beta_bound"]), color="0.9", label="|β| bound")
    colours = dict(zip(POLICIES, ("C0", "C1", "C2", "k")))
    notes = []
    for name, f in flights.items():
        c = colours.get(name, None)
        axes[0].plot(f["t"], f["e_theta"], color=c, lw=1, label=name)
        axes[1].plot(f["t"], f["e_phi"], color=c, lw=1)
        axes[2].plot(f["t"], f["beta"], color=c, lw=1)
        axes[3].plot(f["t"], f["surfaces"][:, 2], color=c, lw=1)
        axes[3].plot(f["t"], f["surfaces"][:, 3], color=c, lw=1, ls="--")
        axes[3].plot(f["t"], f["surfaces"][:, 4], color=c, lw=1, ls=":")
        axes[4].plot(f["t"], f["throttle"][:, 0], color=c, lw=1)
        axes[4].plot(f["t"], f["throttle"][:, 1], color=c, lw=1, ls="--")
        notes.append(f"{name}: {int(f['cost'].sum())} steps outside" + (", lost control" if f["lost"] else ""))
    for ax in axes:
        for onset in first["onsets"]:
            ax.axvline(onset, color="r", lw=0.8, alpha=0.6)
    axes[0].set_ylim(-2, 2)  # zoomed on the envelopes (the initial errors reach ±5° and ±10°)
    axes[1].set_ylim(-4, 4)
    labels = ("θ − θr [deg]", "φ − φr [deg]", "β [deg]", "ailerons L —, R --, rudder ··· [deg]",
              "throttle L —, R --")  # fmt: skip
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s] (red: the fault onsets)")
    fig.suptitle(title + "\n" + "; ".join(notes), fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def video(policy: str, level: int, scenario: str, seed: int, path: Path, every: int) -> int:
    """The flight of ``policy`` as the env's frames (every ``every``-th step) into the GIF ``path``, in real time;
    returns the number of frames."""
    import gymnasium as gym
    from PIL import Image

    import baselines

    env = gym.make("otter_gym/TwinOtter-v0", scenario=scenario, level=level, render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    pilot = baselines.make(policy, env)
    frames = [env.render()]
    for k in range(1, 3001):
        action, _ = pilot.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if k % every == 0 or terminated or truncated:
            frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    images = [Image.fromarray(f).quantize(colors=64) for f in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    frame_ms = round(1000 * every * env.unwrapped.metadata["render_fps"] ** -1)
    images[0].save(path, save_all=True, append_images=images[1:], duration=frame_ms, loop=0, optimize=True)
    return len(images)


def main(argv: list[str] | None = None) -> int:
    import baselines

    parser = argparse.ArgumentParser(prog="otter-gym sixdof-flight", description=__doc__.split("\n")[0])
    parser.add_argument("--policies", nargs="+", default=list(POLICIES),
                        choices=list(baselines.WHOLE_AIRCRAFT_REGISTRY))
    parser.add_argument("--level", type=int, default=DEFAULT["level"], choices=(0, 1, 2))
    parser.add_argument("--scenario", default=DEFAULT["scenario"])
    parser.add_argument("--seed", type=int, default=DEFAULT["seed"])
    parser.add_argument("--out", default="docs/figures/sixdof_engine_out.png", help="the figure's file")
    parser.add_argument("--video", default=None, help="also the first policy's flight as a GIF (a path ending .gif)")
    parser.add_argument("--video-every", type=int, default=10, help="a frame every this many steps (default 10)")
    args = parser.parse_args(argv)
    if args.video is not None and not args.video.endswith(".gif"):
        parser.error(f"--video must name a .gif file, got {args.video!r}")
    if args.video_every < 1:
        parser.error(f"--video-every must be an integer >= 1, got {args.video_every}")
    flights = {p: fly(p, args.level, args.scenario, args.seed) for p in args.policies}
    title = f"TwinOtter-v0, level {args.level}, {args.scenario}, seed {args.seed}"
    draw(flights, title, Path(args.out))
    for p, f in flights.items():
        print(f"{p}: {int(f['cost'].sum())} steps outside, lost control: {bool(f['lost'])}")
    print(f"written {args.out}")
    if args.video is not None:
        n = video(args.policies[0], args.level, args.scenario, args.seed, Path(args.video), args.video_every)
        print(f"written {args.video} ({n} frames, {args.policies[0]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
