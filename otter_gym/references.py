"""Pitch reference signals θr(t) with exact first and second derivatives.

Every reference is a sum of an offset, up to :data:`MAX_SINES` sinusoids and up to
:data:`MAX_STEPS` smoothed steps, relative to the operating point's trim pitch::

    θr(t) = θ_trim + offset + Σ A_k sin(ω_k t + φ_k) + Σ Δ_j s((t − t_j)/τ)

where ``s`` is the quintic smoothstep ``10τ³ − 15τ⁴ + 6τ⁵`` (C² at both ends), so θ̇r and
θ̈r are exact and bounded — a backstepping controller needs θ̈r.  The four user-facing
kinds (``constant``, ``sine``, ``steps``, ``random``) are all special cases, which is what
lets one compiled kernel evaluate a batch of mixed references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .jit_utils import sincos, stable_argsort_jit
from .units import DEG
from .validation import check_name, check_real, check_real_array

__all__ = ["MAX_ACCEL_RAD_S2", "MAX_RATE_RAD_S", "MAX_SINES", "MAX_STEPS", "REFERENCE_FIELDS", "REFERENCE_KINDS",
           "ReferenceSpec", "reference_from_dict", "reference_from_fields"]  # fmt: skip

MAX_SINES = 4
MAX_STEPS = 8
REFERENCE_KINDS = ("constant", "sine", "steps", "random")
MAX_EXCURSION_DEG = 8.0
"""Largest |θr − θ_trim| a reference may command (keeps V inside the credible 50–95 m/s)."""

MAX_RATE_RAD_S = 10.0
"""Largest |θ̇r| a reference may have: the observation's range for it (573°/s, far beyond flight)."""
MAX_ACCEL_RAD_S2 = 100.0
"""Largest |θ̈r| a reference may have: the observation's range for it."""
STEP_PEAK_RATE = 1.875
"""Peak of the smoothed step's rate per unit step and 1/τ: max of 30 x²(1−x)² at x = 1/2."""
STEP_PEAK_ACCEL = 60.0 * (3 - math.sqrt(3)) / 6 * (3 + math.sqrt(3)) / 6 * math.sqrt(3) / 3
"""Peak of its acceleration per unit step and 1/τ², at x = (3−√3)/6."""

# packed row layout (what the kernel evaluates)
_BASE = 0
_AMP = 1
_FREQ = _AMP + MAX_SINES
_PHASE = _FREQ + MAX_SINES
_RISE = _PHASE + MAX_SINES
_STEP_T = _RISE + 1
_STEP_D = _STEP_T + MAX_STEPS
REFERENCE_ROW = _STEP_D + MAX_STEPS

# field layout: a ReferenceSpec as numbers (ReferenceSpec.fields, reference_from_fields), the
# form compiled code draws and stores; unlike the packed row it keeps the kind and the offset
R_KIND, R_OFFSET, R_N_SINES = 0, 1, 2
R_SINES = 3  # (amplitude, frequency, phase) per component
R_N_STEPS = R_SINES + 3 * MAX_SINES
R_STEPS = R_N_STEPS + 1  # (time, increment) per step
R_RISE = R_STEPS + 2 * MAX_STEPS
REFERENCE_FIELDS = R_RISE + 1


def _reference_core(t, row):
    """``(θr, θ̇r, θ̈r)`` at time ``t`` for one packed row (scalar code, numba-compiled too)."""
    r = row[_BASE]
    rd = 0.0
    rdd = 0.0
    for k in range(MAX_SINES):
        a = row[_AMP + k]
        if a != 0.0:
            w = row[_FREQ + k]
            s, c = sincos(w * t + row[_PHASE + k])
            r += a * s
            rd += a * w * c
            rdd -= a * w * w * s
    tau = row[_RISE]
    for j in range(MAX_STEPS):
        if t <= row[_STEP_T + j]:
            break  # steps are packed in order of time (pack_fields_jit): the later ones have not begun
        d = row[_STEP_D + j]
        if d != 0.0:
            x = (t - row[_STEP_T + j]) / tau
            if x >= 1.0:
                r += d
            elif x > 0.0:
                x2 = x * x
                r += d * x2 * x * (10.0 - 15.0 * x + 6.0 * x2)
                rd += d * 30.0 * x2 * (1.0 - x) * (1.0 - x) / tau
                rdd += d * 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (tau * tau)
    return r, rd, rdd


reference_jit = numba.njit(cache=True, error_model="numpy")(_reference_core)


