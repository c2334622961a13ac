"""``otter-gym feasibility``: can *any* controller keep one episode inside its scored envelope?

The privileged oracle (``baselines/oracle.py``) is the benchmark's bound row.  For an episode
it fails, either no controller can fly it (the episode is infeasible and the generator should
not draw it) or the oracle is weak there.  :func:`certify` decides that over a window
``[start_s, start_s + horizon_s]`` by searching the elevator commands directly.  The whole aircraft's
certifier (``--env TwinOtter-v0``, :mod:`experiments.sixdof_feasibility`) is its own plant behind the same
sequential LP and verdicts (steps 5 and 6: :func:`sequential_lp`).

Read top to bottom:

1. **Start.**  One env is reset (``gym.make("otter_gym/TwinOtterPitch-v0", scenario=..., level=...)``,
   ``reset(seed=seed, options=options)``; the level gives the envelope and names the suites) and
   flown by the oracle up to ``start_s``; there it is
   deep-copied.  The env is deterministic given its state (turbulence and sensor noise come
   from a buffer and a generator stored in it), so every copy stepped with the same actions
   gives the same infos; :func:`certify` checks this bit for bit on the oracle's own commands
   before relying on it.  Default ``start_s``: the earlier of (first fault onset − 0.2 s) and
   (the oracle's first violation − 1 s), not below 0, found by flying the oracle over the whole
   episode first.  The scored envelope ``lower(t), upper(t)`` does not depend on the policy
   (it is a function of t, e(0) and the fault onsets), so it is known along the window.
2. **Decision variables: surface positions, not commands.**  The programme is over the
   actuator positions ``P[k, j]`` the two segments reach at the end of step ``k`` (before the
   faults act on them).  Why: the command → position map has the rate limit and the servo lag
   in it; linearised through commands, a rate-limited step has zero sensitivity (the clip is
   active), which is exactly where a fault transient or a tight initial envelope lives, and
   the linear programme then sees no authority at all.  In positions the actuator is *exactly*
   a set of linear constraints, per segment ``j`` and step ``k``::

       |P[k+1] − P[k]| ≤ rate·dt,
       P[k] + lag·(tmin − P[k]) ≤ P[k+1] ≤ P[k] + lag·(tmax − P[k]),   dmin ≤ P ≤ dmax

   with the servo of that segment at the kernel's time of that step
   (``otter_gym.faults.servo_fault_jit``): ``rate`` and ``lag = 1 − e^(−dt/τ)`` the healthy ones,
   or a degraded servo's own from its onset; ``[tmin, tmax]``, the servo targets it can reach, the
   travel ``[dmin, dmax]``, or for an inverted segment (driven to −command, clipped to the
   travel) its mirror ``[max(dmin, −dmax), min(dmax, −dmin)]``.  A range limitation that has
   captured its centre ``c`` (half-width ``a``) adds ``c − a ≤ P ≤ c + a``: positions outside
   move nothing (the surface is clipped there), so keeping them inside loses no trajectory and
   keeps the linear model where it holds; captured inside the window, ``c`` is the position at
   onset and moves with it (``c + (dc/dP)·δP``, from step 3).  (A range that follows another
   surface fault of the same segment bounds that fault's output, not the actuator: it is left
   out, a relaxation.)  The commands follow by inverting the lag, ``c = P[k] + (P[k+1] − P[k])/lag``
   (the oracle's own inversion), sign-flipped for an inverted segment, mapped onto the normalised
   action; every sequence the nonlinear copy flies is first clipped onto these constraints, step
   by step on the copy's own state.  The rest of the step map is smooth: with ``substeps = 1``
   (required) the kernel applies the faults to the new position (loss of effectiveness, jams and
   floats, a range's clip, an oscillation's known ``A·sin(2πf(t − onset))``), the damage's
   coefficients (c.g. shift, tail damage, from onset) and takes one RK4 step, so the plant state
   after step ``k`` depends on the state before it, the new positions and the fault rows' own
   state.  The sensor faults change only the observation: the scored error is the true
   ``θ − θr`` and the certifier reads the true state, so they enter only through the oracle's
   flight up to ``start_s``.
3. **Linearisation by finite differences on the env's own kernel.**  The state of the map is
   ``z = [V, α, θ, q, s_1..s_m]``, ``s`` the ``F_SURFACE`` column of each jam, float and range
   slot: a jammed or floating surface (it captures the position at onset and then runs at the
   rate limit) or a range's centre (captured at onset, then constant).  Over a step the kernel
   changes only these, ``F_SEEN`` (the envelope's onset report), a range's interval
   ``F_LOW, F_HIGH`` (set with its centre) and a frozen gyro's reading (observation only);
   every copy gets the whole pre-step fault rows.  Along the current trajectory the
   pre-step kernel rows of every step are stored; one call of the compiled transition on a
   batch of ``2·K·(4 + m + 2)`` copies with one coordinate moved ± gives every Jacobian
   ``z[k+1] = A_k z[k] + B_k P[k+1]`` with central differences (a perturbed position is fed
   as a command equal to the position it already holds, to a servo without its command faults,
   so it lands on it exactly and neither the rate limit nor an inversion plays a part; those are
   all in the constraints of step 2).  A position pair is kept inside the positions that move
   the surface (travel and range interval); a range centre is moved without its interval, as
   inside it the centre moves nothing: what it sets is the interval of step 2.  Same code, same
   gust and noise, faults included: no second plant model to drift out of sync.  Condensing
   gives ``δe[k] = Σ_i G[k, i] δP[i]`` (and ``dc/dP`` for each range centre).
4. **The linear programme** (``scipy.optimize.linprog(method="highs")``): minimise ``t``
   subject to ``e[k] + G δP ≤ t·upper[k]`` and ``e[k] + G δP ≥ t·lower[k]`` for every step of
   the window (the envelope scaled by ``t``: ``t`` is the linearised worst margin, ``t − 1`` the
   slack, and ``t ≤ 1`` means zero slack), the actuator constraints of step 2, and a trust region
   ``|δP| ≤ ρ`` per step.  A second LP then keeps ``t`` at its optimum and minimises ``Σ|δP|``,
   so steps that do not bind are left alone (a bare minimax vertex moves them anywhere).
5. **Sequential LP.**  The new positions are re-simulated on a nonlinear copy of the env; a
   step is accepted if the re-simulated worst margin falls, and ``ρ`` grows or shrinks with the
   ratio of actual to predicted improvement.  Converged: the LP predicts no further fall, or
   ``ρ`` has shrunk below :data:`RHO_MIN`.  Warm start: the oracle's own positions.
6. **Verdict.**  ``feasible=True`` when a re-simulated trajectory stays inside over the window
   (worst margin < 1): the command sequence that flies it is returned.  ``feasible=False`` only
   when, at a converged linearisation, the LP without trust region (over *every*
   actuator-feasible position sequence) has optimum ``t > 1`` — infeasible with zero slack —
   and, re-checked, its optimum re-simulated and the plant re-linearised there, the LP is
   again above 1.  That is a certificate on the plant linearised along the trajectory (exact
   in the actuator, approximate in the aerodynamics), not a proof for the nonlinear plant; with
   ``start_s > 0`` it is moreover conditional on the state the oracle reached at ``start_s``.
   How far the linear model holds is then measured on the shortest sub-window that is already
   infeasible (there the surfaces can move least): on sampled actuator-feasible sequences
   (the LP optimum, bang-bang, random) its largest error in margin units is compared with the
   gap ``t − 1`` (``model_checked``).  Otherwise ``None`` (undecided).

The certifier is privileged like the oracle: it reads and writes the env's kernel rows
(``env.unwrapped._batch``) directly, never through ``privileged_state()`` (which only the
oracle may call, ``tests/test_oracle.py``).

Run: ``otter-gym feasibility --suite stuck --seeds 3000012 3000047 [--level L] [--start-s S] [--horizon-s H]
[--out result.json]`` (``--level`` 0, 1 or 2, default 0; ``--suite`` names a suite of that level).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
from dataclasses import asdict, dataclass, field

import gymnasium as gym
import numpy as np
import scipy.optimize
import scipy.sparse as sp

import otter_gym  # noqa: F401 (registers the env id)
from otter_gym.envs import kernel as K
from otter_gym.faults import (
    CLASS_COMMAND,
    F_ANGLE,
    F_HIGH,
    F_KIND,
    F_LOW,
    F_ONSET,
    F_SEGMENT,
    F_SURFACE,
    KIND_CODE,
    SURFACE_KINDS,
    servo_fault_jit,
)
from otter_gym.levels import LEVELS, get_level
from otter_gym.units import DEG

__all__ = ["FeasibilityResult", "certify", "lexicographic_lp", "main", "sequential_lp"]

ENV_ID = "otter_gym/TwinOtterPitch-v0"
FAULT_LEAD_S = 0.2
"""Default start: this long before the first fault onset."""
VIOLATION_LEAD_S = 1.0
"""... or this long before the oracle's first violation, whichever is earlier."""
FD_STEP = np.array([1e-3, 1e-6, 1e-6, 1e-6])
"""Finite-difference steps of V [m/s], α, θ [rad], q [rad/s]; surfaces and positions use 1e-6 rad."""
FD_STEP_SURFACE = 1e-6
RHO_INIT = 1.0 * DEG
"""Initial trust region on the change of each position per iteration [rad]."""
RHO_MIN = 1e-4 * DEG
RHO_MAX = 40.0 * DEG
CONVERGED_GAIN = 1e-7
"""The sequential LP stops when the LP predicts a smaller fall of the worst margin than this."""
RANDOM_SAMPLES = 3
"""Random actuator-feasible sequences on which the linear model is checked (besides the bangs)."""
RATE_SHRINK = 1.0 - 1e-9
"""The LP's rate limit is this fraction of the true one (round-off never meets the clip)."""
STATE_KINDS = ("stuck", "float", "range")
"""Fault kinds whose row keeps a surface state the step carries (F_SURFACE: a jam's or float's surface,
a range limitation's captured centre): the slots of ``z``."""
SURFACE_CODES = tuple(float(KIND_CODE[k]) for k in SURFACE_KINDS)


