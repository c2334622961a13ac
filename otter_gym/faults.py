"""Elevator-segment actuator faults (docs/MODEL.md "Faults"; paper eqs. 38–40).

Each fault acts on one segment ``j`` from its onset time and transforms the surface
position the actuator produced (after travel, rate limit and lag) into the applied one:

* ``loe`` — loss of effectiveness: ``u_applied = h(t)·u``, ``0 < h ≤ 1``; with
  ``ramp_s > 0`` the health falls linearly from 1 to ``health`` over ``ramp_s`` (a
  time-varying ``h_j``); the paper's case is ``h1 = 0.7`` from ``t = 3 s``;
* ``stuck`` — a jam.  With ``angle_deg`` the surface runs away from its position at onset
  to that angle at the actuator's rate limit and stays there (a real jam cannot move the
  surface faster than its actuator can); with ``angle_deg`` ``None`` it holds the position
  it had at onset;
* ``float`` — the surface floats to the trail and produces nothing (``u_applied = 0``),
  reached from its position at onset no faster than the rate limit.

The rate-limited approach is what makes every drawn jam flyable: an instantaneous 13° jump
of the 60 % segment in one step, as the first fault model applied, left some episodes that no
controller could keep inside the envelope (``docs/SCORING.md``, "Every scored episode must be
feasible").

Several faults may hit one segment; they act in order of onset, each on the output of
the previous ones, so the map from the actuator position ``p`` to the applied deflection
is affine, ``u = A·p + B`` (:func:`segment_fault_map_jit`).  Controllers never see any of
this: the env reports active faults in ``info`` only, and the privileged oracle reads them
through ``env.unwrapped.privileged_state()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .jit_utils import PURE, stable_argsort_jit
from .units import DEG
from .validation import check_name, check_real

__all__ = ["COMMAND_KINDS", "FAULT_FIELDS", "FAULT_KINDS", "KIND_CODE", "LEVEL0_KINDS", "MAX_DELAY_S", "MAX_FAULTS",
           "PLANT_KINDS", "SEGMENT_KINDS", "SENSOR_KINDS", "FaultSpec", "fault_dict_from_row", "fault_from_dict",
           "fault_from_fields", "pack_fault_fields_jit"]  # fmt: skip

MAX_FAULTS = 4
"""Faults per episode at most (the generator's limit and the kernel's fault table)."""

LEVEL0_KINDS = ("loe", "stuck", "float")
"""The kinds of level 0 (paper eqs. 38–40): their codes and their numbers never change."""
SURFACE_KINDS = ("loe", "stuck", "float", "range", "oscillation")
"""Faults that transform the surface position the actuator produced into the applied one."""
COMMAND_KINDS = ("inversion", "degraded")
"""Faults inside the servo loop: a wiring fault that inverts the command, a degraded servo."""
SEGMENT_KINDS = (*SURFACE_KINDS, *COMMAND_KINDS)
"""Faults of one elevator segment (they name it: ``segment`` 0 or 1)."""
PLANT_KINDS = ("cg_shift", "tail_damage")
"""Structural damage: it changes the aerodynamic coefficients from its onset on."""
SENSOR_KINDS = ("gyro_bias", "gyro_drift", "gyro_freeze", "attitude_bias", "delay")
"""Faults of the measurements: the true state, the scored error and the dynamics are untouched."""
FAULT_KINDS = (*LEVEL0_KINDS, "range", "oscillation", *COMMAND_KINDS, *PLANT_KINDS, *SENSOR_KINDS)
KIND_CODE = {kind: code for code, kind in enumerate(FAULT_KINDS, start=1)}
"""Numeric code of each fault kind in the packed rows (0: empty slot); level 0's are 1, 2, 3."""
(_LOE, _STUCK, _FLOAT, _RANGE, _OSCILLATION, _INVERSION, _DEGRADED, _CG_SHIFT, _TAIL, _GYRO_BIAS, _GYRO_DRIFT,
 _GYRO_FREEZE, _ATTITUDE_BIAS, _DELAY) = (float(KIND_CODE[k]) for k in FAULT_KINDS)  # fmt: skip
