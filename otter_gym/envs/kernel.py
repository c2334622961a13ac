"""The batched transition shared by the single env and the native vector env.

:class:`PlantBatch` holds the state of N aircraft as struct-of-arrays and advances the
active ones by one control step with one compiled call (:func:`_step_kernel`).  The single
environment is a batch of one, so the single and the vector env run literally the same
code, which is what makes "vector env == N single envs" hold bit for bit.

Per control step and aircraft (all inside the kernel):

1. the normalised action is mapped onto the travel (0 ↦ neutral, ±1 ↦ the stops);
2. the Dryden gust filter advances once (zero-order hold over the step);
3. for each of ``substeps`` integration steps: servo lag (exact exponential) and rate limit,
   travel limit, faults (:func:`otter_gym.faults.apply_faults_jit`), icing drift of the
   coefficients, then one RK4 step of :func:`otter_gym.dynamics._xdot`;
4. loss-of-control check on the true state (a non-finite state is never returned);
5. reference, the nominal envelope (observed) and the scored one (nominal, widened at each
   fault onset; reported in ``info`` only), measurement noise, reward, cost.

Step 3 runs as two passes, the same numbers since nothing in the servo, the faults or the icing
depends on the state: per aircraft, the effective elevator and the icing factor of every substep
into :attr:`PlantBatch.work` (struct-of-arrays rows, by blocks of aircraft); then the RK4 of a
whole block per substep (:func:`_integrate_block`), a loop LLVM compiles to vector instructions
(its sin/cos are :func:`otter_gym.jit_utils.sincos`, not libm calls).  Steps 1–2 are the first
pass, 4–5 a third.  The batch is shared out among the threads by blocks, each block going through
the three passes on one thread: one parallel region per step.

Random numbers come from each aircraft's own numpy generator, drawn inside the compiled code
(:mod:`otter_gym.generators`): at each control step an aircraft with turbulence or sensor
noise draws one tuple of :data:`NOISE_CHANNELS` float32 standard normals (two for the gust
filter, four for the sensors) into :attr:`PlantBatch.noise`; the reset's observation draws the
first tuple (its gust pair unused: the initial gust state is drawn from the stationary
distribution).  A reset draws its episode (:mod:`otter_gym.sampling`) and loads it
(:func:`load_rows_jit`) in the same compiled pass.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np
from numba import prange

from ..disturbances import ICING_INDEX, SENSOR_NOISE_STD, TURBULENCE_LEVELS, dryden_filter
from ..dynamics import COEFFICIENT_NAMES, PARALLEL_THRESHOLD, V_REF_MPS, ActuatorParams, TwinOtterParams, rk4_jit
from ..faults import (
    CLASS_COMMAND,
    CLASS_DELAY,
    CLASS_PLANT,
    CLASS_SENSOR,
    F_ANGLE,
    F_HEALTH,
    F_KIND,
    F_ONSET,
    F_RAMP,
    F_SEEN,
    F_SEGMENT,
    FAULT_FIELDS,
    FAULT_ROW,
    MAX_DELAY_S,
    MAX_FAULTS,
    apply_faults_jit,
    damaged_coefficients_jit,
    delay_steps_jit,
    measurement_faults_jit,
    pack_fault_fields_jit,
    segment_fault_map_jit,
    segment_limits_jit,
    servo_fault_jit,
)
from ..generators import GeneratorTable, generator_from_pointers
from ..jit_utils import PURE, ThreadGovernor, named
from ..observation import N_OBS, OBS_HIGH, OBS_LOW, OBSERVATION_NAMES, ObsIndex  # noqa: F401 (re-exported)
from ..performance import (
    DECAY_KEY,
    _closed_form_phase,
    closed_form_from_phase_jit,
    decay_at_jit,
    decay_by_step,
    envelope_rates_core,
)
from ..references import REFERENCE_FIELDS, REFERENCE_ROW, pack_fields_jit, reference_jit
from ..sampling import (
    E_DURATION,
    E_ENVELOPE,
    E_FAULTS,
    E_ICE_RAMP,
    E_ICE_SEV,
    E_INITIAL_ERROR,
    E_N_FAULTS,
    E_REF,
    E_SCALE,
    E_SENSOR,
    E_STATE,
    E_THETA_TRIM,
    E_TRIM_DELTA,
    E_TURB,
    ENVELOPE_FIELDS,
    EPISODE_ROW,
    EV_FAULT_HOLD,
    EV_FAULT_SETTLE,
    EV_FAULT_WIDTH,
    EV_FRACTION,
    EV_INITIAL_HOLD,
    EV_KNEE,
    EV_OTHER_SIDE,
    EV_SETTLE,
    EV_WIDTH,
    draw_episode_jit,
)
from ..units import DEG

# --- float state columns --------------------------------------------------------------------
S_V, S_ALPHA, S_THETA, S_Q = 0, 1, 2, 3
S_POS1, S_POS2 = 4, 5  # actuator (surface before faults) positions [rad]
S_PREV1, S_PREV2 = 6, 7  # last normalised action
S_GUST1, S_GUST2 = 8, 9  # Dryden filter state
S_TIME = 10
N_STATE = 11

# --- per-episode configuration columns --------------------------------------------------------
# envelope: final width w; the initial boundary's hold, its closed form's constants
# (otter_gym.performance._closed_form_phase: φ0 of the upper and the lower side, ω, r); each
# fault's relaxation hold and closed-form constants (EnvelopeSpec)
C_WIDTH, C_HOLD, C_PHASE0_UP, C_PHASE0_LO, C_OMEGA, C_RATIO = 0, 1, 2, 3, 4, 5
C_FAULT_HOLD, C_FAULT_PHASE0, C_FAULT_OMEGA, C_FAULT_RATIO = 6, 7, 8, 9
C_ICE_SEV, C_ICE_RAMP = 10, 11
C_NOISE = 12  # 12..15 sensor noise std V, alpha, theta, q
C_AD = 16  # 16..19 Dryden Ad (row major)
C_LD = 20  # 20..23 Dryden Ld
C_CW = 24  # 24..25 Dryden output row
C_TURB = 26  # 1.0 if turbulence is on
C_COEF0 = 27  # 27..40 coefficients at t = 0
N_CONFIG = C_COEF0 + len(COEFFICIENT_NAMES)

# --- integer state columns --------------------------------------------------------------------
I_STEP, I_MAX_STEPS, I_NOISE_GIVEN, I_LOSS, I_USES_NOISE, I_FAULT_CLASSES = 0, 1, 2, 3, 4, 5
N_INT = 6
# I_NOISE_GIVEN = 1: the caller writes each step's noise tuple into PlantBatch.noise and the kernel
# draws none (experiments/feasibility.py replays recorded noise through it).  I_FAULT_CLASSES: the
# otter_gym.faults.CLASS_* bits of the episode's faults (0 for level 0's kinds: none of the extra work)

# --- info columns -----------------------------------------------------------------------------
O_V, O_ALPHA, O_THETA, O_Q, O_TIME, O_REF, O_ERROR, O_LOWER, O_UPPER, O_COST = range(10)
O_ELEV1, O_ELEV2, O_LOSS, O_FAULT_EVENT = 10, 11, 12, 13
N_INFO = 14

# --- flag rows (PlantBatch.flags, int64 (N_FLAGS, N)): fault onset in the last step (0/1), loss code
FLAG_ONSET, FLAG_LOSS = 0, 1
N_FLAGS = 2

NOISE_CHANNELS = 6  # 2 gust + 4 sensors

# --- the step kernel's constants, one float64 array (PlantBatch.constants): every array argument
# costs the single env's step about 0.2 µs in numba's dispatch, so the 7 small ones travel as one
K_PHYS = 0  # 8 physical constants (otter_gym.dynamics.PHYSICAL_NAMES)
K_D = 8  # 2 segment weights d1, d2
K_ACT = 10  # 4: travel min, max [rad], rate limit [rad/s], servo time constant [s]
K_LIMITS = 14  # 5: V min, max [m/s], α min, max [rad], |θ| max [rad]
K_WEIGHTS = 19  # 3 reward weights (w_v, w_c, w_l)
K_OBS_LOW = 22  # N_OBS: the observation space's bounds
K_OBS_HIGH = K_OBS_LOW + N_OBS
N_CONSTANTS = K_OBS_HIGH + N_OBS


LOSS_REASONS = (
    None,
    "airspeed below the credible range",
    "airspeed above the credible range",
    "angle of attack below the credible range",
    "angle of attack above the credible range",
    "pitch angle beyond the credible range",
    "non-finite state",
)


OBS_WRITE_ORDER = ("V", "ALPHA", "THETA", "Q", "THETA_REF", "THETA_REF_DOT", "THETA_REF_DDOT", "ERROR",
                   "BOUND_LOWER", "BOUND_UPPER", "TIME", "LAST_ACTION_1", "LAST_ACTION_2")
"""The observation columns in the order ``_observe`` writes them; tied to :class:`ObsIndex` here, so
a column added or moved in one place and not the other fails at import, not silently."""
if tuple(int(getattr(ObsIndex, name)) for name in OBS_WRITE_ORDER) != tuple(range(N_OBS)):  # pragma: no cover
    raise ImportError("otter_gym.envs.kernel writes the observation in another order than ObsIndex")


@numba.njit(cache=True, inline="always")
def _envelopes(config, fault_table, i, t, n, decay, decay_key):
    """Nominal and scored envelope of aircraft i at time t (its step n), and whether a fault began.

    Nominal (observed): the initial boundary, held for C_HOLD, then the fixed-time decay;
    a function of t and e(0) only.  Scored (info): on each side the larger of the nominal
    one and, for each fault with onset t_f ≤ t, the relaxation η_f held until t_f + hold
    and then decaying, so it returns to w within fault_settle_s of t_f whatever came before.
    The side away from e(0) has the scenario's constants: its value comes from the table ``decay``
    (:meth:`PlantBatch.set_envelope_decay`), the same value without a ``tan``.
    """
    cfg = config[i]
    w = cfg[C_WIDTH]
    tau = max(t - cfg[C_HOLD], 0.0)
    eta_up = decay_at_jit(cfg[C_PHASE0_UP], cfg[C_OMEGA], cfg[C_RATIO], cfg[C_HOLD], tau, n, decay, decay_key)
    eta_lo = decay_at_jit(cfg[C_PHASE0_LO], cfg[C_OMEGA], cfg[C_RATIO], cfg[C_HOLD], tau, n, decay, decay_key)
    relax = 0.0
    event = 0.0
    for k in range(fault_table.shape[1]):
        if fault_table[i, k, F_KIND] == 0.0 or fault_table[i, k, F_ONSET] > t:
            break  # sorted by onset, unused rows last
        if fault_table[i, k, F_SEEN] == 0.0:
            fault_table[i, k, F_SEEN] = 1.0
            event = 1.0
        tau_f = max(t - fault_table[i, k, F_ONSET] - cfg[C_FAULT_HOLD], 0.0)
        relax = max(relax, closed_form_from_phase_jit(cfg[C_FAULT_PHASE0], cfg[C_FAULT_OMEGA], cfg[C_FAULT_RATIO],
                                                      tau_f))  # fmt: skip
    return -(w + eta_lo), w + eta_up, -(w + max(eta_lo, relax)), w + max(eta_up, relax), event


@numba.njit(cache=True, inline="always")
def _clipped_action(action, i):
    """Aircraft i's normalised action, clipped to [−1, 1] (out-of-range finite actions are clipped)."""
    return min(max(action[i, 0], -1.0), 1.0), min(max(action[i, 1], -1.0), 1.0)


