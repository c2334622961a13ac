"""What the oracle's privileged knowledge is worth, one input at a time.

``python -m experiments.oracle_ablation [--episodes 512] [--out results/oracle_ablation]``

The oracle (``baselines/oracle.py``) reads the true state, the true coefficients, the expected
gust and the true faults.  A learned student distilled from it (``rl-ftc`` with its optional
DAgger phase, ``experiments/distill.py``) can only infer them from what it measures, so the
question for distillation is which of them the oracle's score rests on.  Read top to bottom:

1. **Episodes**: the validation episodes ``otter-gym train`` selects checkpoints on (its
   mixture of the fault suites and its seeds, :data:`experiments.train.VALIDATION_MIXTURE`),
   the same for every row.
2. **Rows**: ``ppc-ftc`` (what a controller without privilege reaches), the oracle with every
   input, then the oracle with each input replaced by what every controller has
   (``Oracle(privileged_inputs=...)``: the measured state, the nominal coefficients, no gust,
   healthy surfaces), and with only the faults known.
3. **Scores**: success rate, its paired difference from the full oracle (episodes the full
   oracle keeps and the variant loses, and the reverse), mean chatter of segment 1 and IAE.

Results go to ``<out>/oracle_ablation.json`` and ``.md`` with the configuration.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass

import numpy as np

import baselines
from baselines.oracle import PRIVILEGED_INPUTS, Oracle
from otter_gym.evaluation import evaluate
from otter_gym.scenarios import Scenario

from .common import atomic_write_json, atomic_write_text, markdown_table, provenance
from .train import VALIDATION_MIXTURE, VALIDATION_SEED


def _without(*left_out: str) -> tuple[str, ...]:
    return tuple(k for k in PRIVILEGED_INPUTS if k not in left_out)


ROWS: dict[str, tuple[str, ...] | None] = {
    "ppc-ftc (no privilege)": None,
    "oracle (everything)": PRIVILEGED_INPUTS,
    "oracle, measured state": _without("state"),
    "oracle, nominal coefficients": _without("coefficients"),
    "oracle, no gust": _without("gust"),
    "oracle, healthy surfaces": _without("faults"),
    "oracle, faults and gust": ("gust", "faults"),
    "oracle, faults only": ("faults",),
}
"""Row label → the oracle's privileged inputs (None: the reference policy ppc-ftc)."""


@dataclass
class AblationConfig:
    episodes: int = 512
    """Validation episodes (seeds from VALIDATION_SEED, the training mixture of fault suites)."""
    out: str = "results/oracle_ablation"
    """Output folder."""


def _policy(inputs: tuple[str, ...] | None):
    if inputs is None:
        return lambda env: baselines.make("ppc-ftc", env)
    return lambda env: Oracle(env, privileged_inputs=inputs)


def run(cfg: AblationConfig) -> list[dict]:
    if cfg.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
    suite = Scenario(name="validation", mixture=VALIDATION_MIXTURE)
    scored: dict[str, list[dict]] = {}
    for label, inputs in ROWS.items():
        t0 = time.perf_counter()
        scored[label] = evaluate(_policy(inputs), suite, cfg.episodes, VALIDATION_SEED,
                                 num_envs=min(cfg.episodes, 512), progress=False)  # fmt: skip
        print(f"{label}: {time.perf_counter() - t0:.1f} s", flush=True)
    full = np.array([r["success"] for r in scored["oracle (everything)"]])
    rows = []
    for label, res in scored.items():
        success = np.array([r["success"] for r in res])
        rows.append({
            "row": label,
            "privileged_inputs": list(ROWS[label]) if ROWS[label] is not None else None,
            "success": float(success.mean()),
            "lost_vs_full_oracle": int(((full == 1) & (success < 1)).sum()),
            "gained_vs_full_oracle": int(((full < 1) & (success == 1)).sum()),
            "chatter_seg1_rad": float(np.mean([r["chatter_seg1_rad"] for r in res])),
            "iae_deg_s": float(np.mean([r["iae_deg_s"] for r in res])),
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.oracle_ablation", description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=AblationConfig.episodes, help="validation episodes (%(default)s)")
    ap.add_argument("--out", default=AblationConfig.out, help="output folder (default: %(default)s)")
    args = ap.parse_args(argv)
    cfg = AblationConfig(episodes=args.episodes, out=args.out)
    rows = run(cfg)
    header = ["row", "success", "lost vs full oracle", "gained", "chatter seg1 [rad]", "IAE [° s]"]
    md = markdown_table(header, [[r["row"], r["success"], r["lost_vs_full_oracle"], r["gained_vs_full_oracle"],
                                  r["chatter_seg1_rad"], r["iae_deg_s"]] for r in rows])  # fmt: skip
    print(md)
    atomic_write_text(f"{cfg.out}/oracle_ablation.md", md + "\n")
    atomic_write_json(f"{cfg.out}/oracle_ablation.json", {"config": asdict(cfg), "validation_seed": VALIDATION_SEED,
                                                          "mixture": [list(m) for m in VALIDATION_MIXTURE],
                                                          **provenance(), "rows": rows})  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