FLOAT_POSITION_RAD = 0.0
"""Where a floating surface settles: the trail, zero deflection (docs/MODEL.md "Faults")."""
NO_SEGMENT = -1
"""The ``segment`` of a fault that acts on no elevator segment (damage, sensors)."""
MAX_DELAY_S = 0.2
"""Longest transport delay a ``delay`` fault may give the measurements [s] (the kernel keeps this
much of each aircraft's true state)."""

# fault classes (a bit each): what an episode's faults need the kernel to do beyond level 0's work
CLASS_COMMAND, CLASS_PLANT, CLASS_SENSOR, CLASS_DELAY = 1, 2, 4, 8

# the coefficient indices (otter_gym.dynamics.COEFFICIENT_NAMES) the damage acts on
_CX4, _CZ1, _CZ4, _CM1, _CM4, _CM5 = 3, 4, 7, 9, 12, 13
_N_CM = 5  # Cm1..Cm5 at 9..13 pair with Cz1..Cz5 at 4..8

# packed fault row: one per fault slot.  F_SURFACE is the state of a jammed or floating
# surface, the centre of a range limitation or a frozen gyro's output (NaN until onset);
# F_SEEN marks onsets the env has already reported; F_LOW, F_HIGH bound what the segment's
# surface can do (the travel; a range limitation's interval once captured).
F_SEGMENT, F_KIND, F_ONSET, F_HEALTH, F_RAMP, F_ANGLE, F_SURFACE, F_SEEN, F_LOW, F_HIGH = range(10)
FAULT_ROW = 10


@dataclass(frozen=True)
class FaultSpec:
    """One fault.  Angles in rad inside; see :func:`fault_from_dict` for the dict form.

    The three value fields hold each kind's parameters (docs/MODEL.md "Faults"): ``health``
    (loe, tail_damage: the remaining fraction; cg_shift: the shift [fraction of the chord, + aft]),
    ``ramp_s`` (loe, cg_shift: the time over which it builds up; degraded: the servo time constant [s];
    oscillation: the frequency [Hz]; delay: the delay [s]) and ``angle_rad`` (stuck: the jam angle, None to hold;
    range: the half-width left; degraded: the rate limit [rad/s]; oscillation: the amplitude;
    gyro_bias [rad/s]; gyro_drift [rad/s²]; attitude_bias).  ``segment`` is -1 for the kinds that
    act on no segment.
    """

    segment: int
    kind: str
    onset_s: float
    health: float = 1.0
    angle_rad: float | None = None
    ramp_s: float = 0.0

    def fields(self) -> NDArray[np.float64]:
        """This fault as numbers (the ``FS_*`` layout; :func:`fault_from_fields` inverts it)."""
        angle = math.nan if self.angle_rad is None else self.angle_rad
        return np.array([self.segment, KIND_CODE[self.kind], self.onset_s, self.health, self.ramp_s, angle])

    def to_dict(self) -> dict:
        """The ``reset(options={"faults": [...]})`` form (degrees at the edge)."""
        angle_deg = None if self.angle_rad is None else self.angle_rad / DEG
        return _fault_dict(self.segment, self.kind, self.onset_s, self.health, self.ramp_s, angle_deg)


def _fault_dict(segment: int, kind: str, onset_s: float, health: float, ramp_s: float,
                angle_deg: float | None) -> dict:  # fmt: skip
    """The dict form of one fault from its fields, the angle already in degrees: the one definition
    behind :meth:`FaultSpec.to_dict` and :func:`fault_dict_from_row` (a packed info row holds the angle
    in degrees, and converting it back to radians first would not give the same last bit)."""
    d = {"segment": segment, "kind": kind, "onset_s": onset_s}
    if kind not in SEGMENT_KINDS:
        del d["segment"]
    if kind == "loe":
        d["health"] = health
        if ramp_s:
            d["ramp_s"] = ramp_s
    elif kind == "stuck":
        d["angle_deg"] = angle_deg
    slots = {"health": health, "ramp_s": ramp_s}
    for key, (slot, factor, *_) in _PARAMETERS.get(kind, {}).items():
        # every angle parameter is the angle_rad field over DEG, i.e. angle_deg itself
        d[key] = angle_deg if slot == "angle_rad" else slots[slot] / factor
    return d


