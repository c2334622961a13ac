"""The episode draw, compiled: a scenario as a table of numbers, an episode as a row of numbers.

:class:`otter_gym.scenarios.Scenario` describes a distribution over episodes; this module
draws from it.  ``Scenario.table()`` packs the scenario (and, for a mixture, every scenario it
can pick) into the rows of a float64 table (the ``T_*`` columns); :func:`draw_episode_jit`
draws one episode from it into a float64 row (the ``E_*`` columns) with the env's own numpy
generator, inside compiled code, so a batch of resets is one compiled call
(``otter_gym.envs.kernel.draw_and_load_jit``, with the generators of :mod:`otter_gym.generators`).  The draws are
numpy's, in the order the docstrings of :class:`~otter_gym.scenarios.Scenario` describe; the
readable :class:`~otter_gym.scenarios.EpisodeSpec` is built from the row on demand
(``scenarios.episode_from_row``).

Why compiled: a reset drew its episode in Python in 95–183 µs (reference, trims, a rejection
loop over fault sets); in a batch of 4 096 aircraft with frequent losses of control that was
most of the time of a step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .disturbances import ICING_INDEX
from .dynamics import COEFFICIENT_NAMES, _xdot, trim_jit
from .faults import (
    F_HEALTH,
    F_KIND,
    F_RAMP,
    FAULT_FIELDS,
    FAULT_KINDS,
    FAULT_ROW,
    FS_ANGLE,
    FS_HEALTH,
    FS_KIND,
    FS_ONSET,
    FS_RAMP,
    FS_SEGMENT,
    KIND_CODE,
    MAX_FAULTS,
    NO_SEGMENT,
    damaged_coefficients_jit,
)
from .jit_utils import stable_argsort_jit
from .references import (
    R_KIND,
    R_N_SINES,
    R_OFFSET,
    R_RISE,
    R_SINES,
    REFERENCE_FIELDS,
    REFERENCE_KINDS,
    REFERENCE_ROW,
    max_excursion_jit,
    pack_fields_jit,
    periodic_steps_jit,
    random_sines_jit,
    reference_jit,
)
from .units import DEG

MAX_FAULT_DRAWS = 1000
"""Draws (fault sets, initial errors) for one episode before the generator gives up: a
scenario that cannot produce a flyable episode is a configuration error, raised as such."""
INITIAL_RESPONSE_S = 0.2
"""Time the aircraft, starting at rest with a rate-limited elevator, needs before its pitch
rate follows a command (q̇ ≈ 10 rad/s² per rad of elevator at 40°/s: ~2°/s after 0.2 s)."""
INITIAL_RESPONSE_TIMES = np.linspace(0.0, INITIAL_RESPONSE_S, 9)  # where the initial drift is checked

N_COEF = len(COEFFICIENT_NAMES)
MAX_CHOICES = 32
"""Entries of ``Scenario.initial_error_choices_deg`` at most."""
MAX_LIST = 16
"""Entries of ``Scenario.reference_kinds`` and ``Scenario.turbulence`` at most (repeats weight them)."""
MAX_MIXTURE = 16
"""Entries of ``Scenario.mixture`` at most."""
ENVELOPE_FIELDS = 9
"""The fields of :class:`~otter_gym.scenarios.EnvelopeSpec`, in its declaration order."""
(EV_WIDTH, EV_FRACTION, EV_OTHER_SIDE, EV_SETTLE, EV_FAULT_WIDTH, EV_FAULT_HOLD, EV_FAULT_SETTLE, EV_KNEE,
 EV_INITIAL_HOLD) = range(ENVELOPE_FIELDS)  # fmt: skip

_CONSTANT, _SINE, _STEPS, _RANDOM = (REFERENCE_KINDS.index(k) for k in ("constant", "sine", "steps", "random"))
_LOE, _STUCK, _FLOAT = KIND_CODE["loe"], KIND_CODE["stuck"], KIND_CODE["float"]
_RANGE, _OSCILLATION, _INVERSION, _DEGRADED = (KIND_CODE[k] for k in ("range", "oscillation", "inversion", "degraded"))
_CG_SHIFT, _TAIL = KIND_CODE["cg_shift"], KIND_CODE["tail_damage"]
_GYRO_BIAS, _GYRO_DRIFT, _GYRO_FREEZE = KIND_CODE["gyro_bias"], KIND_CODE["gyro_drift"], KIND_CODE["gyro_freeze"]
_ATTITUDE_BIAS, _DELAY = KIND_CODE["attitude_bias"], KIND_CODE["delay"]
_SEGMENT_CODES_MAX = _DEGRADED  # the segment kinds have codes 1.._DEGRADED (otter_gym.faults.FAULT_KINDS)
N_KIND_SLOTS = len(FAULT_KINDS)

KIND_RANGES = ("range_half_width_deg", "oscillation_amplitude_deg", "oscillation_frequency_hz", "degraded_rate_deg_s",
               "degraded_time_constant_s", "cg_shift_mac", "cg_shift_ramp_s", "tail_health", "gyro_bias_deg_s",
               "gyro_drift_deg_s2", "attitude_bias_deg", "delay_s")  # fmt: skip
"""The :class:`~otter_gym.scenarios.Scenario` ranges of the kinds beyond level 0, in the table's order."""
(K_HALF_RANGE, K_OSC_AMP, K_OSC_FREQ, K_RATE, K_TAU, K_CG, K_CG_RAMP, K_TAIL, K_GYRO_BIAS, K_GYRO_DRIFT,
 K_ATT_BIAS, K_DELAY) = (2 * k for k in range(len(KIND_RANGES)))  # fmt: skip