@numba.njit(cache=True, inline="always")
def _draw_noise(pointers, int_state, noise, i):
    """This step's noise tuple of aircraft i from its own generator (unless the caller gives it)."""
    if int_state[i, I_USES_NOISE] != 0 and int_state[i, I_NOISE_GIVEN] == 0:
        rng = generator_from_pointers(pointers[i])
        for c in range(NOISE_CHANNELS):
            noise[i, c] = rng.standard_normal(dtype=np.float32)


@numba.njit(cache=True, inline="always")
def _observe(state, config, ref_params, fault_table, int_state, noise, history, i, obs, info, obs_low, obs_high, dt,
             decay, decay_key):  # fmt: skip
    """Write observation and info for aircraft i at its current time (sensor noise: this step's tuple).

    With sensor faults the sensors' inputs are the true state ``delay`` steps ago (the history keeps
    it), then the biases, drift and freeze of :func:`otter_gym.faults.measurement_faults_jit`, then the noise.
    """
    t = state[i, S_TIME]
    r, rd, rdd = reference_jit(t, ref_params[i])
    nom_lower, nom_upper, lower, upper, event = _envelopes(config, fault_table, i, t, int_state[i, I_STEP], decay,
                                                           decay_key)  # fmt: skip
    e = state[i, S_THETA] - r
    mV = state[i, S_V]
    ma = state[i, S_ALPHA]
    mth = state[i, S_THETA]
    mq = state[i, S_Q]
    frozen = False
    classes = int_state[i, I_FAULT_CLASSES]
    if classes & CLASS_SENSOR:
        rows = fault_table[i]
        if classes & CLASS_DELAY:
            k = int_state[i, I_STEP]
            depth = history.shape[1]
            slot = k % depth
            history[i, slot, 0] = mV
            history[i, slot, 1] = ma
            history[i, slot, 2] = mth
            history[i, slot, 3] = mq
            lag_steps = delay_steps_jit(t, dt, rows)
            if lag_steps > 0:
                src = max(k - lag_steps, 0) % depth  # before the episode began: its initial state
                mV = history[i, src, 0]
                ma = history[i, src, 1]
                mth = history[i, src, 2]
                mq = history[i, src, 3]
        mth, mq, frozen = measurement_faults_jit(t, rows, mth, mq)
    if int_state[i, I_USES_NOISE] != 0:
        mV += config[i, C_NOISE + 0] * noise[i, 2]
        ma += config[i, C_NOISE + 1] * noise[i, 3]
        mth += config[i, C_NOISE + 2] * noise[i, 4]
        if not frozen:  # a frozen gyro repeats one reading
            mq += config[i, C_NOISE + 3] * noise[i, 5]
    # in the order of OBS_WRITE_ORDER (checked against ObsIndex at import)
    vals = (mV, ma, mth, mq, r, rd, rdd, mth - r, nom_lower, nom_upper, t, state[i, S_PREV1], state[i, S_PREV2])
    for j in range(len(vals)):
        v = vals[j]
        lo = obs_low[j]
        hi = obs_high[j]
        obs[i, j] = lo if v < lo else (hi if v > hi else v)
    info[i, O_V] = state[i, S_V]
    info[i, O_ALPHA] = state[i, S_ALPHA]
    info[i, O_THETA] = state[i, S_THETA]
    info[i, O_Q] = state[i, S_Q]
    info[i, O_TIME] = t
    info[i, O_REF] = r
    info[i, O_ERROR] = e
    info[i, O_LOWER] = lower
    info[i, O_UPPER] = upper
    info[i, O_COST] = 1.0 if (e >= upper or e <= lower) else 0.0
    info[i, O_LOSS] = int_state[i, I_LOSS]
    info[i, O_FAULT_EVENT] = event
    return e, lower, upper


