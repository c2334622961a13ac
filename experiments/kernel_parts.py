"""Where the vector env's step goes: the step kernel timed whole and with one part removed at a time.

Run ``otter-gym bench-speed --kernel-parts`` (or ``python -m experiments.kernel_parts``). Read top
to bottom:

1. **The aircraft**: N of them (``standard`` episodes by default) are reset and flown for 30
   steps with trim-hold actions, so that they are mid-episode: envelopes converging,
   some faults begun. The kernel's arrays are then copied, to restore before every timing.
2. **The parts**: each entry of :data:`PARTS` is a set of textual edits of the kernel's
   source (``otter_gym/envs/kernel.py``: the step kernel and the observation it writes) that
   removes one part, e.g. the RK4 call replaced by a trivial update. The edited source is
   compiled afresh, serial, as the env's own serial kernel is, so every figure is one core's.
3. **The timing**: the whole kernel and each variant step the same aircraft ``steps`` times from
   the same restored state, best of ``repeats``. A part's cost is the whole kernel's time minus
   its variant's, per aircraft and step.

The parts interact: removing the integrator leaves the aircraft where they are, and the work
after it then differs. So the costs need not add up to the whole, and from run to run the smaller
ones move by 10 ns or more (three quiet runs: envelopes 14–32 ns, faults 1–19 ns).
:func:`check_parts` fails loudly, naming the part, when an edit no longer applies to the
kernel's source (the kernel changed; update the edit here).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

PARTS: dict[str, tuple[tuple[str, str], ...]] = {
    "RK4 integration": (
        ("""                _integrate_block(w[W_V], w[W_ALPHA], w[W_THETA], w[W_Q], w[N_WORK_ROWS + 2 * s],
                                 w[N_WORK_ROWS + 2 * s + 1], w[W_GUST], w[W_COEF:N_WORK_ROWS], active[lo:lo + width],
                                 plant, h)  # fmt: skip""", "                w[W_V, 0] += 1e-12 * lo"),
    ),
    "faults": (
        ("u1 = apply_faults_jit(t, p1, 0.0, fault_table[i], max_move, True)", "u1 = p1"),
        ("u2 = apply_faults_jit(t, p2, 1.0, fault_table[i], max_move, True)", "u2 = p2"),
    ),
    "noise draw": (
        ("                _draw_noise(pointers, int_state, noise, i)\n", "                pass\n"),
    ),
    "reference": (
        ("r, rd, rdd = reference_jit(t, ref_params[i])", "r, rd, rdd = state[i, S_THETA], 0.0, 0.0"),
    ),
    "envelopes": (
        ("nom_lower, nom_upper, lower, upper, event = _envelopes(config, fault_table, i, t, int_state[i, I_STEP], "
         "decay,\n                                                           decay_key)  # fmt: skip",
         "nom_lower, nom_upper, lower, upper, event = -0.01, 0.01, -0.01, 0.01, 0.0"),
    ),
    "observation writes": (
        ("""    for j in range(len(vals)):
        v = vals[j]
        lo = obs_low[j]
        hi = obs_high[j]
        obs[i, j] = lo if v < lo else (hi if v > hi else v)""",
         "    obs[i, 0] = mV + ma + mth + mq + r + rd + rdd + nom_lower + nom_upper + t"),
    ),
}  # fmt: skip
"""Each part of the step kernel and the edits of its source that remove it."""

_START = "@numba.njit(cache=True, inline=\"always\")\ndef _observe("
_END = "\n# The serial kernel is compiled with parallel=True too"


def _kernel_source() -> str:
    """The source from ``_observe`` to the end of ``_make_step_kernel`` (what the edits apply to)."""
    import inspect

    from otter_gym.envs import kernel

    src = inspect.getsource(kernel)
    if src.count(_START) != 1 or _END not in src:
        raise ValueError("otter_gym/envs/kernel.py no longer has _observe (its decorator as in "
                         "experiments/kernel_parts._START) before the kernels' compilation (_END): update "
                         "experiments/kernel_parts")  # fmt: skip
    return src[src.index(_START):src.index(_END)]


