"""``otter_gym/TwinOtter-v0``: the whole aircraft, single env and native vector env.

Both stand on :class:`otter_gym.sixdof.batch.AircraftBatch`; the single env is a batch of one, drawn
and stepped by the same code as each row of the vector env, so the native vector env equals
Gymnasium's ``SyncVectorEnv`` of single envs bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from ..faults import (
    F_KIND,
    F_ONSET,
    F_SEGMENT,
    FAULT_KINDS,
    FLOAT_POSITION_RAD,
    LEVEL0_KINDS,
    FaultSpec,
    fault_from_dict,
)
from ..jit_utils import PURE, named
from ..performance import EnvelopeSpec, closed_form_from_phase_jit, decay_at_jit
from ..references import (
    R_N_STEPS,
    R_RISE,
    R_STEPS,
    REFERENCE_FIELDS,
    REFERENCE_ROW,
    pack_fields_jit,
    reference_jit,
)
from ..scenarios import LossOfControlLimits
from ..sixdof.batch import (
    AERO_MIXING,
    CF_KIND,
    CF_ONSET,
    CF_RAMP,
    CF_SEVERITY,
    COEFFICIENT_FAULT_KINDS,
    N_SURFACES,
    SURFACE_FAULT_KINDS,
    SURFACE_NAMES,
    AircraftBatch,
    CoefficientFault,
    step_kernel,
)
from ..sixdof.rigid_body import X_D, X_P, X_Q, X_Q0, X_R, X_U, X_V, X_W, quaternion_from_euler, roll_pitch_jit
from ..sixdof.trim import Trim, trim
from ..units import DEG
from ..validation import check_name, check_real, check_real_array
from . import kernel as K
from .common import frame_ready

__all__ = ["LOSS_REASONS_6DOF", "SIXDOF_LEVELS", "SIXDOF_OBSERVATION_NAMES", "SIXDOF_SCENARIOS", "SixDofLevel",
           "SixDofLimits", "TwinOtterEnv", "TwinOtterVectorEnv", "action_from_deflection", "deflection_from_action",
           "fault_margins", "get_sixdof_level"]  # fmt: skip

SIXDOF_OBSERVATION_NAMES = (
    "V", "alpha", "beta", "p", "q", "r", "theta", "phi", "altitude_change", "theta_ref", "theta_ref_dot",
    "theta_ref_ddot", "phi_ref", "phi_ref_dot", "phi_ref_ddot", "error_theta", "error_phi", "theta_bound_lower",
    "theta_bound_upper", "phi_bound_lower", "phi_bound_upper", "time", "last_elevator_1", "last_elevator_2",
    "last_aileron_left", "last_aileron_right", "last_rudder", "last_throttle_left", "last_throttle_right",
)  # fmt: skip
N_OBS = len(SIXDOF_OBSERVATION_NAMES)
_OBS_THETA, _OBS_PHI, _OBS_THETA_REF, _OBS_PHI_REF = (SIXDOF_OBSERVATION_NAMES.index(k) for k in
                                                      ("theta", "phi", "theta_ref", "phi_ref"))  # fmt: skip
N_ACTIONS = 7
_ACTION_WHAT = f"action (shape ({N_ACTIONS},))"  # how the single env names its action in an error
SIXDOF_SCENARIOS = ("nominal", "loe", "stuck", "float", "compound", "engine_out")
"""The suites so far: nominal flight, level 0's fault kinds on a surface drawn at random (two faults on two
surfaces for ``compound``), or one engine failing (``engine_out``).  Every drawn fault set leaves the elevator and
the ailerons :data:`MIN_MARGIN_DEG` beyond their trims (:func:`_draw_faults`), so that the privileged oracle
(``baselines.sixdof_oracle``) flies at least 99 % of every suite."""
ENGINE_NAMES = ("left", "right")
OBS_BOUND = 1.0e4
"""Every observation lies within ±this (SI units: far beyond any flight the loss-of-control limits allow)."""

THETA_ENVELOPE = EnvelopeSpec()
"""The pitch error's envelope: level 0's of the pitch env (±0.5° in the end)."""
PHI_ENVELOPE = EnvelopeSpec(final_half_width_deg=1.5, initial_other_side_deg=4.0, knee_deg=4.0,
                            fault_half_width_deg=6.0)
"""The bank error's envelope: ±1.5° in the end (bank tracking is looser than pitch tracking: a provisional
width, to be calibrated against the privileged bound)."""
BETA_BOUND_DEG = 3.0
"""|β| above this counts as outside the envelope (a provisional bound)."""
INITIAL_ALTITUDE_M = 1524.0  # 5000 ft
TRIM_SPEEDS_MPS = (60.0, 62.0, 64.0, 66.0, 68.0, 70.0, 72.0)
"""The episode's initial speed is one of these trims (exact trims: no start-up transient)."""
DURATION_S = 30.0
DT = 0.01
PITCH_RISE_S = 2.5
"""A pitch step takes this long (the reference's quintic smooth step, up to 10° from level to level)."""
BANK_RISE_S = 5.0
"""A bank turn's roll-in and roll-out each take this long (peak roll rate 13°/s for 35°).  Why so long: with one
aileron jammed the other gives half the roll authority: on 256 stuck episodes of the tuning seeds the privileged
oracle fails 1.2 % with roll-ins of 4 s and none with 5 s (26 % with 2.5 s, when a jam held where it was)."""
JAM_OFFSET_DEG = 3.0
"""A drawn jam runs away to an angle within this of its surface's trim (the jam's angle is known when the episode
is drawn, so the margins it leaves can be checked: :data:`MIN_MARGIN_DEG`)."""
MIN_MARGIN_DEG = (4.0, 5.0, -math.inf)
"""A drawn fault set must leave the elevator and the aileron inputs at least this much travel beyond their trims on
both sides (:func:`fault_margins`; the rudder: no bound); others are redrawn.  Why: with a segment floating at the
trail the other one cannot hold a pitch-down step (the oracle fails with 2.4° left), and with both ailerons
jammed or one jammed and the other weak no bank turn can be flown.  On 512 compound episodes of the tuning
seeds every one the oracle failed had less than 5° on a side of one of the two."""
MAX_REDRAWS = 1000