def _layout(*sizes: tuple[str, int]) -> tuple[dict[str, int], int]:
    offsets, k = {}, 0
    for name, size in sizes:
        offsets[name] = k
        k += size
    return offsets, k


# --- the scenario table: one row per scenario (row 0 the one drawn from; a mixture's entries below)
_T, TABLE_ROW = _layout(
    ("DURATION", 1), ("TRIM", 2), ("E0", 2), ("N_CHOICES", 1), ("CHOICES", MAX_CHOICES),
    ("N_REF_KINDS", 1), ("REF_KINDS", MAX_LIST), ("AMP", 2), ("FREQ", 2), ("PERIOD", 2), ("RISE", 2),
    ("FIXED_REF", 1), ("REF", REFERENCE_FIELDS),
    ("FAULT_COUNT", 2), ("N_KINDS", 1), ("KINDS", N_KIND_SLOTS), ("KIND_WEIGHTS", N_KIND_SLOTS), ("ONSET", 2),
    ("HEALTH", 2), ("KIND_RANGES", 2 * len(KIND_RANGES)), ("MAX_DIVERGENCE", 1), ("FAULT_DRAW", 1),
    ("HOLD_P", 1), ("STUCK_MARGIN", 1), ("STUCK_OFFSET", 1), ("MIN_MARGIN", 1), ("N_FIXED_FAULTS", 1),
    ("FIXED_FAULTS", MAX_FAULTS * FAULT_FIELDS),
    ("SPREAD", 1), ("ICING", 2), ("ICING_RAMP", 1), ("N_TURB", 1), ("TURB", MAX_LIST), ("SENSOR", 1),
    ("ENVELOPE", ENVELOPE_FIELDS), ("N_SUBS", 1), ("SUBS", MAX_MIXTURE), ("SUB_CDF", MAX_MIXTURE),
)  # fmt: skip
T_DURATION, T_TRIM, T_E0, T_N_CHOICES, T_CHOICES = (_T[k] for k in ("DURATION", "TRIM", "E0", "N_CHOICES", "CHOICES"))
T_N_REF_KINDS, T_REF_KINDS, T_AMP, T_FREQ = (_T[k] for k in ("N_REF_KINDS", "REF_KINDS", "AMP", "FREQ"))
T_PERIOD, T_RISE, T_FIXED_REF, T_REF = (_T[k] for k in ("PERIOD", "RISE", "FIXED_REF", "REF"))
T_FAULT_COUNT, T_N_KINDS, T_KINDS, T_KIND_WEIGHTS = (_T[k] for k in ("FAULT_COUNT", "N_KINDS", "KINDS", "KIND_WEIGHTS"))
T_ONSET, T_HEALTH, T_HOLD_P, T_STUCK_MARGIN = (_T[k] for k in ("ONSET", "HEALTH", "HOLD_P", "STUCK_MARGIN"))
T_MIN_MARGIN, T_N_FIXED_FAULTS, T_FIXED_FAULTS = (_T[k] for k in ("MIN_MARGIN", "N_FIXED_FAULTS", "FIXED_FAULTS"))
T_STUCK_OFFSET = _T["STUCK_OFFSET"]
T_SPREAD, T_ICING, T_ICING_RAMP, T_N_TURB, T_TURB = (_T[k] for k in ("SPREAD", "ICING", "ICING_RAMP", "N_TURB", "TURB"))
T_SENSOR, T_ENVELOPE, T_N_SUBS, T_SUBS, T_SUB_CDF = (_T[k] for k in ("SENSOR", "ENVELOPE", "N_SUBS", "SUBS", "SUB_CDF"))
T_KIND_RANGES, T_MAX_DIVERGENCE, T_FAULT_DRAW = (_T[k] for k in ("KIND_RANGES", "MAX_DIVERGENCE", "FAULT_DRAW"))
FAULT_DRAW_LEVEL0, FAULT_DRAW_ANY = 0, 1
"""``T_FAULT_DRAW``: level 0's draw (at most two faults, one per segment, loe/stuck/float: its episodes never
change) or the draw of any kind (:func:`_draw_any_faults`, up to MAX_FAULTS, damage and sensors too)."""