def _lag(dt: float, tau: float) -> float:
    """The servo's exact first-order lag over one step, ``1 − e^(−dt/τ)`` (1 without lag)."""
    return 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0


# -------------------------------------------------------------------------------------------
# 1. Result
# -------------------------------------------------------------------------------------------


@dataclass
class FeasibilityResult:
    """What :func:`certify` found for one episode window.

    Attributes
    ----------
    feasible : bool or None
        True: a re-simulated command sequence stays inside the envelope over the window.
        False: the linear programme on the linearised plant is infeasible with zero slack
        (optimum ``lp_bound > 1``), re-checked at its own optimum (see the module docstring).
        None: undecided.
    worst_margin : float
        Worst margin (max of e/upper, e/lower; < 1 inside) of the best re-simulated trajectory.
    iterations : int
        Sequential-LP iterations used (linearisations solved with a trust region).
    message : str
        How the verdict was reached, in words and numbers.
    actions : list of [float, float]
        The normalised commands of the best trajectory, one pair per step from ``start_s``.
    scenario, level, seed, start_s, horizon_s :
        The window certified (``horizon_s`` is cut at the end of the episode).
    oracle_worst_margin : float
        The oracle's worst margin over the same window (the warm start).
    lp_bound : float or None
        Optimum of the LP without trust region at the best iterate: the linearised plant's
        lowest reachable worst margin (None if not computed).
    check_window_s : float or None
        Length of the window (from ``start_s``) on which the linear model was checked against
        the nonlinear plant: the shortest one already infeasible, lengthened until the
        model's error there is below the gap ``t − 1`` (or the whole window).
    model_error : float or None
        The linear model's largest error (margin units) on sampled actuator-feasible sequences
        of that window (:func:`_model_error`).
    model_checked : bool
        For ``feasible=False``: ``model_error`` is below the gap, so on every sampled sequence
        the nonlinear plant is as infeasible as the linear model says (otherwise the verdict
        rests on the linearisation alone).
    positions_deg : list of [float, float]
        Actuator positions of the best trajectory [deg].
    history : list of dict
        Per iteration: trust region [deg], predicted and re-simulated worst margin, accepted.
    """

    feasible: bool | None
    worst_margin: float
    iterations: int
    message: str
    actions: list = field(default_factory=list)
    scenario: str = ""
    level: int = 0
    seed: int = 0
    start_s: float = 0.0
    horizon_s: float = 0.0
    oracle_worst_margin: float = math.nan
    lp_bound: float | None = None
    check_window_s: float | None = None
    model_error: float | None = None
    model_checked: bool = False
    positions_deg: list = field(default_factory=list)
    history: list = field(default_factory=list)

    @property
    def verdict(self) -> str:
        """``"feasible"``, ``"infeasible"``, ``"infeasible (linearised only)"`` or ``"undecided"``."""
        if self.feasible is False:
            return "infeasible" if self.model_checked else "infeasible (linearised only)"
        return {True: "feasible", None: "undecided"}[self.feasible]


# -------------------------------------------------------------------------------------------
# 2. The env: reset, the oracle up to the start, copies
# -------------------------------------------------------------------------------------------


def _check_inputs(scenario, horizon_s, iterations, start_s, level=0) -> None:
    suites = get_level(level).suites  # ValueError naming the levels there are
    if not isinstance(scenario, str) or scenario not in suites:
        where = "" if level == 0 else f" at level {level}"
        raise KeyError(f"unknown suite {scenario!r}{where}; known: {sorted(suites)}")
    check_window(horizon_s, iterations, start_s)


def check_window(horizon_s, iterations, start_s) -> None:
    """``ValueError`` for a horizon that is not a positive number of seconds, iterations that are not an integer
    >= 0, or a start that is neither None nor a number of seconds >= 0."""
    if isinstance(horizon_s, bool) or not isinstance(horizon_s, (int, float)) or not (
            math.isfinite(horizon_s) and horizon_s > 0):  # fmt: skip
        raise ValueError(f"horizon_s must be a finite number of seconds > 0, got {horizon_s!r}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if start_s is not None and (isinstance(start_s, bool) or not isinstance(start_s, (int, float))
                                or not (math.isfinite(start_s) and start_s >= 0)):  # fmt: skip
        raise ValueError(f"start_s must be None or a finite number of seconds >= 0, got {start_s!r}")