@dataclass(frozen=True)
class SixDofLevel:
    """One level of ``TwinOtter-v0``: its envelopes, its sideslip bound and its suites' fault sizes.

    Level 0 is the first published definition (:data:`SIXDOF_LEVELS`); levels 1 and 2 tighten the envelopes as the
    pitch env's levels do (``otter_gym.levels``: θ ±0.25° and ±0.15°, the fault relaxation narrower and shorter;
    φ ±0.75° and ±0.6°), bound the sideslip to 2°, and add an oscillating surface and surface faults on top of an
    engine failure.  The pitch env's range limitation is left out: it holds the surface about wherever it is at
    its onset, so the margin it leaves is not known when the episode is drawn (an aileron limited in mid roll-in
    cannot roll back: the oracle failed 8 % of level 1's stuck suite with it).  The privileged oracle flies at
    least 99 % of every suite.
    """

    number: int
    theta_envelope: EnvelopeSpec
    phi_envelope: EnvelopeSpec
    beta_bound_deg: float
    suites: Mapping[str, tuple[str, ...]]
    """Suite name → the surface fault kinds it draws from (empty: none)."""
    fault_count: Mapping[str, int]
    """Suite name → how many surface faults it draws (on different surfaces)."""
    engine_out: Mapping[str, bool]
    """Suite name → whether one engine fails too."""
    loe_health: tuple[float, float] = (0.2, 0.8)
    jam_offset_deg: float = JAM_OFFSET_DEG
    range_half_width_deg: tuple[float, float] = (2.0, 4.0)
    oscillation_amplitude_deg: tuple[float, float] = (0.3, 1.0)
    oscillation_frequency_hz: tuple[float, float] = (0.5, 2.0)
    min_margin_deg: tuple[float, float, float] = MIN_MARGIN_DEG
    """The travel a drawn fault set must leave the elevator, aileron and rudder inputs beyond their trims
    (:func:`fault_margins`); others are redrawn."""
    engine_out_rudder_margin_deg: float = 5.0
    """With an engine out the rudder must keep this much beyond its trim on both sides as well (it holds the
    asymmetric thrust: a jammed rudder cannot)."""
    summary: str = ""
    coefficient_kinds: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Suite name → the faults of the aircraft's aerodynamics it draws, one of each
    (:data:`~otter_gym.sixdof.batch.COEFFICIENT_FAULT_KINDS`; a suite not named: none)."""
    tail_damage_severity: tuple[float, float] = (0.3, 0.6)
    """A damaged vertical tail loses this fraction of its terms
    (:data:`otter_gym.sixdof.aerodynamics.TAIL_DAMAGE_TERMS`) at once, at 5–20 s."""
    icing_severity: tuple[float, float] = (0.15, 0.3)
    """Icing takes this fraction of its terms (:data:`otter_gym.sixdof.aerodynamics.ICING_TERMS`) over
    :attr:`icing_ramp_s`, from an onset at 2–10 s."""
    icing_ramp_s: tuple[float, float] = (10.0, 20.0)

    def __post_init__(self) -> None:
        # read-only: a published level never changes
        for name in ("suites", "fault_count", "engine_out", "coefficient_kinds"):
            object.__setattr__(self, name, types.MappingProxyType(dict(getattr(self, name))))

    def margins_of(self, scenario: str) -> np.ndarray:
        """The margins (3,) [rad] a ``scenario`` fault set must leave (:attr:`min_margin_deg`, the rudder's raised
        in a suite with an engine out)."""
        m = np.array(self.min_margin_deg, dtype=np.float64)
        if self.engine_out[scenario] and self.fault_count[scenario] > 0:
            m[2] = max(m[2], self.engine_out_rudder_margin_deg)
        return m * DEG


def _level_envelopes(theta_final_deg: float, phi_final_deg: float, theta_fault_deg: float, hold_s: float,
                     settle_s: float) -> tuple[EnvelopeSpec, ...]:  # fmt: skip
    """θ's and φ's envelopes of a level: θ's as the pitch env's level, φ's relaxation at a fault as much wider
    than θ's as at level 0."""
    ratio = PHI_ENVELOPE.fault_half_width_deg / THETA_ENVELOPE.fault_half_width_deg
    theta = EnvelopeSpec(final_half_width_deg=theta_final_deg, fault_half_width_deg=theta_fault_deg,
                         fault_hold_s=hold_s, fault_settle_s=settle_s)  # fmt: skip
    phi_fault_deg = ratio * theta_fault_deg
    phi = dataclasses.replace(PHI_ENVELOPE, final_half_width_deg=phi_final_deg, fault_half_width_deg=phi_fault_deg,
                              fault_hold_s=hold_s, fault_settle_s=settle_s)
    return theta, phi


_LEVEL0_SUITES = {"nominal": (), "loe": ("loe",), "stuck": ("stuck",), "float": ("float",),
                  "compound": LEVEL0_KINDS, "engine_out": ()}  # fmt: skip
_SURFACE_LOST = ("stuck", "float", "oscillation")
_HARDER_SUITES = {"nominal": (), "loe": ("loe",), "stuck": _SURFACE_LOST, "compound": ("loe", *_SURFACE_LOST),
                  "engine_out": ("loe", *_SURFACE_LOST), "damage": (), "icing": ()}  # fmt: skip
_AIRCRAFT_FAULTS = {"damage": ("tail_damage",), "icing": ("icing",)}
SIXDOF_LEVELS: dict[int, SixDofLevel] = {
    0: SixDofLevel(0, THETA_ENVELOPE, PHI_ENVELOPE, BETA_BOUND_DEG, _LEVEL0_SUITES,
                   {"nominal": 0, "loe": 1, "stuck": 1, "float": 1, "compound": 2, "engine_out": 0},
                   {k: k == "engine_out" for k in _LEVEL0_SUITES}, summary="level 0's surface faults, "
                   "an engine failure, θ ±0.5°, φ ±1.5°, |β| ≤ 3°"),
    1: SixDofLevel(1, *_level_envelopes(0.25, 0.75, 1.0, 0.3, 3.0), 2.0, _HARDER_SUITES,
                   {"nominal": 0, "loe": 1, "stuck": 1, "compound": 2, "engine_out": 1, "damage": 0, "icing": 0},
                   {k: k == "engine_out" for k in _HARDER_SUITES}, jam_offset_deg=4.0, min_margin_deg=(4.0, 7.0, -2.0),
                   summary="θ ±0.25°, φ ±0.75°, |β| ≤ 2°; oscillations too; an engine out with a surface fault; "
                   "vertical-tail damage; icing", coefficient_kinds=_AIRCRAFT_FAULTS, tail_damage_severity=(0.3, 0.6),
                   icing_severity=(0.1, 0.2), icing_ramp_s=(10.0, 20.0)),
    2: SixDofLevel(2, *_level_envelopes(0.15, 0.6, 0.75, 0.2, 2.0), 2.0, _HARDER_SUITES,
                   {"nominal": 0, "loe": 2, "stuck": 1, "compound": 3, "engine_out": 2, "damage": 0, "icing": 0},
                   {k: k == "engine_out" for k in _HARDER_SUITES}, loe_health=(0.1, 0.6), jam_offset_deg=5.0,
                   range_half_width_deg=(1.0, 3.0), oscillation_amplitude_deg=(0.5, 2.0),
                   oscillation_frequency_hz=(0.5, 3.0), min_margin_deg=(4.0, 7.0, -2.0),
                   summary="θ ±0.15°, φ ±0.6°, |β| ≤ 2°; bigger faults, three at once, two with an engine out; "
                   "more of the tail lost; more ice, sooner", coefficient_kinds=_AIRCRAFT_FAULTS,
                   tail_damage_severity=(0.5, 0.8), icing_severity=(0.2, 0.3), icing_ramp_s=(5.0, 15.0)),
}
"""Every level of ``TwinOtter-v0`` by number; a level's definition never changes once published."""


def get_sixdof_level(level: int) -> SixDofLevel:
    """The :class:`SixDofLevel` numbered ``level`` (``ValueError`` naming the levels there are)."""
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or int(level) not in SIXDOF_LEVELS:
        raise ValueError(f"TwinOtter-v0: level must be one of {sorted(SIXDOF_LEVELS)}, got {level!r}")
    return SIXDOF_LEVELS[int(level)]
REWARD_WEIGHTS = (0.5, 0.1, 1.0)
"""(w_v, w_c, w_l): the violation factor, the action-change penalty, the per-step cost of a loss of control
(the pitch env's)."""


@dataclass(frozen=True)
class SixDofLimits(LossOfControlLimits):
    """Loss of control of the whole aircraft: the pitch env's limits (wider in speed and α: JSBSim's tables
    reach further than the paper's fits) and a sideslip and a bank limit."""

    min_airspeed_mps: float = 40.0
    max_airspeed_mps: float = 100.0
    max_alpha_deg: float = 18.0
    max_abs_beta_deg: float = 20.0
    max_abs_bank_deg: float = 75.0


INFO_COLUMNS = ("time", "error_theta", "error_phi", "beta", "cost", "theta_bound_lower", "theta_bound_upper",
                "phi_bound_lower", "phi_bound_upper")
"""The info the observation kernel writes, and the floats of ``info`` in this order (the bounds are the scored
envelope's [rad], widened at fault onsets)."""