_PARAMETERS: dict[str, dict[str, tuple]] = {
    # kind: {dict key: (FaultSpec field, factor to SI, low, high, low_open)}; loe and stuck are read apart
    "range": {"half_range_deg": ("angle_rad", DEG, 0.0, 40.0, False)},
    "oscillation": {"amplitude_deg": ("angle_rad", DEG, 0.0, 10.0, False),
                    "frequency_hz": ("ramp_s", 1.0, 0.0, 20.0, True)},
    "degraded": {"rate_limit_deg_s": ("angle_rad", DEG, 0.0, 1000.0, True),
                 "time_constant_s": ("ramp_s", 1.0, 0.0, 1.0, False)},
    "cg_shift": {"shift_mac": ("health", 1.0, -0.5, 0.5, False), "ramp_s": ("ramp_s", 1.0, 0.0, 600.0, False)},
    "tail_damage": {"health": ("health", 1.0, 0.0, 1.0, True)},
    "gyro_bias": {"bias_deg_s": ("angle_rad", DEG, -20.0, 20.0, False)},
    "gyro_drift": {"drift_deg_s2": ("angle_rad", DEG, -5.0, 5.0, False)},
    "attitude_bias": {"bias_deg": ("angle_rad", DEG, -10.0, 10.0, False)},
    "delay": {"delay_s": ("ramp_s", 1.0, 0.0, MAX_DELAY_S, False)},
}  # fmt: skip
"""The parameters of the kinds beyond level 0: each is required, in SI inside, range-checked."""
if any(slot == "angle_rad" and factor != DEG for p in _PARAMETERS.values() for slot, factor, *_ in p.values()):
    raise ImportError("a fault's angle parameter must be in degrees in its dict form (_fault_dict relies on it)")

_FAULT_KEYS = {
    "loe": {"segment", "kind", "onset_s", "health", "ramp_s"},
    "stuck": {"segment", "kind", "onset_s", "angle_deg"},
    **{kind: {"kind", "onset_s", *(("segment",) if kind in SEGMENT_KINDS else ()), *_PARAMETERS.get(kind, ())}
       for kind in FAULT_KINDS if kind not in ("loe", "stuck")},
}  # fmt: skip


def fault_parameter_bounds(kind: str, key: str, magnitude: bool = False) -> tuple[float, float, bool]:
    """``(low, high, low_open)`` of the dict-form parameter ``key`` of a ``kind`` fault (its units: degrees
    where named); with ``magnitude`` the bounds of its absolute value."""
    if kind in ("loe", "tail_damage") and key == "health":
        return 0.0, 1.0, True
    _, _, low, high, low_open = _PARAMETERS[kind][key]
    if magnitude and low < 0:
        return 0.0, max(-low, high), False
    return low, high, low_open


