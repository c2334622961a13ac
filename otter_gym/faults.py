"""Elevator-segment actuator faults (MODEL.md "Faults"; paper eqs. 38–40).

Each fault acts on one segment ``j`` from its onset time and transforms the surface
position the actuator produced (after travel, rate limit and lag) into the applied one:

* ``loe`` — loss of effectiveness: ``u_applied = h(t)·u``, ``0 < h ≤ 1``; with
  ``ramp_s > 0`` the health falls linearly from 1 to ``health`` over ``ramp_s`` (a
  time-varying ``h_j``); the paper's case is ``h1 = 0.7`` from ``t = 3 s``;
* ``stuck`` — lock in place at ``angle_deg``, or at the position held at onset when
  ``angle_deg`` is ``None``;
* ``float`` — the surface floats to the trail and produces nothing, ``u_applied = 0``.

Several faults may hit one segment; they act in order of onset, each on the output of
the previous ones.  Controllers never see any of this: the env reports active faults in
``info`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["FAULT_KINDS", "FaultSpec", "fault_from_dict", "pack_faults"]

DEG = math.pi / 180.0
FAULT_KINDS = ("loe", "stuck", "float")
_KIND_CODE = {"loe": 1, "stuck": 2, "float": 3}

# packed fault row: one per fault slot
F_SEGMENT, F_KIND, F_ONSET, F_HEALTH, F_RAMP, F_ANGLE, F_CAPTURED, F_SEEN = range(8)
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
    kind = d.get("kind")
    if kind not in FAULT_KINDS:
        raise ValueError(f"fault kind must be one of {FAULT_KINDS}, got {kind!r}")
    extra = set(d) - _FAULT_KEYS[kind]
    if extra:
        raise KeyError(f"unknown key(s) {sorted(extra)} for a {kind!r} fault; allowed: {sorted(_FAULT_KEYS[kind])}")
    seg = d.get("segment")
    if isinstance(seg, bool) or seg not in (0, 1):
        raise ValueError(f"fault segment must be 0 or 1, got {seg!r}")
    onset = d.get("onset_s", 0.0)
    if isinstance(onset, bool) or not isinstance(onset, (int, float)) or not math.isfinite(onset) or onset < 0:
        raise ValueError(f"fault onset_s must be a finite number >= 0, got {onset!r}")
    health, angle, ramp = 1.0, None, 0.0
    if kind == "loe":
        health = d.get("health")
        if isinstance(health, bool) or not isinstance(health, (int, float)) or not (0.0 < health <= 1.0):
            raise ValueError(f"loe fault health must be a number in (0, 1], got {health!r}")
        ramp = d.get("ramp_s", 0.0)
        if isinstance(ramp, bool) or not isinstance(ramp, (int, float)) or not (math.isfinite(ramp) and ramp >= 0):
            raise ValueError(f"loe fault ramp_s must be a finite number >= 0, got {ramp!r}")
    if kind == "stuck":
        a = d.get("angle_deg")
        if a is not None:
            lo, hi = travel_rad[0] / DEG, travel_rad[1] / DEG
            if isinstance(a, bool) or not isinstance(a, (int, float)) or not (lo <= a <= hi):
                raise ValueError(
                    f"stuck fault angle_deg must be None or within the travel [{lo:g}, {hi:g}]°, got {a!r}"
                )
            angle = float(a) * DEG
    return FaultSpec(int(seg), kind, float(onset), float(health), angle, float(ramp))


def pack_faults(faults: tuple[FaultSpec, ...], slots: int) -> NDArray[np.float64]:
    """Kernel rows ``(slots, FAULT_ROW)`` sorted by onset; unused slots have kind 0."""
    if len(faults) > slots:
        raise ValueError(f"at most {slots} faults per episode, got {len(faults)}")
    rows = np.zeros((slots, FAULT_ROW))
    rows[:, F_ONSET] = np.inf
    rows[:, F_CAPTURED] = np.nan
    for k, f in enumerate(sorted(faults, key=lambda f: f.onset_s)):
        rows[k, F_SEGMENT] = f.segment
        rows[k, F_KIND] = _KIND_CODE[f.kind]
        rows[k, F_ONSET] = f.onset_s
        rows[k, F_HEALTH] = f.health
        rows[k, F_RAMP] = f.ramp_s
        rows[k, F_ANGLE] = np.nan if f.angle_rad is None else f.angle_rad
    return rows


@numba.njit(cache=True)
def apply_faults_jit(t, position, segment, rows):
    """Applied deflection of ``segment`` at time ``t`` from the actuator ``position`` [rad].

    Mutates ``rows[:, F_CAPTURED]`` the first time a hold-at-onset stuck fault is active.
    """
    out = position
    for k in range(rows.shape[0]):
        kind = rows[k, F_KIND]
        if kind == 0.0 or rows[k, F_SEGMENT] != segment or t < rows[k, F_ONSET]:
            continue
        if kind == 1.0:
            ramp = rows[k, F_RAMP]
            h = rows[k, F_HEALTH]
            if ramp > 0.0:
                frac = (t - rows[k, F_ONSET]) / ramp
                if frac < 1.0:
                    h = 1.0 - (1.0 - h) * frac
            out = h * out
        elif kind == 2.0:
            if math.isnan(rows[k, F_CAPTURED]):
                a = rows[k, F_ANGLE]
                rows[k, F_CAPTURED] = out if math.isnan(a) else a
            out = rows[k, F_CAPTURED]
        else:
            out = 0.0
    return out
