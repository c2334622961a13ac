"""Scoring against the prescribed envelope (``docs/SCORING.md``).

Rollouts that produce the records are in :mod:`otter_gym.evaluation`.

Every policy is scored on the same envelope, which the scenario defines (the env reports it
as ``info["bound_lower"]``/``info["bound_upper"]``), never the controller's own bounds.

* :class:`EpisodeRecord` — the arrays of one rollout (t = 0 and after every step).
* :func:`score_episode` — every metric of docs/SCORING.md from one record.
* :func:`summarize` — mean and 95 % confidence interval of each metric over episodes.
* :func:`confidence_interval` — one policy over episodes: Wilson for rates, Student-t otherwise.
* :func:`hierarchical_bootstrap` — a learned policy over training seeds *and* episodes.
* :func:`paired_difference` — two policies on the same episodes: the interval of the mean
  difference (paired, so the episode-to-episode spread both share cancels).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .units import DEG

__all__ = [
    "BINARY_METRICS",
    "METRICS",
    "UNIT_INTERVAL_METRICS",
    "EpisodeRecord",
    "confidence_interval",
    "hierarchical_bootstrap",
    "metric_bounds",
    "paired_difference",
    "score_episode",
    "summarize",
]

POST_FAULT_WINDOW_S = 3.0
STEADY_STATE_FRACTION = 0.2
SATURATION_TOLERANCE = 1e-6
N_BOOT = 4000
"""Default number of bootstrap resamples (:func:`hierarchical_bootstrap`, :func:`paired_difference`)."""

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
    """Every metric of docs/SCORING.md (see :data:`METRICS`) for one episode."""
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


# --------------------------------------------------------------------------------------------
# bootstrap intervals
# --------------------------------------------------------------------------------------------

Interval = tuple[float, float, float]
"""``(mean, low, high)``."""

_CHUNK_ELEMENTS = 1 << 21
"""Resamples are drawn in chunks of about this many array elements (bounded memory)."""


def _check_bootstrap_args(n_boot: int, confidence: float) -> None:
    if isinstance(n_boot, bool) or not isinstance(n_boot, (int, np.integer)) or n_boot < 1:
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def _bootstrap(
    groups: Sequence[NDArray[np.float64]],
    weights: Sequence[float],
    *,
    shared_episodes: bool,
    n_boot: int,
    confidence: float,
    rng: np.random.Generator | int | None,
) -> Interval:
    """The one two-level percentile bootstrap behind :func:`hierarchical_bootstrap` and
    :func:`paired_difference`.

    Parameters
    ----------
    groups : sequence of 2-D float arrays, shape ``(n_seeds_k, n_episodes)``
        Per-episode values of one policy per array, one row per training seed; NaN marks a
        missing value.  Each resample draws every array's rows (seeds) with replacement,
        independently per array.
    weights : sequence of float
        The statistic combines the arrays as ``Σ_k weights[k] · (mean over array k)``.
    shared_episodes : bool
        True: the episodes are the same for every row and array (columns are aligned), so one
        draw of episode indices serves every resampled seed of every array; the per-episode
        value is the weighted sum of the means over the resampled seeds (NaN where any array
        has no finite value), and the statistic is its mean over the resampled episodes with
        a finite value.  False (one array only): the columns are unrelated — each resampled
        seed draws its own episodes, as many as it has finite values, and the statistic is
        the mean over all the pooled draws.
    n_boot, confidence, rng
        See :func:`hierarchical_bootstrap`.

    Returns
    -------
    (mean, low, high) : tuple of float
        The statistic on the data as given and the equal-tailed percentile interval of its
        resampled values; NaN for all three when there is no finite value.
    """
    _check_bootstrap_args(n_boot, confidence)
    gen = np.random.default_rng(rng)
    mats = [np.asarray(g, dtype=np.float64) for g in groups]
    w = np.asarray(weights, dtype=np.float64)
    if shared_episodes:
        per_episode = sum(wk * _nanmean(m, axis=0) for wk, m in zip(w, mats))
        point = _nanmean(per_episode)
        n_episodes = mats[0].shape[1]
        width = sum(m.shape[0] for m in mats) * n_episodes
    else:
        if len(mats) != 1:
            raise ValueError("unshared episodes are resampled for one policy only")
        (m,) = mats
        # finite values first in each row; a seed with none contributes nothing and is dropped
        counts = np.isfinite(m).sum(axis=1)
        order = np.argsort(~np.isfinite(m), axis=1, kind="stable")
        m = np.take_along_axis(m, order, axis=1)[counts > 0]
        counts = counts[counts > 0]
        point = float(w[0] * m[np.isfinite(m)].mean()) if len(counts) else math.nan
        width = m.size
    if not math.isfinite(point):
        return (math.nan, math.nan, math.nan)
    chunk = max(1, _CHUNK_ELEMENTS // max(width, 1))
    stats = np.empty(n_boot)
    for start in range(0, n_boot, chunk):
        b = min(chunk, n_boot - start)
        if shared_episodes:
            ep = gen.integers(0, n_episodes, size=(b, n_episodes))
            value = np.zeros((b, n_episodes))
            for wk, mk in zip(w, mats):
                seeds = gen.integers(0, mk.shape[0], size=(b, mk.shape[0]))
                value += wk * _nanmean(mk[seeds[:, :, None], ep[:, None, :]], axis=1)
            stats[start : start + b] = _nanmean(value, axis=1)
        else:
            seeds = gen.integers(0, len(counts), size=(b, len(counts)))
            n = counts[seeds]  # (b, S): how many episodes each resampled seed draws
            ep = np.floor(gen.random((b, len(counts), m.shape[1])) * n[:, :, None]).astype(np.intp)
            mask = np.arange(m.shape[1]) < n[:, :, None]
            draws = np.where(mask, m[seeds[:, :, None], ep], 0.0)
            stats[start : start + b] = w[0] * draws.sum(axis=(1, 2)) / n.sum(axis=1)
    stats = stats[np.isfinite(stats)]
    if len(stats) == 0:
        return (point, math.nan, math.nan)
    tail = 50.0 * (1.0 - confidence)
    lo, hi = np.percentile(stats, [tail, 100.0 - tail])
    return (point, float(lo), float(hi))


def _nanmean(x: NDArray[np.float64], axis: int | None = None) -> Any:
    """Mean of the finite entries (NaN where there is none), without numpy's empty-slice warning."""
    finite = np.isfinite(x)
    total = np.where(finite, x, 0.0).sum(axis=axis)
    count = finite.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return float(out) if axis is None else out