def fault_from_dict(d: dict, travel_rad: tuple[float, float]) -> FaultSpec:
    """Validate one fault dict of ``reset(options={"faults": [...]})``.

    Every fault has ``"kind"`` and ``"onset_s"`` (≥ 0); the segment kinds also ``"segment"``
    (0 or 1).  Level 0's kinds: ``loe`` (``"health"`` in (0, 1], ``"ramp_s"`` ≥ 0 optional),
    ``stuck`` (``"angle_deg"`` within the travel, or None to hold the position at onset),
    ``float``.  The others (docs/MODEL.md "Faults"): ``range`` (``"half_range_deg"``),
    ``oscillation`` (``"amplitude_deg"``, ``"frequency_hz"``), ``inversion``, ``degraded``
    (``"rate_limit_deg_s"``, ``"time_constant_s"``), ``cg_shift`` (``"shift_mac"``, ``"ramp_s"``),
    ``tail_damage`` (``"health"``), ``gyro_bias`` (``"bias_deg_s"``), ``gyro_drift``
    (``"drift_deg_s2"``), ``gyro_freeze``, ``attitude_bias`` (``"bias_deg"``), ``delay``
    (``"delay_s"`` ≤ :data:`MAX_DELAY_S`).
    """
    if not isinstance(d, dict):
        raise ValueError(f"a fault must be a dict, got {d!r}")
    kind = check_name("fault kind", d.get("kind"), FAULT_KINDS)
    extra = set(d) - _FAULT_KEYS[kind]
    if extra:
        raise KeyError(f"unknown key(s) {sorted(extra, key=str)} for a {kind!r} fault; allowed: "
                       f"{sorted(_FAULT_KEYS[kind])}")  # fmt: skip
    seg = NO_SEGMENT
    if kind in SEGMENT_KINDS:
        seg = int(check_real("fault segment", d.get("segment"), 0, 1, integer=True))
    onset = check_real("fault onset_s", d.get("onset_s", 0.0), 0.0)
    values = {"health": 1.0, "angle_rad": None, "ramp_s": 0.0}
    if kind == "loe":
        values["health"] = check_real("loe fault health", d.get("health"), 0.0, 1.0, low_open=True)
        values["ramp_s"] = check_real("loe fault ramp_s", d.get("ramp_s", 0.0), 0.0)
    if kind == "stuck" and d.get("angle_deg") is not None:
        lo, hi = travel_rad[0] / DEG, travel_rad[1] / DEG
        what = "stuck fault angle_deg (within the travel; None holds the position at onset)"
        values["angle_rad"] = check_real(what, d["angle_deg"], lo, hi) * DEG
    for key, (slot, factor, low, high, low_open) in _PARAMETERS.get(kind, {}).items():
        if key not in d:
            raise KeyError(f"a {kind!r} fault needs {key!r}; its keys: {sorted(_FAULT_KEYS[kind])}")
        values[slot] = check_real(f"{kind} fault {key}", d[key], low, high, low_open=low_open) * factor
    return FaultSpec(seg, kind, onset, **values)


# an episode's fault as numbers (FaultSpec.fields, fault_from_fields): the form compiled code
# draws and EpisodeSpec rows store; the angle is NaN for a jam that holds its position at onset
FS_SEGMENT, FS_KIND, FS_ONSET, FS_HEALTH, FS_RAMP, FS_ANGLE = range(6)  # the vector env's FAULT_COLUMNS
FAULT_FIELDS = 6
_KIND_NAMES = {code: kind for kind, code in KIND_CODE.items()}


def fault_from_fields(f: NDArray[np.float64]) -> FaultSpec:
    """The :class:`FaultSpec` whose :meth:`~FaultSpec.fields` are ``f``."""
    angle = float(f[FS_ANGLE])
    return FaultSpec(int(f[FS_SEGMENT]), _KIND_NAMES[int(f[FS_KIND])], float(f[FS_ONSET]), float(f[FS_HEALTH]),
                     None if math.isnan(angle) else angle, float(f[FS_RAMP]))  # fmt: skip


def fault_dict_from_row(row: ArrayLike) -> dict | None:
    """The fault dict (:meth:`FaultSpec.to_dict`) of one packed info row, or None for an unused row.

    ``row`` is one row of the envs' ``info["faults"]`` or ``info["scenario"]["faults"]``: the
    fields in the ``FS_*`` order (the vector env's ``FAULT_COLUMNS``: segment, kind code, onset_s,
    health, ramp_s, angle_deg), the angle in degrees, NaN for none, kind 0 for an unused row.
    """
    f = np.asarray(row, dtype=np.float64)
    if f.shape != (FAULT_FIELDS,):
        raise ValueError(f"a packed fault row has {FAULT_FIELDS} columns, got shape {f.shape}")
    code = int(f[FS_KIND])
    if code == 0:
        return None
    angle = float(f[FS_ANGLE])
    return _fault_dict(int(f[FS_SEGMENT]), _KIND_NAMES[code], float(f[FS_ONSET]), float(f[FS_HEALTH]),
                       float(f[FS_RAMP]), None if math.isnan(angle) else angle)  # fmt: skip


