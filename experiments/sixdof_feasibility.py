"""``otter-gym feasibility --env TwinOtter-v0``: can *any* controller keep a whole-aircraft episode inside?

The pitch env's certifier (:mod:`experiments.feasibility`) for ``otter_gym/TwinOtter-v0``: the same question,
the same sequential linear programme (:func:`experiments.feasibility.sequential_lp`, one driver for both envs) and
the same verdicts, on the whole aircraft's plant.  Read top to bottom:

1. **Start.**  A one-row :class:`~otter_gym.envs.sixdof_env.TwinOtterVectorEnv` is reset and flown by the
   privileged oracle (``baselines.make("oracle", env)``) over the whole episode; before every step the row's
   arrays are kept (:data:`BATCH_ROWS`, :data:`ENV_ROWS`: the plant's state, the engines, the actuators, the
   faults' rows and the envelope's constants: everything a step reads).  The env has no noise and no
   turbulence, so a row loaded with these arrays and stepped with the same actions gives the same infos: checked
   bit for bit on the oracle's own actions before anything relies on it.  Default start: the oracle's first
   violation − 1 s if it has one (the pitch env's earlier of that and the first onset − 0.2 s would start seconds
   before most of the whole aircraft's violations), else the first fault onset − 0.2 s; not below 0.  The scored
   envelopes (θ's and φ's, widened at fault onsets, and the |β| bound) are functions of time alone, so they are
   known along the window whatever is flown.
2. **Decision variables**: per step k the positions the five surfaces reach at its end
   (:data:`~otter_gym.sixdof.batch.SURFACE_NAMES`) and the two throttle actions.  The actuator is exactly a set
   of linear constraints on positions (the pitch certifier's: the rate limit, the servo lag's reach toward the
   travel, the travel); the whole aircraft has no command faults (no inversion, no degraded servo), so these are
   the healthy servo's at every step.  A sequence is flown by inverting the lag, ``c = P[k] + (P[k+1] − P[k])/lag``,
   after clipping each position onto what the actuator reaches from where it is.  The throttles are actions in
   [−1, 1] (the engines' own dynamics are in the plant).
3. **Linearisation by central differences on the env's own transition**: the state of the map is
   ``z = [the rigid body's 13, each engine's continuous five (N1, rpm, blade angle, limited throttle, torque),
   each jam's and float's surface]``; one call of the env's compiled transition on a batch of
   ``2·K·(n_z + 7) + K`` rows, each loaded with one step's arrays and one coordinate moved ± (and each step once
   as it is), gives ``z[k+1] = A_k z[k] + B_k u[k+1]`` and the scored outputs
   ``y[k+1] = (θ − θr, φ − φr, β) = C_k z[k] + D_k u[k+1]`` (a perturbed position is fed as a command equal to the
   position the actuator already holds, so it lands there exactly).  The step has branches: the engines' torque
   limiter (JSBSim's IELU) switches on and off at full throttle, a jammed surface stops at its target.  Where the
   two one-sided slopes of a coordinate disagree by more than :data:`SIDES_DISAGREE` of the larger, a branch
   switched between them and the smaller is taken; a centred difference across the switch would read it as a
   sensitivity of thousands, which the LP would then exploit.  Condensing gives ``δy[k] = Σ_i G[k, i] δu[i]``.
4. **The linear programme** (``scipy.optimize.linprog(method="highs")``): minimise ``t`` with every output within
   ``t`` times its envelope side at every step (θ, φ: their scored bounds; β: ±the level's bound), the actuator's
   constraints and a trust region (``ρ`` on a position [rad], :data:`THROTTLE_PER_RAD` · ``ρ`` on a throttle
   action); then ``Σ|δu|`` at that ``t``.  Then the sequential LP and the verdict exactly as the pitch env's
   (its module docstring, steps 5 and 6): ``feasible=True`` when a re-simulated sequence stays inside over the
   window, ``False`` only for a zero-slack LP with no solution at a converged linearisation, re-checked at its own
   optimum, with the linear model's error sampled on the shortest window already infeasible
   (``model_checked``); otherwise ``None``.

The certifier is privileged like the oracle: it reads and writes the env's rows (``env.batch`` and the env's
per-row arrays) directly, never through ``privileged_state()`` or ``faults_flown()``.

Run: ``otter-gym feasibility --env TwinOtter-v0 --level 2 --suite compound --seeds 200123 [--start-s S]
[--horizon-s H] [--out result.json]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from otter_gym.envs.sixdof_env import INFO_COLUMNS, TwinOtterVectorEnv, action_from_deflection, get_sixdof_level
from otter_gym.faults import F_KIND, F_ONSET, F_SURFACE, KIND_CODE
from otter_gym.sixdof.batch import CF_KIND, CF_ONSET, N_SURFACES
from otter_gym.sixdof.propulsion import E_N1, E_PITCH, E_RPM, E_THROTTLE, E_TORQUE
from otter_gym.sixdof.rigid_body import N_STATE
from otter_gym.units import DEG

from .feasibility import (
    FAULT_LEAD_S,
    RANDOM_SAMPLES,
    RATE_SHRINK,
    VIOLATION_LEAD_S,
    FeasibilityResult,
    _lag,
    _margin,
    check_window,
    lexicographic_lp,
    sequential_lp,
)

__all__ = ["EpisodeFeasibility", "WholeAircraftPlant", "certify_episode", "certify_whole_aircraft"]

BATCH_ROWS = ("state", "engines", "surfaces", "applied", "faults", "engine_failures", "coefficient_faults", "steps",
              "coefficients", "propulsion_held", "lost", "trim_commands", "trim_throttle")  # fmt: skip
"""The :class:`~otter_gym.sixdof.batch.AircraftBatch` arrays of one aircraft (its row of each)."""
ENV_ROWS = ("_steps", "_ref_rows", "_env_c", "_h0", "_last", "_previous")
"""The env's own arrays of one row: its step count, references, envelope constants, initial height and actions."""
N_INPUTS = N_SURFACES + 2
"""Per step: five positions and two throttle actions."""
ENGINE_COORDINATES = (E_N1, E_RPM, E_PITCH, E_THROTTLE, E_TORQUE)
"""An engine's continuous state (its IELU and failure flags are not differentiated)."""
STATE_KINDS = ("stuck", "float")
"""Fault kinds whose row keeps a surface state the step carries (``F_SURFACE``: the jammed or floating surface)."""
FD_RELATIVE = 1e-6
"""A state coordinate's finite-difference step is this times max(1, |its value|)."""
FD_INPUT = 1e-6
"""A position's [rad] and a throttle action's finite-difference step."""
MAX_WINDOWS = 8
""":func:`certify_episode`'s default: at most this many repaired windows."""
MAX_HORIZON_S = 8.0
"""The longest window [s]: the LP's dense envelope rows grow with its square (8 s: about 0.3 GB)."""
SIDES_DISAGREE = 0.1
"""A finite difference's two one-sided slopes further apart than this share of the larger: a branch switches
between them (:meth:`WholeAircraftPlant.linearise` takes the smaller)."""
THROTTLE_PER_RAD = 0.05 / DEG
"""The trust region on a throttle action per radian of a position's: 1° ↔ 0.05 (2.5 % of the throttle)."""