@numba.njit(cache=True)
def pack_fields_jit(fields, theta_trim, row):
    """Write the kernel row of the reference ``fields`` around ``theta_trim`` [rad] into ``row``."""
    row[:] = 0.0
    row[_BASE] = theta_trim + fields[R_OFFSET]
    for k in range(int(fields[R_N_SINES])):
        row[_AMP + k] = fields[R_SINES + 3 * k]
        row[_FREQ + k] = fields[R_SINES + 3 * k + 1]
        row[_PHASE + k] = fields[R_SINES + 3 * k + 2]
    row[_RISE] = fields[R_RISE]
    n = int(fields[R_N_STEPS])
    times = fields[R_STEPS:R_STEPS + 2 * n:2]
    order = stable_argsort_jit(times)  # by time, stably: reference_jit stops at the first not begun
    for j in range(MAX_STEPS):
        row[_STEP_T + j] = math.inf  # unused steps never begin
    for j in range(n):
        row[_STEP_T + j] = fields[R_STEPS + 2 * order[j]]
        row[_STEP_D + j] = fields[R_STEPS + 2 * order[j] + 1]


@numba.njit(cache=True)
def max_excursion_jit(fields):
    """An upper bound of |θr − θ_trim| over all time (:meth:`ReferenceSpec.max_excursion_rad`):
    |offset| + Σ|A_k| + the largest |level| the steps reach, taken in order of time."""
    amplitudes = 0.0
    for k in range(int(fields[R_N_SINES])):
        amplitudes += abs(fields[R_SINES + 3 * k])
    bound = abs(fields[R_OFFSET]) + amplitudes
    n = int(fields[R_N_STEPS])
    times = fields[R_STEPS:R_STEPS + 2 * n:2]
    increments = fields[R_STEPS + 1:R_STEPS + 2 * n:2]
    # by (time, increment), as sorted() of the step tuples: stable sorts, the secondary key first
    order = stable_argsort_jit(increments)
    order = order[stable_argsort_jit(times[order])]
    level = 0.0
    worst = 0.0
    for j in range(n):
        level += fields[R_STEPS + 2 * order[j] + 1]
        worst = max(worst, abs(level))
    return bound + worst


@numba.njit(cache=True)
def periodic_steps_jit(amplitude_rad, period_s, rise_s, fields):
    """The ``steps`` reference without explicit times into ``fields``: +A after one period, then
    alternating −A, +A, … (jumps of 2A) every period, :data:`MAX_STEPS` of them."""
    fields[R_RISE] = rise_s
    fields[R_N_STEPS] = MAX_STEPS
    for j in range(MAX_STEPS):
        fields[R_STEPS + 2 * j] = period_s * (j + 1)
        fields[R_STEPS + 2 * j + 1] = (amplitude_rad if j == 0 else 2 * amplitude_rad) * (1.0 if j % 2 == 0 else -1.0)


@numba.njit(cache=True)
def random_sines_jit(rng, amplitude_rad, max_frequency, components, fields):
    """The ``random`` reference into ``fields``: ``components`` sines whose amplitudes split
    ``amplitude_rad`` by Dirichlet(1, …, 1) weights (numpy's: unit gammas over their sum), so the
    peak never exceeds it, frequencies U(0.1·max, max) and phases U(0, 2π), drawn in that order."""
    n = components
    weights = np.empty(n)
    total = 0.0
    for k in range(n):
        weights[k] = rng.standard_gamma(1.0)
        total = total + weights[k]
    inverse = 1.0 / total
    freqs = rng.uniform(0.1 * max_frequency, max_frequency, n)
    phases = rng.uniform(0.0, 2 * math.pi, n)
    fields[R_N_SINES] = n
    for k in range(n):
        fields[R_SINES + 3 * k] = amplitude_rad * (weights[k] * inverse)
        fields[R_SINES + 3 * k + 1] = freqs[k]
        fields[R_SINES + 3 * k + 2] = phases[k]


@numba.njit(cache=True)
def _evaluate_times_jit(ts, row):
    out = np.empty((ts.size, 3))
    for k in range(ts.size):
        out[k, 0], out[k, 1], out[k, 2] = reference_jit(ts[k], row)
    return out