# --- an episode row
_E, EPISODE_ROW = _layout(
    ("SCENARIO", 1), ("THETA_TRIM", 1), ("STATE", 4), ("TRIM_DELTA", 1), ("INITIAL_ERROR", 1),
    ("REF", REFERENCE_FIELDS), ("N_FAULTS", 1), ("FAULTS", MAX_FAULTS * FAULT_FIELDS), ("SCALE", N_COEF),
    ("ICE_SEV", 1), ("ICE_RAMP", 1), ("TURB", 1), ("SENSOR", 1), ("DURATION", 1), ("ENVELOPE", ENVELOPE_FIELDS),
    ("REJECTED_FAULTS", 1), ("REJECTED_E0", 1),
)  # fmt: skip
E_SCENARIO, E_THETA_TRIM, E_STATE, E_TRIM_DELTA = (_E[k] for k in ("SCENARIO", "THETA_TRIM", "STATE", "TRIM_DELTA"))
E_INITIAL_ERROR, E_REF, E_N_FAULTS, E_FAULTS = (_E[k] for k in ("INITIAL_ERROR", "REF", "N_FAULTS", "FAULTS"))
E_SCALE, E_ICE_SEV, E_ICE_RAMP, E_TURB = (_E[k] for k in ("SCALE", "ICE_SEV", "ICE_RAMP", "TURB"))
E_SENSOR, E_DURATION, E_ENVELOPE = (_E[k] for k in ("SENSOR", "DURATION", "ENVELOPE"))
E_REJECTED_FAULTS, E_REJECTED_E0 = _E["REJECTED_FAULTS"], _E["REJECTED_E0"]

# --- why a draw failed (draw_episode_jit's return value; scenarios.raise_draw_error words them)
OK, NO_FAULT_SET, NO_INITIAL_ERROR, NO_TRIM, NO_FAULT_KIND = range(5)
DIVERGENCE_EPS = 1e-6
"""Relative step of the Jacobian's central differences in :func:`divergence_ok_jit`."""


# --- the plant facts a draw needs, as one array (scenarios.plant_array): the physical parameters,
# the nominal coefficients, the segments' shares d1, d2 and the travel [min, max] (rad)
P_PHYS = 0
P_COEF = 8
P_D = P_COEF + N_COEF
P_TRAVEL = P_D + 2
PLANT_FIELDS = P_TRAVEL + 2


@numba.njit(cache=True)
def _trim(theta, plant, coef):
    """(V, α, δ, ok) of the trim at ``theta`` with coefficients ``coef`` (ok False: there is none)."""
    return trim_jit(theta, plant[P_PHYS:P_COEF], coef, plant[P_D] + plant[P_D + 1])


@numba.njit(cache=True, inline="always")
def stuck_range_jit(segment, delta_trim, d0, d1, dmin, dmax, margin):
    """Stuck angles of ``segment`` for which the other segment still reaches the trim
    ``delta_trim`` with ``margin`` of travel to spare on both sides (``stuck_reachable_range``)."""
    dj = d0 if segment == 0 else d1
    do = d1 if segment == 0 else d0
    total = d0 + d1
    lo = (delta_trim * total - do * (dmax - margin)) / dj
    hi = (delta_trim * total - do * (dmin + margin)) / dj
    return max(lo, dmin), min(hi, dmax)


@numba.njit(cache=True, inline="always")
def _draw_jam_angle(rng, tab, segment, delta_trim, d0, d1, dmin, dmax):
    """A drawn jam's angle: within what ``stuck_angle_margin_deg`` leaves the other segment and within
    ``stuck_max_offset_deg`` of the trim (ADDSAFE's jams at small deflections; infinite at level 0)."""
    lo, hi = stuck_range_jit(segment, delta_trim, d0, d1, dmin, dmax, tab[T_STUCK_MARGIN] * DEG)
    offset = tab[T_STUCK_OFFSET] * DEG
    return rng.uniform(max(lo, delta_trim - offset), min(hi, delta_trim + offset))