def _take(env: TwinOtterVectorEnv, i: int = 0) -> dict[str, np.ndarray]:
    """Row ``i``'s arrays (copies): what a step of it reads and writes."""
    out = {k: getattr(env.batch, k)[i].copy() for k in BATCH_ROWS}
    out.update({k: getattr(env, k)[i].copy() for k in ENV_ROWS})
    return out


def _put(env: TwinOtterVectorEnv, rows: dict[str, np.ndarray]) -> None:
    """Load every row of ``env`` from ``rows`` (each array's first axis one per row, or one row for all), in
    place (the batch's step holds its arrays)."""
    for k in BATCH_ROWS:
        getattr(env.batch, k)[:] = rows[k]
    for k in ENV_ROWS:
        getattr(env, k)[:] = rows[k]
    env._autoreset[:] = False
    env._ended = 0
    env._started = True


def _stack(snapshots: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([s[k] for s in snapshots]) for k in snapshots[0]}


@dataclass
class WholeAircraftTrajectory:
    """One re-simulated window of the whole aircraft."""

    inputs: np.ndarray  # (K, 7): positions reached at the end of each step [rad], throttle actions
    actions: np.ndarray  # (K, 7) normalised actions sent
    error: np.ndarray  # (K, 3): θ − θr, φ − φr, β after each step [rad]
    lower: np.ndarray  # (K, 3) scored lower bounds (β: −its bound)
    upper: np.ndarray  # (K, 3)
    margin: np.ndarray  # (K,) the largest of the three margins
    worst: float  # max margin; inf if control was lost
    rows: dict  # each step's pre-step arrays (_take), stacked (K, ...)
    infos: np.ndarray  # (K, 9) each step's info columns (INFO_COLUMNS)
    final: dict  # the arrays after the last step (_take)
    lost_step: int  # the first step whose state lost control (K if none)

    @property
    def positions(self) -> np.ndarray:
        return self.inputs[:, :N_SURFACES]