def _fly_oracle(env, steps: int) -> tuple[np.ndarray, list[dict], bool]:
    """Fly ``env`` (unwrapped, already reset) with the oracle for ``steps`` steps, in place.

    Returns the actions (float64, as :func:`otter_gym.evaluation.rollout` clips them), the
    infos and whether control was lost (the flight stops there).
    """
    import baselines

    oracle = baselines.make("oracle", env)
    obs = env.unwrapped._obs[0].copy()
    actions, infos = [], []
    for k in range(steps):
        a, _ = oracle.predict(obs, episode_start=np.array([k == 0]), deterministic=True)
        a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
        obs, _, term, trunc, info = env.step(a)
        actions.append(a)
        infos.append(info)
        if term:
            return np.asarray(actions).reshape(-1, 2), infos, True
        if trunc:
            break
    return np.asarray(actions).reshape(-1, 2), infos, False


def _margin(e, lower, upper):
    """Scoring's margin per step: e/upper for e ≥ 0, e/lower otherwise (< 1 inside)."""
    e = np.asarray(e, dtype=np.float64)
    return np.where(e >= 0.0, e / np.asarray(upper), e / np.asarray(lower))


def _default_start(env0, dt: float) -> float:
    """The earlier of (first onset − 0.2 s) and (the oracle's first violation − 1 s), ≥ 0."""
    env = copy.deepcopy(env0)
    steps = int(env._batch.int_state[0, K.I_MAX_STEPS])
    _, infos, _ = _fly_oracle(env, steps)
    candidates = [f.onset_s - FAULT_LEAD_S for f in env0.episode.faults]
    margin = _margin([i["error"] for i in infos], [i["bound_lower"] for i in infos], [i["bound_upper"] for i in infos])
    if (margin >= 1.0).any() or infos[-1]["loss_of_control"]:
        first = int(np.argmax(margin >= 1.0)) if (margin >= 1.0).any() else len(infos) - 1
        candidates.append(infos[first]["time"] - VIOLATION_LEAD_S)
    if not candidates:
        return 0.0
    return max(0.0, math.floor(min(candidates) / dt + 1e-9) * dt)


# -------------------------------------------------------------------------------------------
# 3. Simulating a position sequence on a nonlinear copy of the env
# -------------------------------------------------------------------------------------------


@dataclass
class Trajectory:
    """One re-simulated window: what the env did with the commands inverting ``positions``."""

    positions: np.ndarray  # (K, 2) positions reached at the end of each step [rad]
    actions: np.ndarray  # (K, 2) normalised commands sent
    error: np.ndarray  # (K,) e after each step
    lower: np.ndarray
    upper: np.ndarray
    margin: np.ndarray  # (K,)
    worst: float  # max margin; inf if control was lost
    rows: dict  # pre-step kernel rows of every step (F, FA, I, CN) and the noise tuple it drew (NB)
    limits: np.ndarray  # (K, 2, 2) per step: [low, high] of the positions moving each surface (Plant.position_limits)
    ranges: list  # per step: the (segment, fault row) of the range limitations that narrow them
    centre_sens: dict = field(default_factory=dict)  # fault row → (K, 2K) d centre[k] / dP (Plant.linearise)

    @property
    def inputs(self) -> np.ndarray:
        """The sequential LP's variables (:func:`sequential_lp`): here the positions."""
        return self.positions