@numba.njit(cache=True)
def authority_jit(faults, n, hold_position, d0, d1, dmin, dmax):
    """The effective elevator ``[lo, hi]`` reachable once the first ``n`` fault ``fields`` are in
    place (``elevator_authority``): per segment, in order of onset, a loss of effectiveness
    scales the gain (and a fixed position), a jam fixes the surface (at ``hold_position``
    without an angle), a float fixes it at 0; a range limitation confines it to its half-width
    about ``hold_position`` (where the surface flies), an oscillation takes its amplitude off both
    ends (the limit cycle must fit), an inverted servo reaches only the mirror of the travel."""
    lo = 0.0
    hi = 0.0
    order = stable_argsort_jit(faults[:n, FS_ONSET])  # stable by onset
    for seg in range(2):
        gain = 1.0
        fixed = math.nan  # NaN: the surface is not fixed
        low, high = dmin, dmax  # the positions the segment can still take
        for j in order:
            f = faults[j]
            if f[FS_SEGMENT] != seg:
                continue
            kind = f[FS_KIND]
            if kind == _LOE:
                gain *= f[FS_HEALTH]
                if not math.isnan(fixed):
                    fixed = fixed * f[FS_HEALTH]
            elif kind == _STUCK:
                gain = 0.0
                fixed = hold_position if math.isnan(f[FS_ANGLE]) else f[FS_ANGLE]
            elif kind == _FLOAT:
                gain = 0.0
                fixed = 0.0
            elif kind == _RANGE:
                low = max(low, hold_position - f[FS_ANGLE])
                high = min(high, hold_position + f[FS_ANGLE])
            elif kind == _OSCILLATION:
                low += f[FS_ANGLE]
                high -= f[FS_ANGLE]
            elif kind == _INVERSION:
                low, high = max(low, -dmax), min(high, -dmin)
        if low > high:  # an oscillation wider than what is left: the segment holds nothing
            low = high = 0.5 * (low + high)
        base = 0.0 if math.isnan(fixed) else fixed
        dj = d0 if seg == 0 else d1
        lo += dj * (base + gain * low)
        hi += dj * (base + gain * high)
    return lo, hi


@numba.njit(cache=True)
def _draw_reference(rng, tab, ref):
    """A reference from the table's kinds and ranges into the fields ``ref`` (reference_from_dict's
    forms: the ``steps`` kind alternates ±A every period, ``random`` is three sines)."""
    ref[:] = 0.0
    kind = int(tab[T_REF_KINDS + rng.integers(0, int(tab[T_N_REF_KINDS]))])
    amp = rng.uniform(tab[T_AMP], tab[T_AMP + 1])
    freq = rng.uniform(tab[T_FREQ], tab[T_FREQ + 1])
    ref[R_KIND] = kind
    ref[R_RISE] = 1.0  # ReferenceSpec's default, unused without steps
    if kind == _CONSTANT:
        ref[R_OFFSET] = rng.uniform(-amp, amp) * DEG
    elif kind == _SINE:
        ref[R_N_SINES] = 1
        ref[R_SINES] = amp * DEG
        ref[R_SINES + 1] = freq
        ref[R_SINES + 2] = rng.uniform(0.0, 2 * math.pi)
    elif kind == _STEPS:
        period = rng.uniform(tab[T_PERIOD], tab[T_PERIOD + 1])
        periodic_steps_jit(amp * DEG, period, rng.uniform(tab[T_RISE], tab[T_RISE + 1]), ref)
    else:
        random_sines_jit(rng, amp * DEG, freq, 3, ref)


@numba.njit(cache=True)
def _draw_initial_error(rng, tab, ref, packed):
    """e(0) [rad] and how many draws were rejected (-1: none found).

    The aircraft starts at rest and its rate-limited elevator needs about
    :data:`INITIAL_RESPONSE_S` to build up a pitch rate, while the envelope's initial side is
    only |e(0)|/κ: a draw whose error the reference alone would carry beyond that side within
    that time (e(t) = e(0) − (θr(t) − θr(0)) with θ held) cannot be met by any controller, so
    it is drawn again.
    """
    pack_fields_jit(ref, 0.0, packed)
    times = INITIAL_RESPONSE_TIMES
    drift = np.empty(times.size)
    r0 = reference_jit(times[0], packed)[0]
    for k in range(times.size):
        drift[k] = reference_jit(times[k], packed)[0] - r0
    kappa = tab[T_ENVELOPE + EV_FRACTION]
    w = tab[T_ENVELOPE + EV_WIDTH] * DEG
    n_choices = int(tab[T_N_CHOICES])
    for rejected in range(MAX_FAULT_DRAWS):
        if n_choices > 0:
            e0 = tab[T_CHOICES + rng.integers(0, n_choices)] * DEG
        else:
            e0 = rng.uniform(tab[T_E0], tab[T_E0 + 1]) * DEG
        side = max(abs(e0) / kappa, w)
        sign = -1.0 if e0 < 0.0 else 1.0
        ok = True
        for k in range(times.size):
            if sign * (e0 - drift[k]) >= side:
                ok = False
                break
        if ok:
            return e0, rejected
    return 0.0, -1