class WholeAircraftPlant:
    """The nonlinear window of the whole aircraft from a start row, and its batched linearisation (the interface
    :func:`experiments.feasibility.sequential_lp` drives)."""

    samples = (f"{1 + 4 + RANDOM_SAMPLES} sampled actuator-feasible sequences (LP optimum, four bang-bang, "
               f"{RANDOM_SAMPLES} random)")  # fmt: skip

    def __init__(self, start: dict[str, np.ndarray], steps: int, scenario: str, level: int):
        self.start, self.steps, self.scenario, self.level = start, steps, scenario, level
        probe = TwinOtterVectorEnv(1, scenario=scenario, level=level)
        b = probe.batch
        if b.substeps != 1:
            raise ValueError(f"the certifier needs substeps=1 (the default), got {b.substeps}")
        self.travel = b.travel.copy()
        self.lo, self.hi = self.travel[:, 0], self.travel[:, 1]
        rate, tau = b.servo
        self.lag = _lag(b.dt, tau)
        self.max_move = rate * b.dt
        self.beta_bound = probe.level.beta_bound_deg * DEG
        self.p0 = start["surfaces"].copy()
        kinds = start["faults"][:, F_KIND]
        self.slots = np.flatnonzero(np.isin(kinds, [KIND_CODE[k] for k in STATE_KINDS]))
        self.nz = N_STATE + 2 * len(ENGINE_COORDINATES) + len(self.slots)
        self._envs: dict[int, TwinOtterVectorEnv] = {1: probe}

    def _env(self, n: int) -> TwinOtterVectorEnv:
        if n not in self._envs:
            self._envs[n] = TwinOtterVectorEnv(n, scenario=self.scenario, level=self.level)
        return self._envs[n]

    def _z(self, env: TwinOtterVectorEnv) -> np.ndarray:
        """(n, n_z): every row's map state (module docstring, step 3)."""
        b = env.batch
        return np.concatenate([b.state, b.engines[:, :, ENGINE_COORDINATES].reshape(b.n, -1),
                               b.faults[:, self.slots, F_SURFACE]], axis=1)  # fmt: skip

    def _step(self, env: TwinOtterVectorEnv, actions: np.ndarray):
        _, _, _, _, info, code = env._transition_rows(actions)
        env._autoreset[:] = False  # a row that ended is not restarted: its later steps are not scored
        env._ended = 0
        return info, code

    # -- simulation ---------------------------------------------------------------------------
    def simulate(self, inputs: np.ndarray) -> WholeAircraftTrajectory:
        """Fly ``inputs`` (K, 7) from the start (each position clipped onto what the actuator reaches that step)."""
        return self.simulate_many(np.asarray(inputs)[None])[0]

    def simulate_many(self, inputs: np.ndarray) -> list[WholeAircraftTrajectory]:
        """:meth:`simulate` of every sequence of ``inputs`` (B, K, 7) side by side (one row each)."""
        B, n = inputs.shape[0], inputs.shape[1]
        env = self._env(B)
        _put(env, self.start)
        b = env.batch
        rows = {k: np.empty((B, n, *v.shape), dtype=v.dtype) for k, v in self.start.items()}
        reached, sent = np.empty((B, n, N_INPUTS)), np.empty((B, n, N_INPUTS))
        out, lower, upper = np.empty((B, n, 3)), np.empty((B, n, 3)), np.empty((B, n, 3))
        infos = np.empty((B, n, len(INFO_COLUMNS)))
        lost = np.zeros(B, dtype=np.bool_)
        lost_step = np.full(B, n)
        for k in range(n):
            for name in BATCH_ROWS:
                rows[name][:, k] = getattr(b, name)
            for name in ENV_ROWS:
                rows[name][:, k] = getattr(env, name)
            p = b.surfaces.copy()
            reach_hi = np.minimum(p + self.max_move * RATE_SHRINK, p + self.lag * (self.hi - p))
            reach_lo = np.maximum(p - self.max_move * RATE_SHRINK, p + self.lag * (self.lo - p))
            target = np.clip(inputs[:, k, :N_SURFACES], reach_lo, reach_hi)
            command = np.clip(p + (target - p) / self.lag, self.lo, self.hi)
            sent[:, k, :N_SURFACES] = action_from_deflection(command, self.travel)
            sent[:, k, N_SURFACES:] = np.clip(inputs[:, k, N_SURFACES:], -1.0, 1.0)
            info, code = self._step(env, sent[:, k])
            reached[:, k, :N_SURFACES] = b.surfaces
            reached[:, k, N_SURFACES:] = env._last[:, N_SURFACES:]
            out[:, k] = info[:, 1:4]
            infos[:, k] = info
            lower[:, k, :2], upper[:, k, :2] = info[:, [5, 7]], info[:, [6, 8]]  # θ's and φ's scored bounds
            lost_step[(code != 0) & (lost_step == n)] = k
            lost |= code != 0
        lower[..., 2], upper[..., 2] = -self.beta_bound, self.beta_bound
        margin = _margin(out, lower, upper).max(axis=2)
        result = []
        for i in range(B):
            worst = math.inf if lost[i] or not np.isfinite(margin[i]).all() else float(margin[i].max())
            final = _take(env, i)
            result.append(WholeAircraftTrajectory(reached[i], sent[i], out[i], lower[i], upper[i], margin[i], worst,
                                                  {k: v[i] for k, v in rows.items()}, infos[i], final,
                                                  int(lost_step[i])))  # fmt: skip
        return result

    # -- linearisation ------------------------------------------------------------------------
    def linearise(self, tr: WholeAircraftTrajectory) -> np.ndarray:
        """``G`` (K, 3, 7K): the sensitivity of the outputs after step k to the inputs of every step ≤ k."""
        Kn, nz = len(tr.error), self.nz
        nc = nz + N_INPUTS
        n = 2 * Kn * nc + Kn
        env = self._env(n)
        # row (k, c, s): step k's arrays, coordinate c moved by sign s; then each step's own, unmoved (the last Kn)
        _put(env, {k: np.concatenate([np.repeat(v, 2 * nc, axis=0), v]) for k, v in tr.rows.items()})
        b = env.batch
        idx = np.arange(n - Kn).reshape(Kn, nc, 2)
        sign = np.array([-1.0, 1.0])
        below, above = np.empty((Kn, nc)), np.empty((Kn, nc))  # how far each pair lies below and above the value
        z0 = self._z(env)[idx[:, 0, 0]]  # (K, nz) the pre-step map states
        step = FD_RELATIVE * np.maximum(1.0, np.abs(np.nan_to_num(z0)))
        n_rb, n_eng = N_STATE, 2 * len(ENGINE_COORDINATES)
        for c in range(nz):
            r = idx[:, c]  # (K, 2)
            d = sign[None] * step[:, c, None]
            if c < n_rb:
                b.state[r, c] += d
            elif c < n_rb + n_eng:
                e, m = divmod(c - n_rb, len(ENGINE_COORDINATES))
                b.engines[r, e, ENGINE_COORDINATES[m]] += d
            else:  # (NaN before the capture stays NaN: no sensitivity)
                b.faults[r, self.slots[c - n_rb - n_eng], F_SURFACE] += d
            below[:, c] = above[:, c] = step[:, c]
        # the actuator already holds the step's new position and is commanded to it: it lands exactly there
        positions = np.repeat(tr.inputs[:, :N_SURFACES], 2 * nc, axis=0).reshape(Kn, nc, 2, N_SURFACES)
        throttle = np.repeat(tr.inputs[:, N_SURFACES:], 2 * nc, axis=0).reshape(Kn, nc, 2, 2)
        h = FD_INPUT
        for j in range(N_INPUTS):  # a centred pair kept inside the travel (and the throttle's [−1, 1])
            c = nz + j
            if j < N_SURFACES:
                a = np.clip(tr.inputs[:, j] - h, self.lo[j], self.hi[j] - 2 * h)
                positions[:, c, 0, j], positions[:, c, 1, j] = a, a + 2 * h
            else:
                a = np.clip(tr.inputs[:, j] - h, -1.0, 1.0 - 2 * h)
                throttle[:, c, 0, j - N_SURFACES], throttle[:, c, 1, j - N_SURFACES] = a, a + 2 * h
            below[:, c], above[:, c] = tr.inputs[:, j] - a, a + 2 * h - tr.inputs[:, j]
        b.surfaces[:] = np.concatenate([positions.reshape(-1, N_SURFACES), tr.inputs[:, :N_SURFACES]])
        throttles = np.concatenate([throttle.reshape(-1, 2), tr.inputs[:, N_SURFACES:]])
        actions = np.concatenate([action_from_deflection(b.surfaces, self.travel), throttles], axis=1)
        info, _ = self._step(env, actions)
        out = np.concatenate([self._z(env), info[:, 1:4]], axis=1)
        post, own = out[:-Kn].reshape(Kn, nc, 2, nz + 3), out[-Kn:, None]
        # (K, nc, nz + 3): d (z[k+1], y[k+1]) / d col, centred; where the two sides disagree (a branch of the
        # step switching between them: the engines' torque limiter, a surface reaching its target) the side with
        # the smaller slope, so that a switch is not read as a huge sensitivity
        with np.errstate(divide="ignore", invalid="ignore"):
            J = (post[:, :, 1] - post[:, :, 0]) / (below + above)[:, :, None]
            up = (post[:, :, 1] - own) / above[:, :, None]
            down = (own - post[:, :, 0]) / below[:, :, None]
            both = (above > 0)[:, :, None] & (below > 0)[:, :, None]
            switch = both & (np.abs(up - down) > SIDES_DISAGREE * np.maximum(np.abs(up), np.abs(down)))
            J = np.where(switch, np.where(np.abs(up) < np.abs(down), up, down), J)
        J = np.nan_to_num(J, nan=0.0, posinf=0.0, neginf=0.0)
        G = np.zeros((Kn, 3, N_INPUTS * Kn))
        S = np.zeros((nz, N_INPUTS * Kn))  # d z[k] / d u (z[0] fixed)
        for k in range(Kn):
            cols = slice(N_INPUTS * k, N_INPUTS * (k + 1))
            A, B = J[k, :nz, :nz].T, J[k, nz:, :nz].T
            C, D = J[k, :nz, nz:].T, J[k, nz:, nz:].T
            G[k, :, :cols.start] = C @ S[:, :cols.start]
            G[k, :, cols] = D
            S[:, :cols.start] = A @ S[:, :cols.start]
            S[:, cols] = B
        return G

    # -- the linear programme -----------------------------------------------------------------
    def _trust(self, n: int) -> np.ndarray:
        """(7n,) the trust region's scale of each variable (1 on a position, THROTTLE_PER_RAD on a throttle)."""
        return np.tile(np.r_[np.ones(N_SURFACES), np.full(2, THROTTLE_PER_RAD)], n)

    def step_size(self, d: np.ndarray) -> float:
        """The largest change in trust-region units [rad]."""
        return float(np.max(np.abs(d).ravel() / self._trust(len(d))))

    def solve_lp(self, tr: WholeAircraftTrajectory, G: np.ndarray, rho: float | None, steps: int | None = None,
                 minimal_change: bool = True) -> tuple[np.ndarray | None, float]:  # fmt: skip
        """Minimise the linearised worst margin over the input changes ``d`` of the first ``steps`` steps
        (``rho=None``: no trust region); lexicographic with ``Σ|d|`` as the pitch env's
        (:func:`experiments.feasibility.solve_lp`).  Returns ``(d (steps, 7), t*)`` or ``(None, nan)``."""
        n = len(tr.error) if steps is None else steps
        nv = N_INPUTS * n
        Gn = G[:n, :, :nv]
        up, lo_abs, err = tr.upper[:n], -tr.lower[:n], tr.error[:n]
        ones = -np.ones((3 * n, 1))
        env_A = np.block([[(Gn / up[:, :, None]).reshape(3 * n, nv), ones],
                          [(-Gn / lo_abs[:, :, None]).reshape(3 * n, nv), ones]])  # fmt: skip
        env_b = np.concatenate([(-err / up).ravel(), (err / lo_abs).ravel()])
        # the actuator, over the position variables x (5n, variable 7k + j is P[k+1, j]; P[0] fixed)
        pick = sp.csr_matrix((np.ones(N_SURFACES * n), (np.arange(N_SURFACES * n),
                              (N_INPUTS * np.arange(n)[:, None] + np.arange(N_SURFACES)).ravel())),
                             shape=(N_SURFACES * n, nv))  # fmt: skip
        P = tr.positions[:n]
        prev = np.vstack([self.p0, P[:-1]])
        eye = sp.identity(N_SURFACES * n, format="csr")
        shift = sp.eye(N_SURFACES * n, k=-N_SURFACES, format="csr")  # (shift @ x)[5k + j] = x[k−1, j]
        keep = (1 - self.lag) * shift
        mm = self.max_move * RATE_SHRINK
        lo, hi = np.tile(self.lo, n), np.tile(self.hi, n)
        step_now = (P - prev).ravel()
        act_A = sp.vstack([eye - shift, shift - eye, eye - keep, keep - eye]) @ pick
        act_b = np.concatenate([mm - step_now, mm + step_now,
                                self.lag * hi + (1 - self.lag) * prev.ravel() - P.ravel(),
                                -self.lag * lo - (1 - self.lag) * prev.ravel() + P.ravel()])  # fmt: skip
        A_ub = sp.vstack([sp.csr_matrix(env_A), sp.hstack([act_A, sp.csr_matrix((act_A.shape[0], 1))])], format="csr")
        b_ub = np.concatenate([env_b, act_b])
        U = tr.inputs[:n]
        low = np.concatenate([np.broadcast_to(self.lo, (n, N_SURFACES)), np.full((n, 2), -1.0)], axis=1)
        high = np.concatenate([np.broadcast_to(self.hi, (n, N_SURFACES)), np.full((n, 2), 1.0)], axis=1)
        lo_b, hi_b = (low - U).ravel(), (high - U).ravel()
        scale = self._trust(n)
        if rho is not None:
            lo_b, hi_b = np.maximum(lo_b, -rho * scale), np.minimum(hi_b, rho * scale)
        lo_b, hi_b = np.minimum(lo_b, 0.0), np.maximum(hi_b, 0.0)
        x, t_star = lexicographic_lp(A_ub, b_ub, lo_b, hi_b, 1.0 / scale, minimal_change)
        return (None if x is None else x.reshape(n, N_INPUTS)), t_star

    def model_error(self, lin: WholeAircraftTrajectory, G: np.ndarray, n: int) -> tuple[float, list]:
        """The linear model's largest error (margin units) over the first ``n`` steps on sampled actuator-feasible
        sequences (the rest of the window keeps ``lin``'s inputs): the LP's optimum, four bang-bang runs (both
        elevator segments, the ailerons in roll and the rudder each toward a stop: nose up or down, rolling left
        or right, with the rudder with or against the roll) and :data:`RANDOM_SAMPLES` random ones
        (piecewise-constant targets).  A sample, not a bound."""
        d, _ = self.solve_lp(lin, G, None, n)
        if d is None:
            return math.inf, []
        K = len(lin.error)
        optimum = lin.inputs.copy()
        optimum[:n] += d
        candidates = [optimum]
        for pitch, roll, yaw in ((1, 1, 1), (-1, -1, -1), (1, -1, 1), (-1, 1, -1)):
            toward = np.array([pitch, pitch, roll, -roll, yaw * roll])
            cand = lin.inputs.copy()
            cand[:, :N_SURFACES] = np.where(toward > 0, self.hi, self.lo)
            candidates.append(cand)
        rng = np.random.default_rng(0)
        for _ in range(RANDOM_SAMPLES):
            hold = rng.integers(5, 30, size=K)
            change = np.cumsum(hold) - hold
            targets = rng.uniform(self.lo, self.hi, size=(K, N_SURFACES))
            cand = lin.inputs.copy()
            cand[:, :N_SURFACES] = targets[np.searchsorted(change, np.arange(K), side="right") - 1]
            candidates.append(cand)
        stack = np.stack(candidates)
        stack[:, n:] = lin.inputs[n:]
        sims = self.simulate_many(stack)
        eps = 0.0
        for sim in sims:
            if sim.lost_step < n or not np.isfinite(sim.margin[:n]).all():  # (its outputs mean nothing then)
                return math.inf, sims
            pred = lin.error[:n] + (G[:n] @ (sim.inputs - lin.inputs).ravel())
            side = np.where(sim.error[:n] >= 0, sim.upper[:n], -sim.lower[:n])
            eps = max(eps, float(np.max(np.abs(pred - sim.error[:n]) / side)))
        return eps, sims


