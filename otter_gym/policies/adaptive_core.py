r"""The second backstepping step, fault compensation and adaptation shared by the adaptive controllers.

Every adaptive controller of the project — the reference :class:`~otter_gym.policies.PPCFTC`
and the baselines ``ppc-classic``, ``ppc-fixed-bound`` and ``abs-ftc`` — differs only in its
*first* step: how the tracking error ``e = θ − θr`` is transformed into ``z1`` and which
virtual pitch-rate command ``α1`` (with its exact derivative ``α̇1``) that implies.  Given
``α1``, ``α̇1`` and the cross term ``c·γ1·z1`` (``γ1 = ∂z1/∂e``, ``c`` the weight of
``V1 = ½ c z1²``), the rest is the same mathematics (docs/CONTROLLER.md §3–4, §6), written once
here as :func:`second_step` (scalar numba code, inlined into each controller's batched kernel):

1. ``z2 = q − α1``; with a barrier (``V_b = (δ2² − z2²)^(−1/2)``, paper eq. 9)
   ``γ3 = (δ2² − z2²)^(−3/2)`` and ``|z2|`` clamped to ``(1 − ε)δ2`` (Remark 4, reported as
   an excursion); without one (``V2 = ½ z2²``, classical adaptive backstepping) ``γ3 = 1``.
2. ``v = −φᵀϑ̂ + α̇1 − k2 z2 − c γ1 z1 / γ3`` with ``φ = [V²α, V²α², V², V²q]``.
3. ``u = ϖ̂0 · v/(b V²) + ϖ̂1`` (paper eqs. 38–40: ϖ̂0 estimates 1/ζ, ϖ̂1 the stuck offset),
   clipped to the travel.
4. The known actuator model (lag, rate limit, travel; no faults) predicts the surface
   position; **anti-windup**: adaptation is frozen at steps whose command is clipped or
   differs from that prediction by more than a tolerance.
5. **Adaptation with projection** (explicit Euler)::

       ϑ̂̇ = Γϑ φ γ3 z2,   ϖ̂̇0 = −Γϖ0 γ3 z2 v,   ϖ̂̇1 = −Γϖ1 γ3 z2 b V²

   ϑ̂ projected onto a box around the nominal model, ϖ̂0 ∈ [1, ϖ0_max], |ϖ̂1| ≤ ϖ1_max, and the
   ϖ̂ steps rate-bounded.

The adaptive state lives in its own array ``A`` (columns :data:`A_TH` … :data:`A_POS`), the
packed parameters in ``kc`` (:func:`pack_core`, by name), so each controller keeps its own
state ``X`` and parameters ``k`` for its first step.  The tuning of this shared part is
:class:`AdaptiveCoreConfig`; :class:`~otter_gym.policies.PPCFTCConfig` and the baselines'
configs extend it.  The family also shares the counter layout (:data:`CNT_EXC_E`,
:data:`CNT_EXC_Z2`, :data:`CNT_SAT`), the observation reading (:func:`read_observation`) and the
output tail (``write_outputs_jit``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from ..dynamics import PARALLEL_THRESHOLD, V_REF_MPS
from ..observation import ObsIndex
from ..units import DEG
from .base import Policy

__all__ = [
    "A_POS",
    "A_TH",
    "A_W0",
    "A_W1",
    "N_A",
    "AdaptiveBackstepping",
    "AdaptiveCoreConfig",
    "batch_loops",
    "clamp_counted_jit",
    "pack_core",
    "projection_box",
    "second_step",
    "second_step_and_outputs_jit",
    "second_step_jit",
    "to_action",
    "to_action_jit",
]


@dataclass(frozen=True)
class AdaptiveCoreConfig:
    """The tuning of the shared second step (SI units, radians): the fields every adaptive controller has.

    :class:`~otter_gym.policies.PPCFTCConfig` and the baselines' configs extend it; none re-declares
    a field it does not change.

    Subclasses add the fields of their first step and validate them in :meth:`_validate`
    (call ``super()._validate()``).  A bad value raises ``ValueError`` naming the field and
    the allowed range.
    """

    k1: float = 2.0
    """Gain of the first backstepping step [1/s] (as in the reference)."""
    k2: float = 10.0
    """Gain of the second step on ``z2 = q − α1`` [1/s] (as in the reference)."""
    lyapunov_weight: float = 3.0e-5
    """``c`` in ``V1 = ½ c z1²``: weight of the cross term ``c γ1 z1/γ3`` in ``v`` [units of z1⁻²·rad²/s²].

    The reference's value (docs/CONTROLLER.md §8): 10⁻⁴ gave a stiffer small-error loop that, with
    a segment stuck and the other weakened, entered a rate-limited oscillation (compound tuning
    seeds 100 000–100 999: success 0.988 at 10⁻⁴, 0.996 at 1–3·10⁻⁵).  Baselines whose first step
    differs set their own (see the subclass)."""
    z2_barrier: bool = True
    """``True``: barrier Lyapunov function on ``z2`` (``V_b = (δ2² − z2²)^(−1/2)``, as the
    reference); ``False``: quadratic ``V2 = ½ z2²`` (classical adaptive backstepping)."""
    delta2_rad_s: float = 60.0 * DEG
    """``δ2``: barrier of ``z2`` [rad/s] (unused without the barrier)."""
    guard_eps: float = 1e-3
    """Remark 4: transformed errors and ``z2`` are kept within ``(1 − ε)`` of their bounds [-]."""
    theta_hat0: tuple[float, float, float, float] | None = None
    """``ϑ̂(0)`` [SI]; ``None`` = the nominal ``ϑ`` of the env's parameters."""
    gamma_theta: tuple[float, float, float, float] = (1e-8, 1e-9, 1e-6, 1e-9)
    """Diagonal of ``Γϑ`` [SI]."""
    theta_box_rel: float = 1.0
    """Projection of ``ϑ̂``: half-width of the box around nominal, relative to ``|ϑ_nom|`` [-]."""
    theta_box_bias_rad_s2: float = 1.0
    """Extra half-width of the box of the bias term ``ϑ3``, as a pitch acceleration at 75 m/s [rad/s²]."""
    varpi0_init: float = 1.0
    """``ϖ̂0(0)``: initial estimate of ``1/ζ`` [-]."""
    varpi1_init_rad: float = 0.0
    """``ϖ̂1(0)``: initial estimate of the stuck-offset compensation [rad]."""
    gamma_varpi0: float = 600.0
    """``Γϖ0``: adaptation gain of ``ϖ̂0`` [SI]."""
    gamma_varpi1: float = 3.0
    """``Γϖ1``: adaptation gain of ``ϖ̂1`` [SI]."""
    varpi0_rate_max: float = 2.0
    """Rate bound of ``ϖ̂0`` [1/s]."""
    varpi1_rate_max_rad_s: float = 10.0 * DEG
    """Rate bound of ``ϖ̂1`` [rad/s]."""
    varpi0_max: float = 4.0
    """Projection: ``ϖ̂0 ∈ [1, varpi0_max]`` [-]."""
    varpi1_max_rad: float = 0.35
    """Projection: ``|ϖ̂1| ≤ varpi1_max_rad`` [rad]."""
    freeze_adaptation_when_saturated: bool = True
    """Anti-windup: no adaptation at steps whose command is clipped or cannot be followed."""
    adapt_tracking_tol_rad: float = 1.0 * DEG
    """Anti-windup: adaptation is also frozen while the command differs from the surface position
    predicted by the known actuator model by more than this [rad]."""

    def __post_init__(self) -> None:
        self._validate()

    # -- validation helpers ---------------------------------------------------------------------
    def _need(self, name: str, ok: bool, allowed: str) -> None:
        if not ok:
            raise ValueError(f"{type(self).__name__}.{name} must be {allowed}, got {getattr(self, name)!r}")

    def _number(self, name: str) -> float:
        v = getattr(self, name)
        self._need(name, isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
                   "a finite number")  # fmt: skip
        return float(v)

    def _validate(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("theta_hat0", "gamma_theta"):
                if v is None and f.name == "theta_hat0":
                    continue
                self._need(f.name, isinstance(v, tuple) and len(v) == 4
                           and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                   for x in v), "a tuple of 4 finite numbers")  # fmt: skip
            elif f.type in ("str", str):
                self._need(f.name, isinstance(v, str), "a string")
            elif isinstance(f.default, bool) or f.type in ("bool", bool):
                self._need(f.name, isinstance(v, bool), "a bool")
            elif f.type in ("int", int):
                self._need(f.name, isinstance(v, int) and not isinstance(v, bool), "an integer")
            else:
                self._number(f.name)
        for name in ("k1", "k2", "lyapunov_weight", "delta2_rad_s", "varpi0_rate_max", "varpi1_rate_max_rad_s",
                     "adapt_tracking_tol_rad"):  # fmt: skip
            self._need(name, getattr(self, name) > 0, "> 0")
        self._need("guard_eps", 0 < self.guard_eps < 0.5, "in (0, 0.5)")
        self._need("gamma_theta", all(g >= 0 for g in self.gamma_theta), "4 numbers >= 0")
        for name in ("gamma_varpi0", "gamma_varpi1", "theta_box_rel", "theta_box_bias_rad_s2", "varpi1_max_rad"):
            self._need(name, getattr(self, name) >= 0, ">= 0")
        self._need("varpi0_max", self.varpi0_max >= 1, ">= 1")
        self._need("varpi0_init", 1 <= self.varpi0_init <= self.varpi0_max, "in [1, varpi0_max]")
        self._need("varpi1_init_rad", abs(self.varpi1_init_rad) <= self.varpi1_max_rad,
                   "in [-varpi1_max_rad, varpi1_max_rad]")  # fmt: skip