@numba.njit(cache=True)
def _draw_fault_kind(rng, tab, structural_allowed):
    """A fault kind code by the table's weights; only loe once a jam or float is drawn (0: none allowed)."""
    n = int(tab[T_N_KINDS])
    total = 0
    for k in range(n):
        if tab[T_KINDS + k] == _LOE or structural_allowed:
            total += int(tab[T_KIND_WEIGHTS + k])
    if total == 0:
        return 0
    draw = rng.integers(0, total)
    for k in range(n):
        if tab[T_KINDS + k] == _LOE or structural_allowed:
            w = int(tab[T_KIND_WEIGHTS + k])
            if draw < w:
                return int(tab[T_KINDS + k])
            draw -= w
    return 0


@numba.njit(cache=True)
def _draw_faults(rng, tab, plant, delta_trim, faults):
    """One to ``fault_count`` faults on distinct segments into ``faults``; their number (-1: no kind allowed)."""
    n = rng.integers(int(tab[T_FAULT_COUNT]), int(tab[T_FAULT_COUNT + 1]) + 1)
    segments = rng.permutation(2)
    structural = False  # at most one stuck/float per episode: the other surface must remain usable
    d0, d1, dmin, dmax = plant[P_D], plant[P_D + 1], plant[P_TRAVEL], plant[P_TRAVEL + 1]
    count = min(n, 2)
    for k in range(count):
        seg = segments[k]
        kind = _draw_fault_kind(rng, tab, not structural)
        if kind == 0:
            return -1
        f = faults[k]
        f[:] = 0.0
        f[FS_SEGMENT] = seg
        f[FS_KIND] = kind
        f[FS_ONSET] = rng.uniform(tab[T_ONSET], tab[T_ONSET + 1])
        f[FS_HEALTH] = 1.0
        f[FS_ANGLE] = math.nan
        if kind == _LOE:
            f[FS_HEALTH] = rng.uniform(tab[T_HEALTH], tab[T_HEALTH + 1])
        elif kind == _STUCK:
            structural = True
            if not rng.uniform(0.0, 1.0) < tab[T_HOLD_P]:
                f[FS_ANGLE] = _draw_jam_angle(rng, tab, seg, delta_trim, d0, d1, dmin, dmax)
        else:
            structural = True
    return count


@numba.njit(cache=True, inline="always")
def _uniform_range(rng, tab, k):
    """One uniform draw from the table's kind range ``k`` (a ``K_*`` offset)."""
    return rng.uniform(tab[T_KIND_RANGES + k], tab[T_KIND_RANGES + k + 1])


@numba.njit(cache=True, inline="always")
def _signed_range(rng, tab, k):
    """A magnitude from kind range ``k`` with a random sign (a bias or drift of either sense)."""
    v = _uniform_range(rng, tab, k)
    return -v if rng.random() < 0.5 else v


@numba.njit(cache=True)
def _kind_allowed(code, free0, free1, disabled, degraded, used):
    """Whether a fault of kind ``code`` can join the set drawn so far: a segment kind needs a segment
    without a fault, a jam, float or inversion only while no other is drawn and the other servo is not degraded
    (one surface must stay usable, and fast enough; the two inverted would reverse the whole elevator); one
    structural damage at most (a c.g. shift on a damaged tail asks for more elevator, faster, than is left); a
    sensor kind at most once."""
    if code <= _SEGMENT_CODES_MAX:
        if not (free0 or free1):
            return False
        lost = code == _STUCK or code == _FLOAT or code == _INVERSION
        return not ((disabled or degraded) and lost) and not (disabled and code == _DEGRADED)
    if code == _CG_SHIFT or code == _TAIL:
        return not (used[_CG_SHIFT] or used[_TAIL])
    return not used[code]