@dataclass(frozen=True)
class ReferenceSpec:
    """A concrete reference (angles in rad, relative to the trim pitch unless ``base``)."""

    kind: str = "sine"
    offset_rad: float = 0.0
    sines: tuple[tuple[float, float, float], ...] = ()
    """(amplitude [rad], frequency [rad/s], phase [rad]) per component."""
    steps: tuple[tuple[float, float], ...] = ()
    """(time [s], increment [rad]) per smoothed step."""
    rise_time_s: float = 1.0

    def __post_init__(self) -> None:
        check_name("ReferenceSpec.kind", self.kind, REFERENCE_KINDS)
        if len(self.sines) > MAX_SINES or len(self.steps) > MAX_STEPS:
            raise ValueError(f"a reference has at most {MAX_SINES} sines and {MAX_STEPS} steps, "
                             f"got {len(self.sines)} and {len(self.steps)}")  # fmt: skip

    def fields(self) -> NDArray[np.float64]:
        """This reference as numbers (the ``R_*`` layout; :func:`reference_from_fields` inverts it)."""
        f = np.zeros(REFERENCE_FIELDS)
        f[R_KIND] = REFERENCE_KINDS.index(self.kind)
        f[R_OFFSET] = self.offset_rad
        f[R_N_SINES] = len(self.sines)
        for k, sine in enumerate(self.sines):
            f[R_SINES + 3 * k:R_SINES + 3 * k + 3] = sine
        f[R_N_STEPS] = len(self.steps)
        for j, step in enumerate(self.steps):
            f[R_STEPS + 2 * j:R_STEPS + 2 * j + 2] = step
        f[R_RISE] = self.rise_time_s
        return f

    def pack(self, theta_trim: float) -> NDArray[np.float64]:
        """The kernel row for this reference around ``theta_trim`` [rad]."""
        row = np.empty(REFERENCE_ROW)
        pack_fields_jit(self.fields(), float(theta_trim), row)
        return row

    def evaluate(self, t: ArrayLike, theta_trim: float = 0.0) -> tuple[NDArray, NDArray, NDArray]:
        """``(θr, θ̇r, θ̈r)`` at the times ``t`` (any shape), around ``theta_trim``."""
        ts = np.asarray(t, dtype=np.float64)
        out = _evaluate_times_jit(np.ascontiguousarray(ts.ravel()), self.pack(theta_trim)).reshape((*ts.shape, 3))
        return out[..., 0], out[..., 1], out[..., 2]

    def max_rates(self) -> tuple[float, float]:
        """Upper bounds of |θ̇r| [rad/s] and |θ̈r| [rad/s²] over all time.

        Sines add ``A·ω`` and ``A·ω²``; a smoothed step of size Δ peaks at ``1.875·|Δ|/τ`` in rate
        and ``5.774·|Δ|/τ²`` in acceleration (the quintic's extrema), and steps never overlap
        (they are at least one rise time apart), so the worst one counts once.
        """
        rate = sum(abs(a) * w for a, w, _ in self.sines)
        accel = sum(abs(a) * w * w for a, w, _ in self.sines)
        worst = max((abs(d) for _, d in self.steps), default=0.0)
        tau = self.rise_time_s
        return rate + STEP_PEAK_RATE * worst / tau, accel + STEP_PEAK_ACCEL * worst / (tau * tau)

    def max_excursion_rad(self) -> float:
        """An upper bound of |θr − θ_trim| over all time."""
        return float(max_excursion_jit(self.fields()))


def reference_from_fields(f: NDArray[np.float64]) -> ReferenceSpec:
    """The :class:`ReferenceSpec` whose :meth:`~ReferenceSpec.fields` are ``f``."""
    n_sines, n_steps = int(f[R_N_SINES]), int(f[R_N_STEPS])
    sines = tuple(tuple(float(v) for v in f[R_SINES + 3 * k:R_SINES + 3 * k + 3]) for k in range(n_sines))
    steps = tuple(tuple(float(v) for v in f[R_STEPS + 2 * j:R_STEPS + 2 * j + 2]) for j in range(n_steps))
    return ReferenceSpec(REFERENCE_KINDS[int(f[R_KIND])], float(f[R_OFFSET]), sines, steps, float(f[R_RISE]))


_ALLOWED_KEYS = {
    "constant": {"kind", "offset_deg"},
    "sine": {"kind", "offset_deg", "amplitude_deg", "frequency_rad_s", "phase_rad"},
    "steps": {"kind", "offset_deg", "amplitude_deg", "period_s", "rise_time_s", "times_s", "values_deg"},
    "random": {"kind", "offset_deg", "amplitude_deg", "max_frequency_rad_s", "components"},
}


def _number(d: dict, key: str, default: float, lo: float, hi: float, what: str) -> float:
    return check_real(f"reference {key!r} ({what})", d.get(key, default), lo, hi)