# columns of the adaptive state A
A_TH = 0  # 0..3: ϑ̂
A_W0, A_W1 = 4, 5  # ϖ̂0, ϖ̂1
A_POS = 6  # surface position predicted by the known actuator model [rad]
N_A = 7

def pack_fields(config, fields: tuple[str, ...], derived: dict | None = None,
                derived_names: tuple[str, ...] = ()) -> NDArray[np.float64]:
    """A kernel's parameter vector: ``config``'s ``fields`` then ``derived[name]`` for ``derived_names``.

    The kernel indexes the vector by constants made from the same tuples, so a field cannot be
    packed in the wrong place without a ``KeyError`` or ``AttributeError`` naming it.
    """
    derived = derived or {}
    missing = set(derived_names) ^ set(derived)
    if missing:
        raise KeyError(f"derived kernel parameters do not match their names: {sorted(missing)}")
    values = [float(getattr(config, name)) for name in fields] + [float(derived[name]) for name in derived_names]
    return np.ascontiguousarray(values, dtype=np.float64)


# packed parameters kc: the config fields of the shared second step, then values derived
# from the config and the plant knowledge (pack_core); the KC_* indices are made from the names
KC_CONFIG_FIELDS = (
    "k2", "delta2_rad_s", "guard_eps", "gamma_varpi0", "gamma_varpi1", "varpi0_max", "varpi1_max_rad",
    "freeze_adaptation_when_saturated", "adapt_tracking_tol_rad", "varpi0_rate_max", "varpi1_rate_max_rad_s",
)  # fmt: skip
KC_DERIVED = ("gamma_theta0", "gamma_theta1", "gamma_theta2", "gamma_theta3", "b", "dmin", "dmax", "dt", "rate",
              "lag", "barrier")  # fmt: skip