@numba.njit(cache=True)
def pack_fault_fields_jit(fields, n, rows, travel_min, travel_max):
    """Kernel rows ``(slots, FAULT_ROW)`` of the first ``n`` fault ``fields``, sorted by onset
    (stably, as ``sorted(faults, key=onset)``); unused slots have kind 0 and come last.  The
    kernels rely on that order: they stop at the first row not yet begun.  Returns the episode's
    fault classes (``CLASS_*`` bits: what the kernel must do beyond level 0's faults)."""
    order = stable_argsort_jit(fields[:n, FS_ONSET])
    rows[:] = 0.0
    rows[:, F_ONSET] = np.inf
    rows[:, F_SURFACE] = np.nan
    classes = 0
    for k in range(n):
        f = fields[order[k]]
        rows[k, F_SEGMENT] = f[FS_SEGMENT]
        rows[k, F_KIND] = f[FS_KIND]
        rows[k, F_ONSET] = f[FS_ONSET]
        rows[k, F_HEALTH] = f[FS_HEALTH]
        rows[k, F_RAMP] = f[FS_RAMP]
        rows[k, F_ANGLE] = f[FS_ANGLE]
        rows[k, F_LOW] = travel_min
        rows[k, F_HIGH] = travel_max
        kind = f[FS_KIND]
        if kind == _INVERSION or kind == _DEGRADED:
            classes |= CLASS_COMMAND
        elif kind == _CG_SHIFT or kind == _TAIL:
            classes |= CLASS_PLANT
        elif kind == _DELAY:
            classes |= CLASS_SENSOR | CLASS_DELAY
        elif kind >= _GYRO_BIAS:
            classes |= CLASS_SENSOR
    return classes


@numba.njit(cache=True, inline="always")
def _loe_health(t, rows, k):
    """Health of loss-of-effectiveness row ``k`` at time ``t`` (linear ramp from 1 if any)."""
    h = rows[k, F_HEALTH]
    ramp = rows[k, F_RAMP]
    if ramp > 0.0:
        frac = (t - rows[k, F_ONSET]) / ramp
        if frac < 1.0:
            h = 1.0 - (1.0 - h) * frac
    return h


@numba.njit(cache=True, inline="always")
def _surface_target(rows, k):
    """Where jammed/floating row ``k`` drives its surface (NaN: it holds its position)."""
    return FLOAT_POSITION_RAD if rows[k, F_KIND] == _FLOAT else rows[k, F_ANGLE]


@numba.njit(cache=True, inline="always")
def _run_toward(s, target, max_move):
    """``s`` moved toward ``target`` by at most ``max_move`` (a NaN target holds ``s``)."""
    if math.isnan(target):
        return s
    return s + max(-max_move, min(max_move, target - s))


@numba.njit(cache=True, inline="always")
def _oscillation(t, rows, k):
    """The limit cycle oscillatory row ``k`` adds at time ``t`` (0 at its onset: no jump)."""
    return rows[k, F_ANGLE] * math.sin(2.0 * math.pi * rows[k, F_RAMP] * (t - rows[k, F_ONSET]))