@numba.njit(cache=True)
def _draw_any_faults(rng, tab, plant, delta_trim, faults):
    """Up to ``fault_count`` faults of any kind into ``faults`` (``FAULT_DRAW_ANY``); their number, -1 if
    no kind the table allows fits the set.

    Per fault, in this order: its kind among those :func:`_kind_allowed` leaves (one integer against the
    weights), its segment if it has one (a free one; one integer if both are), its onset, then what the
    kind needs (loe: health; stuck: hold or an angle as level 0's draw; range: half-width; oscillation:
    amplitude, frequency; degraded: rate limit, time constant; cg_shift: the aft shift, its ramp; tail_damage:
    health; gyro bias, drift, attitude bias: a magnitude and a sign; delay: the delay).
    """
    n = rng.integers(int(tab[T_FAULT_COUNT]), int(tab[T_FAULT_COUNT + 1]) + 1)
    free0 = True
    free1 = True
    disabled = False  # a surface lost (jam, float, inversion)
    degraded = False  # a servo degraded
    used = np.zeros(N_KIND_SLOTS + 1, dtype=np.bool_)
    d0, d1, dmin, dmax = plant[P_D], plant[P_D + 1], plant[P_TRAVEL], plant[P_TRAVEL + 1]
    n_kinds = int(tab[T_N_KINDS])
    for k in range(n):
        total = 0
        for m in range(n_kinds):
            if _kind_allowed(int(tab[T_KINDS + m]), free0, free1, disabled, degraded, used):
                total += int(tab[T_KIND_WEIGHTS + m])
        if total == 0:
            return -1
        draw = rng.integers(0, total)
        kind = 0
        for m in range(n_kinds):
            code = int(tab[T_KINDS + m])
            if _kind_allowed(code, free0, free1, disabled, degraded, used):
                w = int(tab[T_KIND_WEIGHTS + m])
                if draw < w:
                    kind = code
                    break
                draw -= w
        used[kind] = True
        f = faults[k]
        f[:] = 0.0
        f[FS_KIND] = kind
        f[FS_SEGMENT] = NO_SEGMENT
        f[FS_HEALTH] = 1.0
        f[FS_ANGLE] = math.nan
        if kind <= _SEGMENT_CODES_MAX:
            seg = 0 if free0 else 1
            if free0 and free1:
                seg = rng.integers(0, 2)
            f[FS_SEGMENT] = seg
            if seg == 0:
                free0 = False
            else:
                free1 = False
        f[FS_ONSET] = rng.uniform(tab[T_ONSET], tab[T_ONSET + 1])
        if kind == _LOE:
            f[FS_HEALTH] = rng.uniform(tab[T_HEALTH], tab[T_HEALTH + 1])
        elif kind == _STUCK:
            disabled = True
            if not rng.uniform(0.0, 1.0) < tab[T_HOLD_P]:
                f[FS_ANGLE] = _draw_jam_angle(rng, tab, f[FS_SEGMENT], delta_trim, d0, d1, dmin, dmax)
        elif kind == _FLOAT or kind == _INVERSION:
            disabled = True
        elif kind == _RANGE:
            f[FS_ANGLE] = _uniform_range(rng, tab, K_HALF_RANGE) * DEG
        elif kind == _OSCILLATION:
            f[FS_ANGLE] = _uniform_range(rng, tab, K_OSC_AMP) * DEG
            f[FS_RAMP] = _uniform_range(rng, tab, K_OSC_FREQ)
        elif kind == _DEGRADED:
            degraded = True
            f[FS_ANGLE] = _uniform_range(rng, tab, K_RATE) * DEG
            f[FS_RAMP] = _uniform_range(rng, tab, K_TAU)
        elif kind == _CG_SHIFT:
            f[FS_HEALTH] = _uniform_range(rng, tab, K_CG)
            f[FS_RAMP] = _uniform_range(rng, tab, K_CG_RAMP)
        elif kind == _TAIL:
            f[FS_HEALTH] = _uniform_range(rng, tab, K_TAIL)
        elif kind == _GYRO_BIAS:
            f[FS_ANGLE] = _signed_range(rng, tab, K_GYRO_BIAS) * DEG
        elif kind == _GYRO_DRIFT:
            f[FS_ANGLE] = _signed_range(rng, tab, K_GYRO_DRIFT) * DEG
        elif kind == _ATTITUDE_BIAS:
            f[FS_ANGLE] = _signed_range(rng, tab, K_ATT_BIAS) * DEG
        elif kind == _DELAY:
            f[FS_RAMP] = _uniform_range(rng, tab, K_DELAY)
    return n


@numba.njit(cache=True)
def _charpoly4(a):
    """Coefficients ``c1..c4`` of ``det(sI − A) = s⁴ + c1 s³ + c2 s² + c3 s + c4`` (Faddeev–LeVerrier)."""
    m = np.eye(4)
    c = np.zeros(5)
    c[0] = 1.0
    for k in range(1, 5):
        am = a @ m
        c[k] = -np.trace(am) / k
        m = am + c[k] * np.eye(4)
    return c