class Plant:
    """The nonlinear window from the start copy of the env, and its batched linearisation."""

    def __init__(self, start_env, steps: int):
        self.env = start_env  # unwrapped, at start_s; never stepped itself
        b = start_env._batch
        if b.substeps != 1:
            raise ValueError(f"the certifier needs substeps=1 (the default), got {b.substeps}")
        self.steps = steps
        self.dmin, self.dmax, rate, tau = (float(v) for v in b.act)
        self.max_move = rate * b.dt  # the healthy servo's (the per-step values below include the faults)
        self.lag = _lag(b.dt, tau)
        self.p0 = b.state[0, K.S_POS1:K.S_POS2 + 1].copy()
        rows = b.fault_table[0]
        kinds = rows[:, F_KIND]
        self.slots = np.flatnonzero(np.isin(kinds, [KIND_CODE[k] for k in STATE_KINDS]))
        self.nz = 4 + len(self.slots)
        # per step k (the move from P[k] to P[k+1], at the kernel's time of that step) and segment: the
        # servo's lag and move per step (a degraded servo's own from its onset) and the servo targets it
        # can reach (an inverted segment is commanded the mirror of its target: the mirror of the travel)
        self.times = (int(b.int_state[0, K.I_STEP]) + np.arange(steps)) * b.dt
        self.servo_lag, self.servo_move, self.command_sign = (np.empty((steps, 2)) for _ in range(3))
        self.target_low, self.target_high = np.full((steps, 2), self.dmin), np.full((steps, 2), self.dmax)
        mirror = max(self.dmin, -self.dmax), min(self.dmax, -self.dmin)
        for k, t in enumerate(self.times):
            for j in range(2):
                sign, r, ta = servo_fault_jit(t, rows, float(j), 1.0, rate, tau, -2.0, 2.0)
                self.servo_lag[k, j], self.servo_move[k, j] = _lag(b.dt, ta), r * b.dt
                self.command_sign[k, j] = 1.0 if sign > 0.0 else -1.0
                if sign < 0.0:
                    self.target_low[k, j], self.target_high[k, j] = mirror
        self._fd = None

    def position_limits(self, rows: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, list]:
        """The actuator positions that still move each surface at time ``t`` (rows before the step).

        The travel, narrowed by every range limitation that has captured its interval, unless a
        surface fault of the same segment began before it (then its interval bounds that fault's
        output, not the actuator: it is left out, a relaxation).  Returns ``(low, high, bounding)``,
        ``bounding`` the ``(segment, fault row)`` pairs of the ranges that narrowed it.
        """
        low, high = np.array([self.dmin, self.dmin]), np.array([self.dmax, self.dmax])
        bounding, blocked = [], [False, False]
        for k in range(rows.shape[0]):
            kind = rows[k, F_KIND]
            if kind == 0.0 or t < rows[k, F_ONSET]:
                break  # sorted by onset, unused rows last
            j = int(rows[k, F_SEGMENT])
            if j not in (0, 1) or kind not in SURFACE_CODES or blocked[j]:
                continue
            if kind == KIND_CODE["range"] and not math.isnan(rows[k, F_SURFACE]):
                low[j], high[j] = max(low[j], rows[k, F_LOW]), min(high[j], rows[k, F_HIGH])
                bounding.append((j, k))
            elif kind != KIND_CODE["range"]:
                blocked[j] = True
        return low, high, bounding

    samples = f"{1 + 4 + RANDOM_SAMPLES} sampled actuator-feasible sequences (LP optimum, bang-bang, random)"
    """What :meth:`model_error` samples, in words (:func:`sequential_lp`'s message)."""

    def solve_lp(self, tr, G, rho, steps=None, minimal_change=True):
        """:func:`solve_lp` on this plant."""
        return solve_lp(self, tr, G, rho, steps, minimal_change)

    def model_error(self, lin, G, n):
        """:func:`_model_error` on this plant."""
        return _model_error(self, lin, G, n)

    @staticmethod
    def step_size(d: np.ndarray) -> float:
        """The largest change of a position [rad] (the trust region's unit)."""
        return float(np.abs(d).max())

    def to_action(self, c):
        return np.clip(np.where(c >= 0.0, c / self.dmax, -c / self.dmin), -1.0, 1.0)

    def simulate(self, positions: np.ndarray) -> Trajectory:
        """Step a copy of the start env toward ``positions``: each is first clipped onto what the actuator
        can reach that step (its rate, lag and mirror, and a range's interval), then commanded (lag inverted)."""
        env = copy.deepcopy(self.env)
        b = env._batch
        n = len(positions)
        rows = {"F": np.empty((n, K.N_STATE)), "FA": np.empty((n, *b.fault_table.shape[1:])),
                "I": np.empty((n, K.N_INT), dtype=np.int64), "NB": np.empty((n, K.NOISE_CHANNELS), dtype=np.float32),
                "CN": np.empty((n, b.coef_now.shape[1]))}  # fmt: skip
        reached, acts, limits = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2, 2))
        ranges: list[list] = [[] for _ in range(n)]
        err, lo, up = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
        lost = False
        for k in range(n):
            rows["F"][k], rows["FA"][k], rows["I"][k] = b.state[0], b.fault_table[0], b.int_state[0]
            rows["CN"][k] = b.coef_now[0]
            low, high, ranges[k] = self.position_limits(b.fault_table[0], b.state[0, K.S_TIME])
            limits[k] = low, high
            p = b.state[0, K.S_POS1:K.S_POS2 + 1]
            lag, move = self.servo_lag[k], self.servo_move[k]
            tlo, thi = self.target_low[k], self.target_high[k]
            reach_hi = np.minimum(p + move, p + lag * (thi - p))
            reach_lo = np.maximum(p - move, p + lag * (tlo - p))
            target = np.clip(np.clip(positions[k], low, high), reach_lo, reach_hi)
            c = np.clip(p + (target - p) / lag, tlo, thi)
            acts[k] = self.to_action(self.command_sign[k] * c)
            _, _, term, _, info = env.step(acts[k])
            rows["NB"][k] = b.noise[0]  # the noise tuple this step drew
            reached[k] = b.state[0, K.S_POS1:K.S_POS2 + 1]
            err[k], lo[k], up[k] = info["error"], info["bound_lower"], info["bound_upper"]
            if term:
                lost = True
                reached[k + 1:] = reached[k]
                acts[k + 1:] = acts[k]
                limits[k + 1:] = limits[k]
                break
        margin = _margin(err, lo, up)
        worst = math.inf if lost or not np.isfinite(margin).all() else float(margin.max())
        return Trajectory(reached, acts, err, lo, up, margin, worst, rows, limits, ranges)

    # -- linearisation ----------------------------------------------------------------------
    def _fd_batch(self):
        """A kernel batch of 2·K·(nz + 2) rows (built once; rows refilled per linearisation)."""
        if self._fd is None:
            nc = self.nz + 2
            n = 2 * self.steps * nc
            batch = self.env.config.make_batch(n)
            src = self.env._batch
            batch.config[:] = src.config[0]
            batch.refresh_work_coefficients()  # (the RK4 reads them from its work rows)
            batch.ref_params[:] = src.ref_params[0]
            flags = np.zeros(n, dtype=np.bool_)
            bufs = (np.ones(n, dtype=np.bool_), np.zeros((n, 2)), np.zeros((n, K.N_OBS), dtype=np.float32),
                    np.zeros((n, K.N_INFO)), np.zeros(n), flags, flags.copy())  # fmt: skip
            self._fd = (batch, bufs)
        return self._fd

    def linearise(self, tr: Trajectory) -> np.ndarray:
        """``G`` (K, 2K): sensitivity of e after step k to the positions of every step ≤ k."""
        Kn, nz, nc = self.steps, self.nz, self.nz + 2
        batch, bufs = self._fd_batch()
        shape = (Kn, nc, 2)
        F = np.broadcast_to(tr.rows["F"][:, None, None], (*shape, K.N_STATE)).copy()
        FA = np.broadcast_to(tr.rows["FA"][:, None, None], (*shape, *tr.rows["FA"].shape[1:])).copy()
        I = np.broadcast_to(tr.rows["I"][:, None, None], (*shape, K.N_INT)).copy()
        I[..., K.I_NOISE_GIVEN] = 1  # the kernel uses the recorded noise tuples, draws none
        # the servo's faults (inversion, degraded servo) are not the copies' business: each copy already
        # holds its new position and is commanded to it, which a healthy servo reaches exactly
        I[..., K.I_FAULT_CLASSES] &= ~CLASS_COMMAND
        NB = np.broadcast_to(tr.rows["NB"][:, None, None], (*shape, K.NOISE_CHANNELS)).copy()
        CN = np.broadcast_to(tr.rows["CN"][:, None, None], (*shape, tr.rows["CN"].shape[1])).copy()
        pos = np.broadcast_to(tr.positions[:, None, None], (*shape, 2)).copy()
        sign = np.array([-1.0, 1.0])
        width = np.empty(nc)
        for c in range(4):  # plant state
            F[:, c, :, c] += sign * FD_STEP[c]
            width[c] = 2 * FD_STEP[c]
        # jammed/floating surfaces and range centres (NaN before capture stays NaN); a range's interval
        # (F_LOW, F_HIGH) stays: inside it, where the LP keeps the positions, the centre moves nothing
        for i, slot in enumerate(self.slots):
            FA[:, 4 + i, :, slot, F_SURFACE] += sign * FD_STEP_SURFACE
            width[4 + i] = 2 * FD_STEP_SURFACE
        h = FD_STEP_SURFACE
        for j in range(2):  # new positions: a centred pair kept inside the positions that move the surface
            c = nz + j
            a = np.clip(tr.positions[:, j] - h, tr.limits[:, 0, j], tr.limits[:, 1, j] - 2 * h)
            pos[:, c, 0, j], pos[:, c, 1, j] = a, a + 2 * h
            width[c] = 2 * h
        # the servo already holds the new position and is commanded to it: it lands exactly there
        F[..., K.S_POS1:K.S_POS2 + 1] = pos
        n = F.shape[0] * nc * 2
        batch.state[:], batch.fault_table[:] = F.reshape(n, -1), FA.reshape(n, *FA.shape[3:])
        batch.int_state[:] = I.reshape(n, -1)
        batch.noise[:], batch.coef_now[:] = NB.reshape(n, -1), CN.reshape(n, -1)
        active, action, obs, info, reward, term, trunc = bufs
        action[:] = self.to_action(pos.reshape(n, 2))
        if batch.step(active, action, obs, info, reward, term, trunc)[0] < 0:  # the kernel moved nothing
            raise ValueError("feasibility: a linearisation's positions map to non-finite actions")
        post = np.concatenate([batch.state[:, K.S_V:K.S_Q + 1], batch.fault_table[:, self.slots, F_SURFACE]], axis=1)
        post = post.reshape(Kn, nc, 2, nz)
        J = (post[:, :, 1] - post[:, :, 0]) / width[None, :, None]  # (K, nc, nz): d z[k+1] / d col
        J = np.nan_to_num(J, nan=0.0, posinf=0.0, neginf=0.0)
        # condense z[k+1] = A_k z[k] + B_k P[k+1] (z[0] fixed) into de[k] = G[k] dP; the range centres'
        # sensitivities d z[k] / dP go with the trajectory (the LP's intervals move with them)
        G = np.zeros((Kn, 2 * Kn))
        M = np.zeros((nz, 2 * Kn))
        centres = [(i, s) for i, s in enumerate(self.slots) if tr.rows["FA"][0, s, F_KIND] == KIND_CODE["range"]]
        tr.centre_sens = {int(slot): np.zeros((Kn, 2 * Kn)) for _, slot in centres}
        for k in range(Kn):
            for i, slot in centres:
                tr.centre_sens[int(slot)][k] = M[4 + i]
            A, B = J[k, :nz].T, J[k, nz:].T
            M[:, : 2 * k] = A @ M[:, : 2 * k]
            M[:, 2 * k:2 * k + 2] = B
            G[k] = M[K.S_THETA]
        return G