# --- work rows: the RK4 loop's struct-of-arrays, by blocks of aircraft (PlantBatch.work, shape
# (blocks, N_WORK_ROWS + 2·substeps, width + WORK_PAD)): aircraft i is column i % width of block i // width
W_V, W_ALPHA, W_THETA, W_Q = 0, 1, 2, 3  # the state the integrator advances
W_GUST = 4  # vertical gust w_g [m/s], held over the control step
W_COEF = 5  # 5..18 the episode's coefficients at t = 0 (config[:, C_COEF0:]), written at its load; the
# damaged ones (otter_gym.faults.CLASS_PLANT) at each step
N_WORK_ROWS = W_COEF + len(COEFFICIENT_NAMES)
# then, per substep s: the effective elevator δ (row N_WORK_ROWS + 2 s) and the icing factor (+ 1)

_ICED = tuple(k in set(ICING_INDEX.tolist()) for k in range(len(COEFFICIENT_NAMES)))
"""Per coefficient, whether icing scales it (a tuple of constants: compiled code folds the choice)."""
if len(_ICED) != 14:  # pragma: no cover
    raise ImportError("otter_gym.envs.kernel._integrate_block lists 14 coefficients; COEFFICIENT_NAMES has "
                      f"{len(_ICED)}")


WORK_BLOCK = 256
"""Aircraft per block of the work rows (fewer in a smaller batch: the next power of two ≥ N)."""
WORK_PAD = 8
"""Doubles of padding after each work row: rows 2 KB apart would share L1 cache sets (4 KB aliasing)."""


@numba.njit(cache=True, error_model="numpy")
def _integrate_block(V, alpha, theta, q, delta, ice, gust, coef, active, plant, h):
    """One RK4 substep of length ``h`` for a block of aircraft, in place on work rows (1-D views).

    Arithmetic only (``rk4_jit`` is inlined, its sin/cos are :func:`otter_gym.jit_utils.sincos`,
    ``plant`` is a tuple of the 8 constants), so LLVM vectorises the loop: 4 aircraft per
    instruction.  What that needs, measured: separate 1-D arrays (rows of one 2-D array alias as
    far as LLVM can tell), a loop from 0 (an offset start defeats it), and the inactive aircraft
    integrated too, their result dropped by a select rather than a branch.
    """
    iced = _ICED
    for i in range(active.shape[0]):
        v = V[i]
        f = ice[i]
        # the 14 coefficients as a tuple (an array would be allocated), the iced ones times f; written
        # out: through an inlined helper LLVM vectorised the loop or not depending on compile order
        c = (coef[0, i] * f if iced[0] else coef[0, i], coef[1, i] * f if iced[1] else coef[1, i],
             coef[2, i] * f if iced[2] else coef[2, i], coef[3, i] * f if iced[3] else coef[3, i],
             coef[4, i] * f if iced[4] else coef[4, i], coef[5, i] * f if iced[5] else coef[5, i],
             coef[6, i] * f if iced[6] else coef[6, i], coef[7, i] * f if iced[7] else coef[7, i],
             coef[8, i] * f if iced[8] else coef[8, i], coef[9, i] * f if iced[9] else coef[9, i],
             coef[10, i] * f if iced[10] else coef[10, i], coef[11, i] * f if iced[11] else coef[11, i],
             coef[12, i] * f if iced[12] else coef[12, i], coef[13, i] * f if iced[13] else coef[13, i])
        v1, a1, t1, q1 = rk4_jit(v, alpha[i], theta[i], q[i], delta[i], gust[i] / v, plant, c, h)
        live = active[i]
        V[i] = v1 if live else v
        alpha[i] = a1 if live else alpha[i]
        theta[i] = t1 if live else theta[i]
        q[i] = q1 if live else q[i]