KC_NAMES = KC_CONFIG_FIELDS + KC_DERIVED
(KC_K2, KC_D2, KC_EPS, KC_GW0, KC_GW1, KC_W0MAX, KC_W1MAX, KC_FREEZE, KC_TOL, KC_W0RATE, KC_W1RATE, KC_G0,
 KC_G1, KC_G2, KC_G3, KC_B, KC_DMIN, KC_DMAX, KC_DT, KC_RATE, KC_LAG, KC_BARRIER) = range(len(KC_NAMES))  # fmt: skip
N_KC = len(KC_NAMES)


def pack_core(cfg, plant, barrier: bool = True) -> NDArray[np.float64]:
    """The parameter vector ``kc`` of :func:`second_step` from a config and the plant knowledge."""
    act = plant.actuator
    derived = {
        **{f"gamma_theta{j}": g for j, g in enumerate(cfg.gamma_theta)},
        "b": plant.params.b, "dmin": act.min_deflection_rad, "dmax": act.max_deflection_rad, "dt": plant.dt,
        "rate": act.rate_limit_rad_s,
        "lag": 1.0 - math.exp(-plant.dt / act.servo_time_constant_s) if act.servo_time_constant_s > 0 else 1.0,
        "barrier": 1.0 if barrier else 0.0,
    }  # fmt: skip
    kc = pack_fields(cfg, KC_CONFIG_FIELDS, derived, KC_DERIVED)
    assert kc.size == N_KC
    return kc