# -------------------------------------------------------------------------------------------
# 4. The linear programme
# -------------------------------------------------------------------------------------------


def solve_lp(plant: Plant, tr: Trajectory, G: np.ndarray, rho: float | None, steps: int | None = None,
             minimal_change: bool = True) -> tuple[np.ndarray | None, float]:
    """Minimise the linearised worst margin ``t`` over position changes ``dP`` (``|dP| ≤ rho``).

    Over the first ``steps`` steps of ``tr`` (all by default); ``rho=None``: no trust region.
    With ``minimal_change`` it is lexicographic: the first LP gives the optimum ``t*``; a second
    one keeps ``t ≤ t*`` and minimises ``Σ|dP|``, so the steps that do not bind stay where they
    are (the minimax LP alone returns a vertex that moves them anywhere in the trust region,
    which only adds linearisation error).  Returns ``(dP (steps, 2), t*)``, or ``(None, nan)`` if
    HiGHS finds no solution.
    """
    n = len(tr.error) if steps is None else steps
    nv = 2 * n
    G = G[:n, :nv]
    up, lo_abs, err = tr.upper[:n], -tr.lower[:n], tr.error[:n]
    # envelope (scaled by t): (e + G dP)/upper ≤ t and −(e + G dP)/|lower| ≤ t
    env_A = np.block([[G / up[:, None], -np.ones((n, 1))], [-G / lo_abs[:, None], -np.ones((n, 1))]])
    env_b = np.concatenate([-err / up, err / lo_abs])
    # actuator (per segment and step, variable 2k + j is P[k+1, j]; P[0] fixed): rate and lag reach,
    # with each step's own rate, lag and reachable targets (Plant), and a range's interval
    P = tr.positions[:n]
    prev = np.vstack([plant.p0, P[:-1]])
    eye = sp.identity(nv, format="csr")
    shift = sp.eye(nv, k=-2, format="csr")  # (shift @ dP)[2k + j] = dP[k−1, j]
    mm, lag = plant.servo_move[:n].ravel() * RATE_SHRINK, plant.servo_lag[:n].ravel()
    tlo, thi = plant.target_low[:n].ravel(), plant.target_high[:n].ravel()
    step_now = (P - prev).ravel()
    keep = sp.diags(1 - lag) @ shift
    range_A, range_b = _range_rows(tr, n)
    act_A = sp.vstack([eye - shift, shift - eye, eye - keep, keep - eye, range_A])
    act_b = np.concatenate([mm - step_now, mm + step_now,
                            lag * thi + (1 - lag) * prev.ravel() - P.ravel(),
                            -lag * tlo - (1 - lag) * prev.ravel() + P.ravel(), range_b])  # fmt: skip
    act_A = sp.hstack([act_A, sp.csr_matrix((act_A.shape[0], 1))])
    A_ub = sp.vstack([sp.csr_matrix(env_A), act_A], format="csr")
    b_ub = np.concatenate([env_b, act_b])
    lo_b = (plant.dmin - P).ravel()
    hi_b = (plant.dmax - P).ravel()
    if rho is not None:
        lo_b, hi_b = np.maximum(lo_b, -rho), np.minimum(hi_b, rho)
    lo_b, hi_b = np.minimum(lo_b, 0.0), np.maximum(hi_b, 0.0)
    x, t_star = lexicographic_lp(A_ub, b_ub, lo_b, hi_b, np.ones(nv), minimal_change)
    return (None if x is None else x.reshape(n, 2)), t_star


def lexicographic_lp(A_ub, b_ub, lo_b: np.ndarray, hi_b: np.ndarray, weights: np.ndarray,
                     minimal_change: bool = True) -> tuple[np.ndarray | None, float]:  # fmt: skip
    """The certifiers' LP (both envs): over ``[d, t]`` (``t`` the last column of ``A_ub``) minimise ``t`` subject to
    ``A_ub [d, t] ≤ b_ub`` and ``lo_b ≤ d ≤ hi_b``; with ``minimal_change`` then keep ``t ≤ t*`` (+ HiGHS's
    tolerance) and minimise ``Σ weights·|d|``, so that the variables that do not bind stay where they are (the
    minimax LP alone returns a vertex that moves them anywhere in the bounds).  Returns ``(d, t*)``, or
    ``(None, nan)`` if HiGHS finds no solution."""
    nv = len(lo_b)
    bounds = np.column_stack([np.append(lo_b, -np.inf), np.append(hi_b, np.inf)])
    cost = np.zeros(nv + 1)
    cost[-1] = 1.0
    res = scipy.optimize.linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.status != 0:
        return None, math.nan
    t_star = float(res.x[-1])
    if not minimal_change:
        return res.x[:nv], t_star
    # second stage: u ≥ |d| as nv more variables
    eye = sp.identity(nv, format="csr")
    A2 = sp.vstack([sp.hstack([A_ub, sp.csr_matrix((A_ub.shape[0], nv))]),
                    sp.hstack([eye, sp.csr_matrix((nv, 1)), -eye]),
                    sp.hstack([-eye, sp.csr_matrix((nv, 1)), -eye])], format="csr")  # fmt: skip
    b2 = np.concatenate([b_ub, np.zeros(2 * nv)])
    bounds2 = np.vstack([bounds[:-1], [-np.inf, t_star + 1e-7 * max(1.0, abs(t_star))],
                         np.column_stack([np.zeros(nv), np.full(nv, np.inf)])])  # fmt: skip
    cost2 = np.concatenate([np.zeros(nv + 1), weights])
    res2 = scipy.optimize.linprog(cost2, A_ub=A2, b_ub=b2, bounds=bounds2, method="highs")
    x = res2.x if res2.status == 0 else res.x
    return x[:nv], t_star