def hierarchical_bootstrap(
    values_by_seed: Sequence[Sequence[float] | NDArray[np.float64]],
    n_boot: int = N_BOOT,
    confidence: float = 0.95,
    rng: np.random.Generator | int | None = 0,
    bounds: tuple[float, float] = (-math.inf, math.inf),
) -> Interval:
    """Mean and interval of a metric over training seeds and episodes (a learned policy).

    Each resample draws the training seeds with replacement, then, within each drawn seed,
    that seed's episodes with replacement; the statistic is the mean over all the pooled
    episodes.  The interval is the equal-tailed percentile interval of the resampled
    statistic, so it widens when the seeds disagree (a t-interval over a few seed means, or
    an interval over the pooled episodes as if they were independent, does not show that).

    Parameters
    ----------
    values_by_seed : sequence of 1-D array-likes
        One array per training seed: the metric on each episode.  The arrays may have
        different lengths; non-finite values (NaN: e.g. a post-fault peak without a fault;
        ±inf) are dropped, and a seed with no finite value is left out.
    n_boot : int, default :data:`N_BOOT`
        Number of resamples.
    confidence : float, default 0.95
        Coverage of the interval, in (0, 1).
    rng : numpy.random.Generator or int or None, default 0
        Source of the resampling.  An int (the default: 0) gives the same interval on every
        call, so published tables regenerate exactly; a Generator is advanced.
    bounds : (float, float), default (−inf, inf)
        The range the quantity can take; the interval is clipped to it.

    Returns
    -------
    (mean, low, high) : tuple of float
        ``mean`` is the mean over all finite values of all seeds.  With one seed this is the
        ordinary percentile bootstrap over episodes.  All NaN when there is no finite value.

    Examples
    --------
    >>> mean, lo, hi = hierarchical_bootstrap([[1.0, 1.2, 0.9], [2.0, 2.1, 1.8]])
    >>> lo < mean < hi
    True
    """
    rows = [np.asarray(v, dtype=np.float64).ravel() for v in values_by_seed]
    if not rows:
        return (math.nan, math.nan, math.nan)
    padded = np.full((len(rows), max(len(r) for r in rows)), np.nan)
    for i, r in enumerate(rows):
        padded[i, : len(r)] = r
    mean, lo, hi = _bootstrap([padded], [1.0], shared_episodes=False, n_boot=n_boot, confidence=confidence, rng=rng)
    return (mean, max(lo, bounds[0]), min(hi, bounds[1]))


def _as_seed_matrix(x: Any, name: str) -> NDArray[np.float64]:
    m = np.asarray(x, dtype=np.float64)
    if m.ndim == 1:
        m = m[None, :]
    if m.ndim != 2 or m.shape[0] == 0:
        raise ValueError(f"{name} must have shape (episodes,) or (training seeds, episodes), got shape {m.shape}")
    return m