def _make_step_kernel(parallel: bool):
    loop = prange if parallel else range

    def step_kernel(active, action, state, config, coef_now, ref_params, fault_table, int_state, noise, pointers, work,
                    flags, history, block_counts, decay, decay_key, constants, dt, substeps, obs, info, reward,
                    terminated, truncated):  # fmt: skip
        n = state.shape[0]
        h = dt / substeps
        dmin, dmax = constants[K_ACT + 0], constants[K_ACT + 1]
        rate, tau = constants[K_ACT + 2], constants[K_ACT + 3]
        d1, d2 = constants[K_D + 0], constants[K_D + 1]
        obs_low = constants[K_OBS_LOW:K_OBS_LOW + N_OBS]
        obs_high = constants[K_OBS_HIGH:K_OBS_HIGH + N_OBS]
        lag = 1.0 - math.exp(-h / tau) if tau > 0.0 else 1.0
        max_move = rate * h
        width = work.shape[2] - WORK_PAD  # aircraft per block (the last block may hold fewer)
        c = K_PHYS
        plant = (constants[c], constants[c + 1], constants[c + 2], constants[c + 3], constants[c + 4],
                 constants[c + 5], constants[c + 6], constants[c + 7])  # fmt: skip
        # One parallel loop over the blocks of aircraft, each block taken through the three passes
        # below by one thread: one fork and join per step where a loop per pass made three (each a
        # barrier at which a thread waits for the slowest, for long when another process holds a
        # core), and a block's rows (about 1.3 kB an aircraft) stay in that core's cache from pass
        # to pass.  The same arithmetic per aircraft as three loops over all of them: bit-identical.
        # fault onsets and ended episodes per block, every entry written below (the batch's rows: the kernel
        # allocates nothing; a prange reduction of a count in a nested loop defeats numba)
        onsets, ends = block_counts[0], block_counts[1]
        # every action finite, or nothing moves (the caller raises; checking here saves it a pass in numpy)
        for i in range(n):
            if not (math.isfinite(action[i, 0]) and math.isfinite(action[i, 1])):
                return -1, 0
        for b in loop(work.shape[0]):
            w = work[b]
            lo = b * width
            hi = min(lo + width, n)
            # 1. per aircraft: actuators, faults, gust and icing for every substep, into the work rows
            # (none of it depends on the aircraft's state, so it can all come before the integration)
            for i in range(lo, hi):
                if not active[i]:
                    continue
                j = i - lo
                a1, a2 = _clipped_action(action, i)
                c1 = a1 * dmax if a1 >= 0.0 else -a1 * dmin
                c2 = a2 * dmax if a2 >= 0.0 else -a2 * dmin
                p1 = state[i, S_POS1]
                p2 = state[i, S_POS2]
                t0 = state[i, S_TIME]
                # Dryden gust, held over the control step
                wg = 0.0
                if int_state[i, I_USES_NOISE] != 0:
                    _draw_noise(pointers, int_state, noise, i)
                    if config[i, C_TURB] != 0.0:
                        s1 = state[i, S_GUST1]
                        s2 = state[i, S_GUST2]
                        x1 = noise[i, 0]
                        x2 = noise[i, 1]
                        cfg = config[i]
                        n1 = cfg[C_AD + 0] * s1 + cfg[C_AD + 1] * s2 + cfg[C_LD + 0] * x1 + cfg[C_LD + 1] * x2
                        n2 = cfg[C_AD + 2] * s1 + cfg[C_AD + 3] * s2 + cfg[C_LD + 2] * x1 + cfg[C_LD + 3] * x2
                        state[i, S_GUST1] = n1
                        state[i, S_GUST2] = n2
                        wg = config[i, C_CW + 0] * n1 + config[i, C_CW + 1] * n2
                u1 = 0.0
                u2 = 0.0
                sev = config[i, C_ICE_SEV]
                classes = int_state[i, I_FAULT_CLASSES]
                # the coefficients at the start of the step, for the RK4: damaged ones written here every
                # step; otherwise the work rows hold the episode's since its load (load_rows_jit): 14 loads
                # and 14 strided stores an aircraft and step fewer
                if classes & CLASS_PLANT:
                    damaged_coefficients_jit(t0, fault_table[i], config[i, C_COEF0:C_COEF0 + N_WORK_ROWS - W_COEF],
                                             coef_now[i])  # fmt: skip
                    for k in range(N_WORK_ROWS - W_COEF):
                        w[W_COEF + k, j] = coef_now[i, k]
                for s in range(substeps):
                    t = t0 + s * h
                    # servo: exact first-order lag over h, then rate and travel limits (each segment's own
                    # command, lag and rate under an inversion or a degraded servo)
                    k1, k2 = c1, c2
                    lag1, lag2 = lag, lag
                    move1, move2 = max_move, max_move
                    if classes & CLASS_COMMAND:
                        k1, rate1, tau1 = servo_fault_jit(t, fault_table[i], 0.0, c1, rate, tau, dmin, dmax)
                        k2, rate2, tau2 = servo_fault_jit(t, fault_table[i], 1.0, c2, rate, tau, dmin, dmax)
                        lag1 = 1.0 - math.exp(-h / tau1) if tau1 > 0.0 else 1.0
                        lag2 = 1.0 - math.exp(-h / tau2) if tau2 > 0.0 else 1.0
                        move1 = rate1 * h
                        move2 = rate2 * h
                    m1 = (k1 - p1) * lag1
                    m2 = (k2 - p2) * lag2
                    m1 = max(-move1, min(move1, m1))
                    m2 = max(-move2, min(move2, m2))
                    # snap when within 1e-12 rad: an exponential approach never lands and would
                    # otherwise decay into subnormal numbers (slow arithmetic, odd-looking infos)
                    p1 = k1 if abs(k1 - p1 - m1) < 1e-12 else max(dmin, min(dmax, p1 + m1))
                    p2 = k2 if abs(k2 - p2 - m2) < 1e-12 else max(dmin, min(dmax, p2 + m2))
                    # faults: rows sorted by onset, so the first one tells whether any has begun (a
                    # shortcut, same numbers: apply_faults_jit would return the positions unchanged)
                    if fault_table[i, 0, F_KIND] != 0.0 and fault_table[i, 0, F_ONSET] <= t:
                        u1 = apply_faults_jit(t, p1, 0.0, fault_table[i], max_move, True)
                        u2 = apply_faults_jit(t, p2, 1.0, fault_table[i], max_move, True)
                    else:
                        u1 = p1
                        u2 = p2
                    w[N_WORK_ROWS + 2 * s, j] = d1 * u1 + d2 * u2
                    ice = 1.0
                    if sev != 0.0:
                        ice = 1.0 - sev * min(t / config[i, C_ICE_RAMP], 1.0)
                        for k in ICING_INDEX:
                            coef_now[i, k] = w[W_COEF + k, j] * ice
                    w[N_WORK_ROWS + 2 * s + 1, j] = ice
                state[i, S_POS1] = p1
                state[i, S_POS2] = p2
                info[i, O_ELEV1] = u1
                info[i, O_ELEV2] = u2
                w[W_V, j] = state[i, S_V]
                w[W_ALPHA, j] = state[i, S_ALPHA]
                w[W_THETA, j] = state[i, S_THETA]
                w[W_Q, j] = state[i, S_Q]
                w[W_GUST, j] = wg
            # 2. RK4 of the block's aircraft, substep by substep
            for s in range(substeps):
                _integrate_block(w[W_V], w[W_ALPHA], w[W_THETA], w[W_Q], w[N_WORK_ROWS + 2 * s],
                                 w[N_WORK_ROWS + 2 * s + 1], w[W_GUST], w[W_COEF:N_WORK_ROWS], active[lo:lo + width],
                                 plant, h)  # fmt: skip
            # 3. per aircraft: loss of control, the new state, observation, reward
            count = 0  # aircraft with a fault onset this step: the caller looks them up (onset) only if any
            ended = 0  # aircraft whose episode ended this step: the caller scans for them only if any
            for i in range(lo, hi):
                if not active[i]:
                    flags[FLAG_ONSET, i] = 0  # (onset: this step's; the loss code stays the last one observed)
                    continue
                j = i - lo
                V = w[W_V, j]
                al = w[W_ALPHA, j]
                th = w[W_THETA, j]
                q = w[W_Q, j]
                a1, a2 = _clipped_action(action, i)  # (again: cheaper than carrying it over in the work rows)
                # loss of control on the true state; never hand back a non-finite state
                code = 0
                if not (math.isfinite(V) and math.isfinite(al) and math.isfinite(th) and math.isfinite(q)):
                    code = 6
                    V = state[i, S_V]
                    al = state[i, S_ALPHA]
                    th = state[i, S_THETA]
                    q = state[i, S_Q]
                elif V < constants[K_LIMITS + 0]:
                    code = 1
                elif V > constants[K_LIMITS + 1]:
                    code = 2
                elif al < constants[K_LIMITS + 2]:
                    code = 3
                elif al > constants[K_LIMITS + 3]:
                    code = 4
                elif abs(th) > constants[K_LIMITS + 4]:
                    code = 5
                state[i, S_V] = V
                state[i, S_ALPHA] = al
                state[i, S_THETA] = th
                state[i, S_Q] = q
                prev1 = state[i, S_PREV1]
                prev2 = state[i, S_PREV2]
                state[i, S_PREV1] = a1
                state[i, S_PREV2] = a2
                int_state[i, I_STEP] += 1
                state[i, S_TIME] = int_state[i, I_STEP] * dt  # exact multiples of dt, no accumulated round-off
                int_state[i, I_LOSS] = code
                e, lower, upper = _observe(state, config, ref_params, fault_table, int_state, noise, history, i, obs,
                                           info, obs_low, obs_high, dt, decay, decay_key)  # fmt: skip
                onset = info[i, O_FAULT_EVENT] != 0.0
                flags[FLAG_ONSET, i] = 1 if onset else 0
                flags[FLAG_LOSS, i] = code
                count += 1 if onset else 0
                # reward (see the env docstring): tracking in (0, 1] with a gradient at every error
                # (linear inside the envelope, exponential beyond, C¹ at its edge); a loss of control
                # costs w_l per step the episode would still have run: the return it forfeits
                half = upper if e >= 0.0 else -lower
                margin = abs(e) / half
                outside = info[i, O_COST]
                chatter = ((a1 - prev1) * (a1 - prev1) + (a2 - prev2) * (a2 - prev2)) * 0.125
                track = 1.0 - 0.5 * margin if margin <= 1.0 else 0.5 * math.exp(1.0 - margin)
                forfeited = float(int_state[i, I_MAX_STEPS] - int_state[i, I_STEP] + 1) if code != 0 else 0.0
                reward[i] = (track * (1.0 - constants[K_WEIGHTS + 0] * outside) - constants[K_WEIGHTS + 1] * chatter
                             - constants[K_WEIGHTS + 2] * forfeited)
                terminated[i] = code != 0
                truncated[i] = code == 0 and int_state[i, I_STEP] >= int_state[i, I_MAX_STEPS]
                ended += 1 if (terminated[i] or truncated[i]) else 0
            onsets[b] = count
            ends[b] = ended
        total = 0
        total_ended = 0
        for b in range(work.shape[0]):  # (not onsets.sum(): another parallel region)
            total += onsets[b]
            total_ended += ends[b]
        return total, total_ended

    return step_kernel