def _range_rows(tr: Trajectory, n: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The range limitations' intervals as LP rows ``A dP ≤ b`` over the first ``n`` steps.

    After a range limitation of segment ``j`` has captured its centre ``c`` (half-width ``a``), the
    positions stay in ``[c − a, c + a]`` (the travel is the variables' bounds): outside it they move
    nothing, so no trajectory is lost, and the finite differences are taken inside.  A centre captured
    in the window moves with the positions that set it: ``c + (dc/dP)·dP`` (``tr.centre_sens``).  A
    bound the trajectory already breaks (round-off) is kept at where it is.
    """
    nv = 2 * n
    A, b = [], []
    for k in range(n):
        for j, row in tr.ranges[k]:
            c, a = tr.rows["FA"][k, row, F_SURFACE], tr.rows["FA"][k, row, F_ANGLE]
            sens = tr.centre_sens.get(row)
            s = np.zeros(nv) if sens is None else sens[k, :nv].copy()
            s[2 * k + j] -= 1.0  # s·dP = dc − dP[k, j]
            A += [-s, s]  # dP − dc ≤ c + a − P,  dc − dP ≤ P − (c − a)
            b += [max(c + a - tr.positions[k, j], 0.0), max(tr.positions[k, j] - c + a, 0.0)]
    if not A:
        return sp.csr_matrix((0, nv)), np.zeros(0)
    return sp.csr_matrix(np.array(A)), np.array(b)


# -------------------------------------------------------------------------------------------
# 5. The certifier
# -------------------------------------------------------------------------------------------


def certify(
    scenario: str,
    seed: int,
    start_s: float | None = None,
    horizon_s: float = 2.0,
    iterations: int = 30,
    options: dict | None = None,
    warm_start: str = "oracle",
    stop_margin: float = 1.0,
    level: int = 0,
) -> FeasibilityResult:
    """Decide whether some command sequence keeps the episode inside its envelope over a window.

    Parameters
    ----------
    scenario : str
        Suite name of ``level`` (``otter_gym.levels.level_suites(level)``; level 0: ``otter_gym.scenarios.SUITES``).
    seed : int
        ``env.reset(seed=seed)``.
    start_s : float, optional
        Start of the window [s] (rounded down to the control step); the oracle flies the
        episode up to it.  Default: the earlier of (first fault onset − 0.2 s) and (the oracle's
        first violation − 1 s), not below 0.
    horizon_s : float, default 2.0
        Length of the window [s] (> 0; cut at the end of the episode).
    iterations : int, default 30
        Maximum sequential-LP iterations (0: only check the warm start and the LP bound).
    options : dict, optional
        ``reset(options=...)`` of the episode (e.g. constructed faults).
    warm_start : {"oracle", "hold"}, default "oracle"
        First trajectory: the oracle's positions, or both surfaces held where they start.
    stop_margin : float, default 1.0
        Stop as soon as a re-simulated worst margin is below this (1: first feasible one).
    level : int, default 0
        Benchmark level (``otter_gym.levels``): its envelope and its suites.

    Returns
    -------
    FeasibilityResult

    Raises
    ------
    KeyError
        A suite the level does not have.
    ValueError
        An unknown level, a non-positive horizon, negative iterations or start, a start at or after the episode end,
        an unknown ``warm_start``, or an env with ``substeps != 1``.
    RuntimeError
        If two copies of the env stepped with the same actions give different infos.
    """
    _check_inputs(scenario, horizon_s, iterations, start_s, level)
    if warm_start not in ("oracle", "hold"):
        raise ValueError(f"warm_start must be 'oracle' or 'hold', got {warm_start!r}")
    env0 = gym.make(ENV_ID, scenario=scenario, level=level).unwrapped
    env0.reset(seed=seed, options=options)
    dt = env0.dt
    total = int(env0._batch.int_state[0, K.I_MAX_STEPS])
    if start_s is None:
        start_s = _default_start(env0, dt)
    k0 = math.floor(start_s / dt + 1e-9)
    if k0 >= total:
        raise ValueError(f"start_s={start_s} is at or after the end of the episode ({total * dt:g} s)")
    steps = min(max(1, round(horizon_s / dt)), total - k0)

    # 1. the oracle up to the start; the start copy; determinism of copies
    _, _, lost = _fly_oracle(env0, k0)
    if lost:
        raise ValueError(f"the oracle loses control before start_s={k0 * dt:g} s; pick an earlier start")
    start = copy.deepcopy(env0)
    probe = copy.deepcopy(start)
    oracle_actions, oracle_infos, _ = _fly_oracle(probe, steps)
    replay = copy.deepcopy(start)
    oracle_positions = []
    for a, ref in zip(oracle_actions, oracle_infos):
        got = replay.step(a)[4]
        if got["error"] != ref["error"] or not np.array_equal(got["state"], ref["state"]):
            raise RuntimeError("two copies of the env stepped with the same actions disagree; cannot certify")
        oracle_positions.append(replay._batch.state[0, K.S_POS1:K.S_POS2 + 1].copy())
    plant = Plant(start, steps)
    base = dict(scenario=scenario, level=level, seed=seed, start_s=k0 * dt, horizon_s=steps * dt)

    # warm start
    if warm_start == "oracle" and len(oracle_actions) == steps:
        warm = plant.simulate(np.asarray(oracle_positions))
    else:
        warm = plant.simulate(np.tile(plant.p0, (steps, 1)))
    oracle_margin = _margin([i["error"] for i in oracle_infos], [i["bound_lower"] for i in oracle_infos],
                            [i["bound_upper"] for i in oracle_infos])  # fmt: skip
    oracle_worst = float(oracle_margin.max()) if len(oracle_infos) == steps else math.inf

    def result(feasible, message, used, best, history, **extra):
        return FeasibilityResult(feasible=feasible, worst_margin=best.worst, iterations=used, message=message,
                                 actions=best.actions.tolist(), oracle_worst_margin=oracle_worst,
                                 positions_deg=(best.positions / DEG).tolist(), history=history, **base, **extra)

    return sequential_lp(plant, warm, iterations=iterations, stop_margin=stop_margin, start_step=k0, dt=dt,
                         oracle_worst=oracle_worst, result=result)


def sequential_lp(plant, warm, *, iterations: int, stop_margin: float, start_step: int, dt: float,
                  oracle_worst: float, result, start_state: str = "the oracle's state"):
    """Steps 5 and 6 of the module docstring on any plant: the sequential LP from ``warm``, then the verdict.

    ``plant`` simulates an input sequence (``simulate(inputs) -> trajectory`` with ``worst``, ``error`` and
    ``inputs``), linearises along a trajectory (``linearise(tr) -> G``), solves the LP
    (``solve_lp(tr, G, rho, steps=None, minimal_change=True) -> (d, t)``), samples the linear model's error
    (``model_error(lin, G, n) -> (eps, trajectories)``, its samples named by ``samples``) and measures a step
    in trust-region units (``step_size(d)``): the pitch env's :class:`Plant` and the whole aircraft's
    (``experiments.sixdof_feasibility``).  ``result(feasible, message, used, best, history, **extra)`` makes
    the caller's result; ``start_state`` names what the window starts from in its messages.
    """
    k0 = start_step
    best = warm
    history: list[dict] = []

    def done(feasible, message, used, **extra):
        return result(feasible, message, used, best, history, **extra)

    # sequential LP with a trust region on the inputs
    rho = RHO_INIT
    used = 0
    converged = False
    G = plant.linearise(best) if math.isfinite(best.worst) else None
    while used < iterations and best.worst >= stop_margin and G is not None:
        if rho < RHO_MIN:
            converged = True  # no step the linearisation trusts improves the nonlinear plant
            break
        used += 1
        d, t_pred = plant.solve_lp(best, G, rho)
        if d is None:
            rho /= 4
            history.append({"rho_deg": rho / DEG, "predicted": None, "actual": None, "accepted": False})
            continue
        gain_pred = best.worst - t_pred
        if gain_pred < CONVERGED_GAIN:  # the linearisation predicts nothing better
            converged = True
            history.append({"rho_deg": rho / DEG, "predicted": t_pred, "actual": None, "accepted": False})
            break
        trial = plant.simulate(best.inputs + d)
        ratio = (best.worst - trial.worst) / gain_pred
        accepted = trial.worst < best.worst
        history.append({"rho_deg": rho / DEG, "predicted": t_pred, "actual": trial.worst, "accepted": accepted})
        if ratio > 0.75 and plant.step_size(d) > 0.5 * rho:
            rho = min(2 * rho, RHO_MAX)
        elif ratio < 0.25:
            rho /= 4
        if accepted:
            best = trial
            G = plant.linearise(best)
    if best.worst < 1.0:
        return done(True, f"re-simulated trajectory inside the envelope: worst margin {best.worst:.4f} < 1 "
                          f"(oracle {oracle_worst:.4f}) after {used} iteration(s)", used)  # fmt: skip
    if G is None:
        return done(None, "the warm start loses control; no linearisation to start from", used)

    # the LP without trust region at the best iterate: the linearised plant's best over every
    # actuator-feasible sequence; then re-simulated and re-linearised at its own optimum
    d, t1 = plant.solve_lp(best, G, None)
    if d is None:
        return done(None, "HiGHS found no solution of the LP without trust region", used)
    lin = best  # the linearisation point
    far = plant.simulate(lin.inputs + d)
    best = far if far.worst < best.worst else best
    if far.worst < 1.0:
        return done(True, f"the LP without trust region found a trajectory inside: worst margin {far.worst:.4f}",
                    used, lp_bound=t1)  # fmt: skip
    if t1 < 1.0:
        return done(None, f"undecided: the linearised plant reaches worst margin {t1:.4f} < 1 but the nonlinear "
                          f"plant does not (best re-simulated {best.worst:.4f})", used, lp_bound=t1)  # fmt: skip
    t2 = plant.solve_lp(far, plant.linearise(far), None)[1] if math.isfinite(far.worst) else math.nan

    # how far the linear model can be trusted: on windows from the shortest one that is already
    # infeasible, compare it with the nonlinear plant on sampled actuator-feasible sequences
    # (the shorter the window, the less the surfaces can move and the better the model)
    lo, hi = 0, len(lin.error)  # the zero-slack LP is feasible on `lo` steps, infeasible on `hi`
    while hi - lo > 1:
        mid = (lo + hi) // 2
        t_mid = plant.solve_lp(lin, G, None, mid, minimal_change=False)[1]
        lo, hi = (lo, mid) if t_mid > 1.0 else (mid, hi)
    check = None  # (gap − error, window steps, t on it, model error)
    n = hi
    while True:
        t_n = plant.solve_lp(lin, G, None, n, minimal_change=False)[1]
        eps, sims = plant.model_error(lin, G, n)
        best = min([best, *sims], key=lambda tr: tr.worst)
        if best.worst < 1.0:  # a sampled sequence happens to fly the window
            return done(True, f"a sequence sampled to check the linear model stays inside: worst margin "
                              f"{best.worst:.4f} < 1 (oracle {oracle_worst:.4f})", used, lp_bound=t1)  # fmt: skip
        if check is None or t_n - 1.0 - eps > check[0]:
            check = (t_n - 1.0 - eps, n, t_n, eps)
        if check[0] > 0 or n == len(lin.error):
            break
        n = min(len(lin.error), math.ceil(1.5 * n))
    _, nb, t_b, eps = check
    strong = check[0] > 0
    window = f"{k0 * dt:g}-{(k0 + nb) * dt:g} s"
    numbers = (f"LP without trust region: optimum t = {t1:.4f} at the best iterate (re-simulated {lin.worst:.4f}), "
               f"t = {t2:.4f} re-linearised at its own optimum (re-simulated {far.worst:.4f}); over {window} alone "
               f"t = {t_b:.4f}, and the linear model's largest error there on {plant.samples} is {eps:.2g} "
               f"(margin units) {'<' if strong else '>='} the gap {t_b - 1:.4f}; oracle {oracle_worst:.4f}")
    extra = dict(lp_bound=t1, check_window_s=nb * dt, model_error=eps, model_checked=strong)
    if converged and t2 > 1.0:
        where = "from t = 0, i.e. for the whole episode" if k0 == 0 else f"from {start_state} at {k0 * dt:g} s"
        trust = ("and the linear model is accurate on every sampled sequence the surfaces can fly there"
                 if strong else "but the linear model is NOT accurate on the sampled sequences of any window "
                 "checked, so this rests on the linearisation")  # fmt: skip
        msg = (f"infeasible on the linearised plant at a converged linearisation, re-checked, {where}: the "
               f"zero-slack LP has no solution ({trust}). {numbers}")
        return done(False, msg, used, **extra)
    why = "the sequential LP did not converge (raise iterations)" if not converged else "re-linearised t <= 1"
    return done(None, f"undecided: {why}. {numbers}", used, **extra)


def _model_error(plant: Plant, lin: Trajectory, G: np.ndarray, n: int) -> tuple[float, list[Trajectory]]:
    """How well the model linearised at ``lin`` predicts the nonlinear plant over the first ``n`` steps.

    Samples the actuator-feasible sequences on that window (the rest of the window keeps
    ``lin``'s positions): the LP's minimal-change optimum, the four bang-bang runs (each segment
    at its rate limit toward a stop, nose up or down) and :data:`RANDOM_SAMPLES` random ones.
    Returns the largest prediction error (margin units, |e_lin − e| / envelope side) and the
    re-simulated trajectories.  A sample, not a bound: the model is not proven accurate in between.
    """
    d, _ = solve_lp(plant, lin, G, None, n)
    if d is None:
        return math.inf, []
    optimum = lin.positions.copy()
    optimum[:n] += d
    stops = np.array([plant.dmin, plant.dmax])
    candidates = [optimum] + [np.tile([stops[i], stops[j]], (len(lin.error), 1)) for i in (0, 1) for j in (0, 1)]
    rng = np.random.default_rng(0)
    for _ in range(RANDOM_SAMPLES):  # piecewise-constant random targets, a few hundred ms each
        hold = rng.integers(5, 30, size=len(lin.error))
        change = np.cumsum(hold) - hold
        targets = rng.uniform(plant.dmin, plant.dmax, size=(len(change), 2))
        candidates.append(targets[np.searchsorted(change, np.arange(len(lin.error)), side="right") - 1])
    eps, sims = 0.0, []
    for cand in candidates:
        cand = cand.copy()
        cand[n:] = lin.positions[n:]
        sim = plant.simulate(cand)
        sims.append(sim)
        if not np.isfinite(sim.error[:n]).all():
            return math.inf, sims
        pred = lin.error[:n] + G[:n] @ (sim.positions - lin.positions).ravel()
        side = np.where(sim.error[:n] >= 0, sim.upper[:n], -sim.lower[:n])
        eps = max(eps, float(np.max(np.abs(pred - sim.error[:n]) / side)))
    return eps, sims


# -------------------------------------------------------------------------------------------
# 6. Command line
# -------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    from otter_gym import SIXDOF_ENV_ID
    from otter_gym.envs.sixdof_env import SIXDOF_LEVELS

    from .common import atomic_write_json, provenance
    from .sixdof_feasibility import MAX_HORIZON_S, MAX_WINDOWS

    pitch, whole = (i.removeprefix("otter_gym/") for i in (ENV_ID, SIXDOF_ENV_ID))
    ap = argparse.ArgumentParser(prog="otter-gym feasibility", description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default=pitch, choices=(pitch, whole),
                    help=f"the env whose episodes to certify (default {pitch}; {whole}: "
                         "experiments/sixdof_feasibility.py)")  # fmt: skip
    ap.add_argument("--level", type=int, default=0, help="benchmark level whose suite --suite names")
    ap.add_argument("--suite", required=True,
                    help=f"a suite of --level: {pitch}: " + "; ".join(f"level {n}: {', '.join(lv.suites)}"
                                                                     for n, lv in LEVELS.items())
                    + f". {whole}: " + "; ".join(f"level {n}: {', '.join(lv.suites)}"
                                                 for n, lv in SIXDOF_LEVELS.items()))  # fmt: skip
    ap.add_argument("--seeds", type=int, nargs="+", required=True, help="episode seeds of the suite to examine")
    ap.add_argument("--start-s", type=float, default=None,
                    help=f"window start [s] (default, {pitch}: min(first onset - 0.2, oracle's first violation - 1); "
                         f"{whole}: the oracle's first violation - 1, else the first onset - 0.2; >= 0)")  # fmt: skip
    ap.add_argument("--horizon-s", type=float, default=2.0,
                    help=f"window length [s] (default 2; {whole}: at most {MAX_HORIZON_S:g})")
    ap.add_argument("--iterations", type=int, default=30, help="maximum sequential-LP iterations")
    ap.add_argument("--options", default=None, help="reset options as JSON, e.g. '{\"initial_error_deg\": 0}'")
    ap.add_argument("--episode", action="store_true",
                    help=f"{whole} only: the whole episode, the oracle's flight repaired window by window (each "
                         "window starts --lead-s before a violation, so no --start-s)")  # fmt: skip
    ap.add_argument("--max-windows", type=int, default=None,
                    help=f"--episode: at most this many repaired windows (default {MAX_WINDOWS})")
    ap.add_argument("--lead-s", type=float, default=None,
                    help=f"--episode: each window starts this long before the violation it repairs [s] (default "
                         f"{VIOLATION_LEAD_S:g})")  # fmt: skip
    ap.add_argument("--out", default=None, help="write the results to this JSON file (after every seed)")
    args = ap.parse_args(argv)
    options = json.loads(args.options) if args.options else None
    if args.episode and (args.env != whole or args.start_s is not None):
        raise ValueError(f"--episode is for --env {whole}, without --start-s (each window starts 1 s before a "
                         "violation)")  # fmt: skip
    if not args.episode and (args.max_windows is not None or args.lead_s is not None):
        raise ValueError("--max-windows and --lead-s are options of --episode")
    if args.env == whole:
        from .sixdof_feasibility import certify_episode, certify_whole_aircraft  # (imported: MAX_WINDOWS)

        def run(suite, seed, start_s, horizon_s, iterations, options, level):
            if args.episode:
                given = {"max_windows": args.max_windows, "lead_s": args.lead_s}
                return certify_episode(suite, seed, horizon_s, iterations, options, level,
                                       **{k: v for k, v in given.items() if v is not None})
            return certify_whole_aircraft(suite, seed, start_s, horizon_s, iterations, options, level=level)

        level = SIXDOF_LEVELS.get(args.level)
        if level is None:
            raise ValueError(f"{whole}: --level must be one of {sorted(SIXDOF_LEVELS)}, got {args.level}")
        if args.suite not in level.suites:
            raise KeyError(f"unknown {whole} suite {args.suite!r} at level {args.level}; known: {sorted(level.suites)}")
        check_window(args.horizon_s, args.iterations, args.start_s)
    else:
        run = certify
        _check_inputs(args.suite, args.horizon_s, args.iterations, args.start_s, args.level)
    results = []
    where = "" if args.level == 0 else f" (level {args.level})"
    for seed in args.seeds:
        r = run(args.suite, seed, args.start_s, args.horizon_s, args.iterations, options=options, level=args.level)
        results.append(r)
        if args.episode:
            print(f"{args.suite} seed {seed}{where}: {r.verdict}, worst margin {r.worst_margin:.4g} over the whole "
                  f"episode (oracle {r.oracle_worst_margin:.4g}), {len(r.windows)} window(s) certified")  # fmt: skip
        else:
            bound = "—" if r.lp_bound is None else f"{r.lp_bound:.4f}"
            print(f"{args.suite} seed {seed}{where}: {r.verdict}, worst margin {r.worst_margin:.4g} (oracle "
                  f"{r.oracle_worst_margin:.4g}, LP bound {bound}) window {r.start_s:g}-{r.start_s + r.horizon_s:g} "
                  f"s, {r.iterations} iterations")  # fmt: skip
        print(f"  {r.message}")
        if args.out:  # after every seed: an interrupted run keeps the seeds it finished
            rows = [_json_row(x) for x in results]
            atomic_write_json(args.out, {"config": vars(args), **provenance(), "results": rows})
    if args.out:
        print(f"written {args.out}")
    return 0


def _json_row(result) -> dict:
    """A result as JSON: its fields and its verdict (an episode's windows each with theirs)."""
    row = {"verdict": result.verdict, **asdict(result)}
    if "windows" in row:
        row["windows"] = [_json_row(w) for w in result.windows]
    return row


if __name__ == "__main__":
    raise SystemExit(main())
