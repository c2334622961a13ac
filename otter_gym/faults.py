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
from numpy.typing import NDArray

from .jit_utils import stable_argsort_jit
from .units import DEG
from .validation import check_name, check_real

__all__ = ["FAULT_FIELDS", "FAULT_KINDS", "KIND_CODE", "MAX_FAULTS", "FaultSpec", "fault_from_dict",
           "fault_from_fields", "pack_fault_fields_jit"]  # fmt: skip

MAX_FAULTS = 4
"""Faults per episode at most (the generator's limit and the kernel's fault table)."""

FAULT_KINDS = ("loe", "stuck", "float")
KIND_CODE = {"loe": 1, "stuck": 2, "float": 3}
"""Numeric code of each fault kind in the packed rows (0: empty slot)."""
_LOE, _STUCK, _FLOAT = 1.0, 2.0, 3.0
FLOAT_POSITION_RAD = 0.0
"""Where a floating surface settles: the trail, zero deflection (docs/MODEL.md "Faults")."""

# packed fault row: one per fault slot.  F_SURFACE is the state of a jammed or floating
# surface (NaN until onset); F_SEEN marks onsets the env has already reported.
F_SEGMENT, F_KIND, F_ONSET, F_HEALTH, F_RAMP, F_ANGLE, F_SURFACE, F_SEEN = range(8)
FAULT_ROW = 8


@dataclass(frozen=True)
class FaultSpec:
    """One actuator fault.  Angles in rad inside; see :func:`fault_from_dict` for the dict form."""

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
        d = {"segment": self.segment, "kind": self.kind, "onset_s": self.onset_s}
        if self.kind == "loe":
            d["health"] = self.health
            if self.ramp_s:
                d["ramp_s"] = self.ramp_s
        if self.kind == "stuck":
            d["angle_deg"] = None if self.angle_rad is None else self.angle_rad / DEG
        return d


_FAULT_KEYS = {
    "loe": {"segment", "kind", "onset_s", "health", "ramp_s"},
    "stuck": {"segment", "kind", "onset_s", "angle_deg"},
    "float": {"segment", "kind", "onset_s"},
}


def fault_from_dict(d: dict, travel_rad: tuple[float, float]) -> FaultSpec:
    """Validate one fault dict of ``reset(options={"faults": [...]})``.

    ``{"segment": 0|1, "kind": "loe"|"stuck"|"float", "onset_s": float, "health": float
    (loe, in (0, 1]), "ramp_s": float (loe, optional, ≥ 0), "angle_deg": float|None (stuck;
    within the travel; None holds the position at onset)}``.
    """
    if not isinstance(d, dict):
        raise ValueError(f"a fault must be a dict, got {d!r}")
    kind = check_name("fault kind", d.get("kind"), FAULT_KINDS)
    extra = set(d) - _FAULT_KEYS[kind]
    if extra:
        raise KeyError(f"unknown key(s) {sorted(extra)} for a {kind!r} fault; allowed: {sorted(_FAULT_KEYS[kind])}")
    seg = check_real("fault segment", d.get("segment"), 0, 1, integer=True)
    onset = check_real("fault onset_s", d.get("onset_s", 0.0), 0.0)
    health, angle, ramp = 1.0, None, 0.0
    if kind == "loe":
        health = check_real("loe fault health", d.get("health"), 0.0, 1.0, low_open=True)
        ramp = check_real("loe fault ramp_s", d.get("ramp_s", 0.0), 0.0)
    if kind == "stuck" and d.get("angle_deg") is not None:
        lo, hi = travel_rad[0] / DEG, travel_rad[1] / DEG
        what = "stuck fault angle_deg (within the travel; None holds the position at onset)"
        angle = check_real(what, d["angle_deg"], lo, hi) * DEG
    return FaultSpec(int(seg), kind, onset, health, angle, ramp)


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


@numba.njit(cache=True)
def pack_fault_fields_jit(fields, n, rows):
    """Kernel rows ``(slots, FAULT_ROW)`` of the first ``n`` fault ``fields``, sorted by onset
    (stably, as ``sorted(faults, key=onset)``); unused slots have kind 0 and come last.  The
    kernels rely on that order: they stop at the first row not yet begun."""
    order = stable_argsort_jit(fields[:n, FS_ONSET])
    rows[:] = 0.0
    rows[:, F_ONSET] = np.inf
    rows[:, F_SURFACE] = np.nan
    for k in range(n):
        f = fields[order[k]]
        rows[k, F_SEGMENT] = f[FS_SEGMENT]
        rows[k, F_KIND] = f[FS_KIND]
        rows[k, F_ONSET] = f[FS_ONSET]
        rows[k, F_HEALTH] = f[FS_HEALTH]
        rows[k, F_RAMP] = f[FS_RAMP]
        rows[k, F_ANGLE] = f[FS_ANGLE]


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


@numba.njit(cache=True, error_model="numpy")
def apply_faults_jit(t, position, segment, rows, max_move, advance):
    """Applied deflection of ``segment`` at time ``t`` from the actuator ``position`` [rad].

    A jammed or floating surface starts from the position it had at onset (the output of
    the earlier faults) and moves toward its target by at most ``max_move`` per call (the
    actuator's rate limit times the integration step).  With ``advance`` true (the
    integration substeps) that motion is stored in ``rows[:, F_SURFACE]``; with it false
    (reporting the applied deflection between steps) nothing is changed.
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
    not captured the surface yet passes the position through (it captures the next one).
    Nothing is changed.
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
        s = rows[k, F_SURFACE]
        if math.isnan(s):
            continue  # not captured yet: it will capture whatever the actuator does next
        gain = 0.0
        offset = _run_toward(s, _surface_target(rows, k), max_move)
    return gain, offset