# The serial kernel is compiled with parallel=True too although it has no prange: numba's parallel
# pipeline optimises the loop body better (measured, one core, N = 1024: 290 against 400 ns per
# aircraft and step, results bit-identical); it runs on the calling thread all the same.  That
# pipeline warns that it found nothing to parallelise: _compile_serial_quietly silences it.
# error_model="numpy": no zero-divisor checks (branches to a Python exception); no divisor here can be 0.
# _nrt=False (jit_utils.PURE): the kernel allocates nothing, and without numba's runtime its views of the rows
# take no atomic reference counts.
_KERNEL_OPTIONS = dict(PURE, parallel=True)
_step_serial = numba.njit(**_KERNEL_OPTIONS)(named(_make_step_kernel(False), "step_kernel_serial"))
_step_parallel = numba.njit(**_KERNEL_OPTIONS)(named(_make_step_kernel(True), "step_kernel_parallel"))

# Threading layer: numba's default choice (GNU OpenMP here) is the fastest on an idle machine
# (N = 4096, 2 cores, the ratio to CartPole's native vector env: 0.47-0.48 against 0.32-0.38 with
# numba's "workqueue" layer and 0.41-0.46 with OMP_WAIT_POLICY=PASSIVE; N = 512: 1.12-1.18 against
# 0.42-0.45 and 0.78-0.91).  OpenMP threads spin-wait, so when another process holds a core the
# parallel kernel falls far behind the serial one (N = 4096: 5-23 ms a step against 2.2 ms); each
# batch's ThreadGovernor then runs it on the calling thread alone (and back on all when that is
# faster again).  NUMBA_NUM_THREADS=1 (as the benchmark runner's workers set) skips the question.
# The lock makes the kernel safe to call from several Python threads whichever layer is in use
# (workqueue is not re-entrant).
_PARALLEL_LOCK = threading.Lock()


@numba.njit(cache=True)
def _observe_kernel(mask, state, config, ref_params, fault_table, int_state, noise, pointers, history, obs_low,
                    obs_high, obs, info, flags, dt, decay, decay_key):  # fmt: skip
    for i in range(state.shape[0]):
        if mask[i]:
            _draw_noise(pointers, int_state, noise, i)  # the first tuple: its gust pair goes unused
            _observe(state, config, ref_params, fault_table, int_state, noise, history, i, obs, info, obs_low, obs_high,
                     dt, decay, decay_key)  # fmt: skip
            flags[FLAG_ONSET, i] = 1 if info[i, O_FAULT_EVENT] != 0.0 else 0
            flags[FLAG_LOSS, i] = int_state[i, I_LOSS]
            # applied deflections after the faults active at this time (docs/API.md: info["elevator"])
            t = state[i, S_TIME]
            info[i, O_ELEV1] = apply_faults_jit(t, state[i, S_POS1], 0.0, fault_table[i], 0.0, False)
            info[i, O_ELEV2] = apply_faults_jit(t, state[i, S_POS2], 1.0, fault_table[i], 0.0, False)


@numba.njit(cache=True)
def _fault_maps_kernel(state, fault_table, act, max_move, gain, offset, sign, rate, tau, low, high):
    """Per aircraft and segment, the next applied deflection as ``gain·p + offset``, the servo's command
    sign, rate limit and time constant, and the actuator positions that still have an effect."""
    for i in range(state.shape[0]):
        t = state[i, S_TIME]
        for j in range(2):
            gain[i, j], offset[i, j] = segment_fault_map_jit(t, float(j), fault_table[i], max_move)
            command, rate[i, j], tau[i, j] = servo_fault_jit(t, fault_table[i], float(j), 1.0, act[2], act[3], -2.0,
                                                             2.0)  # fmt: skip
            sign[i, j] = 1.0 if command > 0.0 else -1.0
            low[i, j], high[i, j] = segment_limits_jit(t, float(j), fault_table[i], act[0], act[1])


# Dryden filter table: one row per turbulence level (index of TURBULENCE_LEVELS), built by PlantBatch
DR_AD, DR_LD, DR_CW, DR_P0, DR_SIGMA = 0, 4, 8, 10, 14
DRYDEN_ROW = 15


@numba.njit(cache=True, inline="always")
def envelope_constants_jit(env, e0, out):
    """The closed-form constants of an envelope (``env``: :class:`~otter_gym.performance.EnvelopeSpec`'s fields in
    order, the ``EV_*`` layout) for the initial error ``e0`` into ``out[C_WIDTH:C_FAULT_RATIO + 1]``: the final
    half-width, the initial hold, φ0 of the upper and the lower side, ω, r, then the fault relaxation's hold,
    φ0, ω, r (docs/SCORING.md; also the whole aircraft's, :mod:`otter_gym.envs.sixdof_env`)."""
    w = env[EV_WIDTH] * DEG
    side = max(abs(e0) / env[EV_FRACTION], w)
    other = max(env[EV_OTHER_SIDE] * DEG, w)
    knee = env[EV_KNEE] * DEG
    out[C_WIDTH] = w
    # each boundary holds for its hold time, then converges within its settle time − hold
    out[C_HOLD] = env[EV_INITIAL_HOLD]
    lam_a, lam_b = envelope_rates_core(env[EV_SETTLE] - env[EV_INITIAL_HOLD], knee)
    out[C_PHASE0_UP], out[C_OMEGA], out[C_RATIO] = _closed_form_phase((side if e0 >= 0 else other) - w, lam_a, lam_b)
    out[C_PHASE0_LO] = _closed_form_phase((other if e0 >= 0 else side) - w, lam_a, lam_b)[0]
    out[C_FAULT_HOLD] = env[EV_FAULT_HOLD]
    lam_a, lam_b = envelope_rates_core(env[EV_FAULT_SETTLE] - env[EV_FAULT_HOLD], knee)
    out[C_FAULT_PHASE0], out[C_FAULT_OMEGA], out[C_FAULT_RATIO] = _closed_form_phase(
        max(env[EV_FAULT_WIDTH] * DEG - w, 0.0), lam_a, lam_b)