# -------------------------------------------------------------------------------------------
# The certifier
# -------------------------------------------------------------------------------------------


@dataclass
class Flight:
    """A flight of the whole episode (or of its end): per step its pre-step arrays, its inputs (positions reached,
    throttle actions), the actions sent, its info columns and margins; whether control was lost (it stops there)."""

    snaps: list
    inputs: np.ndarray  # (n, 7)
    actions: np.ndarray  # (n, 7)
    infos: np.ndarray  # (n, 9), INFO_COLUMNS
    margin: np.ndarray  # (n,) the largest of the three margins
    lost: bool

    @property
    def worst(self) -> float:
        return math.inf if self.lost else float(self.margin.max())

    def first_violation(self) -> int | None:
        """The first step outside (or the last step flown if control was lost inside), None if there is none."""
        if (self.margin >= 1.0).any():
            return int(np.argmax(self.margin >= 1.0))
        return len(self.margin) - 1 if self.lost else None


def _fly_oracle(env: TwinOtterVectorEnv) -> Flight:
    """The oracle from where ``env`` (one row) is to the end of its episode (its state fresh: it starts there)."""
    import baselines

    oracle = baselines.make("oracle", env)
    obs = env._observe()[0]
    snaps, inputs, actions, infos = [], [], [], []
    lost = False
    for k in range(env._max_steps - int(env._steps[0])):
        snaps.append(_take(env))
        a, _ = oracle.predict(obs, episode_start=np.array([k == 0]), deterministic=True)
        obs, _, term, trunc, info = env.step(np.asarray(a, dtype=np.float64))
        inputs.append(np.r_[env.batch.surfaces[0], env._last[0, N_SURFACES:]])
        actions.append(env._last[0].copy())
        infos.append([info[c][0] for c in INFO_COLUMNS])
        if term[0]:
            lost = True
            break
        if trunc[0]:
            break
    infos = np.array(infos)
    margin = _info_margin(infos, env.level.beta_bound_deg * DEG)
    return Flight(snaps, np.array(inputs), np.array(actions), infos, margin, lost)