@numba.njit(cache=True)
def divergence_ok_jit(theta, plant, coef, rate_bound):
    """Whether every mode of the aircraft with coefficients ``coef``, trimmed at ``theta``, diverges no
    faster than ``e^(rate_bound·t)``: ``A − rate_bound·I`` Hurwitz or on its boundary (Routh–Hurwitz for
    degree 4 on the characteristic polynomial; ``A`` the Jacobian of the equations of motion at the trim
    by central differences).  A statically unstable aircraft (a c.g. aft of the neutral point) with a
    slow divergence is flyable with feedback; a fast one is not, with a rate-limited elevator."""
    V, alpha, delta, ok = _trim(theta, plant, coef)
    if not ok:
        return False
    phys = plant[P_PHYS:P_COEF]
    x0 = np.array([V, alpha, theta, 0.0])
    a = np.empty((4, 4))
    for j in range(4):
        step = DIVERGENCE_EPS * max(1.0, abs(x0[j]))
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += step
        xm[j] -= step
        fp = _xdot(xp[0], xp[1], xp[2], xp[3], delta * (plant[P_D] + plant[P_D + 1]), 0.0, phys, coef)
        fm = _xdot(xm[0], xm[1], xm[2], xm[3], delta * (plant[P_D] + plant[P_D + 1]), 0.0, phys, coef)
        for r in range(4):
            a[r, j] = (fp[r] - fm[r]) / (2.0 * step)
    for r in range(4):
        a[r, r] -= rate_bound
    c = _charpoly4(a)
    c1, c2, c3, c4 = c[1], c[2], c[3], c[4]
    return c1 > 0 and c2 > 0 and c3 > 0 and c4 >= 0 and c1 * c2 > c3 and c1 * c2 * c3 >= c3 * c3 + c1 * c1 * c4


@numba.njit(cache=True)
def _damage_needs(faults, n, theta_trim, excursion, plant, scale, iced, rate_bound):
    """The effective elevator ``(lo, hi, ok)`` the trims need once the drawn damage is in place (over the
    reference's range, with and without icing); ok False if the damaged aircraft has no trim there or
    diverges faster than ``rate_bound`` (:func:`divergence_ok_jit`) at the operating pitch."""
    need_lo = math.inf
    need_hi = -math.inf
    damage = False
    rows = np.zeros((n, FAULT_ROW))  # the kernel's rows (otter_gym.faults), every fault in place
    for k in range(n):
        rows[k, F_KIND] = faults[k, FS_KIND]
        rows[k, F_HEALTH] = faults[k, FS_HEALTH]
        rows[k, F_RAMP] = faults[k, FS_RAMP]
        damage = damage or faults[k, FS_KIND] == _CG_SHIFT or faults[k, FS_KIND] == _TAIL
    if not damage:
        return need_lo, need_hi, True
    coef_nominal = plant[P_COEF:P_D]
    damaged = np.empty(N_COEF)
    for which in range(2):
        base = coef_nominal * (scale if which == 0 else iced)
        damaged_coefficients_jit(0.0, rows, base, damaged)
        if not divergence_ok_jit(theta_trim, plant, damaged, rate_bound):
            return need_lo, need_hi, False
        for side in (-1.0, 1.0):
            tr = _trim(theta_trim + side * excursion, plant, damaged)
            if not tr[3]:
                return need_lo, need_hi, False
            need_lo = min(need_lo, tr[2])
            need_hi = max(need_hi, tr[2])
    return need_lo, need_hi, True


