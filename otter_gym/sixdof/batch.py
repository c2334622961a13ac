"""N whole aircraft advanced by one compiled call per control step: the plant of ``otter_gym/TwinOtter-v0``.

Per control step and aircraft (:func:`step_kernel`; on numba's threads from ``PARALLEL_THRESHOLD`` aircraft, a
block of :data:`BLOCK` aircraft per task):

1. each of the five surfaces (:data:`SURFACE_NAMES`) moves toward its command: exact first-order
   servo lag over a substep, then the rate limit, then its travel (the pitch env's actuator model,
   :class:`otter_gym.dynamics.ActuatorParams`'s lag and rate; each surface's travel from JSBSim's
   definition);
2. the aerodynamic inputs: the elevator is the mean of its two segments (JSBSim's one elevator cut
   into two equal halves), the aileron input the antisymmetric part ``(left − right)/2``
   (:mod:`otter_gym.sixdof.aerodynamics`), the rudder itself;
3. both engines advance one step (an engine whose failure onset, :attr:`AircraftBatch.engine_failures`, has
   come gives no power from then on) (:func:`otter_gym.sixdof.propulsion.propulsion_step_jit`; for a block, its
   arithmetic bit for bit, vectorised across the aircraft: :func:`otter_gym.sixdof.lanes.propulsion_lanes_jit`) at
   the air of the aircraft's altitude, and their force and moment are held over the step;
   Before 2, each surface's faults (``otter_gym.faults``' surface kinds, the pitch env's code, a surface's
   index as its "segment") turn its position into its deflection (:attr:`AircraftBatch.applied`);
4. ``substeps`` RK4 steps of the rigid body, the block's aircraft at once (:func:`otter_gym.sixdof.lanes.rk4_lanes_jit`:
   :func:`otter_gym.sixdof.rigid_body.rk4_into_jit`'s arithmetic, bit for bit, vectorised across the aircraft); a
   state that turns non-finite is not kept (the aircraft is flagged, its state that of its last finite substep, and
   it takes no further substep).

The state is struct-of-arrays per aircraft: :attr:`AircraftBatch.state` (N, 13), ``engines`` (N, 2, 7),
``surfaces`` (N, 5).  A batch of one runs the same kernel, so one aircraft and N aircraft agree bit for bit.
The kernel and the plant's functions allocate nothing and are compiled without numba's runtime
(:data:`otter_gym.jit_utils.PURE`): the scratch is the batch's, one block's rows (:data:`otter_gym.sixdof.lanes.N_ROWS`)
per block.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import prange

from ..dynamics import PARALLEL_THRESHOLD, ActuatorParams
from ..faults import (
    F_HIGH,
    F_KIND,
    F_LOW,
    F_ONSET,
    F_SEGMENT,
    FAULT_ROW,
    MAX_FAULTS,
    SURFACE_KINDS,
    FaultSpec,
    apply_faults_jit,
    pack_fault_fields_jit,
    segment_fault_map_jit,
)
from ..jit_utils import PURE, named
from ..units import G0
from .aerodynamics import ICING_TERMS, N_K, TAIL_DAMAGE_TERMS, PackedTables
from .atmosphere import isa_jit
from .definition import DHC6Definition, load_dhc6, per_definition
from .lanes import (
    LANES,
    N_ROWS,
    PITCH,
    R_ACC,
    R_AIN,
    R_ALIVE,
    R_ENGINE,
    R_HELD,
    R_K,
    R_K_CLEAN,
    R_PRESSURE,
    R_RHO,
    R_SOUND,
    R_THROTTLE,
    R_X,
    R_Y,
    R_Z,
    at,
    propulsion_lanes_jit,
    rk4_lanes_jit,
)
from .propulsion import E_FAILED, N_ENGINE_STATE, load_propulsion, propulsion_step_jit, propulsion_tables
from .rigid_body import N_STATE, P_CT, X_D, X_P, X_Q, X_Q0, X_R, X_U, X_V, X_W, RigidBody, rk4_into_jit

__all__ = ["AERO_MIXING", "COEFFICIENT_FAULT_KINDS", "ELEVATOR_SEGMENT_WEIGHTS", "SURFACE_CHANNEL",
           "SURFACE_FAULT_KINDS", "SURFACE_NAMES", "AircraftBatch", "CoefficientFault", "channel_intervals",
           "coefficients_at_jit", "step_kernel"]  # fmt: skip

SURFACE_NAMES = ("elevator_1", "elevator_2", "aileron_left", "aileron_right", "rudder")
S_E1, S_E2, S_AL, S_AR, S_R = range(5)
N_SURFACES = 5
BLOCK = LANES
"""Aircraft per block of the step kernel (a block is one thread's unit of work)."""
LANES_FROM = 4
"""A block of at least this many aircraft is integrated at once (:func:`otter_gym.sixdof.lanes.rk4_lanes_jit`); a
smaller one (a single env's, the last of a batch) aircraft by aircraft, by the same arithmetic: the passes over
the lanes cost a single env's step 1.5–2 µs."""
SURFACE_FAULT_KINDS = SURFACE_KINDS
"""The faults a surface can have here: ``otter_gym.faults``' kinds that act on a surface's position."""
ELEVATOR_SEGMENT_WEIGHTS = (0.5, 0.5)
"""JSBSim's DHC-6 has one elevator; here it is two segments of equal area, each half of its effect."""
AERO_MIXING = np.array([[ELEVATOR_SEGMENT_WEIGHTS[0], ELEVATOR_SEGMENT_WEIGHTS[1], 0.0, 0.0, 0.0],
                        [0.0, 0.0, 0.5, -0.5, 0.0],
                        [0.0, 0.0, 0.0, 0.0, 1.0]])  # fmt: skip
"""The aerodynamic inputs (elevator, aileron, rudder) as this matrix times the five surfaces' deflections (the step
kernel's own sums, step 2 of the module docstring)."""
SURFACE_CHANNEL = np.array([0, 0, 1, 1, 2])
"""The aerodynamic input (a row of :data:`AERO_MIXING`) each surface drives."""
COEFFICIENT_FAULT_KINDS = ("tail_damage", "icing")
"""Faults of the aircraft itself, not of a surface: they scale aerodynamic constants
(:data:`otter_gym.sixdof.aerodynamics.TAIL_DAMAGE_TERMS`, :data:`~otter_gym.sixdof.aerodynamics.ICING_TERMS`)."""
CF_KIND, CF_ONSET, CF_SEVERITY, CF_RAMP = range(4)
N_CF_FIELDS = 4
MAX_COEFFICIENT_FAULTS = len(COEFFICIENT_FAULT_KINDS)
_TAIL_DAMAGE, _ICING = 1.0, 2.0  # their codes in CF_KIND (0: none)


class CoefficientFault(NamedTuple):
    """A fault of the aircraft's aerodynamics: from ``onset_s`` on, each constant of its kind's terms is
    ``(1 − severity·min((t − onset)/ramp_s, 1))`` of its clean value (``ramp_s`` 0: at once)."""

    kind: str
    """``tail_damage`` or ``icing`` (:data:`COEFFICIENT_FAULT_KINDS`)."""
    onset_s: float
    severity: float
    """The fraction of the terms' magnitude lost once the ramp is over, in [0, 1)."""
    ramp_s: float = 0.0


@numba.njit(**PURE)
def coefficients_at_jit(t, rows, clean, k):
    """Write into ``k`` the aerodynamic constants at time ``t`` under the coefficient faults ``rows``
    (:data:`MAX_COEFFICIENT_FAULTS`, :data:`N_CF_FIELDS`): ``clean`` with each begun fault's terms scaled
    (:class:`CoefficientFault`).  The kinds' terms are disjoint, so each constant is written by one fault at most."""
    for j in range(rows.shape[0]):
        kind = rows[j, CF_KIND]
        if kind == 0.0 or rows[j, CF_ONSET] > t:
            continue
        ramp = rows[j, CF_RAMP]
        done = 1.0 if ramp <= 0.0 else min((t - rows[j, CF_ONSET]) / ramp, 1.0)
        keep = 1.0 - rows[j, CF_SEVERITY] * done
        if kind == _TAIL_DAMAGE:
            for m in TAIL_DAMAGE_TERMS:
                k[m] = clean[m] * keep
        else:
            for m in ICING_TERMS:
                k[m] = clean[m] * keep


def channel_intervals(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The intervals (3,) of the elevator, aileron and rudder inputs [rad] that surfaces deflecting within
    ``[low, high]`` (5,) span (:data:`AERO_MIXING`; a jammed surface has ``low == high``)."""
    m = AERO_MIXING
    return (np.where(m >= 0.0, m * low, m * high).sum(axis=1),
            np.where(m >= 0.0, m * high, m * low).sum(axis=1))  # fmt: skip


def _make_step_kernel(parallel: bool):
    loop = prange if parallel else range

    def step_kernel(active, commands, throttle, state, engines, surfaces, applied, faults, engine_failures,
                    coefficient_faults, steps, body, aero, coefficients, prop, travel, servo, dt, substeps, flags, held,
                    scratch):  # fmt: skip
        n = state.shape[0]
        h = dt / substeps
        rate, tau = servo[0], servo[1]
        lag = 1.0 - math.exp(-h / tau) if tau > 0.0 else 1.0
        max_move = rate * h
        w1, w2 = ELEVATOR_SEGMENT_WEIGHTS  # (AERO_MIXING's rows, written out)
        # every input checked before any aircraft moves (the caller names the error; cheaper here than in numpy)
        for i in range(n):
            for j in range(N_SURFACES):
                if not math.isfinite(commands[i, j]):
                    return -1
            for e in range(2):
                if not (0.0 <= throttle[i, e] <= 1.0):  # (False for NaN too)
                    return -2
        # blocks of BLOCK aircraft, one thread each, with the block's own scratch (the batch's: the kernel allocates
        # nothing).  Aircraft by aircraft: the engines, then each substep's surfaces and faults; then the block's
        # RK4 at once (otter_gym.sixdof.lanes: the same arithmetic per aircraft, bit for bit, vectorised).
        for b in loop((n + BLOCK - 1) // BLOCK):
            s = scratch[b]
            lo = b * BLOCK
            m = min(n, lo + BLOCK) - lo
            lanes = m >= LANES_FROM
            for lane in range(m):
                i = lo + lane
                s[at(R_ALIVE, lane)] = 1.0 if active[i] else 0.0
                if not active[i]:
                    continue
                x = state[i]
                rho, a, _, pressure = isa_jit(-x[X_D])
                for e in range(2):  # an engine failure from its onset on
                    if steps[i] * dt >= engine_failures[i, e]:
                        engines[i, e, E_FAILED] = 1.0
                s[at(R_RHO, lane)] = rho
                s[at(R_SOUND, lane)] = a
                for k in range(N_STATE):
                    s[at(R_X + k, lane)] = x[k]
                if lanes:  # the engines of the block at once, below
                    s[at(R_PRESSURE, lane)] = pressure
                    for e in range(2):
                        s[at(R_THROTTLE + e, lane)] = throttle[i, e]
                        for k in range(N_ENGINE_STATE):
                            s[at(R_ENGINE + e * N_ENGINE_STATE + k, lane)] = engines[i, e, k]
                else:  # the propulsive force, moment and thrust coefficient held over the step (kept)
                    out = held[i]
                    propulsion_step_jit(engines[i], throttle[i], 1.0, x[X_U], x[X_V], x[X_W], x[X_P], x[X_Q], x[X_R],
                                        rho, a, pressure, dt, prop, out)  # fmt: skip
                    for k in range(P_CT + 1):
                        s[at(R_HELD + k, lane)] = out[k]
            if lanes:  # (propulsion_step_jit's arithmetic, bit for bit, vectorised across the block)
                propulsion_lanes_jit(s, m, prop, 1.0, dt)
                for lane in range(m):
                    i = lo + lane
                    if not active[i]:
                        continue
                    for k in range(P_CT + 1):
                        held[i, k] = s[at(R_HELD + k, lane)]
                    for e in range(2):
                        for k in range(N_ENGINE_STATE):
                            engines[i, e, k] = s[at(R_ENGINE + e * N_ENGINE_STATE + k, lane)]
            for sub in range(substeps):
                for lane in range(m):
                    i = lo + lane
                    if s[at(R_ALIVE, lane)] <= 0.0:  # (not active, or lost in an earlier substep)
                        continue
                    t = steps[i] * dt + sub * h
                    rows = faults[i]
                    # faults are sorted by onset: the first row tells whether any has begun
                    faulty = rows[0, F_KIND] != 0.0 and rows[0, F_ONSET] <= t
                    for j in range(N_SURFACES):
                        lo_j, hi_j = travel[j, 0], travel[j, 1]
                        c = min(max(commands[i, j], lo_j), hi_j)
                        p = surfaces[i, j]
                        mv = max(-max_move, min(max_move, (c - p) * lag))
                        # snap within 1e-12 rad: an exponential approach never lands (subnormal numbers otherwise)
                        p = c if abs(c - p - mv) < 1e-12 else max(lo_j, min(hi_j, p + mv))
                        surfaces[i, j] = p
                        # the pitch env's surface faults, each surface a "segment" of its own (its index)
                        applied[i, j] = apply_faults_jit(t, p, float(j), rows, max_move, True) if faulty else p
                    s[at(R_AIN, lane)] = w1 * applied[i, S_E1] + w2 * applied[i, S_E2]
                    s[at(R_AIN + 1, lane)] = 0.5 * (applied[i, S_AL] - applied[i, S_AR])
                    s[at(R_AIN + 2, lane)] = applied[i, S_R]
                    s[at(R_AIN + 3, lane)] = 0.0  # flaps up
                    # the aircraft's own constants: the definition's, scaled by its coefficient faults (the same
                    # values without one, so the same arithmetic).  Without one they are the definition's
                    # (set_coefficient_faults), which the block's rows keep from step to step (R_K_CLEAN)
                    cf = coefficient_faults[i]
                    if cf[0, CF_KIND] != 0.0:  # (packed from the first row: set_coefficient_faults)
                        coefficients_at_jit(t, cf, aero.k, coefficients[i])
                        s[at(R_K_CLEAN, lane)] = 0.0
                    elif s[at(R_K_CLEAN, lane)] == 1.0:
                        continue
                    else:
                        s[at(R_K_CLEAN, lane)] = 1.0
                    for k in range(N_K):
                        s[at(R_K + k, lane)] = coefficients[i, k]
                if lanes:
                    rk4_lanes_jit(s, m, body, aero, h)
                else:  # a few aircraft (a single env): each its own RK4, the same arithmetic without the passes' cost
                    work = s[at(R_Z, 0):at(R_Z, 0) + 5 * N_STATE].reshape((5, N_STATE))
                    y = s[at(R_ACC, 0):at(R_ACC, 0) + N_STATE]
                    aero_in = s[at(R_ACC + 1, 0):at(R_ACC + 1, 0) + 4]
                    for lane in range(m):
                        if s[at(R_ALIVE, lane)] <= 0.0:
                            continue
                        i = lo + lane
                        for k in range(4):
                            aero_in[k] = s[at(R_AIN + k, lane)]
                        rk4_into_jit(state[i], aero_in, held[i], body, PackedTables(aero.blob, aero.index,
                                     coefficients[i]), s[at(R_RHO, lane)], s[at(R_SOUND, lane)], h, work, y)
                        for k in range(N_STATE):
                            s[at(R_Y + k, lane)] = y[k]
                for lane in range(m):
                    if s[at(R_ALIVE, lane)] <= 0.0:
                        continue
                    finite = True
                    for k in range(N_STATE):
                        finite = finite and math.isfinite(s[at(R_Y + k, lane)])
                    if not finite:  # not kept, and no further substep (the aircraft is flagged)
                        s[at(R_ALIVE, lane)] = -1.0
                        continue
                    for k in range(N_STATE):
                        state[lo + lane, k] = s[at(R_Y + k, lane)]
                        s[at(R_X + k, lane)] = s[at(R_Y + k, lane)]
            for lane in range(m):
                i = lo + lane
                if active[i]:
                    flags[i] = 0 if s[at(R_ALIVE, lane)] > 0.0 else 1
                    steps[i] += 1
        return 0

    return step_kernel


@numba.njit(cache=True)
def _fault_maps_jit(steps, dt, faults, max_move, gain, offset):
    """Each surface's deflection at the next step as ``gain·p + offset`` of its actuator position p (the faults'
    :func:`otter_gym.faults.segment_fault_map_jit`, a surface's index as its segment)."""
    for i in range(faults.shape[0]):
        for j in range(N_SURFACES):
            gain[i, j], offset[i, j] = segment_fault_map_jit(steps[i] * dt, float(j), faults[i], max_move)


@numba.njit(**PURE)
def _coefficients_all_jit(t, rows, clean, out):
    for i in range(rows.shape[0]):
        coefficients_at_jit(t[i], rows[i], clean, out[i])


_step_serial = numba.njit(**PURE)(named(_make_step_kernel(False), "sixdof_step_serial"))
_step_parallel = numba.njit(parallel=True, **PURE)(named(_make_step_kernel(True), "sixdof_step_parallel"))


def step_kernel(parallel: bool):
    """The compiled step, ``kernel(active, commands, throttle, *AircraftBatch.plant) -> code`` (0, or −1/−2 for a
    non-finite command or a throttle outside [0, 1], then nothing moved): on numba's threads or on the caller's.
    For code above the batch that fuses its own work with the step in one compiled call (the env's transition);
    :meth:`AircraftBatch.step` is the checked way in."""
    return _step_parallel if parallel else _step_serial


class AircraftBatch:
    """N DHC-6s: their state and one compiled step for all (module docstring).

    Args:
        n: the number of aircraft.
        dt: the control step [s].
        substeps: RK4 steps per control step.
        definition: the DHC-6 (default: JSBSim's, :func:`otter_gym.sixdof.load_dhc6`).
        actuator: the surfaces' servo lag and rate limit (the travel is each surface's own).
        gravity_mps2: the gravity of the flat Earth.

    Example:
        >>> import numpy as np
        >>> from otter_gym.sixdof.batch import AircraftBatch
        >>> from otter_gym.sixdof.trim import trim
        >>> b = AircraftBatch(3)
        >>> b.start(trim(b.rigid_body, b.propulsion, 67.0, 1524.0))
        >>> b.step(b.trim_commands, b.trim_throttle)
        >>> bool(np.all(b.lost == 0))
        True
    """

    def __init__(self, n: int, *, dt: float = 0.01, substeps: int = 1, definition: DHC6Definition | None = None,
                 actuator: ActuatorParams | None = None, gravity_mps2: float = G0):  # fmt: skip
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"AircraftBatch: n must be an integer >= 1, got {n!r}")
        if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
            raise ValueError(f"AircraftBatch: substeps must be an integer >= 1, got {substeps!r}")
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise ValueError(f"AircraftBatch: dt must be in (0, 0.1] s, got {dt!r}")
        d = definition if definition is not None else load_dhc6()
        act = actuator if actuator is not None else ActuatorParams()
        default = ActuatorParams()
        if (act.min_deflection_rad, act.max_deflection_rad) != (default.min_deflection_rad, default.max_deflection_rad):
            raise ValueError("AircraftBatch: each surface's travel comes from JSBSim's definition; leave the "
                             "actuator's travel at its default (only its rate limit and servo lag are used)")
        self.n, self.dt, self.substeps = int(n), float(dt), int(substeps)
        self.rigid_body = RigidBody(d, gravity_mps2=gravity_mps2)
        self.propulsion = _propulsion_of(d)
        self.travel = np.array([d.elevator_range_rad, d.elevator_range_rad, d.aileron_range_rad, d.aileron_range_rad,
                                d.rudder_range_rad], dtype=np.float64)  # fmt: skip
        self.servo = np.array([act.rate_limit_rad_s, act.servo_time_constant_s])
        self.state = np.zeros((self.n, N_STATE))
        self.state[:, X_Q0] = 1.0  # a unit quaternion until started
        self.engines = np.zeros((self.n, 2, N_ENGINE_STATE))
        self.surfaces = np.zeros((self.n, N_SURFACES))
        """The actuators' positions [rad]."""
        self.applied = np.zeros((self.n, N_SURFACES))
        """The surfaces' deflections after the faults [rad] (what the aerodynamics sees)."""
        self.faults = np.zeros((self.n, MAX_FAULTS, FAULT_ROW))
        """Each aircraft's faults, packed as the pitch env packs them (``otter_gym.faults``), a surface's index as
        its segment."""
        self.faults[:, :, F_ONSET] = np.inf
        self.engine_failures = np.full((self.n, 2), np.inf)
        """Each engine's failure onset [s] (inf: none)."""
        self.coefficient_faults = np.zeros((self.n, MAX_COEFFICIENT_FAULTS, N_CF_FIELDS))
        """Each aircraft's faults of its aerodynamics (:class:`CoefficientFault`, packed: kind code, onset, severity,
        ramp; kind 0 for none)."""
        self.coefficients = np.tile(self.rigid_body.tables.k, (self.n, 1))
        """Each aircraft's aerodynamic constants as its last substep flew them (the definition's until a coefficient
        fault begins).  State the step writes, not an input: without a coefficient fault a block of aircraft flies the
        definition's constants it keeps in its scratch (``lanes.R_K_CLEAN``), whatever this row holds."""
        self.propulsion_held = np.zeros((self.n, 7))
        """The engines' force and moment about the CG [N, N·m, body axes] and the summed thrust coefficient that the
        last step held over its substeps (``otter_gym.sixdof.rigid_body``'s ``P_FX`` … ``P_CT``)."""
        self.steps = np.zeros(self.n, dtype=np.int64)
        """Control steps since each aircraft's start (its time is ``steps · dt``)."""
        self.lost = np.zeros(self.n, dtype=np.int64)
        """1 where the last step's state turned non-finite (that aircraft's state was not kept)."""
        self.trim_commands = np.zeros((self.n, N_SURFACES))
        self.trim_throttle = np.zeros((self.n, 2))
        self.parallel = self.n >= PARALLEL_THRESHOLD
        """Whether the step runs on numba's threads (:func:`step_kernel`)."""
        self._step = step_kernel(self.parallel)
        self._all = np.ones(self.n, dtype=np.bool_)
        scratch = np.zeros(((self.n + BLOCK - 1) // BLOCK, N_ROWS * PITCH))
        self.plant = (self.state, self.engines, self.surfaces, self.applied, self.faults, self.engine_failures,
                      self.coefficient_faults, self.steps, self.rigid_body.body, self.rigid_body.tables,
                      self.coefficients, self.propulsion, self.travel, self.servo, self.dt, self.substeps, self.lost,
                      self.propulsion_held, scratch)  # fmt: skip
        """What :func:`step_kernel` takes after the commands: the batch's arrays (changed in place, never
        replaced) and constants."""

    def start(self, trim, rows: np.ndarray | None = None) -> None:
        """Put the aircraft ``rows`` (default: all) in the trimmed flight ``trim``
        (:class:`otter_gym.sixdof.trim.Trim`), surfaces at their trim positions."""
        if trim.surfaces[3] != 0.0 or trim.advance != 1.0:
            raise ValueError("AircraftBatch.start: the batch flies with the flaps up and the propellers' advance at 1; "
                             f"got a trim with flaps {trim.surfaces[3]} deg and advance {trim.advance}")
        idx = np.arange(self.n) if rows is None else np.asarray(rows)
        self.state[idx] = trim.state
        self.engines[idx] = trim.engines
        self.propulsion_held[idx] = trim.propulsion
        segments = np.array([trim.elevator, trim.elevator, trim.aileron, -trim.aileron, trim.rudder])
        self.surfaces[idx] = segments
        self.applied[idx] = segments
        self.steps[idx] = 0
        self.lost[idx] = 0
        self.set_faults(idx, [])
        self.engine_failures[idx] = np.inf
        self.set_coefficient_faults(idx, [])
        self.trim_commands[idx] = segments
        self.trim_throttle[idx] = trim.throttle

    def set_faults(self, rows, faults: list[FaultSpec]) -> None:
        """Give the aircraft ``rows`` the surface faults ``faults`` (``FaultSpec.segment`` a surface's index,
        :data:`SURFACE_NAMES`; level 0's kinds and the other surface kinds of ``otter_gym.faults``)."""
        if len(faults) > MAX_FAULTS:
            raise ValueError(f"AircraftBatch.set_faults: at most {MAX_FAULTS} faults, got {len(faults)}")
        for f in faults:
            if not (isinstance(f, FaultSpec) and 0 <= f.segment < N_SURFACES and f.kind in SURFACE_FAULT_KINDS):
                raise ValueError(f"AircraftBatch.set_faults: a fault must be a FaultSpec of a kind in "
                                 f"{SURFACE_FAULT_KINDS} on a surface 0..{N_SURFACES - 1} ({SURFACE_NAMES}), got {f!r}")
        fields = np.zeros((MAX_FAULTS, 6))
        for k, f in enumerate(faults):
            fields[k] = f.fields()
        for i in np.atleast_1d(rows):
            pack_fault_fields_jit(fields, len(faults), self.faults[i], 0.0, 0.0)
            for k in range(len(faults)):  # each row's own surface's travel
                j = int(self.faults[i, k, F_SEGMENT])
                self.faults[i, k, F_LOW], self.faults[i, k, F_HIGH] = self.travel[j]

    def set_coefficient_faults(self, rows, faults: list[CoefficientFault]) -> None:
        """Give the aircraft ``rows`` the faults of their aerodynamics ``faults`` (at most one of each kind of
        :data:`COEFFICIENT_FAULT_KINDS`); their constants start clean."""
        kinds = [getattr(f, "kind", None) for f in faults]
        if not all(isinstance(f, CoefficientFault) for f in faults) or len(set(kinds)) != len(kinds):
            raise ValueError(f"AircraftBatch.set_coefficient_faults: CoefficientFaults, at most one of each kind of "
                             f"{COEFFICIENT_FAULT_KINDS}, got {faults!r}")  # fmt: skip
        packed = np.zeros((MAX_COEFFICIENT_FAULTS, N_CF_FIELDS))
        for j, f in enumerate(faults):
            if f.kind not in COEFFICIENT_FAULT_KINDS:
                raise ValueError(f"AircraftBatch.set_coefficient_faults: kind must be one of "
                                 f"{COEFFICIENT_FAULT_KINDS}, got {f.kind!r}")  # fmt: skip
            if not (0.0 <= f.onset_s and 0.0 <= f.severity < 1.0 and 0.0 <= f.ramp_s < math.inf):
                raise ValueError("AircraftBatch.set_coefficient_faults: onset_s >= 0, severity in [0, 1) and ramp_s "
                                 f">= 0 (finite), got {f!r}")  # fmt: skip
            packed[j] = (COEFFICIENT_FAULT_KINDS.index(f.kind) + 1.0, f.onset_s, f.severity, f.ramp_s)
        idx = np.atleast_1d(rows)
        self.coefficient_faults[idx] = packed
        self.coefficients[idx] = self.rigid_body.tables.k

    def coefficients_next(self) -> np.ndarray:
        """(N, N_K): each aircraft's aerodynamic constants at the start of its next step (its coefficient faults at
        that time).  Privileged: what only the oracle may know."""
        out = np.tile(self.rigid_body.tables.k, (self.n, 1))
        _coefficients_all_jit(self.steps * self.dt, self.coefficient_faults, self.rigid_body.tables.k, out)
        return out

    def fault_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """(gain, offset), each (N, 5): the next step makes surface j's deflection ``gain·p + offset`` of its
        actuator position p (1 and 0 for a healthy surface; 0 and where it goes for a jammed or floating one;
        the health for a loss of effectiveness).  Privileged: what only the oracle may know."""
        gain, offset = np.empty((self.n, N_SURFACES)), np.empty((self.n, N_SURFACES))
        _fault_maps_jit(self.steps, self.dt, self.faults, self.servo[0] * self.dt / self.substeps, gain, offset)
        return gain, offset

    def step(self, commands: np.ndarray, throttle: np.ndarray, active: np.ndarray | None = None) -> None:
        """One control step: ``commands`` (N, 5) surface positions [rad] (clipped to each travel), ``throttle``
        (N, 2) in [0, 1] per engine; only the ``active`` aircraft (a bool (N,) mask; default all) move."""
        commands = _as_float_array(commands)
        throttle = _as_float_array(throttle)
        if commands.shape != (self.n, N_SURFACES) or throttle.shape != (self.n, 2):
            raise ValueError(f"AircraftBatch.step: commands must be ({self.n}, {N_SURFACES}) and throttle "
                             f"({self.n}, 2), got {commands.shape} and {throttle.shape}")  # fmt: skip
        if active is None:
            active = self._all
        elif not (type(active) is np.ndarray and active.dtype == np.bool_ and active.shape == (self.n,)):
            raise ValueError(f"AircraftBatch.step: active must be a bool array of shape ({self.n},)")
        code = self._step(active, commands, throttle, *self.plant)
        if code == -1:
            raise ValueError("AircraftBatch.step: every surface command must be finite (no aircraft was moved)")
        if code == -2:
            raise ValueError("AircraftBatch.step: every throttle must be in [0, 1] (no aircraft was moved)")


_propulsion_of = per_definition(lambda d: propulsion_tables(d, load_propulsion(d)))
"""The packed engine and propeller tables of a definition, read once (the engine files' XML took 5 ms of every
batch's construction)."""


def _as_float_array(a) -> np.ndarray:
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a  # the usual form, as it is (np.ascontiguousarray costs a microsecond even then)
    return np.ascontiguousarray(a, dtype=np.float64)