LOSS_REASONS_6DOF = (None, "airspeed too low", "airspeed too high", "angle of attack too low",
                     "angle of attack too high", "sideslip too large", "pitch too large", "bank too large",
                     "non-finite state")  # fmt: skip


@functools.cache
def _trims() -> tuple[Trim, ...]:
    b = AircraftBatch(1)
    return tuple(trim(b.rigid_body, b.propulsion, v, INITIAL_ALTITUDE_M) for v in TRIM_SPEEDS_MPS)


def _envelope_constants(spec: np.ndarray, e0: float, out: np.ndarray) -> None:
    """The closed-form constants of the envelope ``spec`` (an :class:`EnvelopeSpec`'s fields as an array) from
    e(0) into ``out``, as the pitch env's kernel forms them (:func:`otter_gym.envs.kernel.envelope_constants_jit`;
    the kernel's ``C_WIDTH`` … ``C_FAULT_RATIO`` order)."""
    out[:] = 0.0
    K.envelope_constants_jit(spec, float(e0), out)


def _side_decay(specs: list[np.ndarray], max_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per channel (θ, φ), the decay of its envelope's side away from e(0) at every step of an episode, and the
    tables' keys (:func:`otter_gym.envs.kernel.side_decay`): that side's constants are the level's, the same for every
    row, so the observation reads its value instead of calling ``tan`` (the same value, bit for bit)."""
    tables, keys = zip(*(K.side_decay(spec, DT, max_steps + 1) for spec in specs))
    out = np.zeros((len(specs), max(len(t) for t in tables)))
    for k, table in enumerate(tables):
        out[k, :len(table)] = table
    return out, np.array(keys)


@numba.njit(**PURE)
def _actions_jit(actions, neg, pos, resetting, trim_commands, trim_throttle, last, previous, steps, moving, commands,
                 throttle):  # fmt: skip
    """The actions clipped to [−1, 1] and mapped onto each surface's travel and the throttles' [0, 1]; a
    resetting row gets its trim (it does not move).  Keeps the last actions (``previous`` the ones before) and
    counts the steps of the moving rows.  Returns how many rows reset."""
    resets = 0
    for i in range(actions.shape[0]):
        moving[i] = not resetting[i]
        resets += 1 if resetting[i] else 0
        for j in range(N_ACTIONS):
            previous[i, j] = last[i, j]
            if moving[i]:
                last[i, j] = min(max(actions[i, j], -1.0), 1.0)
        for j in range(N_SURFACES):
            a = last[i, j]
            commands[i, j] = trim_commands[i, j] if resetting[i] else (a * pos[j] if a >= 0.0 else a * neg[j])
        for e in range(2):
            throttle[i, e] = trim_throttle[i, e] if resetting[i] else 0.5 * (last[i, N_SURFACES + e] + 1.0)
        if moving[i]:
            steps[i] += 1
    return resets


@numba.njit(cache=True, inline="always")
def _relaxation(c, since_onset):
    """The envelope's widening ``since_onset`` s after a fault's onset (held, then decaying to 0)."""
    return closed_form_from_phase_jit(c[K.C_FAULT_PHASE0], c[K.C_FAULT_OMEGA], c[K.C_FAULT_RATIO],
                                      max(since_onset - c[K.C_FAULT_HOLD], 0.0))  # fmt: skip


@numba.njit(cache=True, inline="always")
def _bounds(c, t, n, faults, engine_failures, coefficient_faults, decay, key):
    """(nominal lower, nominal upper, scored lower, scored upper) of the envelope with constants ``c``
    (:func:`_envelope_constants`) at ``t``, step ``n``: the scored one widened at each fault onset (a surface's, an
    engine's, the aircraft's own), as the pitch env's.  ``decay`` and ``key``: the side away from e(0) at every
    step (:func:`_side_decay`)."""
    tau = max(t - c[K.C_HOLD], 0.0)
    eta_up = decay_at_jit(c[K.C_PHASE0_UP], c[K.C_OMEGA], c[K.C_RATIO], c[K.C_HOLD], tau, n, decay, key)
    eta_lo = decay_at_jit(c[K.C_PHASE0_LO], c[K.C_OMEGA], c[K.C_RATIO], c[K.C_HOLD], tau, n, decay, key)
    relax = 0.0
    for k in range(faults.shape[0]):
        if faults[k, F_KIND] == 0.0 or faults[k, F_ONSET] > t:
            break  # sorted by onset, unused rows last
        relax = max(relax, _relaxation(c, t - faults[k, F_ONSET]))
    for e in range(engine_failures.shape[0]):
        if engine_failures[e] <= t:
            relax = max(relax, _relaxation(c, t - engine_failures[e]))
    for k in range(coefficient_faults.shape[0]):
        if coefficient_faults[k, CF_KIND] != 0.0 and coefficient_faults[k, CF_ONSET] <= t:
            relax = max(relax, _relaxation(c, t - coefficient_faults[k, CF_ONSET]))
    w = c[K.C_WIDTH]
    return -(w + eta_lo), w + eta_up, -(w + max(eta_lo, relax)), w + max(eta_up, relax)


def _make_observe(parallel: bool):
    loop = numba.prange if parallel else range

    def observe(state, steps, ref_rows, env_c, faults, engine_failures, coefficient_faults, h0, last, lost, limits, dt,
                beta_bound, decay, decay_keys, obs, info, code):  # fmt: skip
        """Observation (float32: the *nominal* envelopes, nothing that reveals a fault), the info columns
        (:data:`INFO_COLUMNS`: the *scored* envelopes, widened at fault onsets) and the loss-of-control code."""
        for i in loop(state.shape[0]):
            x = state[i]
            t = steps[i] * dt
            u, v, w = x[X_U], x[X_V], x[X_W]
            vt = math.sqrt(u * u + v * v + w * w)
            alpha = math.atan2(w, u)
            beta = math.atan2(v, math.sqrt(u * u + w * w))
            phi, theta = roll_pitch_jit(x[X_Q0], x[X_Q0 + 1], x[X_Q0 + 2], x[X_Q0 + 3])
            tr, trd, trdd = reference_jit(t, ref_rows[i, 0])
            pr, prd, prdd = reference_jit(t, ref_rows[i, 1])
            et, ep = theta - tr, phi - pr
            n = steps[i]
            ntl, ntu, tl, tu = _bounds(env_c[i, 0], t, n, faults[i], engine_failures[i], coefficient_faults[i],
                                       decay[0], decay_keys[0])  # fmt: skip
            npl, npu, pl, pu = _bounds(env_c[i, 1], t, n, faults[i], engine_failures[i], coefficient_faults[i],
                                       decay[1], decay_keys[1])  # fmt: skip
            vals = (vt, alpha, beta, x[X_P], x[X_Q], x[X_R], theta, phi, -x[X_D] - h0[i], tr, trd, trdd, pr, prd, prdd,
                    et, ep, ntl, ntu, npl, npu, t)  # fmt: skip
            for j in range(len(vals)):
                obs[i, j] = min(max(vals[j], -OBS_BOUND), OBS_BOUND)
            for j in range(N_ACTIONS):
                obs[i, len(vals) + j] = last[i, j]
            c = 0
            if lost[i] != 0:
                c = 8
            elif vt < limits[0]:
                c = 1
            elif vt > limits[1]:
                c = 2
            elif alpha < limits[2]:
                c = 3
            elif alpha > limits[3]:
                c = 4
            elif abs(beta) > limits[4]:
                c = 5
            elif abs(theta) > limits[5]:
                c = 6
            elif abs(phi) > limits[6]:
                c = 7
            code[i] = c
            outside = et <= tl or et >= tu or ep <= pl or ep >= pu or abs(beta) >= beta_bound
            info[i, 0], info[i, 1], info[i, 2], info[i, 3] = t, et, ep, beta
            info[i, 4] = 1.0 if outside else 0.0
            info[i, 5], info[i, 6], info[i, 7], info[i, 8] = tl, tu, pl, pu

    return observe


# (PURE: it allocates nothing); the rows in parallel from the batch's PARALLEL_THRESHOLD on
_OBSERVE_OPTIONS = PURE
_observe_serial = numba.njit(**_OBSERVE_OPTIONS)(named(_make_observe(False), "sixdof_observe_serial"))
_observe_parallel = numba.njit(parallel=True, **_OBSERVE_OPTIONS)(named(_make_observe(True), "sixdof_observe_parallel"))


@numba.njit(**PURE)
def _reward_jit(info, last, previous, code, steps, moving, max_steps, weights, reward, terminated, truncated,
                autoreset):  # fmt: skip
    """The reward of every row (the env's docstring; 0 for a row that reset in this step), whether its episode
    ended, and so whether it resets at the next step."""
    w_v, w_c, w_l = weights[0], weights[1], weights[2]
    ended = 0
    for i in range(info.shape[0]):
        terminated[i] = code[i] != 0 and moving[i]
        truncated[i] = steps[i] >= max_steps and not terminated[i] and moving[i]
        autoreset[i] = terminated[i] or truncated[i]
        ended += 1 if autoreset[i] else 0
        if not moving[i]:
            reward[i] = 0.0
            continue
        tr = 0.0
        for e, lo, up in ((info[i, 1], info[i, 5], info[i, 6]), (info[i, 2], info[i, 7], info[i, 8])):
            m = abs(e) / (up if e >= 0.0 else -lo)
            tr += 0.5 * (1.0 - 0.5 * m if m <= 1.0 else 0.5 * math.exp(1.0 - min(m, 700.0)))
        chatter = 0.0
        for j in range(N_ACTIONS):
            chatter += (last[i, j] - previous[i, j]) ** 2
        forfeited = float(max_steps - steps[i] + 1) if code[i] != 0 else 0.0
        reward[i] = tr * (1.0 - w_v * info[i, 4]) - w_c * chatter / 28.0 - w_l * forfeited
    return ended


def _make_transition(parallel: bool):
    plant_step = step_kernel(parallel)
    observe = _observe_parallel if parallel else _observe_serial

    def transition(actions, resetting, neg, pos, trim_commands, trim_throttle, last, previous, steps, moving,
                   commands, throttle, plant, state, faults, engine_failures, coefficient_faults, lost, ref_rows, env_c,
                   h0, limits, beta_bound, decay, decay_keys, weights, max_steps, obs, info, code, reward, terminated,
                   truncated):  # fmt: skip
        """One step of every row in one compiled call: the actions (all finite, or −1 and nothing moves), the
        plant (``plant`` is :attr:`AircraftBatch.plant`, ``state`` … ``lost`` its arrays), the observation and
        the reward.  Returns how many episodes ended (those rows reset at the next step)."""
        for i in range(actions.shape[0]):
            for j in range(N_ACTIONS):
                if not math.isfinite(actions[i, j]):
                    return -1
        _actions_jit(actions, neg, pos, resetting, trim_commands, trim_throttle, last, previous, steps, moving,
                     commands, throttle)  # fmt: skip
        # a row that resets this step (reset before this call) does not move
        if plant_step(moving, commands, throttle, *plant) != 0:
            return -2  # (the commands and throttles of finite actions are valid: not reached)
        observe(state, steps, ref_rows, env_c, faults, engine_failures, coefficient_faults, h0, last, lost, limits, DT,
                beta_bound, decay, decay_keys, obs, info, code)  # fmt: skip
        return _reward_jit(info, last, previous, code, steps, moving, max_steps, weights, reward, terminated,
                           truncated, resetting)  # fmt: skip

    return transition


_transition_serial = numba.njit(**PURE)(named(_make_transition(False), "sixdof_transition_serial"))
_transition_parallel = numba.njit(**PURE)(named(_make_transition(True), "sixdof_transition_parallel"))


def _draw(rng: np.random.Generator) -> dict[str, Any]:
    """One episode from the generator ``rng`` (the draws in this order)."""
    trim_index = int(rng.integers(len(TRIM_SPEEDS_MPS)))
    e_theta0 = rng.uniform(-5.0, 5.0) * DEG
    e_phi0 = rng.uniform(-10.0, 10.0) * DEG
    theta_fields = np.zeros(REFERENCE_FIELDS)
    n_theta = int(rng.integers(1, 4))
    theta_fields[R_N_STEPS] = n_theta
    theta_fields[R_RISE] = PITCH_RISE_S
    targets, times = np.empty(n_theta), np.empty(n_theta)
    for j in range(n_theta):
        targets[j] = rng.uniform(-5.0, 5.0) * DEG
        times[j] = rng.uniform(2.0, DURATION_S - 5.0)
    level = 0.0
    for j, k in enumerate(np.argsort(times, kind="stable")):  # each step from the level the earlier ones left
        theta_fields[R_STEPS + 2 * j] = times[k]
        theta_fields[R_STEPS + 2 * j + 1] = targets[k] - level
        level = targets[k]
    phi_fields = np.zeros(REFERENCE_FIELDS)
    turns = int(rng.integers(1, 3))
    phi_fields[R_RISE] = BANK_RISE_S
    start = 2.0
    flown = 0
    for j in range(turns):
        on = start + rng.uniform(0.0, 4.0)
        bank = (-1.0, 1.0)[int(rng.integers(2))] * rng.uniform(20.0, 35.0) * DEG  # (rng.choice's draw, cheaper)
        hold = rng.uniform(4.0, 8.0)
        if on + BANK_RISE_S + hold + BANK_RISE_S > DURATION_S - 1.0:
            break  # a turn that would not be rolled out a second before the end is not flown
        phi_fields[R_STEPS + 4 * j:R_STEPS + 4 * j + 4] = (on, bank, on + BANK_RISE_S + hold, -bank)
        flown += 1
        start = on + BANK_RISE_S + hold + BANK_RISE_S
    phi_fields[R_N_STEPS] = 2 * flown
    return {"trim": trim_index, "e_theta0": e_theta0, "e_phi0": e_phi0, "theta_fields": theta_fields,
            "phi_fields": phi_fields}  # fmt: skip


def _draw_engine_failure(rng: np.random.Generator, level: SixDofLevel, scenario: str) -> np.ndarray:
    """The engines' failure onsets of a ``scenario`` episode (inf: none), drawn after everything else: where the
    level's suite has one, either engine fails at 5–20 s."""
    onsets = np.full(2, np.inf)
    if level.engine_out[scenario]:
        onsets[int(rng.integers(2))] = float(rng.uniform(5.0, 20.0))
    return onsets


def _draw_coefficient_faults(rng: np.random.Generator, level: SixDofLevel, scenario: str) -> list[CoefficientFault]:
    """The faults of the aircraft's aerodynamics of a ``scenario`` episode, drawn last (a suite without them draws
    nothing, so its episodes are those before they existed): a damaged vertical tail at 5–20 s, losing
    :attr:`SixDofLevel.tail_damage_severity` at once; icing from 2–10 s, taking :attr:`SixDofLevel.icing_severity`
    over :attr:`SixDofLevel.icing_ramp_s`."""
    out = []
    for kind in level.coefficient_kinds.get(scenario, ()):
        if kind == "tail_damage":
            onset = float(rng.uniform(5.0, 20.0))
            out.append(CoefficientFault(kind, onset, float(rng.uniform(*level.tail_damage_severity))))
        else:
            onset = float(rng.uniform(2.0, 10.0))
            severity = float(rng.uniform(*level.icing_severity))
            out.append(CoefficientFault(kind, onset, severity, float(rng.uniform(*level.icing_ramp_s))))
    return out


def coefficient_fault_from_dict(d: dict) -> CoefficientFault:
    """A fault of the aircraft of ``reset(options={"faults": [...]})``: ``{"kind": "tail_damage", "onset_s": 8.0,
    "severity": 0.5}`` or ``{"kind": "icing", "onset_s": 2.0, "severity": 0.3, "ramp_s": 15.0}`` (``ramp_s`` 0 by
    default: at once)."""
    kind = check_name("aircraft fault kind", d.get("kind"), COEFFICIENT_FAULT_KINDS)
    extra = set(d) - {"kind", "onset_s", "severity", "ramp_s"}
    if extra:
        raise KeyError(f"a {kind} fault takes 'onset_s', 'severity' and 'ramp_s', got {sorted(extra)}")
    if "severity" not in d:
        raise KeyError(f"a {kind} fault needs 'severity' (the fraction of its terms lost, in [0, 1))")
    severity = check_real(f"{kind} severity (the fraction of its terms lost)", d["severity"], 0.0, 1.0,
                          high_open=True)
    return CoefficientFault(kind, check_real(f"{kind} onset_s", d.get("onset_s", 0.0), 0.0), severity,
                            check_real(f"{kind} ramp_s", d.get("ramp_s", 0.0), 0.0))  # fmt: skip


def fault_margins(faults: list[FaultSpec], trim_surfaces: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """How far the elevator, aileron and rudder inputs can still go beyond their trims under ``faults`` [rad]:
    (3, 2), below and above (negative: the trim is out of reach).  A loss of effectiveness scales its surface's
    travel, a jam holds its surface at its angle (a jam that holds where it is, at the trim), a float at the trail
    (:data:`otter_gym.faults.FLOAT_POSITION_RAD`), a range limitation keeps its half-width about the trim, an
    oscillation takes its amplitude off both ends of the travel."""
    # Python floats, not numpy: a draw calls this once a try, and five surfaces are too few for numpy's overhead
    # (50 µs a call).  The sums are :func:`channel_intervals`' and ``AERO_MIXING @ trim`` exactly: each weight is
    # 0, ±½ or 1, so every product is exact and each input sums at most two nonzero terms (one rounding).
    low, high = travel[:, 0].tolist(), travel[:, 1].tolist()
    trims = trim_surfaces.tolist()
    for f in faults:
        j = f.segment
        if f.kind == "loe":
            low[j], high[j] = low[j] * f.health, high[j] * f.health
        elif f.kind in ("stuck", "float"):
            a = FLOAT_POSITION_RAD if f.kind == "float" else (trims[j] if f.angle_rad is None else f.angle_rad)
            low[j] = high[j] = a
        elif f.kind == "range":
            low[j] = max(low[j], trims[j] - f.angle_rad)
            high[j] = min(high[j], trims[j] + f.angle_rad)
        elif f.kind == "oscillation":
            low[j], high[j] = low[j] + f.angle_rad, high[j] - f.angle_rad
    out = np.empty((3, 2))
    for c, weights in enumerate(_MIXING_ROWS):
        lo = hi = trim = 0.0
        for w, a, b, t in zip(weights, low, high, trims):
            if w != 0.0:
                lo, hi, trim = lo + w * (a if w >= 0.0 else b), hi + w * (b if w >= 0.0 else a), trim + w * t
        out[c, 0], out[c, 1] = trim - lo, hi - trim
    return out


_MIXING_ROWS = tuple(tuple(row) for row in AERO_MIXING.tolist())


def _draw_faults(rng: np.random.Generator, scenario: str, trim_surfaces: np.ndarray, travel: np.ndarray,
                 level: SixDofLevel | None = None) -> list[FaultSpec]:  # fmt: skip
    """The surface faults of a ``scenario`` episode of ``level`` (default 0), drawn after the rest of the episode
    (a nominal draw is unchanged): the suite's count of faults on different surfaces drawn uniformly, each of a
    kind drawn from the suite's, with its onset in 5–20 s; a loss of effectiveness keeps
    :attr:`SixDofLevel.loe_health` of the surface; a jam runs away to an angle within
    ±:attr:`SixDofLevel.jam_offset_deg` of its surface's trim; a floating surface goes to the trail; a range
    limitation and an oscillation take their sizes from the level.  A set that leaves less than the level's
    :attr:`~SixDofLevel.min_margin_deg` (:func:`fault_margins`) is redrawn whole."""
    level = SIXDOF_LEVELS[0] if level is None else level
    kinds, count = level.suites[scenario], level.fault_count[scenario]
    if count == 0:
        return []
    floor = level.margins_of(scenario)[:, None]
    for _ in range(MAX_REDRAWS):
        surfaces = rng.permutation(N_SURFACES)[:count]
        out = []
        for k in range(count):
            kind = kinds[0] if len(kinds) == 1 else kinds[int(rng.integers(len(kinds)))]  # (rng.choice's draw)
            onset = float(rng.uniform(5.0, 20.0))
            health, angle, ramp = 1.0, None, 0.0
            j = int(surfaces[k])
            if kind == "loe":
                health = float(rng.uniform(*level.loe_health))
            elif kind == "stuck":
                angle = trim_surfaces[j] + float(rng.uniform(-level.jam_offset_deg, level.jam_offset_deg)) * DEG
            elif kind == "range":
                angle = float(rng.uniform(*level.range_half_width_deg)) * DEG
            elif kind == "oscillation":
                angle = float(rng.uniform(*level.oscillation_amplitude_deg)) * DEG
                ramp = float(rng.uniform(*level.oscillation_frequency_hz))
            out.append(FaultSpec(j, kind, onset, health=health, angle_rad=angle, ramp_s=ramp))
        if (fault_margins(out, trim_surfaces, travel) >= floor).all():
            return out
    raise RuntimeError(f"TwinOtter-v0: no {scenario} fault set with the margins {level.min_margin_deg} deg in "
                       f"{MAX_REDRAWS} draws")  # fmt: skip


def deflection_from_action(action, travel: np.ndarray) -> np.ndarray:
    """Surface deflections [rad] of normalised actions (…, 5): 0 ↦ neutral, ±1 ↦ each surface's stops ``travel``
    (5, 2) (``AircraftBatch.travel``).  The step kernel (:func:`_actions_jit`) is its compiled twin."""
    a = np.asarray(action, dtype=np.float64)
    return np.where(a >= 0.0, a * travel[:, 1], a * -travel[:, 0])


def action_from_deflection(deflection, travel: np.ndarray) -> np.ndarray:
    """The normalised actions (…, 5) that command ``deflection`` [rad], clipped to [−1, 1]
    (:func:`deflection_from_action` inverted)."""
    d = np.asarray(deflection, dtype=np.float64)
    return np.clip(np.where(d >= 0.0, d / travel[:, 1], d / -travel[:, 0]), -1.0, 1.0)


def fault_from_surface_dict(d: dict, travel: np.ndarray) -> FaultSpec:
    """One fault of ``reset(options={"faults": [...]})``: the pitch env's fault dict with ``"surface"`` (a name of
    :data:`otter_gym.sixdof.batch.SURFACE_NAMES`) in place of ``"segment"``; surface kinds only."""
    if not isinstance(d, dict):
        raise ValueError(f"a fault must be a dict, got {d!r}")
    if "segment" in d:
        raise KeyError("a TwinOtter-v0 fault names its 'surface' (one of "
                       f"{SURFACE_NAMES}), not a 'segment'")  # fmt: skip
    surface = check_name("fault surface", d.get("surface"), SURFACE_NAMES)
    j = SURFACE_NAMES.index(surface)
    rest = {k: v for k, v in d.items() if k != "surface"}
    kind = check_name("fault kind", rest.get("kind"), SURFACE_FAULT_KINDS)
    spec = fault_from_dict({**rest, "kind": kind, "segment": 0}, (float(travel[j, 0]), float(travel[j, 1])))
    return dataclasses.replace(spec, segment=j)


class TwinOtterVectorEnv(VectorEnv[NDArray[np.float32], NDArray[np.float32], Any]):
    r"""N whole Twin Otters tracking pitch and bank references (native vector env).

    ## Description

    JSBSim's DHC-6 (:mod:`otter_gym.sixdof`, checked against JSBSim: ``docs/MODEL.md`` §13) with two
    elevator segments, two ailerons, a rudder and two engines.  Track θr(t) (pitch steps) and φr(t)
    (bank-angle turns of 20–35°, each rolled in and out over :data:`BANK_RISE_S`) while keeping the sideslip
    small; each error has a prescribed envelope of the pitch env's family.  ``level=`` (0, 1, 2;
    :data:`SIXDOF_LEVELS`) sets the envelopes, the sideslip bound and the suites; ``scenario=`` is a suite of
    the level (level 0's, :data:`SIXDOF_SCENARIOS`: nominal flight, or level 0's surface faults (loss of
    effectiveness, jam, float) on a surface drawn at random, or one engine failing);
    ``reset(options={"faults": [...]})`` sets them (:func:`fault_from_surface_dict`; an engine failure as
    ``{"kind": "engine_out", "engine": "left", "onset_s": 8.0}``).  A drawn fault set leaves the elevator and
    the ailerons enough travel beyond their trims (the level's margins, :func:`fault_margins`; others are redrawn:
    at the faster trims, where the trim elevator sits nearer its stop, fewer elevator faults pass): the
    privileged oracle flies every suite.  No turbulence or sensor noise yet; the φ envelope and the β bound are
    provisional.

    ## Action Space

    ``Box(-1, 1, (7,), float32)``: elevator 1, elevator 2, left aileron, right aileron, rudder (each
    mapped onto its travel, 0 ↦ neutral, ±1 ↦ the stops; ailerons trailing edge down positive), then the
    left and the right throttle (−1 ↦ idle, +1 ↦ full).

    ## Observation Space

    ``Box(float32, (29,))``, names in :data:`SIXDOF_OBSERVATION_NAMES`: the airspeed, α, β, the body
    rates, θ, φ, the height change, both references with two derivatives, both errors, both envelopes,
    the time and the last action.  Nothing reveals a fault.

    ## Rewards

    With each channel's margin m = |e|/h (h the envelope side), ``track(m) = 1 − m/2`` (m ≤ 1),
    ``½·exp(1 − m)`` beyond, as in the pitch env: ``r = ½(track_θ + track_φ)·(1 − w_v·c) − w_c·|Δa|²/28
    − w_l·n_f``, with c = ``info["cost"]`` (either error outside, or |β| above its bound) and n_f the
    steps forfeited at a loss of control.

    ## Info

    ``time`` [s]; ``error_theta``, ``error_phi`` (θ − θr, φ − φr) and ``beta`` [rad]; ``cost`` (1.0 outside);
    ``theta_bound_lower`` … ``phi_bound_upper``, the *scored* envelopes [rad] (widened at fault onsets, where
    the observation shows the nominal ones); ``loss_of_control`` (0, or a code into ``LOSS_REASONS_6DOF``).
    The vector env's entries are arrays, each with its ``_key`` mask.

    ## Starting State

    A trim (steady level flight at 5000 ft) at one of :data:`TRIM_SPEEDS_MPS`, with θ(0) − θr(0) drawn
    within ±5° and φ(0) − φr(0) within ±10°.

    ## Episode End

    * Termination — loss of control (:class:`SixDofLimits`; ``info["loss_of_control"]`` a code into
      ``LOSS_REASONS_6DOF``).
    * Truncation — 30 s.

    ``autoreset_mode`` ``NEXT_STEP`` (the default: a row that ended starts its next episode at the next step, which
    ignores its action) or ``SAME_STEP`` (it starts it in the step that ended it, whose last observation and info
    go to ``info["final_obs"]`` and ``info["final_info"]``: what Stable-Baselines3 trains on).

    ## Version History

    * v0: the preview (nominal flight, level 0's surface faults, an engine failure; the references and the
      fault draws changed on 2026-12-21: gentler steps and turns, jams at a drawn angle, the margins' rule;
      the scored bounds in ``info`` since 2026-12-21; levels 1 and 2's ``damage`` and ``icing`` suites, faults of the
      aircraft's aerodynamics, since 2026-12-21, drawn last so that every other suite's episodes stay as they were).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}
    whole_aircraft = True
    """Tells ``baselines.make`` to build the whole aircraft's policies."""

    loss_reasons = LOSS_REASONS_6DOF
    """``info["loss_of_control"]``'s codes in words (what SB3's adapter reports)."""

    def __init__(self, num_envs: int = 1, *, scenario: str = "nominal", level: int = 0,
                 limits: SixDofLimits | None = None, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP):
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise ValueError(f"TwinOtterVectorEnv: num_envs must be an integer >= 1, got {num_envs!r}")
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        mode = next((m for m in modes if autoreset_mode in (m, m.value)), None)
        if mode is None:
            raise ValueError(f"TwinOtterVectorEnv: autoreset_mode must be one of {[m.value for m in modes]}, got "
                             f"{autoreset_mode!r}")  # fmt: skip
        self.level = get_sixdof_level(level)
        self.scenario = check_name(f"level-{self.level.number} scenario", scenario, tuple(self.level.suites))
        self.envelopes = (self.level.theta_envelope, self.level.phi_envelope)
        """The nominal envelopes of θ and φ (the observation's; what a prescribed-performance law takes in)."""
        self._envelope_specs = [np.array(dataclasses.astuple(e), dtype=np.float64) for e in self.envelopes]
        self._option_faults: list[FaultSpec] | None = None
        self._option_engines: np.ndarray | None = None
        self._option_aircraft: list[CoefficientFault] | None = None
        n = self.num_envs = int(num_envs)
        self.limits = limits or SixDofLimits()
        self.batch = AircraftBatch(n, dt=DT)
        self.single_action_space = spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (N_OBS,), np.float32)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.observation_names = SIXDOF_OBSERVATION_NAMES
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self._steps = np.zeros(n, dtype=np.int64)
        self._ref_rows = np.zeros((n, 2, REFERENCE_ROW))
        self._env_c = np.zeros((n, 2, K.C_FAULT_RATIO + 1))
        self._h0 = np.zeros(n)
        self._last = np.zeros((n, N_ACTIONS))
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._ended = 0  # how many rows have _autoreset set
        self._started = False
        self._max_steps = round(DURATION_S / DT)
        self._decay, self._decay_keys = _side_decay(self._envelope_specs, self._max_steps)
        self._weights = np.array(REWARD_WEIGHTS)
        # the step's working arrays (nothing of them is handed out)
        self._moving = np.ones(n, dtype=np.bool_)
        self._previous = np.zeros((n, N_ACTIONS))
        self._commands = np.zeros((n, N_SURFACES))
        self._throttle = np.zeros((n, 2))
        lim = self.limits
        self._limits = np.array([lim.min_airspeed_mps, lim.max_airspeed_mps, lim.min_alpha_deg * DEG,
                                 lim.max_alpha_deg * DEG, lim.max_abs_beta_deg * DEG, lim.max_abs_pitch_deg * DEG,
                                 lim.max_abs_bank_deg * DEG])  # fmt: skip
        self._beta_bound = self.level.beta_bound_deg * DEG
        self._transition = _transition_parallel if self.batch.parallel else _transition_serial
        self._actions_what = f"actions (shape ({n}, {N_ACTIONS}))"
        travel = self.batch.travel
        self._neg, self._pos = -travel[:, 0], travel[:, 1]  # action ↦ deflection scales (0 ↦ 0, ±1 ↦ the stops)

    # -- episodes -------------------------------------------------------------------------------
    def _start(self, rows: np.ndarray) -> None:
        trims = _trims()
        for i in rows:
            ep = _draw(self._rngs[i])
            t = trims[ep["trim"]]
            self.batch.start(t, np.array([i]))
            for c, fields, base in ((0, ep["theta_fields"], t.theta), (1, ep["phi_fields"], 0.0)):
                pack_fields_jit(fields, base, self._ref_rows[i, c])
            theta_r0 = reference_jit(0.0, self._ref_rows[i, 0])[0]
            phi_r0 = reference_jit(0.0, self._ref_rows[i, 1])[0]
            # the initial errors as a rotation of the trimmed attitude (body velocity kept)
            x = self.batch.state[i]
            x[X_Q0:X_Q0 + 4] = quaternion_from_euler(phi_r0 + ep["e_phi0"], theta_r0 + ep["e_theta0"], 0.0)
            _envelope_constants(self._envelope_specs[0], ep["e_theta0"], self._env_c[i, 0])
            _envelope_constants(self._envelope_specs[1], ep["e_phi0"], self._env_c[i, 1])
            self._h0[i] = -x[X_D]
            self._steps[i] = 0
            self._last[i] = self._action_of(i)
            faults = (_draw_faults(self._rngs[i], self.scenario, self.batch.trim_commands[i], self.batch.travel,
                                   self.level) if self._option_faults is None else self._option_faults)  # fmt: skip
            self.batch.set_faults(i, faults)
            self.batch.engine_failures[i] = (_draw_engine_failure(self._rngs[i], self.level, self.scenario)
                                             if self._option_engines is None else self._option_engines)  # fmt: skip
            self.batch.set_coefficient_faults(i, _draw_coefficient_faults(self._rngs[i], self.level, self.scenario)
                                              if self._option_aircraft is None else self._option_aircraft)  # fmt: skip

    def _action_of(self, i: int) -> np.ndarray:
        """The normalised action that holds row i's trim."""
        a = action_from_deflection(self.batch.trim_commands[i], self.batch.travel)
        return np.concatenate([a, 2.0 * self.batch.trim_throttle[i] - 1.0])

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        options = dict(options or {})
        faults = options.pop("faults", None)
        if options:
            raise KeyError(f"TwinOtter-v0's reset options: 'faults' only so far, got {sorted(options)}")
        surface_faults = engine_onsets = aircraft = None  # checked in whole before anything is kept
        if faults is not None:
            if not isinstance(faults, (list, tuple)):
                raise ValueError(f"reset option 'faults' must be a list of fault dicts, got {faults!r}")
            engines = [f for f in faults if isinstance(f, dict) and f.get("kind") == "engine_out"]
            whole = [f for f in faults if isinstance(f, dict) and f.get("kind") in COEFFICIENT_FAULT_KINDS]
            aircraft = [coefficient_fault_from_dict(f) for f in whole]
            if len({f.kind for f in aircraft}) != len(aircraft):
                raise ValueError(f"at most one fault of each of {COEFFICIENT_FAULT_KINDS}, got {whole!r}")
            surface_faults = [fault_from_surface_dict(f, self.batch.travel) for f in faults
                              if f not in engines and f not in whole]  # fmt: skip
            engine_onsets = np.full(2, np.inf)
            for f in engines:
                if set(f) - {"kind", "engine", "onset_s"}:
                    raise KeyError(f"an engine_out fault takes 'engine' ({ENGINE_NAMES}) and 'onset_s', "
                                   f"got {sorted(f)}")  # fmt: skip
                e = ENGINE_NAMES.index(check_name("engine", f.get("engine"), ENGINE_NAMES))
                engine_onsets[e] = check_real("engine_out onset_s", f.get("onset_s", 0.0), 0.0)
        self._option_faults, self._option_engines, self._option_aircraft = surface_faults, engine_onsets, aircraft
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, (int, np.integer)) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} environments")
            self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
        self._start(np.arange(self.num_envs))
        # an autoreset draws its episode (SyncVectorEnv's reset())
        self._option_faults = self._option_engines = self._option_aircraft = None
        self._autoreset[:] = False
        self._ended = 0
        self._started = True
        obs, info = self._observe()
        return obs, info

    def privileged_state(self) -> dict[str, np.ndarray]:
        """What no controller may see, for the privileged oracle only (``baselines.sixdof_oracle``; arrays
        (num_envs, ...), copies):

        * ``state`` — the rigid body's true state (:data:`otter_gym.sixdof.rigid_body.STATE_NAMES`);
        * ``surfaces`` — the actuators' positions [rad] (:data:`otter_gym.sixdof.batch.SURFACE_NAMES`);
        * ``effectiveness_next``, ``offset_next`` — the next step's deflection of each surface as
          ``effectiveness·position + offset`` (its faults, :meth:`AircraftBatch.fault_maps`);
        * ``propulsion`` — the engines' force, moment and C_T held over the last step;
        * ``engine_failed`` — 1 for an engine that has failed (its onset passed), else 0;
        * ``coefficients_next`` — each aircraft's aerodynamic constants at its next step (a damaged tail's or icing's
          terms scaled: :meth:`AircraftBatch.coefficients_next`);
        * ``time_s`` — each aircraft's time.
        """
        if not self._started:
            raise RuntimeError("call reset() before privileged_state()")
        b = self.batch
        gain, offset = b.fault_maps()
        t = b.steps * DT
        return {"state": b.state.copy(), "surfaces": b.surfaces.copy(), "effectiveness_next": gain,
                "offset_next": offset, "propulsion": b.propulsion_held.copy(),
                "engine_failed": (b.engine_failures <= t[:, None]).astype(np.float64),
                "coefficients_next": b.coefficients_next(), "time_s": t}  # fmt: skip

    def faults_flown(self) -> list[list[dict[str, Any]]]:
        """Each aircraft's faults in its current episode, by onset: ``{"kind", "surface", "onset_s"}`` for a
        surface (:data:`~otter_gym.sixdof.batch.SURFACE_NAMES`), ``{"kind": "engine_out", "engine",
        "onset_s"}`` for an engine and ``{"kind": "tail_damage" or "icing", "onset_s", "severity", "ramp_s"}`` for the
        aircraft's aerodynamics.  For scoring and figures (the post-fault windows, a failure's title), never
        for a controller: it names the true faults."""
        if not self._started:
            raise RuntimeError("call reset() before faults_flown()")
        b = self.batch
        out = []
        for i in range(self.num_envs):
            row = [{"kind": FAULT_KINDS[int(f[F_KIND]) - 1], "surface": SURFACE_NAMES[int(f[F_SEGMENT])],
                    "onset_s": float(f[F_ONSET])} for f in b.faults[i] if f[F_KIND] != 0.0]  # fmt: skip
            row += [{"kind": "engine_out", "engine": ENGINE_NAMES[e], "onset_s": float(t)}
                    for e, t in enumerate(b.engine_failures[i]) if math.isfinite(t)]  # fmt: skip
            row += [{"kind": COEFFICIENT_FAULT_KINDS[int(f[CF_KIND]) - 1], "onset_s": float(f[CF_ONSET]),
                     "severity": float(f[CF_SEVERITY]), "ramp_s": float(f[CF_RAMP])}
                    for f in b.coefficient_faults[i] if f[CF_KIND] != 0.0]  # fmt: skip
            out.append(sorted(row, key=lambda f: f["onset_s"]))
        return out

    # -- the transition -------------------------------------------------------------------------
    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info, code = self._transition_rows(actions)
        if self.autoreset_mode is AutoresetMode.SAME_STEP and self._ended:
            return self._reset_in_step(obs, reward, terminated, truncated, info, code)
        return obs, reward, terminated, truncated, self._info_dict(info, code)

    def _reset_in_step(self, obs, reward, terminated, truncated, info, code):
        """``SAME_STEP``: the rows whose episodes ended start their next ones in this step; their last observation
        and info go to ``info["final_obs"]`` and ``info["final_info"]`` (numeric arrays masked by
        ``_final_obs``/``_final_info``, as the pitch env's).  The same episodes as ``NEXT_STEP``'s, one call sooner."""
        done = self._autoreset.copy()
        final_obs = np.zeros_like(obs)
        final_obs[done] = obs[done]
        final_info = self._info_dict(info, code, mask=done)
        self._start(np.flatnonzero(done))
        self._autoreset[:] = False
        self._ended = 0
        obs, infos = self._observe()  # (the other rows' as the step left them: the same values)
        infos["final_obs"], infos["_final_obs"] = final_obs, done
        infos["final_info"], infos["_final_info"] = final_info, done
        return obs, reward, terminated, truncated, infos

    def _transition_rows(self, actions, what: str | None = None):
        """:meth:`step`'s arrays: obs, reward, terminated, truncated, the info columns and the loss-of-control
        codes (the single env makes its own info of them); bad actions are refused as ``what``."""
        n = self.num_envs
        what = self._actions_what if what is None else what
        if type(actions) is np.ndarray and actions.dtype == np.float64 and actions.shape == (n, N_ACTIONS):
            a = np.ascontiguousarray(actions)  # the usual form: the transition checks that it is finite
        else:
            a = check_real_array(what, actions, shape=(n, N_ACTIONS), copy=False)
        if self._ended:  # the rows whose episodes ended at the last step start their next ones (they do not move)
            if not np.isfinite(a).all():  # (refused before anything changes: the transition would refuse it later)
                check_real_array(what, a, shape=(n, N_ACTIONS))
            self._start(np.flatnonzero(self._autoreset))
        obs = np.empty((n, N_OBS), dtype=np.float32)
        info = np.empty((n, len(INFO_COLUMNS)))
        code = np.empty(n, dtype=np.int64)
        reward, terminated, truncated = np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        b = self.batch
        ended = self._transition(a, self._autoreset, self._neg, self._pos, b.trim_commands, b.trim_throttle,
                                 self._last, self._previous, self._steps, self._moving, self._commands, self._throttle,
                                 b.plant, b.state, b.faults, b.engine_failures, b.coefficient_faults, b.lost,
                                 self._ref_rows, self._env_c, self._h0, self._limits, self._beta_bound, self._decay,
                                 self._decay_keys, self._weights,
                                 self._max_steps, obs, info, code, reward, terminated, truncated)  # fmt: skip
        if ended < 0:  # a non-finite action: nothing moved
            check_real_array(what, a, shape=(n, N_ACTIONS))
            raise AssertionError("the transition refused actions that check_real_array accepts")  # pragma: no cover
        self._ended = ended
        return obs, reward, terminated, truncated, info, code

    def _observe(self) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """The observation and info of the rows as they are (after a reset)."""
        n = self.num_envs
        obs = np.empty((n, N_OBS), dtype=np.float32)
        info = np.empty((n, len(INFO_COLUMNS)))
        code = np.empty(n, dtype=np.int64)
        b = self.batch
        observe = _observe_parallel if b.parallel else _observe_serial
        observe(b.state, self._steps, self._ref_rows, self._env_c, b.faults, b.engine_failures, b.coefficient_faults,
                self._h0, self._last, b.lost, self._limits, DT, self._beta_bound, self._decay, self._decay_keys, obs,
                info, code)  # fmt: skip
        return obs, self._info_dict(info, code)

    def _info_dict(self, info: np.ndarray, code: np.ndarray, mask: np.ndarray | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {key: info[:, k] for k, key in enumerate(INFO_COLUMNS)}
        out["loss_of_control"] = code
        mask = np.ones(self.num_envs, dtype=np.bool_) if mask is None else mask
        for key in list(out):
            out["_" + key] = mask
        return out


class TwinOtterEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """``otter_gym/TwinOtter-v0``: one whole Twin Otter (:class:`TwinOtterVectorEnv` with one row; see its
    docstring for the spaces, rewards and episode end)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / DT)}
    """``render_fps`` is one frame per control step: a video of every frame plays in real time."""

    def __init__(self, *, scenario: str = "nominal", level: int = 0, limits: SixDofLimits | None = None,
                 render_mode: str | None = None):  # fmt: skip
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self._vec = TwinOtterVectorEnv(1, scenario=scenario, level=level, limits=limits)
        self.level, self.envelopes = self._vec.level, self._vec.envelopes
        self.action_space = self._vec.single_action_space
        self.observation_space = self._vec.single_observation_space
        self.observation_names = SIXDOF_OBSERVATION_NAMES
        self.render_mode = render_mode
        self._history: list[np.ndarray] = []
        self._episode_key: object | None = None
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._vec._rngs = [self.np_random]  # the env's own generator: every draw from it
        obs, info = self._vec.reset(options=options)
        row = self._row(info)
        self._history, self._episode_key = [], object()  # (a new key: the renderer draws a new episode afresh)
        self._record(obs[0], row)
        return obs[0], row

    def step(self, action):
        if not self._vec._started:
            raise RuntimeError("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (N_ACTIONS,) and action.dtype.kind == "f":
            a = action.astype(np.float64).reshape(1, N_ACTIONS)  # (the transition checks that it is finite)
        else:
            a = check_real_array(_ACTION_WHAT, action, shape=(N_ACTIONS,))[None, :]
        obs, reward, term, trunc, info, code = self._vec._transition_rows(a, _ACTION_WHAT)
        row = dict(zip(INFO_COLUMNS, info[0].tolist()))
        row["loss_of_control"] = code[0]
        if self.render_mode is not None:
            self._record(obs[0], row)
        return obs[0], float(reward[0]), bool(term[0]), bool(trunc[0]), row

    # -- rendering ----------------------------------------------------------------------------
    def _record(self, obs: np.ndarray, row: dict) -> None:
        if self.render_mode is None:
            return
        e_t, e_p = row["error_theta"], row["error_phi"]
        self._history.append(np.array(
            [row[k] for k in INFO_COLUMNS] + [obs[_OBS_THETA], obs[_OBS_PHI], obs[_OBS_THETA_REF], obs[_OBS_PHI_REF],
             float(not row["theta_bound_lower"] < e_t < row["theta_bound_upper"]),
             float(not row["phi_bound_lower"] < e_p < row["phi_bound_upper"])]))  # fmt: skip

    def render(self) -> NDArray[np.uint8] | None:
        """A 560×240 frame (``render_mode="rgb_array"``): an attitude indicator (the horizon, the reference
        attitude's horizon dashed) beside the θ and φ errors in their scored envelopes, the faults' onsets
        dashed (:class:`otter_gym.envs.rendering.AttitudeRenderer`)."""
        if not frame_ready(self.render_mode, self._history):
            return None
        if self._renderer is None:
            from .rendering import AttitudeRenderer

            self._renderer = AttitudeRenderer()
        onsets = [f["onset_s"] for f in self._vec.faults_flown()[0]]
        return self._renderer.draw(np.asarray(self._history), onsets, DURATION_S, self._episode_key)

    def close(self) -> None:
        self._renderer = None

    def privileged_state(self) -> dict[str, np.ndarray]:
        """:meth:`TwinOtterVectorEnv.privileged_state` of this one aircraft (arrays of one row)."""
        return self._vec.privileged_state()

    @staticmethod
    def _row(info: dict) -> dict:
        return {k: (v[0] if v.dtype == np.int64 else v[0].item()) for k, v in info.items() if not k.startswith("_")}