def _align(keys_a: Sequence[Hashable], keys_b: Sequence[Hashable], n_a: int, n_b: int) -> NDArray[np.intp]:
    """Indices into b's episodes that put them in a's order (ValueError unless the same episodes)."""
    keys_a, keys_b = list(keys_a), list(keys_b)
    for name, keys, n in (("a", keys_a, n_a), ("b", keys_b, n_b)):
        if len(keys) != n:
            raise ValueError(f"{name} has {n} episodes but {len(keys)} episode keys")
        if len(set(keys)) != len(keys):
            dup = sorted((k for k, c in collections.Counter(keys).items() if c > 1), key=repr)[:5]
            raise ValueError(f"episode keys of {name} repeat (e.g. {dup}): each episode must appear once")
    set_a, set_b = set(keys_a), set(keys_b)  # once: built per element, this was O(n²) (minutes at 20 000)
    only_a = [k for k in keys_a if k not in set_b]
    only_b = [k for k in keys_b if k not in set_a]
    if only_a or only_b:
        raise ValueError(
            "paired differences need the same episodes for both policies: "
            f"{len(only_a)} episode(s) only in a (e.g. {only_a[:5]}), {len(only_b)} only in b (e.g. {only_b[:5]})"
        )
    where = {k: i for i, k in enumerate(keys_b)}
    return np.array([where[k] for k in keys_a], dtype=np.intp)


def paired_difference(
    a: Sequence[float] | NDArray[np.float64],
    b: Sequence[float] | NDArray[np.float64],
    keys_a: Sequence[Hashable] | None = None,
    keys_b: Sequence[Hashable] | None = None,
    n_boot: int = N_BOOT,
    confidence: float = 0.95,
    rng: np.random.Generator | int | None = 0,
) -> Interval:
    """Mean difference ``a − b`` of a metric between two policies on the same episodes.

    The episodes are resampled with replacement and the statistic is the mean over them of
    the per-episode difference, so what the episodes have in common (an easy or a hard
    episode for everyone) cancels and the interval is that of the comparison, not of either
    policy.  A learned policy may give one row per training seed: then each resample also
    draws that policy's seeds with replacement (independently for ``a`` and ``b``), and its
    per-episode value is the mean over the drawn seeds — the same two-level bootstrap as
    :func:`hierarchical_bootstrap`, with the episodes shared between the seeds.

    Parameters
    ----------
    a, b : array-like, shape ``(n_episodes,)`` or ``(n_seeds, n_episodes)``
        The metric per episode (per training seed and episode).  Without keys, column ``i``
        of ``a`` and of ``b`` must be the same episode.  A non-finite value (NaN: e.g. a
        post-fault peak without a fault) drops that episode from the comparison (pairwise);
        for a policy with several seeds, from that seed's mean only.
    keys_a, keys_b : sequence of hashable, optional
        The episode of each column (e.g. its seed, or ``(seed, initial error)``).  Given,
        ``b`` is reordered to ``a``'s episodes; both must hold the same episodes, each once.
    n_boot, confidence, rng
        As in :func:`hierarchical_bootstrap` (an int ``rng``, default 0, is deterministic).

    Returns
    -------
    (mean, low, high) : tuple of float
        Mean of ``a − b`` over the episodes where both are finite and its percentile
        interval.  Identical inputs give ``(0, 0, 0)``.  All NaN if no episode is left.

    Raises
    ------
    ValueError
        When ``a`` and ``b`` are not the same episodes: different numbers of episodes
        (without keys), or keys that differ, repeat or do not match the data.

    Notes
    -----
    A bootstrap sees only the variation in the sample: for 0/1 data (success) where no
    episode tells the two policies apart, the interval is ``[0, 0]`` — no evidence of a
    difference on these episodes, not a difference known to be zero.  Report each policy's
    own rate interval (Wilson) next to it.
    """
    ma, mb = _as_seed_matrix(a, "a"), _as_seed_matrix(b, "b")
    if keys_a is None and keys_b is None:
        if ma.shape[1] != mb.shape[1]:
            raise ValueError(
                f"paired differences need the same episodes for both policies: a has {ma.shape[1]} episodes, "
                f"b has {mb.shape[1]} (pass keys_a and keys_b to align them by episode seed)"
            )
    elif keys_a is None or keys_b is None:
        raise ValueError("pass both keys_a and keys_b, or neither")
    else:
        mb = mb[:, _align(keys_a, keys_b, ma.shape[1], mb.shape[1])]
    # pairwise: an episode missing for one policy is missing for the comparison
    both = _nanmean(ma, axis=0) + _nanmean(mb, axis=0)
    ma = np.where(np.isfinite(both), ma, np.nan)
    mb = np.where(np.isfinite(both), mb, np.nan)
    if np.array_equal(ma, mb, equal_nan=True):
        d = _nanmean(both)
        return (math.nan,) * 3 if math.isnan(d) else (0.0, 0.0, 0.0)
    return _bootstrap([ma, mb], [1.0, -1.0], shared_episodes=True, n_boot=n_boot, confidence=confidence, rng=rng)
