"""Scoring against the prescribed envelope (``shared/design/SCORING.md``).

Rollouts that produce the records are in :mod:`otter_gym.evaluation`.

Every policy is scored on the same envelope, which the scenario defines (the env reports it
as ``info["bound_lower"]``/``info["bound_upper"]``), never the controller's own bounds.

* :class:`EpisodeRecord` — the arrays of one rollout (t = 0 and after every step).
* :func:`score_episode` — every metric of SCORING.md from one record.
* :func:`summarize` — mean and 95 % confidence interval of each metric over episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BINARY_METRICS",
    "METRICS",
    "UNIT_INTERVAL_METRICS",
    "EpisodeRecord",
    "confidence_interval",
    "metric_bounds",
    "score_episode",
    "summarize",
]

DEG = math.pi / 180.0
POST_FAULT_WINDOW_S = 3.0
STEADY_STATE_FRACTION = 0.2
SATURATION_TOLERANCE = 1e-6

METRICS: dict[str, str] = {
    "success": "no step outside the envelope and no loss of control (1/0)",
    "violation_fraction": "share of steps outside the envelope",
    "first_violation_s": "time of the first step outside (inf if none; averages cover the finite ones only)",
    "worst_margin": "max of e/upper (e >= 0) or e/lower (e < 0); < 1 means always inside",
    "iae_deg_s": "integral of |e| dt [deg s]",
    "rmse_deg": "RMS of e [deg]",
    "steady_state_error_deg": "max |e| over the last 20% of the episode [deg]",
    "settling_time_s": "time after which |e| stays below the final half-width (inf if never; averages: finite only)",
    "post_fault_peak_deg": "max |e| in the 3 s after each fault onset, worst over faults [deg] (nan: no fault)",
    "effort_seg1_rad2_s": "integral of the commanded deflection squared, segment 1 [rad^2 s]",
    "effort_seg2_rad2_s": "integral of the commanded deflection squared, segment 2 [rad^2 s]",
    "chatter_seg1_rad": "total variation of the commanded deflection, segment 1 [rad]",
    "chatter_seg2_rad": "total variation of the commanded deflection, segment 2 [rad]",
    "saturation_fraction": "share of steps with a segment commanded to a travel limit",
    "loss_of_control": "terminated early by loss of control (1/0)",
    "duration_s": "simulated time [s]",
}
"""Metric names and definitions (the columns of the benchmark tables)."""


@dataclass
class EpisodeRecord:
    """One rollout: index 0 is the reset, index k the state after step k (SI, rad)."""

    time: NDArray[np.float64]
    error: NDArray[np.float64]
    bound_lower: NDArray[np.float64]
    bound_upper: NDArray[np.float64]
    action: NDArray[np.float64]
    """Normalised actions, shape (T, 2) (one fewer than the other arrays)."""
    deflection_cmd: NDArray[np.float64]
    """Commanded deflections [rad], shape (T, 2)."""
    final_half_width: float
    fault_onsets: tuple[float, ...] = ()
    duration_s: float = 0.0
    loss_of_control: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return len(self.action)


def score_episode(rec: EpisodeRecord) -> dict[str, float | str | None]:
    """Every metric of SCORING.md (see :data:`METRICS`) for one episode."""
    t = np.asarray(rec.time, dtype=np.float64)[1:]
    e = np.asarray(rec.error, dtype=np.float64)[1:]
    lo = np.asarray(rec.bound_lower, dtype=np.float64)[1:]
    up = np.asarray(rec.bound_upper, dtype=np.float64)[1:]
    n = len(e)
    if n == 0:
        raise ValueError("score_episode needs at least one step")
    dt = float(t[0] - rec.time[0])
    outside = (e >= up) | (e <= lo)
    abs_e = np.abs(e)
    margin = np.where(e >= 0, e / up, e / lo)
    horizon = rec.duration_s if rec.duration_s > 0 else float(t[-1])
    ss = abs_e[t >= (1.0 - STEADY_STATE_FRACTION) * horizon - 1e-9]
    above = np.flatnonzero(abs_e >= rec.final_half_width)
    if len(above) == 0:
        settling = 0.0
    elif above[-1] == n - 1 or rec.loss_of_control:
        settling = math.inf
    else:
        settling = float(t[above[-1] + 1])
    peaks = [float(abs_e[(t >= tf) & (t <= tf + POST_FAULT_WINDOW_S)].max(initial=0.0)) / DEG
             for tf in rec.fault_onsets if tf <= t[-1]]  # fmt: skip
    cmd = np.asarray(rec.deflection_cmd, dtype=np.float64)
    act = np.asarray(rec.action, dtype=np.float64)
    tv = np.abs(np.diff(cmd, axis=0)).sum(axis=0) if len(cmd) > 1 else np.zeros(2)
    lost = rec.loss_of_control is not None
    return {
        "success": float(not outside.any() and not lost),
        "violation_fraction": float(outside.mean()),
        "first_violation_s": float(t[np.argmax(outside)]) if outside.any() else math.inf,
        "worst_margin": float(margin.max()),
        "iae_deg_s": float(abs_e.sum() * dt / DEG),
        "rmse_deg": float(np.sqrt(np.mean(e * e)) / DEG),
        "steady_state_error_deg": float(ss.max() / DEG) if len(ss) else math.nan,
        "settling_time_s": settling,
        "post_fault_peak_deg": max(peaks) if peaks else math.nan,
        "effort_seg1_rad2_s": float((cmd[:, 0] ** 2).sum() * dt),
        "effort_seg2_rad2_s": float((cmd[:, 1] ** 2).sum() * dt),
        "chatter_seg1_rad": float(tv[0]),
        "chatter_seg2_rad": float(tv[1]),
        "saturation_fraction": float((np.abs(act) >= 1.0 - SATURATION_TOLERANCE).any(axis=1).mean()),
        "loss_of_control": float(lost),
        "duration_s": float(t[-1]),
        "loss_reason": rec.loss_of_control,
    }


BINARY_METRICS = ("success", "loss_of_control")
"""Metrics that are 0/1 per episode: their intervals are Wilson score intervals."""


UNIT_INTERVAL_METRICS = ("success", "loss_of_control", "violation_fraction", "saturation_fraction")
"""Metrics that are shares in [0, 1]; every other metric is ≥ 0."""


def confidence_interval(
    values, confidence: float = 0.95, binary: bool = False, bounds: tuple[float, float] = (-math.inf, math.inf)
) -> tuple[float, float, float]:
    """``(mean, low, high)`` of the finite ``values``: Student-t, or Wilson for 0/1 data.

    The interval is truncated to ``bounds``, the range the quantity can take (a share cannot
    be below 0 however few the samples).
    """
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return (math.nan, math.nan, math.nan)
    mean = float(v.mean())
    if binary:
        ci = stats.binomtest(round(v.sum()), len(v)).proportion_ci(confidence, method="wilson")
        lo, hi = float(ci.low), float(ci.high)
    elif len(v) == 1 or v.std() == 0:
        lo = hi = mean
    else:
        half = float(stats.t.ppf(0.5 + confidence / 2, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
        lo, hi = mean - half, mean + half
    return (mean, max(lo, bounds[0]), min(hi, bounds[1]))


def metric_bounds(name: str) -> tuple[float, float]:
    """The range a metric can take: [0, 1] for shares, [0, ∞) otherwise."""
    return (0.0, 1.0) if name in UNIT_INTERVAL_METRICS else (0.0, math.inf)


def summarize(results: list[dict], confidence: float = 0.95) -> dict[str, tuple[float, float, float]]:
    """``{metric: (mean, ci_low, ci_high)}`` over episodes (:func:`confidence_interval`)."""
    return {
        name: confidence_interval([r.get(name, math.nan) for r in results if r.get(name) is not None], confidence,
                                  binary=name in BINARY_METRICS, bounds=metric_bounds(name))
        for name in METRICS
    }