def _info_margin(infos: np.ndarray, beta_bound: float) -> np.ndarray:
    """The largest of θ's, φ's and β's margins of each info row (< 1 inside)."""
    return np.maximum.reduce([_margin(infos[:, 1], infos[:, 5], infos[:, 6]), _margin(infos[:, 2], infos[:, 7],
                              infos[:, 8]), np.abs(infos[:, 3]) / beta_bound])  # fmt: skip


def _onsets(start: dict[str, np.ndarray]) -> list[float]:
    """Every fault's onset [s] of the episode (read from its rows, as the certifier is privileged)."""
    f, cf = start["faults"], start["coefficient_faults"]
    out = [float(t) for t in f[f[:, F_KIND] != 0.0, F_ONSET]]
    out += [float(t) for t in start["engine_failures"] if math.isfinite(t)]
    return out + [float(t) for t in cf[cf[:, CF_KIND] != 0.0, CF_ONSET]]


def _checked_env(scenario, seed, level, horizon_s, iterations, start_s, stop_margin, options) -> TwinOtterVectorEnv:
    """A one-row env reset on the episode, after every argument is checked (``KeyError``/``ValueError`` naming
    what is allowed)."""
    lv = get_sixdof_level(level)
    if not isinstance(scenario, str) or scenario not in lv.suites:
        raise KeyError(f"unknown TwinOtter-v0 suite {scenario!r} at level {lv.number}; known: {sorted(lv.suites)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (the episode to certify, replayable from reset), got {seed!r}")
    check_window(horizon_s, iterations, start_s)
    env = TwinOtterVectorEnv(1, scenario=scenario, level=level)
    if not env.batch.dt <= horizon_s <= MAX_HORIZON_S:
        raise ValueError(f"horizon_s must be within [{env.batch.dt:g}, {MAX_HORIZON_S:g}] s (a control step, and the "
                         f"longest window the LP is built for), got {horizon_s!r}")  # fmt: skip
    if isinstance(stop_margin, bool) or not isinstance(stop_margin, (int, float)) or not (
            math.isfinite(stop_margin) and stop_margin > 0):  # fmt: skip
        raise ValueError(f"stop_margin must be a finite number > 0, got {stop_margin!r}")
    env.reset(seed=int(seed), options=options)
    if (env.batch.faults[0, :, F_KIND] == KIND_CODE["range"]).any():
        raise ValueError("the whole aircraft's certifier does not model a range limitation (its interval follows "
                         "the surface's position at onset; no level of TwinOtter-v0 draws one): leave it out of "
                         "the options")  # fmt: skip
    return env