@numba.njit(cache=True)
def draw_episode_jit(rng, tables, plant, out):
    """Draw one episode from scenario table ``tables`` (row 0 drawn from) into ``out``; returns
    (:data:`OK` or the reason it failed, the table row of the failing scenario).

    The order of the draws, each numpy's: a mixture's entry (one uniform against the cumulative
    weights); then the operating pitch, the reference (kind, amplitude, frequency, then what the
    kind needs), e(0) (redrawn while infeasible), the coefficient scales (if any spread), the
    icing severity, the turbulence level, and the fault sets (count, segment order, then per
    fault its kind, onset and what the kind needs), redrawn while they leave less than
    ``min_elevator_margin_deg`` of authority beyond every trim the episode needs.
    """
    row = 0
    while tables[row, T_N_SUBS] > 0:  # a mixture picks one of its entries (itself possibly a mixture)
        u = rng.random()
        n_subs = int(tables[row, T_N_SUBS])
        pick = 0
        while pick < n_subs - 1 and tables[row, T_SUB_CDF + pick] <= u:  # searchsorted(side="right")
            pick += 1
        row = int(tables[row, T_SUBS + pick])
    tab = tables[row]
    out[:] = 0.0
    out[E_SCENARIO] = row
    coef_nominal = plant[P_COEF:P_D]
    theta_trim = rng.uniform(tab[T_TRIM], tab[T_TRIM + 1]) * DEG
    ref = out[E_REF:E_REF + REFERENCE_FIELDS]
    if tab[T_FIXED_REF] != 0.0:
        ref[:] = tab[T_REF:T_REF + REFERENCE_FIELDS]
    else:
        _draw_reference(rng, tab, ref)
    packed = np.empty(REFERENCE_ROW)
    e0, rejected_e0 = _draw_initial_error(rng, tab, ref, packed)
    if rejected_e0 < 0:
        return NO_INITIAL_ERROR, row
    scale = out[E_SCALE:E_SCALE + N_COEF]
    spread = tab[T_SPREAD]
    if spread > 0:
        scale[:] = rng.uniform(1 - spread, 1 + spread, N_COEF)
    else:
        scale[:] = 1.0
    severity = rng.uniform(tab[T_ICING], tab[T_ICING + 1])
    turbulence = tab[T_TURB + rng.integers(0, int(tab[T_N_TURB]))]
    V, alpha, delta, ok = _trim(theta_trim, plant, coef_nominal * scale)
    if not ok:
        return NO_TRIM, row
    faults = out[E_FAULTS:E_FAULTS + MAX_FAULTS * FAULT_FIELDS].reshape(MAX_FAULTS, FAULT_FIELDS)
    rejected = 0
    n_faults = int(tab[T_N_FIXED_FAULTS])
    if n_faults > 0:
        faults[:] = tab[T_FIXED_FAULTS:T_FIXED_FAULTS + MAX_FAULTS * FAULT_FIELDS].reshape(MAX_FAULTS, FAULT_FIELDS)
    else:
        # the trims the episode needs: over the reference's range, with and without the icing
        # reached at the end of the episode (trim is monotone in θ)
        excursion = max_excursion_jit(ref)
        iced = scale.copy()
        loss = severity * min(tab[T_DURATION] / tab[T_ICING_RAMP], 1.0)
        for k in ICING_INDEX:
            iced[k] *= 1.0 - loss
        need_lo = math.inf
        need_hi = -math.inf
        for side in (-1.0, 1.0):
            for which in range(2):
                coef = coef_nominal * (scale if which == 0 else iced)
                ok_side = _trim(theta_trim + side * excursion, plant, coef)
                if not ok_side[3]:
                    return NO_TRIM, row
                need_lo = min(need_lo, ok_side[2])
                need_hi = max(need_hi, ok_side[2])
        margin = tab[T_MIN_MARGIN] * DEG
        d0, d1, dmin, dmax = plant[P_D], plant[P_D + 1], plant[P_TRAVEL], plant[P_TRAVEL + 1]
        found = False
        any_kind = tab[T_FAULT_DRAW] == FAULT_DRAW_ANY
        for rejected in range(MAX_FAULT_DRAWS):  # noqa: B007 (the count is reported)
            faults[:] = 0.0
            if any_kind:
                n_faults = _draw_any_faults(rng, tab, plant, delta, faults)
            else:
                n_faults = _draw_faults(rng, tab, plant, delta, faults)
            if n_faults < 0:
                return NO_FAULT_KIND, row
            lo, hi = authority_jit(faults, n_faults, delta, d0, d1, dmin, dmax)
            lo_need, hi_need = need_lo, need_hi
            if any_kind:  # structural damage moves the trims (and may leave none, or a fast divergence)
                d_lo, d_hi, flyable = _damage_needs(faults, n_faults, theta_trim, excursion, plant, scale, iced,
                                                    tab[T_MAX_DIVERGENCE])  # fmt: skip
                if not flyable:
                    continue
                lo_need, hi_need = min(lo_need, d_lo), max(hi_need, d_hi)
            if lo + margin <= lo_need and hi_need <= hi - margin:
                found = True
                break
        if not found:
            return NO_FAULT_SET, row
    pack_fields_jit(ref, theta_trim, packed)
    theta0 = reference_jit(0.0, packed)[0] + e0
    out[E_THETA_TRIM] = theta_trim
    out[E_STATE] = V
    out[E_STATE + 1] = alpha
    out[E_STATE + 2] = theta0
    out[E_STATE + 3] = 0.0
    out[E_TRIM_DELTA] = delta
    out[E_INITIAL_ERROR] = theta0 - reference_jit(0.0, packed)[0]
    out[E_N_FAULTS] = n_faults
    out[E_ICE_SEV] = severity
    out[E_ICE_RAMP] = tab[T_ICING_RAMP]
    out[E_TURB] = turbulence
    out[E_SENSOR] = tab[T_SENSOR]
    # a mixture's own duration and envelope apply to every episode it draws
    out[E_DURATION] = tables[0, T_DURATION]
    out[E_ENVELOPE:E_ENVELOPE + ENVELOPE_FIELDS] = tables[0, T_ENVELOPE:T_ENVELOPE + ENVELOPE_FIELDS]
    out[E_REJECTED_FAULTS] = rejected
    out[E_REJECTED_E0] = rejected_e0
    return OK, row


__all__ = ["EPISODE_ROW", "MAX_FAULT_DRAWS", "TABLE_ROW", "draw_episode_jit"]