def check_parts(parts: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """The parts asked for (all by default), once every one of their edits applies to the kernel's source."""
    names = tuple(PARTS) if parts is None else tuple(parts)
    unknown = [p for p in names if p not in PARTS]
    if unknown:
        raise KeyError(f"unknown kernel part(s) {unknown}; known: {list(PARTS)}")
    src = _kernel_source()
    for name in names:
        for old, _ in PARTS[name]:
            if src.count(old) != 1:
                raise ValueError(f"kernel part {name!r}: its edit no longer applies to otter_gym/envs/kernel.py "
                                 f"(the text {old.strip()[:60]!r}... occurs {src.count(old)} times, not once); "
                                 "update experiments/kernel_parts.PARTS")  # fmt: skip
    return names


def _compile(edits: tuple[tuple[str, str], ...]):
    """The serial step kernel with ``edits`` applied to its source, compiled afresh (no disk cache)."""
    import numba

    from otter_gym.envs import kernel

    src = _kernel_source().replace("cache=True", "cache=False")
    for old, new in edits:
        src = src.replace(old, new)
    namespace = dict(vars(kernel))
    exec(compile(src, f"<kernel variant of {kernel.__file__}>", "exec"), namespace)
    return numba.njit(parallel=True)(namespace["_make_step_kernel"](False))


def time_parts(scenario: str = "standard", n: int = 4096, steps: int = 20, repeats: int = 7,
               parts: tuple[str, ...] | None = None) -> dict:
    """ns per aircraft and step of the whole serial kernel and of each part (whole − variant).

    Example:
        >>> out = time_parts(n=64, steps=2, repeats=1, parts=("faults",))  # doctest: +SKIP
        >>> sorted(out["parts_ns"])  # doctest: +SKIP
        ['faults']
    """
    import gymnasium as gym
    import numba

    import otter_gym
    from otter_gym.dynamics import ActuatorParams
    from otter_gym.envs import kernel as K
    from otter_gym.units import DEG
    from otter_gym.validation import check_real

    names = check_parts(parts)
    n = int(check_real("n (aircraft)", n, 1, 1_000_000, integer=True))
    steps = int(check_real("steps", steps, 1, 10_000, integer=True))
    repeats = int(check_real("repeats", repeats, 1, 100, integer=True))
    venv = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario=scenario)
    venv.reset(seed=0)
    hold = np.full((n, 2), float(ActuatorParams().to_action(-1.5 * DEG)))
    for _ in range(30):
        venv.step(hold)
    b = venv.unwrapped._batch
    saved = [a.copy() for a in b._arrays]
    outs = (np.empty((n, K.N_OBS), np.float32), np.empty((n, K.N_INFO)), np.zeros(n), np.zeros(n, bool),
            np.zeros(n, bool))  # fmt: skip
    active = np.ones(n, dtype=np.bool_)

    def per_aircraft_ns(kernel_fn) -> float:
        best = np.inf
        for _ in range(repeats + 1):  # the first run compiles
            for a, a0 in zip(b._arrays, saved):
                a[...] = a0
            t0 = time.perf_counter()
            for _ in range(steps):
                kernel_fn(active, hold, *b._arrays, b.constants, b.dt, b.substeps, *outs)
            best = min(best, (time.perf_counter() - t0) / steps)
        return best / n * 1e9

    with warnings.catch_warnings():  # compiling: the serial kernel has no prange (as kernel._step_serial)
        warnings.simplefilter("ignore", numba.NumbaPerformanceWarning)
        whole = per_aircraft_ns(_compile(()))
        costs = {name: whole - per_aircraft_ns(_compile(PARTS[name])) for name in names}
    venv.close()
    return {"scenario": scenario, "num_envs": n, "whole_ns": whole, "parts_ns": costs,
            "rest_ns": whole - sum(costs.values())}  # fmt: skip


def report(res: dict, columns: int = 4) -> str:
    """The figures as Markdown table rows of ``columns`` cells (``bench-speed``'s table has 5)."""
    blank = " |" * (columns - 2)
    lines = [f"| step kernel, one core, N={res['num_envs']} {res['scenario']} episodes, ns per aircraft and step | "
             f"{res['whole_ns']:.0f} |{blank}"]  # fmt: skip
    lines += [f"| of which: {name} | {ns:.0f} |{blank}" for name, ns in res["parts_ns"].items()]
    lines.append(f"| of which: the rest (servo, info, reward, bookkeeping) | {res['rest_ns']:.0f} |{blank}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.kernel_parts", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="standard", help="scenario suite of the aircraft (default: %(default)s)")
    ap.add_argument("--num-envs", type=int, default=4096, help="aircraft (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=7, help="timing repeats, the best is kept (default: %(default)s)")
    args = ap.parse_args(argv)
    print(report(time_parts(args.scenario, args.num_envs, repeats=args.repeats)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