def certify_whole_aircraft(scenario: str, seed: int, start_s: float | None = None, horizon_s: float = 2.0,
                           iterations: int = 30, options: dict | None = None, warm_start: str = "oracle",
                           stop_margin: float = 1.0, level: int = 0) -> FeasibilityResult:  # fmt: skip
    """Decide whether some input sequence keeps a ``TwinOtter-v0`` episode inside its envelopes over a window.

    Parameters
    ----------
    scenario : str
        A suite of ``level`` (``otter_gym.envs.sixdof_env.SIXDOF_LEVELS[level].suites``).
    seed : int
        ``reset(seed=seed)`` of a one-row vector env: the episode the benchmark flies with that seed.
    start_s, horizon_s, iterations, options, warm_start, stop_margin, level :
        As :func:`experiments.feasibility.certify` (``options``: the whole aircraft's reset options,
        ``{"faults": [...]}``; ``warm_start`` ``"hold"`` holds every surface and throttle where it starts).

    Returns
    -------
    FeasibilityResult
        ``actions`` (K, 7) and ``positions_deg`` (K, 5): the five surfaces'.

    Raises
    ------
    KeyError
        A suite the level does not have.
    ValueError
        An unknown level, a seed that is not an integer >= 0, a horizon outside [0.01, :data:`MAX_HORIZON_S`] s,
        negative iterations or start, a start at or after the episode's end or after the oracle lost control, a
        ``stop_margin`` that is not a number > 0, an unknown ``warm_start``, or a range limitation in ``options``
        (not modelled: no level draws one).
    RuntimeError
        If a row loaded with the kept arrays and stepped with the oracle's actions does not repeat its infos.
    """
    if warm_start not in ("oracle", "hold"):
        raise ValueError(f"warm_start must be 'oracle' or 'hold', got {warm_start!r}")
    env = _checked_env(scenario, seed, level, horizon_s, iterations, start_s, stop_margin, options)
    dt, total = env.batch.dt, env._max_steps
    flight = _fly_oracle(env)
    if start_s is None:  # (the pitch env's earlier of the two would start seconds before most violations here)
        first = flight.first_violation()
        if first is not None:
            start_s = flight.infos[first, 0] - VIOLATION_LEAD_S
        else:
            start_s = min(_onsets(flight.snaps[0]), default=FAULT_LEAD_S) - FAULT_LEAD_S
        start_s = max(0.0, math.floor(start_s / dt + 1e-9) * dt)
    k0 = math.floor(start_s / dt + 1e-9)
    if k0 >= total:
        raise ValueError(f"start_s={start_s} is at or after the end of the episode ({total * dt:g} s)")
    if k0 >= len(flight.snaps):
        raise ValueError(f"the oracle loses control before start_s={k0 * dt:g} s; pick an earlier start")
    steps = min(max(1, round(horizon_s / dt)), total - k0)
    return _window(flight, k0, steps, scenario, level, seed, iterations, stop_margin, warm_start)[0]