def side_decay(envelope: np.ndarray, dt: float, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The decay of the side away from e(0) of the envelope ``envelope`` (an
    :class:`~otter_gym.performance.EnvelopeSpec`'s fields, the ``EV_*`` layout) at every step of ``dt``, and its key
    (``otter_gym.performance.decay_by_step``): that side's constants are the envelope's own, the same for every
    episode under it (both envs' kernels read it with ``decay_at_jit``)."""
    c = np.zeros(C_FAULT_RATIO + 1)
    envelope_constants_jit(np.asarray(envelope, dtype=np.float64), 0.0, c)  # (e(0) = 0: the lower side is it)
    return decay_by_step(c[C_PHASE0_LO], c[C_OMEGA], c[C_RATIO], c[C_HOLD], dt, max_steps)


@numba.njit(cache=True)
def load_rows_jit(rows, episodes, pointers, state, config, coef_now, ref_params, fault_table, int_state,
                  coef_nominal, act, dt, dryden, sensor_std, work):  # fmt: skip
    """Start the episodes ``episodes[i]`` (rows of :mod:`otter_gym.sampling`) of the aircraft ``rows``.

    Trimmed state and surfaces, the envelope's closed-form constants (docs/SCORING.md), icing,
    sensor noise, the true coefficients, the packed reference and faults, and, with
    turbulence, the Dryden filter and its initial state drawn from the stationary distribution
    (two normals from the aircraft's generator).
    """
    for i in rows:
        ep = episodes[i]
        env = ep[E_ENVELOPE:E_ENVELOPE + ENVELOPE_FIELDS]
        delta = ep[E_TRIM_DELTA]
        state[i, :] = 0.0
        state[i, S_V:S_Q + 1] = ep[E_STATE:E_STATE + 4]
        state[i, S_POS1] = delta
        state[i, S_POS2] = delta
        a = delta / act[1] if delta >= 0.0 else -delta / act[0]
        a = min(max(a, -1.0), 1.0)
        state[i, S_PREV1] = a
        state[i, S_PREV2] = a
        cfg = config[i]
        cfg[:] = 0.0
        envelope_constants_jit(env, ep[E_INITIAL_ERROR], cfg)
        cfg[C_ICE_SEV] = ep[E_ICE_SEV]
        cfg[C_ICE_RAMP] = ep[E_ICE_RAMP]
        sensor = ep[E_SENSOR] != 0.0
        if sensor:
            cfg[C_NOISE:C_NOISE + 4] = sensor_std
        ncoef = coef_nominal.size
        width = work.shape[2] - WORK_PAD
        block = work[i // width]
        for k in range(ncoef):
            c = coef_nominal[k] * ep[E_SCALE + k]
            cfg[C_COEF0 + k] = c
            coef_now[i, k] = c
            block[W_COEF + k, i % width] = c  # what the step kernel's RK4 reads (damage rewrites it per step)
        pack_fields_jit(ep[E_REF:E_REF + REFERENCE_FIELDS], ep[E_THETA_TRIM], ref_params[i])
        n_faults = int(ep[E_N_FAULTS])
        fields = ep[E_FAULTS:E_FAULTS + MAX_FAULTS * FAULT_FIELDS].reshape(MAX_FAULTS, FAULT_FIELDS)
        classes = pack_fault_fields_jit(fields, n_faults, fault_table[i], act[0], act[1])
        int_state[i, :] = 0
        int_state[i, I_FAULT_CLASSES] = classes
        if classes & CLASS_PLANT:  # damage from t = 0 on is there at the first observation (privileged)
            damaged_coefficients_jit(0.0, fault_table[i], cfg[C_COEF0:C_COEF0 + ncoef], coef_now[i])
        int_state[i, I_MAX_STEPS] = int(np.rint(ep[E_DURATION] / dt))
        filt = dryden[int(ep[E_TURB])]
        turbulent = filt[DR_SIGMA] > 0.0
        int_state[i, I_USES_NOISE] = 1 if (turbulent or sensor) else 0
        if turbulent:
            cfg[C_TURB] = 1.0
            cfg[C_AD:C_AD + 4] = filt[DR_AD:DR_AD + 4]
            cfg[C_LD:C_LD + 4] = filt[DR_LD:DR_LD + 4]
            cfg[C_CW:C_CW + 2] = filt[DR_CW:DR_CW + 2]
            rng = generator_from_pointers(pointers[i])
            x = rng.standard_normal(2)
            state[i, S_GUST1] = filt[DR_P0 + 0] * x[0] + filt[DR_P0 + 1] * x[1]
            state[i, S_GUST2] = filt[DR_P0 + 2] * x[0] + filt[DR_P0 + 3] * x[1]


@numba.njit(cache=True)
def draw_and_load_jit(rows, pointers, tables, plant, episodes, state, config, coef_now, ref_params,
                      fault_table, int_state, coef_nominal, act, dt, dryden, sensor_std, work):  # fmt: skip
    """A reset of the aircraft ``rows`` in one pass: draw each episode (:func:`otter_gym.sampling.draw_episode_jit`),
    then load it (:func:`load_rows_jit`); returns the first failed draw's (code, aircraft, table row).  A
    failed draw changes no aircraft: the episodes are written only once every one of them is drawn."""
    fresh = np.empty((rows.size, episodes.shape[1]))
    for k in range(rows.size):
        rng = generator_from_pointers(pointers[rows[k]])
        code, row = draw_episode_jit(rng, tables, plant, fresh[k])
        if code != 0:
            return code, rows[k], row
    for k in range(rows.size):
        episodes[rows[k]] = fresh[k]
    load_rows_jit(rows, episodes, pointers, state, config, coef_now, ref_params, fault_table, int_state, coef_nominal,
                  act, dt, dryden, sensor_std, work)  # fmt: skip
    return 0, -1, -1


@numba.njit(cache=True)
def active_fault_rows_jit(rows, fault_table, t, out, counts):
    """For each aircraft in ``rows``: its faults with onset <= ``t`` (``t[i]``), in order of onset, as the
    vector env's FAULT_COLUMNS rows (angle in degrees, NaN for a jam holding its position) into ``out[i]``,
    and their number into ``counts[i]``."""
    for i in rows:
        out[i, :, :] = 0.0
        k = 0
        for j in range(fault_table.shape[1]):
            f = fault_table[i, j]
            if f[F_KIND] != 0.0 and f[F_ONSET] <= t[i]:
                out[i, k, 0] = f[F_SEGMENT]
                out[i, k, 1] = f[F_KIND]
                out[i, k, 2] = f[F_ONSET]
                out[i, k, 3] = f[F_HEALTH]
                out[i, k, 4] = f[F_RAMP]
                out[i, k, 5] = f[F_ANGLE] / DEG
                k += 1
        counts[i] = k


@numba.njit(cache=True)
def scenario_rows_jit(rows, last, episodes, fault_table, float_columns, float_divisors, sigma_row, turbulence_sigma,
                      int_columns, mask, floats, ints, sensor, faults=None, initial_state=None,
                      scale=None):  # fmt: skip
    """The vector env's ``info["scenario"]`` arrays (its ``_scenario_arrays``) for the episodes the
    aircraft ``rows`` start, after setting the rows ``last`` (written at the arrays' last use) back to 0.

    ``floats[k, i]`` is episode column ``float_columns[k]`` over ``float_divisors[k]`` (row
    ``sigma_row`` the turbulence σ rather than its level), ``ints[k, i]`` column ``int_columns[k]``;
    with the full info also the faults (:func:`active_fault_rows_jit` at t = ∞), the initial
    state and the parameter scales.
    """
    for i in last:
        mask[i] = False
        floats[:, i] = 0.0
        ints[:, i] = 0
        sensor[i] = False
        if faults is not None:
            faults[i] = 0.0
            initial_state[i] = 0.0
            scale[i] = 0.0
    for i in rows:
        ep = episodes[i]
        mask[i] = True
        for k in range(float_columns.size):
            floats[k, i] = ep[float_columns[k]] / float_divisors[k]
        floats[sigma_row, i] = turbulence_sigma[int(ep[E_TURB])]
        for k in range(int_columns.size):
            ints[k, i] = int(ep[int_columns[k]])
        sensor[i] = ep[E_SENSOR] != 0.0
        if faults is not None:
            initial_state[i] = ep[E_STATE:E_STATE + 4]
            scale[i] = ep[E_SCALE:E_SCALE + scale.shape[1]]
    if faults is not None:
        n = episodes.shape[0]
        active_fault_rows_jit(rows, fault_table, np.full(n, np.inf), faults, np.empty(n, np.int64))


class PlantBatch:
    """State of N aircraft and the compiled transition that advances them.

    Parameters
    ----------
    n : int
        Number of aircraft.
    params, actuator :
        Nominal plant and actuator parameters (episodes scale the coefficients).
    dt : float
        Control step [s]; ``substeps`` RK4 steps of ``dt/substeps`` are taken per control step.
    max_faults : int
        Fault slots per aircraft.

    Besides the per-aircraft state the batch holds the kernel's scratch: :attr:`work` (the RK4's
    struct-of-arrays rows, see ``W_V``), :attr:`flags` (per aircraft: a fault onset in its
    last step, :attr:`onset`, and its loss-of-control code, :attr:`loss`) and :attr:`constants`
    (the small constant arrays as one, see ``K_PHYS``).
    """

    PARALLEL_THRESHOLD = PARALLEL_THRESHOLD

    def __init__(self, n, params: TwinOtterParams, actuator: ActuatorParams, dt: float, substeps: int,
                 limits, reward_weights, max_faults: int = MAX_FAULTS):  # fmt: skip
        self.n = n
        self.params = params
        self.actuator = actuator
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.state = np.zeros((n, N_STATE))
        self.config = np.zeros((n, N_CONFIG))
        self.coef_now = np.zeros((n, len(COEFFICIENT_NAMES)))
        self.ref_params = np.zeros((n, REFERENCE_ROW))
        self.fault_table = np.zeros((n, max_faults, FAULT_ROW))
        self.int_state = np.zeros((n, N_INT), dtype=np.int64)
        self.noise = np.zeros((n, NOISE_CHANNELS), dtype=np.float32)  # this step's noise tuple
        self.generators = GeneratorTable(n)
        self.episodes = np.zeros((n, EPISODE_ROW))  # the episode each aircraft flies (otter_gym.sampling)
        # the RK4 loop's struct-of-arrays (see W_V); finite from the start, as inactive rows are integrated too
        width = min(WORK_BLOCK, 1 << max(n - 1, 0).bit_length())
        self.work = np.zeros((-(-n // width), N_WORK_ROWS + 2 * self.substeps, width + WORK_PAD))
        self.work[:, W_V] = V_REF_MPS
        # per aircraft, contiguous: whether it had a fault onset in its last step (onset) and its loss-of-
        # control code (loss, = info[:, O_LOSS]); reading them costs 8 bytes an aircraft, where the strided
        # info columns the other thread wrote cost a cache line each (28 against 11 µs for the info dict at N = 4096)
        self.flags = np.zeros((N_FLAGS, n), dtype=np.int64)
        self._block_counts = np.zeros((2, self.work.shape[0]), dtype=np.int64)  # the kernel's per-block counts
        # each aircraft's true [V, α, θ, q] of its last steps, a ring by step number: what a delayed sensor reads
        # (written only in episodes with a delay fault; deep enough for otter_gym.faults.MAX_DELAY_S)
        self.history = np.zeros((n, math.ceil(MAX_DELAY_S / self.dt - 1e-9) + 1, 4))
        self.phys = params.physical_array()
        self.d = np.array(params.d, dtype=np.float64)
        self.act = np.array([actuator.min_deflection_rad, actuator.max_deflection_rad,
                             actuator.rate_limit_rad_s, actuator.servo_time_constant_s])  # fmt: skip
        self.limits = np.array([limits.min_airspeed_mps, limits.max_airspeed_mps, limits.min_alpha_deg * DEG,
                                limits.max_alpha_deg * DEG, limits.max_abs_pitch_deg * DEG])  # fmt: skip
        self.weights = np.array(reward_weights, dtype=np.float64)
        self.constants = np.concatenate([self.phys, self.d, self.act, self.limits, self.weights, OBS_LOW, OBS_HIGH])
        if self.constants.shape != (N_CONSTANTS,):  # pragma: no cover
            raise ValueError(f"kernel constants: {self.constants.shape[0]} values, the layout K_* has {N_CONSTANTS}")
        self._step = _step_parallel if n >= self.PARALLEL_THRESHOLD else _step_serial
        self._threads = ThreadGovernor()  # the parallel kernel on all threads or one (see ThreadGovernor)
        self._coef_nominal = params.coefficient_array()
        self.dryden = np.zeros((len(TURBULENCE_LEVELS), DRYDEN_ROW))
        for level, sigma in enumerate(TURBULENCE_LEVELS.values()):
            if sigma > 0:
                f = dryden_filter(sigma, self.dt, V_REF_MPS)
                self.dryden[level, DR_AD:DR_AD + 4] = f.Ad.ravel()
                self.dryden[level, DR_LD:DR_LD + 4] = f.Ld.ravel()
                self.dryden[level, DR_CW:DR_CW + 2] = f.C
                self.dryden[level, DR_P0:DR_P0 + 4] = f.P0_chol.ravel()
                self.dryden[level, DR_SIGMA] = sigma
        self._sensor_std = np.array(SENSOR_NOISE_STD)
        self.decay = np.zeros(1)
        """The decay of the envelope's side away from e(0) at every step (:meth:`set_envelope_decay`; none yet)."""
        self.decay_key = np.full(DECAY_KEY, np.nan)
        if self._step is _step_serial and not _step_serial.signatures:
            self._compile_serial_quietly()

    @property
    def onset(self) -> np.ndarray:
        """(N,) int64, 1 where the aircraft had a fault onset in the last step (0 where that step skipped it)
        or, for the aircraft observed since, at its observation."""
        return self.flags[FLAG_ONSET]

    @property
    def loss(self) -> np.ndarray:
        """(N,) int64, each aircraft's loss-of-control code (``info[:, O_LOSS]``, 0 = none)."""
        return self.flags[FLAG_LOSS]

    # -- episode set-up (compiled, all resetting aircraft at once) -------------------------------
    def draw_and_load(self, rows: np.ndarray, tables: np.ndarray, plant: np.ndarray) -> tuple[int, int, int]:
        """Draw a fresh episode for each aircraft in ``rows`` from the scenario ``tables`` with its own
        generator and start it; returns the first failed draw's (code, aircraft, table row), code 0 if none."""
        code, i, row = draw_and_load_jit(rows, self.generators.pointers, tables, plant, self.episodes,
                                         self.state, self.config, self.coef_now, self.ref_params, self.fault_table,
                                         self.int_state, self._coef_nominal, self.act, self.dt, self.dryden,
                                         self._sensor_std, self.work)  # fmt: skip
        return int(code), int(i), int(row)

    def set_envelope_decay(self, envelope: np.ndarray, max_steps: int) -> None:
        """Tabulate the decay of the side away from e(0) of the envelope ``envelope`` (an
        :class:`~otter_gym.performance.EnvelopeSpec`'s fields, the ``EV_*`` layout) over ``max_steps`` steps: that
        side's constants are the envelope's own, the same for every episode under it, so the kernels read its value
        (``otter_gym.performance.decay_by_step``) where the constants match and compute it elsewhere."""
        # (new arrays: a caller holding the old pair keeps a consistent one)
        self.decay, self.decay_key = side_decay(envelope, self.dt, max_steps)

    def refresh_work_coefficients(self) -> None:
        """Copy every aircraft's coefficients at t = 0 (``config``) into the RK4's work rows, after a
        caller wrote :attr:`config` directly; a load (:meth:`load`, :meth:`draw_and_load`) does it itself."""
        width = self.work.shape[2] - WORK_PAD
        for b in range(self.work.shape[0]):
            rows = self.config[b * width:(b + 1) * width, C_COEF0:C_COEF0 + N_WORK_ROWS - W_COEF]
            self.work[b, W_COEF:N_WORK_ROWS, :rows.shape[0]] = rows.T

    def load(self, rows: np.ndarray) -> None:
        """Start the episodes already written into :attr:`episodes` for the aircraft ``rows``."""
        load_rows_jit(rows, self.episodes, self.generators.pointers, self.state, self.config, self.coef_now,
                      self.ref_params, self.fault_table, self.int_state, self._coef_nominal, self.act, self.dt,
                      self.dryden, self._sensor_std, self.work)  # fmt: skip

    def active_faults(self, rows: np.ndarray, t: np.ndarray, out: np.ndarray, counts: np.ndarray) -> None:
        """The faults with onset <= ``t[i]`` of each aircraft in ``rows``, packed by the vector env's
        FAULT_COLUMNS into ``out[i]`` (their number in ``counts[i]``)."""
        active_fault_rows_jit(rows, self.fault_table, t, out, counts)

    @property
    def _arrays(self) -> tuple[np.ndarray, ...]:
        """The per-aircraft arrays, in the kernels' argument order."""
        return (self.state, self.config, self.coef_now, self.ref_params, self.fault_table, self.int_state, self.noise,
                self.generators.pointers, self.work, self.flags, self.history, self._block_counts, self.decay,
                self.decay_key)  # fmt: skip

    def _compile_serial_quietly(self) -> None:
        """Compile (or load from the cache) the serial kernel with no aircraft active, without numba's
        "no transformation for parallel execution was possible" warning (see ``_step_serial``)."""
        import warnings

        n = self.n
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", numba.NumbaPerformanceWarning)
            self.step(np.zeros(n, dtype=np.bool_), np.zeros((n, 2)), np.empty((n, N_OBS), dtype=np.float32),
                      np.empty((n, N_INFO)), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_))

    # -- the transition ----------------------------------------------------------------------
    def step(self, active, action, obs, info, reward, terminated, truncated) -> tuple[int, int]:
        """Advance the ``active`` aircraft by one control step with normalised ``action``.

        Returns ``(onsets, ended)``: how many of them had a fault onset in this step
        (``info[:, O_FAULT_EVENT]`` marks which, and so does :attr:`onset` among the active ones) and how
        many episodes ended (``terminated | truncated``).  With a non-finite entry anywhere in ``action``
        nothing is changed and ``(-1, 0)`` is returned (the caller names the error)."""
        args = (active, action, *self._arrays, self.constants, self.dt, self.substeps, obs, info, reward, terminated,
                truncated)  # fmt: skip
        if self._step is _step_parallel:
            with _PARALLEL_LOCK:
                return self._threads.call(self._step, *args)
        return self._step(*args)

    def stepper(self, active, action, obs, info, reward, terminated, truncated):
        """A zero-argument :meth:`step` over fixed buffers (the single env's hot path: binding the
        20 kernel arguments once saves a third of its Python overhead)."""
        import functools

        if self._step is _step_parallel:
            return lambda: self.step(active, action, obs, info, reward, terminated, truncated)
        return functools.partial(self._step, active, action, *self._arrays, self.constants, self.dt, self.substeps,
                                 obs, info, reward, terminated, truncated)  # fmt: skip

    def privileged(self, info) -> dict[str, np.ndarray]:
        """The true plant behind the observation (for the privileged oracle only; see
        :meth:`otter_gym.envs.TwinOtterPitchEnv.privileged_state`).  ``info`` is the
        latest info buffer (applied deflections)."""
        n = self.n
        gain, offset, sign, rate, tau, low, high = (np.empty((n, 2)) for _ in range(7))
        # one control step of rate-limited motion (the kernel moves per substep; same total)
        _fault_maps_kernel(self.state, self.fault_table, self.act, self.act[2] * self.dt, gain, offset, sign, rate, tau,
                           low, high)  # fmt: skip
        gust_state = self.state[:, S_GUST1:S_GUST2 + 1]
        ad = self.config[:, C_AD:C_AD + 4].reshape(n, 2, 2)
        expected_state = np.einsum("nij,nj->ni", ad, gust_state)
        gust = np.where(self.config[:, C_TURB] != 0.0,
                        np.einsum("ni,ni->n", self.config[:, C_CW:C_CW + 2], expected_state), 0.0)  # fmt: skip
        return {
            "time": self.state[:, S_TIME].copy(),
            "state": self.state[:, S_V:S_Q + 1].copy(),
            "actuator_position": self.state[:, S_POS1:S_POS2 + 1].copy(),
            "applied_deflection": info[:, O_ELEV1:O_ELEV2 + 1].copy(),
            "effectiveness_next": gain,
            "offset_next": offset,
            "command_sign": sign,
            "rate_limit_rad_s": rate,
            "servo_time_constant_s": tau,
            "position_low": low,
            "position_high": high,
            "coefficients": self.coef_now.copy(),
            "expected_gust_mps": gust,
        }

    def observe(self, mask, obs, info) -> None:
        """Observation and info of the masked aircraft at their current time (after a reset)."""
        state, config, _, ref_params, fault_table, int_state, noise, pointers, _, flags, history, _, _, _ = self._arrays
        _observe_kernel(mask, state, config, ref_params, fault_table, int_state, noise, pointers, history, OBS_LOW,
                        OBS_HIGH, obs, info, flags, self.dt, self.decay, self.decay_key)  # fmt: skip