def reference_from_dict(d: dict, rng: np.random.Generator) -> ReferenceSpec:
    """Build a :class:`ReferenceSpec` from the ``reference`` option of ``reset``.

    Keys (angles in degrees, relative to the trim pitch):

    * ``{"kind": "constant", "offset_deg": 0.0}``
    * ``{"kind": "sine", "amplitude_deg": 1.2, "frequency_rad_s": 0.5, "phase_rad": 0.0, "offset_deg": 0.0}``
    * ``{"kind": "steps", "amplitude_deg": 2.0, "period_s": 5.0, "rise_time_s": 1.0}`` (alternating
      +A, −A, ... every period, starting after one period), or explicit ``"times_s"`` and
      ``"values_deg"`` (levels reached after each step, at most 8);
    * ``{"kind": "random", "amplitude_deg": 2.0, "max_frequency_rad_s": 1.0, "components": 3}``:
      a smooth random signal, a sum of sinusoids drawn from ``rng``.

    Raises ``ValueError`` naming the bad key and the allowed values.
    """
    if not isinstance(d, dict):
        raise ValueError(f"reference must be a dict with a 'kind' key, got {d!r}")
    kind = check_name("reference kind", d.get("kind"), REFERENCE_KINDS)
    extra = set(d) - _ALLOWED_KEYS[kind]
    if extra:
        raise KeyError(
            f"unknown key(s) {sorted(extra)} for a {kind!r} reference; allowed: {sorted(_ALLOWED_KEYS[kind])}"
        )
    lim = MAX_EXCURSION_DEG
    offset = _number(d, "offset_deg", 0.0, -lim, lim, "an offset in degrees") * DEG
    if kind == "constant":
        spec = ReferenceSpec("constant", offset)
    elif kind == "sine":
        a = _number(d, "amplitude_deg", 1.2, 0.0, lim, "an amplitude in degrees") * DEG
        w = _number(d, "frequency_rad_s", 0.5, 0.0, 5.0, "a frequency in rad/s")
        ph = _number(d, "phase_rad", 0.0, -2 * math.pi, 2 * math.pi, "a phase in rad")
        spec = ReferenceSpec("sine", offset, ((a, w, ph),))
    elif kind == "steps":
        rise = _number(d, "rise_time_s", 1.0, 0.05, 10.0, "a rise time in s")
        if "times_s" in d or "values_deg" in d:
            times = check_real_array("steps reference times_s", d.get("times_s", []))
            values = check_real_array("steps reference values_deg", d.get("values_deg", []))
            if times.ndim != 1 or times.shape != values.shape or not 1 <= len(times) <= MAX_STEPS:
                raise ValueError(
                    f"steps reference needs 'times_s' and 'values_deg' of equal length 1..{MAX_STEPS}"
                )
            if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
                raise ValueError("steps reference times_s and values_deg must be finite")
            if np.any(times < 0) or np.any(np.diff(times) < rise):
                raise ValueError("steps reference times_s must be >= 0 and at least rise_time_s apart")
            if np.any(np.abs(values) > lim):
                raise ValueError(f"steps reference values_deg must lie within ±{lim}°")
            levels = np.concatenate([[0.0], values * DEG])
            steps = tuple((float(t), float(dv)) for t, dv in zip(times, np.diff(levels), strict=True))
        else:
            a = _number(d, "amplitude_deg", 2.0, 0.0, lim, "an amplitude in degrees") * DEG
            period = _number(d, "period_s", 5.0, 2 * rise, 1e3, "a period in s, at least 2 rise times")
            f = np.zeros(REFERENCE_FIELDS)
            periodic_steps_jit(a, period, rise, f)
            steps = reference_from_fields(f).steps
        spec = ReferenceSpec("steps", offset, (), steps, rise)
    else:
        a = _number(d, "amplitude_deg", 2.0, 0.0, lim, "an amplitude in degrees") * DEG
        wmax = _number(d, "max_frequency_rad_s", 1.0, 0.01, 5.0, "a frequency in rad/s")
        n = int(check_real("reference 'components'", d.get("components", 3), 1, MAX_SINES, integer=True))
        f = np.zeros(REFERENCE_FIELDS)
        random_sines_jit(rng, a, wmax, n, f)
        spec = ReferenceSpec("random", offset, reference_from_fields(f).sines)
    rate, accel = spec.max_rates()
    if rate > MAX_RATE_RAD_S or accel > MAX_ACCEL_RAD_S2:
        # the observation could not carry it (it would clip silently): refuse instead
        raise ValueError(
            f"reference reaches |θ̇r| ≤ {rate:.3g} rad/s and |θ̈r| ≤ {accel:.3g} rad/s²; at most "
            f"{MAX_RATE_RAD_S:g} rad/s and {MAX_ACCEL_RAD_S2:g} rad/s² are allowed (lengthen rise_time_s "
            "or lower the amplitude or frequency)"
        )
    if spec.max_excursion_rad() > lim * DEG + 1e-12:
        raise ValueError(
            f"reference reaches {spec.max_excursion_rad() / DEG:.2f}° from trim; at most ±{lim}° is allowed"
        )
    return spec