def _window(flight: Flight, k0: int, steps: int, scenario: str, level: int, seed: int, iterations: int,
            stop_margin: float, warm_start: str = "oracle", start_state: str = "the oracle's state"):  # fmt: skip
    """Certify ``steps`` steps of ``flight`` from its step ``k0``, its own inputs the warm start (``"hold"``: every
    input held where it starts).  Returns the :class:`FeasibilityResult`, the best trajectory and the plant."""
    plant = WholeAircraftPlant(flight.snaps[k0], steps, scenario, level)
    dt = plant._env(1).batch.dt
    # a row loaded with the kept arrays repeats the flight bit for bit
    flown = slice(k0, min(k0 + steps, len(flight.snaps)))
    replay = plant._env(1)
    _put(replay, flight.snaps[k0])
    for a, ref in zip(flight.actions[flown], flight.infos[flown]):
        info, _ = plant._step(replay, a[None])
        if not np.array_equal(info[0], ref):
            raise RuntimeError("a row loaded with the kept arrays and stepped with the flight's actions disagrees "
                               "with the flight; cannot certify")  # fmt: skip
    whole = flown.stop - k0 == steps
    if warm_start == "oracle" and whole:
        warm = plant.simulate(flight.inputs[flown])
    else:
        warm = plant.simulate(np.tile(np.r_[plant.p0, flight.snaps[k0]["_last"][N_SURFACES:]], (steps, 1)))
    lost_here = flight.lost and flown.stop == len(flight.snaps)
    oracle_worst = float(flight.margin[flown].max()) if whole and not lost_here else math.inf
    base = dict(scenario=scenario, level=level, seed=seed, start_s=k0 * dt, horizon_s=steps * dt)
    found = {}

    def result(feasible, message, used, best, history, **extra):
        found["best"] = best
        return FeasibilityResult(feasible=feasible, worst_margin=best.worst, iterations=used, message=message,
                                 actions=best.actions.tolist(), oracle_worst_margin=oracle_worst,
                                 positions_deg=(best.positions / DEG).tolist(), history=history, **base, **extra)

    r = sequential_lp(plant, warm, iterations=iterations, stop_margin=stop_margin, start_step=k0, dt=dt,
                      oracle_worst=oracle_worst, result=result, start_state=start_state)
    return r, found["best"], plant


# -------------------------------------------------------------------------------------------
# The whole episode: the oracle's flight repaired window by window
# -------------------------------------------------------------------------------------------