@numba.njit(cache=True, inline="always")
def _range_limits(rows, k, out, advance):
    """The interval range-limited row ``k`` leaves its surface: ``half-width`` about where the surface was
    at onset (captured at the first call after it, stored with ``advance``), within the travel."""
    centre = rows[k, F_SURFACE]
    if math.isnan(centre):
        centre = out
        if advance:
            rows[k, F_SURFACE] = centre
            rows[k, F_LOW] = max(rows[k, F_LOW], centre - rows[k, F_ANGLE])
            rows[k, F_HIGH] = min(rows[k, F_HIGH], centre + rows[k, F_ANGLE])
        return max(rows[k, F_LOW], centre - rows[k, F_ANGLE]), min(rows[k, F_HIGH], centre + rows[k, F_ANGLE])
    return rows[k, F_LOW], rows[k, F_HIGH]


@numba.njit(**PURE)
def apply_faults_jit(t, position, segment, rows, max_move, advance):
    """Applied deflection of ``segment`` at time ``t`` from the actuator ``position`` [rad].

    A jammed or floating surface starts from the position it had at onset (the output of
    the earlier faults) and moves toward its target by at most ``max_move`` per call (the
    actuator's rate limit times the integration step).  A range limitation clips the surface to
    the interval about where it was at onset; an oscillatory failure adds its limit cycle (the
    surface staying within the travel).  With ``advance`` true (the integration substeps) the
    motion and the captured positions are stored in the rows; with it false (reporting the
    applied deflection between steps) nothing is changed.  Command faults (inversion, degraded
    servo) act before the actuator (:func:`servo_fault_jit`), the other kinds on no segment.
    """
    out = position
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break  # the rows are sorted by onset, unused ones last (pack_fault_fields_jit)
        if rows[k, F_SEGMENT] != segment:
            continue
        if kind == _LOE:
            out = _loe_health(t, rows, k) * out
            continue
        if kind > _FLOAT:
            if kind == _OSCILLATION:
                out = max(rows[k, F_LOW], min(rows[k, F_HIGH], out + _oscillation(t, rows, k)))
            elif kind == _RANGE:
                lo, hi = _range_limits(rows, k, out, advance)
                out = max(lo, min(hi, out))
            continue
        s = rows[k, F_SURFACE]
        if math.isnan(s):
            s = out  # the surface is where it was at onset; it moves from the next call on
        elif advance:
            s = _run_toward(s, _surface_target(rows, k), max_move)
        if advance:
            rows[k, F_SURFACE] = s
        out = s
    return out


@numba.njit(cache=True)
def segment_fault_map_jit(t, segment, rows, max_move):
    """The applied deflection of ``segment`` one call ahead, as ``u = A·p + B`` (privileged).

    ``(A, B)`` describe what :func:`apply_faults_jit` with ``advance`` will make of an actuator
    position ``p`` at time ``t``: ``A = 0`` for a jammed or floating surface and ``B`` its
    position after one more rate-limited move; a jam whose onset has passed but that has
    not captured the surface yet passes the position through (it captures the next one); an
    oscillation adds its limit cycle at ``t`` to ``B``.  A range limitation is not affine: its
    interval is :func:`segment_limits_jit`'s.  Nothing is changed.
    """
    gain = 1.0
    offset = 0.0
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break  # the rows are sorted by onset, unused ones last (pack_fault_fields_jit)
        if rows[k, F_SEGMENT] != segment:
            continue
        if kind == _LOE:
            h = _loe_health(t, rows, k)
            gain *= h
            offset *= h
            continue
        if kind > _FLOAT:
            if kind == _OSCILLATION:
                offset += _oscillation(t, rows, k)
            continue
        s = rows[k, F_SURFACE]
        if math.isnan(s):
            continue  # not captured yet: it will capture whatever the actuator does next
        gain = 0.0
        offset = _run_toward(s, _surface_target(rows, k), max_move)
    return gain, offset


@numba.njit(cache=True)
def segment_limits_jit(t, segment, rows, travel_min, travel_max):
    """The interval of actuator positions that still move ``segment``'s surface at time ``t``
    (privileged): the travel, or a range limitation's interval once it has captured the surface."""
    lo = travel_min
    hi = travel_max
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break
        if rows[k, F_SEGMENT] == segment and kind == _RANGE and not math.isnan(rows[k, F_SURFACE]):
            lo = max(lo, rows[k, F_LOW])
            hi = min(hi, rows[k, F_HIGH])
    return lo, hi