def projection_box(cfg, theta_nominal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(ϑ̂(0), box)``: the initial estimate and the projection box (rows lower, upper) of ϑ̂.

    The box is ``ϑ_nom ± theta_box_rel·|ϑ_nom|``, the bias entry widened by
    ``theta_box_bias_rad_s2 / V_REF_MPS²``, and always contains ``ϑ̂(0)``.
    """
    theta_hat0 = theta_nominal.copy() if cfg.theta_hat0 is None else np.array(cfg.theta_hat0, float)
    half = cfg.theta_box_rel * np.abs(theta_nominal)
    half[2] += cfg.theta_box_bias_rad_s2 / V_REF_MPS**2
    lo = np.minimum(theta_nominal - half, theta_hat0)
    hi = np.maximum(theta_nominal + half, theta_hat0)
    return theta_hat0, np.ascontiguousarray(np.stack([lo, hi]))


def z2_barrier(z2, kc):
    """Step 1 with the barrier: ``(z2, γ3, clamped)``, ``|z2|`` clamped to ``(1 − ε)δ2`` (Remark 4)."""
    lim2 = (1.0 - kc[KC_EPS]) * kc[KC_D2]
    clamped = False
    if z2 > lim2:
        z2 = lim2
        clamped = True
    elif z2 < -lim2:
        z2 = -lim2
        clamped = True
    return z2, (kc[KC_D2] * kc[KC_D2] - z2 * z2) ** (-1.5), clamped


def clip_command(u, kc):
    """``(saturated, u clipped to the travel)`` for a deflection command ``u`` [rad]."""
    return u > kc[KC_DMAX] or u < kc[KC_DMIN], min(max(u, kc[KC_DMIN]), kc[KC_DMAX])


def actuator_model(pos, uc, kc):
    """The known actuator (servo lag, rate limit, travel; no faults): the next surface position [rad]."""
    move = (uc - pos) * kc[KC_LAG]
    mmax = kc[KC_RATE] * kc[KC_DT]
    move = min(max(move, -mmax), mmax)
    return min(max(pos + move, kc[KC_DMIN]), kc[KC_DMAX])


z2_barrier_jit = numba.njit(cache=True, inline="always")(z2_barrier)
clip_command_jit = numba.njit(cache=True, inline="always")(clip_command)
actuator_model_jit = numba.njit(cache=True, inline="always")(actuator_model)


# observation columns as plain ints (numba cannot read the IntEnum)
O_V, O_ALPHA, O_THETA, O_Q = int(ObsIndex.V), int(ObsIndex.ALPHA), int(ObsIndex.THETA), int(ObsIndex.Q)
O_THETA_REF, O_THETA_REF_DOT = int(ObsIndex.THETA_REF), int(ObsIndex.THETA_REF_DOT)
O_THETA_REF_DDOT, O_ERROR, O_TIME = int(ObsIndex.THETA_REF_DDOT), int(ObsIndex.ERROR), int(ObsIndex.TIME)


def read_observation(obs, i):
    """``(V, α, q, θ̇r, θ̈r, e, t)`` of entry ``i``: what every adaptive policy's steps read."""
    return (obs[i, O_V], obs[i, O_ALPHA], obs[i, O_Q], obs[i, O_THETA_REF_DOT], obs[i, O_THETA_REF_DDOT],
            obs[i, O_ERROR], obs[i, O_TIME])  # fmt: skip


def second_step(V, al, q, alpha1, alpha1_dot, cross, adaptive, box, kc, i):
    """Steps 1–5 of the module docstring for aircraft ``i``; updates ``adaptive[i]`` in place.

    ``cross`` is ``c·γ1·z1`` of the first step.  Returns
    ``(z2, γ3, v, u, u_clipped, saturated, z2_clamped)``: ``z2`` after the Remark-4 clamp,
    ``u`` the unclipped command [rad].
    """
    dt = kc[KC_DT]
    # 1. z2 and its barrier
    if kc[KC_BARRIER] != 0.0:
        z2, gamma3, clamped = z2_barrier_jit(q - alpha1, kc)
    else:
        z2, gamma3, clamped = q - alpha1, 1.0, False
    # 2-3. desired acceleration and fault-compensating command
    v2 = V * V
    f0 = v2 * al
    f1 = v2 * al * al
    f2 = v2
    f3 = v2 * q
    th0 = adaptive[i, A_TH + 0]
    th1 = adaptive[i, A_TH + 1]
    th2 = adaptive[i, A_TH + 2]
    th3 = adaptive[i, A_TH + 3]
    v = -(f0 * th0 + f1 * th1 + f2 * th2 + f3 * th3) + alpha1_dot - kc[KC_K2] * z2
    v -= cross / gamma3
    bv2 = kc[KC_B] * v2
    w0 = adaptive[i, A_W0]
    w1 = adaptive[i, A_W1]
    u = w0 * v / bv2 + w1
    sat, uc = clip_command_jit(u, kc)
    # 4. the known actuator model (lag, rate limit, travel; no faults): can the surface follow?
    pos = actuator_model_jit(adaptive[i, A_POS], uc, kc)
    adaptive[i, A_POS] = pos
    lagging = abs(uc - pos) > kc[KC_TOL]
    # 5. adaptation with projection, frozen while saturated or not followed (anti-windup)
    if not ((sat or lagging) and kc[KC_FREEZE] != 0.0):
        s3 = gamma3 * z2 * dt
        adaptive[i, A_TH + 0] = min(max(th0 + kc[KC_G0] * f0 * s3, box[0, 0]), box[1, 0])
        adaptive[i, A_TH + 1] = min(max(th1 + kc[KC_G1] * f1 * s3, box[0, 1]), box[1, 1])
        adaptive[i, A_TH + 2] = min(max(th2 + kc[KC_G2] * f2 * s3, box[0, 2]), box[1, 2])
        adaptive[i, A_TH + 3] = min(max(th3 + kc[KC_G3] * f3 * s3, box[0, 3]), box[1, 3])
        dw0 = min(max(-kc[KC_GW0] * s3 * v, -kc[KC_W0RATE] * dt), kc[KC_W0RATE] * dt)
        dw1 = min(max(-kc[KC_GW1] * s3 * bv2, -kc[KC_W1RATE] * dt), kc[KC_W1RATE] * dt)
        adaptive[i, A_W0] = min(max(w0 + dw0, 1.0), kc[KC_W0MAX])
        adaptive[i, A_W1] = min(max(w1 + dw1, -kc[KC_W1MAX]), kc[KC_W1MAX])
    return z2, gamma3, v, u, uc, sat, clamped


def second_step_counted(V, al, q, alpha1, alpha1_dot, cross, adaptive, box, kc, counters, i):
    """:func:`second_step`, counting a ``z2`` clamp and a saturated command in ``counters[i]`` (the
    family's counter layout, :data:`CNT_EXC_Z2`, :data:`CNT_SAT`)."""
    z2, gamma3, v, u, uc, sat, clamped = second_step_jit(V, al, q, alpha1, alpha1_dot, cross, adaptive, box, kc, i)
    if clamped:
        counters[i, CNT_EXC_Z2] += 1
    if sat:
        counters[i, CNT_SAT] += 1
    return z2, gamma3, v, u, uc


def to_action(uc, kc):
    """Normalised action of a (clipped) deflection ``uc`` [rad] (``ActuatorParams.to_action``)."""
    return uc / kc[KC_DMAX] if uc >= 0.0 else -uc / kc[KC_DMIN]


second_step_jit = numba.njit(cache=True, inline="always")(second_step)
second_step_counted_jit = numba.njit(cache=True, inline="always")(second_step_counted)
read_observation_jit = numba.njit(cache=True, inline="always")(read_observation)
to_action_jit = numba.njit(cache=True, inline="always")(to_action)

# the counters every adaptive policy keeps (counters[:, :N_CNT_COMMON]): excursions of the own bound
# (guard clamp of the transformed error), of the z2 barrier, and saturated steps
CNT_EXC_E, CNT_EXC_Z2, CNT_SAT = 0, 1, 2
N_CNT_COMMON = 3

# the diagnostics columns every adaptive backstepping policy writes (diag[:, :N_D_COMMON])
D_Z1, D_Z2, D_ALPHA1, D_ALPHA1_DOT, D_U, D_V, D_GAMMA1, D_GAMMA3 = range(8)
N_D_COMMON = 8


@numba.njit(cache=True, inline="always")
def write_outputs_jit(out, diag, i, uc, kc, z1, z2, alpha1, alpha1_dot, u, v, gamma1, gamma3):
    """The same normalised command on both segments, and the common diagnostics of entry ``i``."""
    a = to_action_jit(uc, kc)
    out[i, 0] = a
    out[i, 1] = a
    common = (z1, z2, alpha1, alpha1_dot, u, v, gamma1, gamma3)  # the columns D_Z1 ... D_GAMMA3, in order
    for j in range(N_D_COMMON):
        diag[i, j] = common[j]


@numba.njit(cache=True, inline="always")
def second_step_and_outputs_jit(V, al, q, z1, gamma1, alpha1, alpha1_dot, cross, adaptive, box, kc, counters, diag,
                                out, i):  # fmt: skip
    """The tail of a law with nothing between its second step and its output: the counted second
    step (eqs. 38-42) and the outputs of entry ``i``."""
    z2, gamma3, v, u, uc = second_step_counted_jit(V, al, q, alpha1, alpha1_dot, cross, adaptive, box, kc, counters, i)
    write_outputs_jit(out, diag, i, uc, kc, z1, z2, alpha1, alpha1_dot, u, v, gamma1, gamma3)


def _serial_loop(obs, own_state, adaptive, counters, diag, box, k, kc, out):
    for i in range(obs.shape[0]):
        _step(obs, own_state, adaptive, counters, diag, box, k, kc, out, i)  # noqa: F821 (bound per law by batch_loops)


def _parallel_loop(obs, own_state, adaptive, counters, diag, box, k, kc, out):
    for i in numba.prange(obs.shape[0]):
        _step(obs, own_state, adaptive, counters, diag, box, k, kc, out, i)  # noqa: F821 (bound per law by batch_loops)


def batch_loops(step, module: str) -> tuple:
    """The serial and the parallel loop over a batch that call ``step(obs, own_state, adaptive,
    counters, diag, box, k, kc, out, i)`` (a law's plain Python step, compiled here inline) for
    every entry ``i``, compiled and cached on disk as functions of ``module``.

    Each law's loops are copies of :func:`_serial_loop` and :func:`_parallel_loop` with the
    compiled step bound as the *global* ``_step`` and the file and name of ``module``.  Why not a closure or a
    function argument: numba's disk cache keys a closure by its pickled captured values and a
    jitted argument by its type, and a dispatcher pickles differently in every process, so
    those loops were recompiled (~8 s) in every new process.  With the owner's file the cache
    sits in the owner's ``__pycache__`` and is invalidated when the owner's source changes (or
    these loops' code).  Entries are independent: serial and parallel agree exactly.
    """
    owner = sys.modules[module]
    step_jit = numba.njit(cache=True, inline="always")(step)
    loops = []
    for template, flags in ((_serial_loop, {}), (_parallel_loop, {"parallel": True})):
        name = f"batch{template.__name__}"
        code = template.__code__.replace(co_filename=owner.__file__, co_name=name)
        fn = types.FunctionType(code, {"numba": numba, "_step": step_jit}, name)
        fn.__module__, fn.__qualname__ = module, name
        loops.append(numba.njit(cache=True, **flags)(fn))
    return tuple(loops)


@numba.njit(cache=True, inline="always")
def clamp_counted_jit(x, lim, counters, i):
    """``x`` clamped to ``[−lim, lim]`` (the Remark-4 guard of a transformed error); a clamp counts
    as an excursion of the own bound (``counters[i, CNT_EXC_E]``)."""
    if x > lim:
        counters[i, CNT_EXC_E] += 1
        return lim
    if x < -lim:
        counters[i, CNT_EXC_E] += 1
        return -lim
    return x


class AdaptiveBackstepping(Policy):
    """Base class of the adaptive backstepping policies: the shared adaptive state and read-outs.

    Subclasses set ``self.config`` (an :class:`AdaptiveCoreConfig`) before calling
    :meth:`_init_core`, allocate their own state in :meth:`_reset_state` (calling
    ``super()._reset_state(n)``) and reset it in :meth:`_reset_entries` (likewise).
    """

    stateful = True
    PARALLEL_THRESHOLD = PARALLEL_THRESHOLD

    def _init_core(self, barrier: bool = True) -> None:
        cfg = self.config
        self.theta_nominal = np.asarray(self.plant.params.theta_vector, dtype=np.float64)
        self.theta_hat0, self._box = projection_box(cfg, self.theta_nominal)
        self._kc = pack_core(cfg, self.plant, barrier)

    def _reset_state(self, n: int) -> None:
        self._adaptive = np.zeros((n, N_A))

    def _reset_entries(self, mask: NDArray[np.bool_], obs: NDArray[np.float64]) -> None:
        cfg = self.config
        adaptive = self._adaptive
        adaptive[mask] = 0.0
        adaptive[mask, A_TH:A_TH + 4] = self.theta_hat0
        adaptive[mask, A_W0] = cfg.varpi0_init
        adaptive[mask, A_W1] = cfg.varpi1_init_rad
        adaptive[mask, A_POS] = self.plant.actuator.to_deflection(obs[mask, ObsIndex.LAST_ACTION_1])

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """One compiled call for the batch: the subclass's ``self._kernel`` over its state arrays."""
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        self._kernel(obs, self._own_state, self._adaptive, self._counters, self._diag, self._box, self._k, self._kc,
                     self._out)  # fmt: skip
        return self._out

    # -- read-outs of the family's counters (CNT_EXC_E, CNT_EXC_Z2, CNT_SAT), per batch entry ------------
    @property
    def excursions_e(self) -> NDArray[np.int64]:
        """Steps at which the guard clamped the transformed error (the own bound was reached)."""
        return self._counters[:, CNT_EXC_E].copy()

    @property
    def excursions_z2(self) -> NDArray[np.int64]:
        """Steps at which the ``z2`` barrier guard clamped ``z2``."""
        return self._counters[:, CNT_EXC_Z2].copy()

    @property
    def saturated_steps(self) -> NDArray[np.int64]:
        """Steps whose command was clipped by the elevator travel."""
        return self._counters[:, CNT_SAT].copy()

    @property
    def theta_hat(self) -> NDArray[np.float64]:
        """Current estimates ``ϑ̂`` (N, 4)."""
        return self._adaptive[:, A_TH:A_TH + 4].copy()

    @property
    def varpi_hat(self) -> NDArray[np.float64]:
        """Current estimates ``[ϖ̂0, ϖ̂1]`` (N, 2)."""
        return self._adaptive[:, A_W0:A_W1 + 1].copy()

    @property
    def theta_box(self) -> NDArray[np.float64]:
        """Projection box of ``ϑ̂``: rows (lower, upper)."""
        return self._box.copy()