@dataclass
class EpisodeFeasibility:
    """What :func:`certify_episode` found for one whole episode.

    Attributes
    ----------
    flyable : bool or None
        True: the actions (the oracle's, with every window's repair) keep the whole episode inside.  False: a window
        from the start of the episode is certified infeasible.  None: not shown (a window undecided, or certified
        infeasible from a state the flight before it reached, or the windows ran out).
    worst_margin : float
        The worst margin of the repaired flight over the whole episode (inf if control was lost).
    oracle_worst_margin : float
        The oracle's own over the whole episode.
    message : str
    windows : list of FeasibilityResult
        Each repair window, in order.
    actions : list of 7 floats per step
        The whole episode's actions from ``reset``: flown by a fresh env they give ``worst_margin``.
    """

    scenario: str
    level: int
    seed: int
    flyable: bool | None
    worst_margin: float
    oracle_worst_margin: float
    message: str
    windows: list
    actions: list

    @property
    def verdict(self) -> str:
        return {True: "flyable", False: "infeasible", None: "not shown flyable"}[self.flyable]


def certify_episode(scenario: str, seed: int, horizon_s: float = 2.0, iterations: int = 30, options: dict | None = None,
                    level: int = 0, max_windows: int = MAX_WINDOWS,
                    lead_s: float = VIOLATION_LEAD_S) -> EpisodeFeasibility:  # fmt: skip
    """Show a whole episode flyable: the oracle's flight, each violation repaired by a certified window.

    The oracle flies the episode; at its first violation (or loss of control) a window of ``horizon_s`` from
    ``lead_s`` (default 1 s) before it is certified (as :func:`certify_whole_aircraft` would, the flight's own
    inputs as warm start, or its inputs held if it lost control inside the window) and, if feasible, its sequence
    replaces the flight there; from the window's end the oracle flies on (a fresh oracle from that state) to the end
    of the episode.  Repeated until the flight stays inside (``flyable=True``, with the whole episode's actions), a
    window is not feasible, or ``max_windows`` windows were certified.  Each window's LP sees only its own horizon,
    so a repair may leave a state the next window cannot mend: ``None`` is "not shown", not "infeasible".

    Raises
    ------
    KeyError, ValueError
        As :func:`certify_whole_aircraft`, and for ``max_windows`` not an integer >= 1 or ``lead_s`` not a number of
        seconds >= 0 at least a control step shorter than ``horizon_s``.
    """
    env = _checked_env(scenario, seed, level, horizon_s, iterations, None, 1.0, options)
    if isinstance(max_windows, bool) or not isinstance(max_windows, int) or max_windows < 1:
        raise ValueError(f"max_windows must be an integer >= 1, got {max_windows!r}")
    dt, total = env.batch.dt, env._max_steps
    if isinstance(lead_s, bool) or not isinstance(lead_s, (int, float)) or not (
            math.isfinite(lead_s) and 0 <= round(lead_s / dt) < round(horizon_s / dt)):  # fmt: skip
        raise ValueError(f"lead_s must be a number of seconds >= 0 at least a step ({dt:g} s) below horizon_s="
                         f"{horizon_s} (the window must hold the violation it repairs), got {lead_s!r}")  # fmt: skip
    flight = _fly_oracle(env)
    oracle_worst = flight.worst
    windows: list[FeasibilityResult] = []

    def done(flyable, message):
        return EpisodeFeasibility(scenario, level, seed, flyable, flight.worst, oracle_worst, message, windows,
                                  flight.actions.tolist())  # fmt: skip

    lead = round(lead_s / dt)
    while True:
        first = flight.first_violation()
        if first is None:
            spans = ", ".join(f"{w.start_s:g}-{w.start_s + w.horizon_s:g} s" for w in windows)
            return done(True, f"the whole episode inside: worst margin {flight.worst:.4f} < 1 (oracle "
                              f"{oracle_worst:.4g}), {len(windows)} window(s) repaired "
                              f"({spans or 'none'})")  # fmt: skip
        if len(windows) == max_windows:
            return done(None, f"{max_windows} windows repaired and the flight is still outside at "
                              f"{first * dt:g} s (raise max_windows)")  # fmt: skip
        k0 = max(0, first - lead)
        steps = min(round(horizon_s / dt), total - k0)  # (>= 1: a violation lies before the end)
        r, best, _ = _window(flight, k0, steps, scenario, level, seed, iterations, 1.0,
                             start_state="the oracle's state" if not windows else "the repaired flight's state")
        windows.append(r)
        if r.feasible is not True:
            return done(False if (r.feasible is False and k0 == 0) else None,
                        f"the window {r.start_s:g}-{r.start_s + r.horizon_s:g} s: {r.verdict} ({r.message})")
        # the window's sequence, then the oracle from where it ends
        after = Flight([], np.empty((0, N_INPUTS)), np.empty((0, N_INPUTS)), np.empty((0, len(INFO_COLUMNS))),
                       np.empty(0), False)  # fmt: skip
        if k0 + steps < total:
            handover = TwinOtterVectorEnv(1, scenario=scenario, level=level)
            _put(handover, best.final)
            after = _fly_oracle(handover)
        window_rows = [{k: v[i] for k, v in best.rows.items()} for i in range(steps)]
        flight = Flight(flight.snaps[:k0] + window_rows + after.snaps,
                        np.concatenate([flight.inputs[:k0], best.inputs, after.inputs]),
                        np.concatenate([flight.actions[:k0], best.actions, after.actions]),
                        np.concatenate([flight.infos[:k0], best.infos, after.infos]),
                        np.concatenate([flight.margin[:k0], best.margin, after.margin]), after.lost)  # fmt: skip