@numba.njit(cache=True, inline="always")
def servo_fault_jit(t, rows, segment, command, rate, tau, travel_min, travel_max):
    """``(command, rate limit, time constant)`` of ``segment``'s servo at time ``t`` under the command
    faults: an inversion (a wiring fault) drives the servo to the opposite deflection, within the
    travel; a degraded servo has its own rate limit and lag from its onset on."""
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break
        if rows[k, F_SEGMENT] != segment:
            continue
        if kind == _INVERSION:
            command = max(travel_min, min(travel_max, -command))
        elif kind == _DEGRADED:
            rate = rows[k, F_ANGLE]
            tau = rows[k, F_RAMP]
    return command, rate, tau


@numba.njit(cache=True, inline="always")
def damaged_coefficients_jit(t, rows, base, out):
    """The coefficients ``base`` after the structural damage begun by time ``t``, into ``out``.

    A c.g. shift of ``Δx̄`` (fraction of the chord, + aft; built up linearly over its ramp, as fuel or
    cargo moves) moves the moment reference: every moment coefficient gains ``−Δx̄`` times its
    normal-force partner, ``Cm_k ← Cm_k − Δx̄·Cz_k`` (so ``Cm1`` rises by ``7.01 Δx̄``; the trimmed
    aircraft's slowest mode turns unstable near ``Δx̄ ≈ 0.18``).
    Horizontal-tail damage keeps the fraction ``h`` of the tail: the pitch stiffness ``Cm1``, the
    damping ``Cm5`` and the elevator's whole effectiveness (``Cm4``, ``Cz4``, ``Cx4``) are scaled by ``h``.
    Damage acts in order of onset, each on the result of the earlier ones.
    """
    for j in range(base.size):
        out[j] = base[j]
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break
        if kind == _CG_SHIFT:
            shift = rows[k, F_HEALTH]
            if rows[k, F_RAMP] > 0.0:
                shift *= min((t - rows[k, F_ONSET]) / rows[k, F_RAMP], 1.0)
            for j in range(_N_CM):
                out[_CM1 + j] -= shift * out[_CZ1 + j]
        elif kind == _TAIL:
            h = rows[k, F_HEALTH]
            out[_CM1] *= h
            out[_CM5] *= h
            out[_CM4] *= h
            out[_CZ4] *= h
            out[_CX4] *= h


@numba.njit(cache=True, inline="always")
def measurement_faults_jit(t, rows, theta, q):
    """The measured ``(θ, q, q frozen)`` at time ``t`` from the sensors' inputs ``theta``, ``q`` (the true
    values, or the delayed ones) under the sensor faults: a gyro bias adds to q, a gyro drift adds
    a bias growing from 0 at its onset, a frozen gyro repeats the q it read at onset (stored at the
    first call after it; its output then carries no noise), an attitude bias adds to θ.  The
    transport delay is the kernel's (it needs the state history)."""
    frozen = False
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break
        if kind == _GYRO_BIAS:
            q += rows[k, F_ANGLE]
        elif kind == _GYRO_DRIFT:
            q += rows[k, F_ANGLE] * (t - rows[k, F_ONSET])
        elif kind == _ATTITUDE_BIAS:
            theta += rows[k, F_ANGLE]
        elif kind == _GYRO_FREEZE:
            if math.isnan(rows[k, F_SURFACE]):
                rows[k, F_SURFACE] = q
            q = rows[k, F_SURFACE]
            frozen = True
    return theta, q, frozen


@numba.njit(cache=True, inline="always")
def delay_steps_jit(t, dt, rows):
    """Steps by which the measurements lag the truth at time ``t`` (0 before a delay's onset)."""
    steps = 0
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or t < rows[k, F_ONSET]:
            break
        if kind == _DELAY:
            steps = max(steps, int(rows[k, F_RAMP] / dt + 0.5))
    return steps
