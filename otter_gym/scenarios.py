"""Scenarios: distributions over episodes, the named suites, and ``reset`` options.

A :class:`Scenario` describes how episodes are drawn (operating point, initial tracking
error, reference, faults, parameter uncertainty and drift, turbulence, sensor noise) and the
scored envelope (:class:`EnvelopeSpec`, ``docs/SCORING.md``).  ``Scenario.sample``
turns it into a concrete :class:`EpisodeSpec` using only the generator it is given (the env's
``np_random``): the draw itself is compiled (:mod:`otter_gym.sampling`) from the scenario packed
as numbers (:meth:`Scenario.table`), and the episode row it writes becomes an
:class:`EpisodeSpec` here (:func:`episode_from_row`).  :func:`apply_options` overrides fields of
that episode from the ``reset(options=...)`` dict of ``docs/API.md``.

Suites (:data:`SUITES`):

``paper``
    Bai et al. (2025) Section 5.  The text says θr = 1.2 sin(0.0005 t) and x3(0) = {15, 7,
    3, 2, 5, 8}: the extraction lost the minus signs and a decimal point.  We read it as the
    reference ``θr = θ_trim + 1.2° sin(0.5 t)`` about the trim at α = 2° (θ_trim = −0.54°,
    V = 77.5 m/s), initial pitch offsets e(0) ∈ {−15, −7, −3, 2, 5, 8}° (docs/CONTROLLER.md §8),
    and the fault "b1 = 0.7 for t > 3 s" as a 30 % loss of effectiveness of segment 1
    (index 0).  No turbulence, noise or parameter error (the paper's "idealized conditions").
``nominal``
    Random operating point, reference and initial error (±10°), no faults, exact model.
``loe``
    As nominal plus one or two loss-of-effectiveness faults, health 0.3–0.9, onset 2–10 s.
``stuck``
    One segment stuck (at a trim-reachable angle or held at onset) or floating.
``compound``
    Faults of every kind, ±20 % coefficient errors, icing drift, moderate turbulence,
    sensor noise and initial errors up to ±20°.
``standard``
    The training mix: each episode is drawn from nominal / loe / stuck / compound with
    weights 0.25 / 0.25 / 0.2 / 0.3.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import sampling as S
from .disturbances import TURBULENCE_LEVELS, IcingSpec
from .dynamics import COEFFICIENT_NAMES, ActuatorParams, TwinOtterParams, trim_scaled
from .faults import (
    FAULT_FIELDS,
    FAULT_KINDS,
    KIND_CODE,
    LEVEL0_KINDS,
    MAX_FAULTS,
    PLANT_KINDS,
    SEGMENT_KINDS,
    FaultSpec,
    fault_from_dict,
    fault_from_fields,
    fault_parameter_bounds,
)
from .observation import MAX_TIME_S
from .performance import EnvelopeSpec
from .references import (
    MAX_ACCEL_RAD_S2,
    MAX_EXCURSION_DEG,
    MAX_RATE_RAD_S,
    REFERENCE_FIELDS,
    REFERENCE_KINDS,
    STEP_PEAK_ACCEL,
    STEP_PEAK_RATE,
    ReferenceSpec,
    reference_from_dict,
    reference_from_fields,
)
from .sampling import INITIAL_RESPONSE_S, MAX_FAULT_DRAWS  # noqa: F401 (documented here)
from .units import DEG
from .validation import check_flag, check_name, check_real, check_real_array

__all__ = [
    "MIN_DURATION_S",
    "OPTION_KEYS",
    "PAPER_OFFSETS_DEG",
    "SUITES",
    "EnvelopeSpec",
    "EpisodeSpec",
    "LossOfControlLimits",
    "Scenario",
    "apply_options",
    "elevator_authority",
    "episode_from_row",
    "episode_to_row",
    "get_scenario",
    "plant_array",
    "stuck_reachable_range",
]

MAX_INITIAL_ERROR_DEG = 30.0
_TURBULENCE_NAMES = tuple(TURBULENCE_LEVELS)  # a level's code in tables and episode rows is its index


@dataclass(frozen=True)
class LossOfControlLimits:
    """The credible region of the model (docs/MODEL.md); leaving it terminates the episode."""

    min_airspeed_mps: float = 50.0
    max_airspeed_mps: float = 95.0
    min_alpha_deg: float = -10.0
    max_alpha_deg: float = 15.0
    max_abs_pitch_deg: float = 45.0


@dataclass(frozen=True)
class EpisodeSpec:
    """One concrete episode: everything the plant needs, drawn from a :class:`Scenario`."""

    scenario: str
    theta_trim_rad: float
    initial_state: tuple[float, float, float, float]
    trim_deflection_rad: float
    reference: ReferenceSpec
    faults: tuple[FaultSpec, ...]
    parameter_scale: tuple[float, ...]
    icing: IcingSpec
    turbulence: str
    sensor_noise: bool
    duration_s: float
    envelope: EnvelopeSpec
    rejected_fault_draws: int = 0
    """Fault sets the generator drew and rejected for this episode because they left too
    little elevator authority (:func:`elevator_authority`); 0 when faults came from options."""
    rejected_initial_errors: int = 0
    """Initial errors drawn and rejected because the reference alone would carry the error out
    of the envelope's initial side before the aircraft can respond (``Scenario``); 0 when the
    initial error or state came from options."""

    @property
    def initial_error_rad(self) -> float:
        """e(0) = θ(0) − θr(0)."""
        return self.initial_state[2] - self.reference.evaluate(0.0, self.theta_trim_rad)[0].item()

    def describe(self) -> dict:
        """A JSON-friendly summary (degrees at the edge), as saved next to results."""
        return {
            "scenario": self.scenario,
            "theta_trim_deg": self.theta_trim_rad / DEG,
            "initial_state": list(self.initial_state),
            "initial_error_deg": self.initial_error_rad / DEG,
            "reference": dataclasses.asdict(self.reference),
            "faults": [f.to_dict() for f in self.faults],
            "parameter_scale": dict(zip(COEFFICIENT_NAMES, self.parameter_scale, strict=True)),
            "icing": dataclasses.asdict(self.icing),
            "turbulence": self.turbulence,
            "sensor_noise": self.sensor_noise,
            "duration_s": self.duration_s,
            "rejected_fault_draws": self.rejected_fault_draws,
            "rejected_initial_errors": self.rejected_initial_errors,
        }


def stuck_reachable_range(
    segment: int, delta_trim: float, d: tuple[float, float], act: ActuatorParams, margin_rad: float
) -> tuple[float, float]:
    """Stuck angles of ``segment`` for which the other segment still reaches the trim
    ``delta_trim`` (effective, rad) with ``margin_rad`` of travel to spare on both sides."""
    return S.stuck_range_jit(segment, delta_trim, d[0], d[1], act.min_deflection_rad, act.max_deflection_rad,
                             margin_rad)  # fmt: skip


def elevator_authority(
    faults: tuple[FaultSpec, ...], hold_position_rad: float, d: tuple[float, float], act: ActuatorParams
) -> tuple[float, float]:
    """The effective elevator ``δ = d1 u1 + d2 u2`` [rad] reachable once every fault is in place.

    Each segment contributes ``d_j·h_j·[δ_min, δ_max]`` (h_j the product of its
    loss-of-effectiveness healths) or, once jammed or floating, ``d_j`` times its fixed
    position (a jam without an angle holds where it was: ``hold_position_rad``, the trim).
    """
    fields = np.array([f.fields() for f in faults]).reshape(len(faults), FAULT_FIELDS)
    return S.authority_jit(fields, len(faults), hold_position_rad, d[0], d[1], act.min_deflection_rad,
                           act.max_deflection_rad)  # fmt: skip


Range = tuple[float, float]


@dataclass(frozen=True)
class Scenario:
    """A distribution over episodes.  Ranges are uniform ``(low, high)``; degrees where named.

    Every field is checked when the scenario is built, by one table of rules (:data:`_FIELD_RULES`: type,
    range, finiteness, ``low <= high``) and then the rules that tie fields together
    (:func:`_check_combinations`: faults begin inside the episode, one weight per kind, references the
    observation can carry, ...).  A bad value raises ``ValueError`` naming the field, the value and
    what is allowed; an unknown suite name in :attr:`mixture` raises ``KeyError``.  Lists are kept as
    tuples and numbers as floats, so a scenario rebuilt from its JSON form equals the original.
    """

    name: str
    duration_s: float = 20.0
    """Episode length [s], at least :data:`MIN_DURATION_S` (and beyond the envelope's initial hold)."""
    theta_trim_deg: Range = (-0.5, 2.0)
    initial_error_deg: Range = (-10.0, 10.0)
    initial_error_choices_deg: tuple[float, ...] = ()
    """If given, e(0) is drawn from these values instead of the range."""
    reference_kinds: tuple[str, ...] = ("constant", "sine", "steps", "random")
    reference_amplitude_deg: Range = (0.5, 3.0)
    reference_frequency_rad_s: Range = (0.2, 1.0)
    reference_step_period_s: Range = (6.0, 10.0)
    """Time between the ``steps`` reference's jumps: at least twice the longest rise, so each
    jump is complete and held before the next begins."""
    reference_step_rise_s: Range = (1.5, 3.0)
    """The ``steps`` reference's rise time.  1.5–3 s keeps |θ̈r| ≤ 5.8·Δ/τ² ≈ 15°/s² for the largest
    6° jumps; a 0.5 s rise would demand ~140°/s², beyond what the rate-limited elevator can follow
    inside a ±0.5° envelope (every controller failed those episodes)."""
    fixed_reference: ReferenceSpec | None = None
    fault_count: tuple[int, int] = (0, 0)
    fault_kinds: tuple[str, ...] = ("loe",)
    """The kinds a fault is drawn from (:data:`~otter_gym.faults.FAULT_KINDS`), each once."""
    fault_kind_weights: tuple[int, ...] = ()
    """Relative weights of :attr:`fault_kinds`, whole numbers (empty: equal).  A kind is drawn as
    one integer in ``[0, Σ weights)``, so weights ``(3, 1)`` draw exactly the episodes that
    listing the first kind three times would."""
    fault_onset_s: Range = (2.0, 10.0)
    loe_health: Range = (0.3, 0.9)
    stuck_hold_probability: float = 0.5
    """A drawn jam holds where the surface was at the onset with this probability; otherwise it
    jams at an angle drawn from what :attr:`stuck_angle_margin_deg` allows."""
    stuck_max_offset_deg: float = math.inf
    """A drawn jam's angle lies within this of the trim deflection as well (the literature's jams at small
    deflections): the runaway to a far angle is the transient a tight envelope cannot absorb."""
    stuck_angle_margin_deg: float = 4.0
    """A jam's drawn angle leaves the healthy segment this much travel beyond the trim on both
    sides (:func:`stuck_reachable_range`), at the trim of the episode's start; it is larger than
    :attr:`min_elevator_margin_deg` because the trims the reference and icing later need are
    checked against that one."""
    min_elevator_margin_deg: float = 2.0
    """Drawn fault sets must leave the effective elevator this much room beyond every trim
    the episode needs (over the reference's range, icing at its worst), on both sides;
    others are redrawn.  Why: a jam or float far from trim combined with a loss of
    effectiveness of the other segment can leave no deflection to trim with, or none to
    spare for turbulence and the reference; no controller can fly those (seen in the
    compound suite: a segment jammed at −20° with the other at 33 % health).  On the tuning
    seeds the privileged oracle loses 3 of 400 compound episodes with a margin of 0 (trim
    only) and none with 2°, the value used."""
    range_half_width_deg: Range = (1.0, 3.0)
    """``range``: the half-width of travel left about the surface's position at onset."""
    oscillation_amplitude_deg: Range = (0.5, 2.0)
    """``oscillation``: the limit cycle's amplitude ..."""
    oscillation_frequency_hz: Range = (0.5, 2.0)
    """... and frequency."""
    degraded_rate_deg_s: Range = (10.0, 20.0)
    """``degraded``: the servo's rate limit from the onset on (nominal 40°/s) ..."""
    degraded_time_constant_s: Range = (0.05, 0.1)
    """... and its lag (nominal 20 ms)."""
    cg_shift_mac: Range = (0.05, 0.2)
    """``cg_shift``: how far aft the c.g. moves, in chords (beyond about 0.18 the trimmed aircraft is
    statically unstable; :attr:`max_divergence_rate_s` bounds how much) ..."""
    cg_shift_ramp_s: Range = (2.0, 5.0)
    """... and the time over which it moves (fuel or cargo does not move in an instant)."""
    tail_health: Range = (0.5, 0.8)
    """``tail_damage``: the fraction of the horizontal tail's stiffness, damping and elevator power left."""
    gyro_bias_deg_s: Range = (0.2, 1.0)
    """``gyro_bias``: the bias's magnitude (its sign is drawn)."""
    gyro_drift_deg_s2: Range = (0.02, 0.1)
    """``gyro_drift``: the growth rate of the gyro's bias, from 0 at onset (its sign is drawn)."""
    attitude_bias_deg: Range = (0.2, 0.5)
    """``attitude_bias``: the pitch-attitude bias's magnitude (its sign is drawn)."""
    delay_s: Range = (0.03, 0.1)
    """``delay``: the transport delay of every measurement from the onset on."""
    max_divergence_rate_s: float = 1.0
    """Drawn damage whose aircraft diverges faster than ``e^(rate·t)`` (its least stable mode at the
    operating pitch) is redrawn: a slow divergence is flyable with feedback, one faster than the
    rate-limited elevator can catch is not [1/s]."""
    fixed_faults: tuple[FaultSpec, ...] = ()
    parameter_spread: float = 0.0
    """Each coefficient is scaled by a factor drawn from U(1 − spread, 1 + spread)."""
    icing_severity: Range = (0.0, 0.0)
    icing_ramp_s: float = 60.0
    turbulence: tuple[str, ...] = ("none",)
    sensor_noise: bool = False
    envelope: EnvelopeSpec = field(default_factory=EnvelopeSpec)
    mixture: tuple[tuple[str | Scenario, float], ...] = ()
    """If given, each episode is drawn from one of these scenarios with these weights (with this
    scenario's ``duration_s`` and ``envelope``; its other fields are not used).  An entry is a
    suite name (:data:`SUITES`) or a :class:`Scenario` of your own (the envs also take the dict
    of its fields, as ``env.spec.to_json()`` writes it)."""

    def __post_init__(self) -> None:
        # every field by its rule (_FIELD_RULES: type and range, kept in a normal form: tuples, floats),
        # then the rules that tie fields together (_check_combinations)
        for name, check in _FIELD_RULES.items():
            label = "Scenario.name" if name == "name" else f"Scenario {self.name!r} {name}"
            object.__setattr__(self, name, check(label, getattr(self, name)))
        _check_combinations(self)

    def _draw_fault_kind(self, rng: np.random.Generator, structural_allowed: bool) -> str:
        """One fault kind by :attr:`fault_kind_weights`; only ``loe`` once a jam or float is drawn."""
        weights = self.fault_kind_weights or (1,) * len(self.fault_kinds)
        pairs = [(k, w) for k, w in zip(self.fault_kinds, weights, strict=True) if k == "loe" or structural_allowed]
        draw = int(rng.integers(sum(w for _, w in pairs)))
        for kind, w in pairs:
            if draw < w:
                return kind
            draw -= w
        raise AssertionError("unreachable: the draw is below the weights' sum")

    def sample(
        self, rng: np.random.Generator, params: TwinOtterParams, actuator: ActuatorParams
    ) -> EpisodeSpec:
        """Draw one episode with ``rng`` (the env's ``np_random``); the draw is compiled
        (:func:`otter_gym.sampling.draw_episode_jit`, which lists the order of the draws)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"Scenario.sample needs a numpy.random.Generator (the env's np_random), got "
                             f"{type(rng).__name__}")  # fmt: skip
        tables, names = self.table()
        row = np.empty(S.EPISODE_ROW)
        code, table_row = S.draw_episode_jit(rng, tables, plant_array(params, actuator), row)
        raise_draw_error(code, names[table_row])
        return episode_from_row(row, names)

    def table(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """This scenario as the rows of numbers compiled code draws from (:mod:`otter_gym.sampling`),
        and the name of each row's scenario; row 0 is this one, a mixture's entries follow.

        Every field was checked when the scenario was built; this packs what the draw uses (a range of a
        kind of reference or fault the scenario never draws is left 0).  Built once per object.
        """
        cached = self.__dict__.get("_table")
        if cached is None:
            cached = _scenario_table(self)
            object.__setattr__(self, "_table", cached)  # not a field: equality and asdict ignore it
        return cached


@functools.lru_cache(maxsize=256)
def plant_array(params: TwinOtterParams, actuator: ActuatorParams) -> np.ndarray:
    """The plant facts an episode draw needs, in the layout of :mod:`otter_gym.sampling` (``P_*``)."""
    out = np.concatenate([params.physical_array(), params.coefficient_array(), np.asarray(params.d, dtype=float),
                          [actuator.min_deflection_rad, actuator.max_deflection_rad]])  # fmt: skip
    if out.size != S.PLANT_FIELDS:  # pragma: no cover (a parameter added without the layout)
        raise ImportError("otter_gym.sampling's plant layout does not match TwinOtterParams")
    out.flags.writeable = False
    return out


_DRAW_ERRORS = {
    S.NO_FAULT_SET: f"no fault set in {MAX_FAULT_DRAWS} draws leaves min_elevator_margin_deg of elevator "
                    "authority; widen its fault ranges",
    S.NO_INITIAL_ERROR: f"no initial error in {MAX_FAULT_DRAWS} draws suits its reference",
    S.NO_TRIM: "a drawn operating point or coefficient scale has no trim with positive dynamic pressure; narrow "
               "theta_trim_deg, parameter_spread or the reference amplitude",
    S.NO_FAULT_KIND: "a second fault must be a loss of effectiveness (at most one jam or float per episode), but "
                     "fault_kinds has no 'loe'; lower fault_count or add 'loe'",
}  # fmt: skip


def raise_draw_error(code: int, scenario_name: str) -> None:
    """Raise the ``ValueError`` for a failed draw (code from :func:`otter_gym.sampling.draw_episode_jit`)."""
    if code != S.OK:
        raise ValueError(f"scenario {scenario_name!r}: {_DRAW_ERRORS[int(code)]}")


def _check_reference_rates(sc: Scenario, amp_deg: float, freq: float | None, rise_s: float | None) -> None:
    """Refuse reference ranges whose extremes reach rates the observation could not carry (as
    reference_from_dict refuses a single reference), when the scenario is built, not when drawn:
    ``freq`` is the highest frequency if sines are drawn, ``rise_s`` the shortest rise if steps."""
    a = amp_deg * DEG
    rate = accel = 0.0
    if freq is not None:
        rate, accel = a * freq, a * freq**2
    if rise_s is not None:  # the largest jump is 2A
        rate = max(rate, STEP_PEAK_RATE * 2 * a / rise_s)
        accel = max(accel, STEP_PEAK_ACCEL * 2 * a / rise_s**2)
    if rate > MAX_RATE_RAD_S or accel > MAX_ACCEL_RAD_S2:
        given = [f"reference_amplitude_deg {sc.reference_amplitude_deg}"]
        given += [f"reference_frequency_rad_s {sc.reference_frequency_rad_s}"] if freq is not None else []
        given += [f"reference_step_rise_s {sc.reference_step_rise_s}"] if rise_s is not None else []
        raise ValueError(f"Scenario {sc.name!r}: with {', '.join(given)} its references can reach |θ̇r| {rate:.3g} "
                         f"rad/s and |θ̈r| {accel:.3g} rad/s²; at most {MAX_RATE_RAD_S:g} and {MAX_ACCEL_RAD_S2:g} "
                         "(lower the amplitude or frequency, or lengthen the rise)")  # fmt: skip


_KIND_RANGE_FIELDS = {
    "range_half_width_deg": ("range", "half_range_deg"),
    "oscillation_amplitude_deg": ("oscillation", "amplitude_deg"),
    "oscillation_frequency_hz": ("oscillation", "frequency_hz"),
    "degraded_rate_deg_s": ("degraded", "rate_limit_deg_s"),
    "degraded_time_constant_s": ("degraded", "time_constant_s"),
    "cg_shift_mac": ("cg_shift", "shift_mac"),
    "cg_shift_ramp_s": ("cg_shift", "ramp_s"),
    "tail_health": ("tail_damage", "health"),
    "gyro_bias_deg_s": ("gyro_bias", "bias_deg_s"),
    "gyro_drift_deg_s2": ("gyro_drift", "drift_deg_s2"),
    "attitude_bias_deg": ("attitude_bias", "bias_deg"),
    "delay_s": ("delay", "delay_s"),
}
"""Each kind range of a :class:`Scenario` and the fault parameter it draws (whose bounds it must keep;
a signed parameter's range is of its magnitude)."""
_KIND_RANGE_BOUNDS = {name: (kind, *fault_parameter_bounds(kind, key, magnitude=True))
                      for name, (kind, key) in _KIND_RANGE_FIELDS.items()}  # fmt: skip
if tuple(_KIND_RANGE_FIELDS) != S.KIND_RANGES:  # pragma: no cover
    raise ImportError("otter_gym.scenarios lists other kind ranges than otter_gym.sampling.KIND_RANGES")


def _check_any_kind_counts(sc: Scenario, most: int) -> None:
    """Refuse a ``fault_count`` the kinds cannot fill: one fault per segment, each other kind once."""
    segment_kinds = [k for k in sc.fault_kinds if k in SEGMENT_KINDS]
    damage = [k for k in sc.fault_kinds if k in PLANT_KINDS]
    sensors = len(sc.fault_kinds) - len(segment_kinds) - len(damage)
    room = min(2, len(segment_kinds) and 2) + min(1, len(damage)) + sensors
    if most > min(room, MAX_FAULTS):
        raise ValueError(f"Scenario {sc.name!r}: fault_count {sc.fault_count} asks for up to {most} faults, but its "
                         f"kinds {sc.fault_kinds} hold at most {min(room, MAX_FAULTS)} (one per segment, one "
                         f"structural damage, each sensor kind once, {MAX_FAULTS} in all)")  # fmt: skip


def _faults_drawn(sc: Scenario) -> bool:
    """Whether ``sc`` draws faults (else its fault ranges are never used): no fixed faults and a count above 0."""
    return not sc.fixed_faults and sc.fault_count[1] > 0


def _any_kind_draw(sc: Scenario) -> bool:
    """Whether ``sc``'s faults come from the draw of levels 1 and 2 (any kind, up to MAX_FAULTS), not level 0's."""
    return not set(sc.fault_kinds) <= set(LEVEL0_KINDS) or sc.fault_count[1] > 2


def _table_row(sc: Scenario) -> np.ndarray:
    """One scenario's row of the table (mixture entries not filled in: :func:`_scenario_table` does).

    Every value was checked when ``sc`` was built (:data:`_FIELD_RULES`, :func:`_check_combinations`);
    this only packs it.  A field the draw never reads is left 0, as the rows have always been written.
    """
    t = np.zeros(S.TABLE_ROW)
    t[S.T_DURATION] = sc.duration_s
    t[S.T_TRIM:S.T_TRIM + 2] = sc.theta_trim_deg
    choices = sc.initial_error_choices_deg
    if not choices:  # (with choices the range is not drawn from)
        t[S.T_E0:S.T_E0 + 2] = sc.initial_error_deg
    t[S.T_CHOICES:S.T_CHOICES + len(choices)] = choices
    t[S.T_N_CHOICES] = len(choices)
    kinds = sc.reference_kinds
    t[S.T_REF_KINDS:S.T_REF_KINDS + len(kinds)] = [REFERENCE_KINDS.index(kind) for kind in kinds]
    t[S.T_N_REF_KINDS] = len(kinds)
    if sc.fixed_reference is not None:  # (then no reference range is drawn from)
        t[S.T_FIXED_REF] = 1.0
        t[S.T_REF:S.T_REF + REFERENCE_FIELDS] = sc.fixed_reference.fields()
    else:  # amplitude and frequency are drawn for every kind; the frequency is used by sines only
        t[S.T_AMP:S.T_AMP + 2], t[S.T_FREQ:S.T_FREQ + 2] = sc.reference_amplitude_deg, sc.reference_frequency_rad_s
        if "steps" in kinds:
            t[S.T_PERIOD:S.T_PERIOD + 2] = sc.reference_step_period_s
            t[S.T_RISE:S.T_RISE + 2] = sc.reference_step_rise_s
    t[S.T_FAULT_COUNT:S.T_FAULT_COUNT + 2] = sc.fault_count
    weights = sc.fault_kind_weights or (1,) * len(sc.fault_kinds)
    t[S.T_N_KINDS] = len(sc.fault_kinds)
    for k, (kind, w) in enumerate(zip(sc.fault_kinds, weights, strict=True)):
        t[S.T_KINDS + k], t[S.T_KIND_WEIGHTS + k] = KIND_CODE[kind], w
    fixed, drawn = sc.fixed_faults, _faults_drawn(sc)
    if not fixed:  # (checked against the starting authority even without faults)
        t[S.T_MIN_MARGIN] = sc.min_elevator_margin_deg
    if drawn:
        t[S.T_ONSET:S.T_ONSET + 2] = sc.fault_onset_s
    if drawn and "loe" in sc.fault_kinds:
        t[S.T_HEALTH:S.T_HEALTH + 2] = sc.loe_health
    if drawn and "stuck" in sc.fault_kinds:
        t[S.T_HOLD_P], t[S.T_STUCK_MARGIN] = sc.stuck_hold_probability, sc.stuck_angle_margin_deg
        t[S.T_STUCK_OFFSET] = sc.stuck_max_offset_deg  # (infinite: no bound beyond the margin's)
    any_kind = _any_kind_draw(sc)
    t[S.T_FAULT_DRAW] = S.FAULT_DRAW_ANY if any_kind else S.FAULT_DRAW_LEVEL0
    if drawn and any_kind:
        for k, name in enumerate(S.KIND_RANGES):
            if _KIND_RANGE_BOUNDS[name][0] in sc.fault_kinds:
                t[S.T_KIND_RANGES + 2 * k:S.T_KIND_RANGES + 2 * k + 2] = getattr(sc, name)
        t[S.T_MAX_DIVERGENCE] = sc.max_divergence_rate_s
    for k, f in enumerate(fixed):
        t[S.T_FIXED_FAULTS + FAULT_FIELDS * k:S.T_FIXED_FAULTS + FAULT_FIELDS * (k + 1)] = f.fields()
    t[S.T_N_FIXED_FAULTS] = len(fixed)
    t[S.T_SPREAD] = sc.parameter_spread
    t[S.T_ICING:S.T_ICING + 2] = sc.icing_severity
    t[S.T_ICING_RAMP] = sc.icing_ramp_s
    levels = sc.turbulence
    t[S.T_TURB:S.T_TURB + len(levels)] = [_TURBULENCE_NAMES.index(level) for level in levels]
    t[S.T_N_TURB] = len(levels)
    t[S.T_SENSOR] = sc.sensor_noise
    t[S.T_ENVELOPE:S.T_ENVELOPE + S.ENVELOPE_FIELDS] = _envelope_values(sc.envelope)
    return t


def _envelope_values(env: EnvelopeSpec) -> tuple[float, ...]:
    return tuple(getattr(env, f.name) for f in dataclasses.fields(EnvelopeSpec))


@functools.lru_cache(maxsize=64)
def _envelope_from_values(values: tuple[float, ...]) -> EnvelopeSpec:
    return EnvelopeSpec(**dict(zip((f.name for f in dataclasses.fields(EnvelopeSpec)), values, strict=True)))


def _mixture_entry(sub: str | Scenario) -> Scenario:
    """A mixture entry as a :class:`Scenario` (a name is one of level 0's :data:`SUITES`)."""
    return SUITES[sub] if isinstance(sub, str) else sub


def _scenario_table(top: Scenario) -> tuple[np.ndarray, tuple[str, ...]]:
    scenarios: list[Scenario] = [top]
    rows: list[np.ndarray] = []
    k = 0
    while k < len(scenarios):
        sc = scenarios[k]
        if sc.mixture:
            t = np.zeros(S.TABLE_ROW)
            t[S.T_DURATION] = sc.duration_s
            t[S.T_ENVELOPE:S.T_ENVELOPE + S.ENVELOPE_FIELDS] = _envelope_values(sc.envelope)
            w = np.array([w for _, w in sc.mixture])
            cdf = (w / w.sum()).cumsum()  # as numpy's Generator.choice(p=...) builds it
            cdf /= cdf[-1]
            t[S.T_N_SUBS] = len(sc.mixture)
            for j, (sub, _) in enumerate(sc.mixture):
                t[S.T_SUBS + j] = len(scenarios)
                t[S.T_SUB_CDF + j] = cdf[j]
                scenarios.append(_mixture_entry(sub))
        else:
            t = _table_row(sc)
        rows.append(t)
        k += 1
    table = np.stack(rows)
    table.flags.writeable = False
    return table, tuple(sc.name for sc in scenarios)


def episode_from_row(row: np.ndarray, names: tuple[str, ...]) -> EpisodeSpec:
    """The :class:`EpisodeSpec` of an episode row (:mod:`otter_gym.sampling`'s ``E_*`` layout)."""
    n_faults = int(row[S.E_N_FAULTS])
    faults = tuple(fault_from_fields(row[S.E_FAULTS + FAULT_FIELDS * k:S.E_FAULTS + FAULT_FIELDS * (k + 1)])
                   for k in range(n_faults))  # fmt: skip
    return EpisodeSpec(
        scenario=names[int(row[S.E_SCENARIO])],
        theta_trim_rad=float(row[S.E_THETA_TRIM]),
        initial_state=tuple(float(v) for v in row[S.E_STATE:S.E_STATE + 4]),
        trim_deflection_rad=float(row[S.E_TRIM_DELTA]),
        reference=reference_from_fields(row[S.E_REF:S.E_REF + REFERENCE_FIELDS]),
        faults=faults,
        parameter_scale=tuple(float(v) for v in row[S.E_SCALE:S.E_SCALE + len(COEFFICIENT_NAMES)]),
        icing=IcingSpec(float(row[S.E_ICE_SEV]), float(row[S.E_ICE_RAMP])),
        turbulence=_TURBULENCE_NAMES[int(row[S.E_TURB])],
        sensor_noise=bool(row[S.E_SENSOR]),
        duration_s=float(row[S.E_DURATION]),
        envelope=_envelope_from_values(tuple(float(v) for v in row[S.E_ENVELOPE:S.E_ENVELOPE + S.ENVELOPE_FIELDS])),
        rejected_fault_draws=int(row[S.E_REJECTED_FAULTS]),
        rejected_initial_errors=int(row[S.E_REJECTED_E0]),
    )


def episode_to_row(ep: EpisodeSpec, scenario_index: int, out: np.ndarray) -> None:
    """Write ``ep`` into the episode row ``out`` (the inverse of :func:`episode_from_row`)."""
    out[:] = 0.0
    out[S.E_SCENARIO] = scenario_index
    out[S.E_THETA_TRIM] = ep.theta_trim_rad
    out[S.E_STATE:S.E_STATE + 4] = ep.initial_state
    out[S.E_TRIM_DELTA] = ep.trim_deflection_rad
    out[S.E_INITIAL_ERROR] = ep.initial_error_rad
    out[S.E_REF:S.E_REF + REFERENCE_FIELDS] = ep.reference.fields()
    if len(ep.faults) > MAX_FAULTS:
        raise ValueError(f"at most {MAX_FAULTS} faults per episode, got {len(ep.faults)}")
    out[S.E_N_FAULTS] = len(ep.faults)
    for k, f in enumerate(ep.faults):
        out[S.E_FAULTS + FAULT_FIELDS * k:S.E_FAULTS + FAULT_FIELDS * (k + 1)] = f.fields()
    out[S.E_SCALE:S.E_SCALE + len(COEFFICIENT_NAMES)] = ep.parameter_scale
    out[S.E_ICE_SEV], out[S.E_ICE_RAMP] = ep.icing.severity, ep.icing.ramp_s
    out[S.E_TURB] = _TURBULENCE_NAMES.index(ep.turbulence)
    out[S.E_SENSOR] = ep.sensor_noise
    out[S.E_DURATION] = ep.duration_s
    out[S.E_ENVELOPE:S.E_ENVELOPE + S.ENVELOPE_FIELDS] = _envelope_values(ep.envelope)
    out[S.E_REJECTED_FAULTS], out[S.E_REJECTED_E0] = ep.rejected_fault_draws, ep.rejected_initial_errors


# -- the rules every Scenario is built by ---------------------------------------------------------------

THETA_TRIM_RANGE_DEG = (-3.0, 6.0)
"""Operating pitch angles an option or a scenario may ask for: within it the nominal aircraft trims inside
the travel and the credible airspeed range (above ≈ 9° the nominal model has no trim at all)."""

MIN_DURATION_S = 1.0
"""The shortest episode a :class:`Scenario` may ask for [s].

Why 1 s: the env's control step is at most 0.1 s (100 Hz by default), so this is at least 10 control
steps (100 by default), and it outlasts both the envelope's initial hold (0.5 s, during which the
boundary does not move) and the elevator's ~0.6 s to full travel at its rate limit, so by the end of
the shortest episode a policy has had full authority and the scored boundary has begun to converge.
Anything shorter scores the initial condition, not the controller (``duration_s=1e-9`` was one step).
A single episode may still be cut shorter by the ``duration_s`` reset option (tests use it to reach
episode ends quickly); the scenario is the distribution a benchmark is run on."""

_Check = Callable[[str, Any], Any]
"""One field's rule: ``check(label, value)`` returns the value as the Scenario keeps it (tuples, floats)
or raises ``ValueError`` (``KeyError`` for an unknown suite name) naming ``label``, the value and what
is allowed."""


def _sequence(label: str, value: Any, what: str) -> tuple:
    """``value`` as a tuple if it is a tuple or list; a string (read letter by letter otherwise) is not."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
        raise ValueError(f"{label} must be a tuple (or list) of {what}, got {value!r:.80} ({type(value).__name__})")
    return tuple(value)


def _text() -> _Check:
    def check(label: str, value: Any) -> str:
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"{label} must be a non-empty string, got {value!r:.80} ({type(value).__name__})")
        return value

    return check


def _real(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False, high_open: bool = False,
          unbounded: bool = False) -> _Check:  # fmt: skip
    """A finite real number in the range; with ``unbounded`` also ``math.inf`` (no bound at all)."""

    def check(label: str, value: Any) -> float:
        if unbounded and isinstance(value, (float, np.floating)) and value == math.inf:
            return math.inf
        return check_real(label, value, low, high, low_open=low_open, high_open=high_open)

    return check


def _range(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False) -> _Check:
    """A uniform range: a pair ``(low, high)`` of finite real numbers in the bounds, low <= high."""

    def check(label: str, value: Any) -> tuple[float, float]:
        if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or len(value) != 2:
            raise ValueError(f"{label} must be a (low, high) pair of real numbers in {'(' if low_open else '['}"
                             f"{low:g}, {high:g}], got {value!r:.80}")  # fmt: skip
        lo, hi = (check_real(f"{label}[{k}]", v, low, high, low_open=low_open) for k, v in enumerate(value))
        if lo > hi:
            raise ValueError(f"{label} must have low <= high, got {value!r}")
        return lo, hi

    return check


def _reals(low: float, high: float, most: int) -> _Check:
    """A tuple of at most ``most`` finite real numbers in ``[low, high]``."""

    def check(label: str, value: Any) -> tuple[float, ...]:
        values = _sequence(label, value, f"real numbers in [{low:g}, {high:g}]")
        if len(values) > most:
            raise ValueError(f"{label} has {len(values)} entries; at most {most}")
        return tuple(check_real(f"{label}[{k}]", v, low, high) for k, v in enumerate(values))

    return check


def _names(allowed: tuple[str, ...], least: int, most: int, distinct: str = "") -> _Check:
    """A tuple of ``least`` to ``most`` names from ``allowed``; each once if ``distinct`` (what a repeat is
    called in the message, and what to do instead)."""

    def check(label: str, value: Any) -> tuple[str, ...]:
        names = _sequence(label, value, f"names from {list(allowed)}")
        if not least <= len(names) <= most:
            raise ValueError(f"{label} needs {least} to {most} entries, got {names!r}")
        for k, name in enumerate(names):
            check_name(f"{label}[{k}]", name, allowed)
        if distinct and len(set(names)) != len(names):
            raise ValueError(f"{label} {names} repeats {distinct}")
        return names

    return check


def _whole(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _count_range(most: int) -> _Check:
    """A pair of whole numbers ``0 <= low <= high <= most``."""

    def check(label: str, value: Any) -> tuple[int, int]:
        if not (isinstance(value, (tuple, list)) and len(value) == 2 and all(_whole(c) for c in value)
                and 0 <= value[0] <= value[1] <= most):  # fmt: skip
            raise ValueError(f"{label} must be whole numbers (low, high) with 0 <= low <= high <= {most}, "
                             f"got {value!r:.80}")  # fmt: skip
        return int(value[0]), int(value[1])

    return check


def _weights() -> _Check:
    """A tuple of whole numbers >= 1 (their number is a combination: one per fault kind)."""

    def check(label: str, value: Any) -> tuple[int, ...]:
        weights = _sequence(label, value, "whole numbers >= 1")
        if not all(_whole(w) and w >= 1 for w in weights):
            raise ValueError(f"{label} must be whole numbers >= 1, got {weights!r:.80}")
        return tuple(int(w) for w in weights)

    return check


def _instance(cls: type, optional: bool = False) -> _Check:
    def check(label: str, value: Any) -> Any:
        if not (isinstance(value, cls) or (optional and value is None)):
            article = "an" if cls.__name__[0] in "AEIOU" else "a"
            raise ValueError(f"{label} must be {'None or ' if optional else ''}{article} {cls.__name__}, got "
                             f"{value!r:.80}")  # fmt: skip
        return value

    return check


_WIDE_TRAVEL_RAD = (-math.pi / 2, math.pi / 2)
"""The travel a fixed jam's angle is checked against when the scenario is built (the actuator is the env's,
not the scenario's: this only refuses angles no elevator has)."""


def _fixed_faults() -> _Check:
    """At most :data:`MAX_FAULTS` :class:`FaultSpec`, each one ``reset(options={"faults": ...})`` would accept."""

    def check(label: str, value: Any) -> tuple[FaultSpec, ...]:
        faults = _sequence(label, value, f"at most {MAX_FAULTS} FaultSpec")
        if len(faults) > MAX_FAULTS:
            raise ValueError(f"{label} has {len(faults)} faults; at most {MAX_FAULTS}")
        for k, f in enumerate(faults):
            _instance(FaultSpec)(f"{label}[{k}]", f)
            try:  # the dict form's checks (kind, segment, onset, each kind's parameters); f itself is kept
                fault_from_dict(f.to_dict(), _WIDE_TRAVEL_RAD)
            except (ValueError, KeyError, TypeError) as e:
                raise ValueError(f"{label}[{k}] {f!r:.120}: {e}") from None
        return faults

    return check


def _mixture() -> _Check:
    """At most :data:`~otter_gym.sampling.MAX_MIXTURE` (suite name or Scenario, weight > 0) pairs."""

    def check(label: str, value: Any) -> tuple[tuple[str | Scenario, float], ...]:
        pairs = _sequence(label, value, "(scenario, weight) pairs")
        if len(pairs) > S.MAX_MIXTURE:
            raise ValueError(f"{label} has {len(pairs)} entries; a mixture has at most {S.MAX_MIXTURE}")
        entries = []
        for k, pair in enumerate(pairs):
            if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
                raise ValueError(f"{label}[{k}] must be a (scenario, weight) pair, got {pair!r:.80}")
            sub, weight = pair
            if isinstance(sub, str):
                known = globals().get("SUITES")  # None while the module builds SUITES itself
                if known is not None and sub not in known:
                    raise KeyError(f"{label}[{k}]: unknown suite {sub!r}; known: {sorted(known)}, or give a Scenario")
            elif not isinstance(sub, Scenario):
                raise ValueError(f"{label}[{k}] must name a suite or be a Scenario, got {sub!r:.80}")
            entries.append((sub, check_real(f"{label}[{k}] weight", weight, 0.0, low_open=True)))
        return tuple(entries)

    return check


_FIELD_RULES: dict[str, _Check] = {
    "name": _text(),
    "duration_s": _real(MIN_DURATION_S, MAX_TIME_S),
    "theta_trim_deg": _range(*THETA_TRIM_RANGE_DEG),
    "initial_error_deg": _range(-MAX_INITIAL_ERROR_DEG, MAX_INITIAL_ERROR_DEG),
    "initial_error_choices_deg": _reals(-MAX_INITIAL_ERROR_DEG, MAX_INITIAL_ERROR_DEG, S.MAX_CHOICES),
    "reference_kinds": _names(REFERENCE_KINDS, 1, S.MAX_LIST),
    "reference_amplitude_deg": _range(0.0, MAX_EXCURSION_DEG),
    "reference_frequency_rad_s": _range(0.0, 5.0),
    "reference_step_period_s": _range(0.0, 1e3),
    "reference_step_rise_s": _range(0.05, 10.0),
    "fixed_reference": _instance(ReferenceSpec, optional=True),
    "fault_count": _count_range(MAX_FAULTS),
    "fault_kinds": _names(FAULT_KINDS, 0, len(FAULT_KINDS), distinct="a kind; give fault_kind_weights instead"),
    "fault_kind_weights": _weights(),
    "fault_onset_s": _range(0.0, MAX_TIME_S),
    "loe_health": _range(0.0, 1.0, low_open=True),
    "stuck_hold_probability": _real(0.0, 1.0),
    "stuck_max_offset_deg": _real(0.0, low_open=True, unbounded=True),
    "stuck_angle_margin_deg": _real(0.0),
    "min_elevator_margin_deg": _real(0.0),
    **{name: _range(low, high, low_open=low_open) for name, (_, low, high, low_open) in _KIND_RANGE_BOUNDS.items()},
    "max_divergence_rate_s": _real(0.0, low_open=True),
    "fixed_faults": _fixed_faults(),
    "parameter_spread": _real(0.0, 1.0, high_open=True),
    "icing_severity": _range(0.0, 0.5),
    "icing_ramp_s": _real(0.0, low_open=True),
    "turbulence": _names(_TURBULENCE_NAMES, 1, S.MAX_LIST),
    "sensor_noise": check_flag,
    "envelope": _instance(EnvelopeSpec),
    "mixture": _mixture(),
}
"""Every :class:`Scenario` field and its rule, applied in this order when a scenario is built (the name first,
since the other messages name the scenario).  In words: ``name`` a non-empty string; ``duration_s`` in
[:data:`MIN_DURATION_S`, ``MAX_TIME_S``]; each ``(low, high)`` range finite, ordered and inside its bounds
(``theta_trim_deg`` within :data:`THETA_TRIM_RANGE_DEG`, ``initial_error_deg`` and its choices within
±``MAX_INITIAL_ERROR_DEG``, ``loe_health`` in (0, 1], each kind range within the bounds of the fault
parameter it draws, ...); the name lists from their vocabularies (``fault_kinds`` each kind once);
``fault_count`` whole numbers up to ``MAX_FAULTS``; ``fixed_faults`` valid :class:`FaultSpec`;
``envelope`` an :class:`EnvelopeSpec`; ``mixture`` (suite or Scenario, weight > 0) pairs.  The rules that
tie fields together are :func:`_check_combinations`'s."""
if set(_FIELD_RULES) != {f.name for f in dataclasses.fields(Scenario)}:  # pragma: no cover
    raise ImportError("otter_gym.scenarios: every Scenario field needs a rule in _FIELD_RULES (and only those)")


def _mixture_leaves(sc: Scenario) -> list[Scenario]:
    """The scenarios a mixture draws its episodes from, nested mixtures opened (names resolved once SUITES exists)."""
    known = globals().get("SUITES")
    leaves: list[Scenario] = []
    for sub, _ in sc.mixture:
        if isinstance(sub, str):
            if known is None:  # (SUITES' own mixture, of suites already checked)
                continue
            sub = known[sub]
        leaves.extend(_mixture_leaves(sub) if sub.mixture else [sub])
    return leaves


def _check_onsets(sc: Scenario, duration_s: float, what: str) -> None:
    """Refuse faults that would begin after an episode of ``duration_s`` has ended: they never happen."""
    if _faults_drawn(sc) and sc.fault_onset_s[1] >= duration_s:
        raise ValueError(f"{what}: fault_onset_s {sc.fault_onset_s} must lie inside the episode (high < duration_s "
                         f"{duration_s:g} s): a fault drawn later never happens")  # fmt: skip
    for k, f in enumerate(sc.fixed_faults):
        if f.onset_s >= duration_s:
            raise ValueError(f"{what}: fixed_faults[{k}] begins at onset_s {f.onset_s:g} s, not inside the episode "
                             f"(duration_s {duration_s:g} s)")  # fmt: skip


def _check_combinations(sc: Scenario) -> None:
    """The rules that tie a scenario's fields together (each field's own are :data:`_FIELD_RULES`').

    The episode outlasts the envelope's initial hold; faults begin inside the episode (a mixture's
    entries are drawn with the mixture's duration); one weight per fault kind; faults drawn need a
    kind and a count the kinds can hold; drawn references within the rates the observation carries
    (sines: a ``random`` reference's lowest frequency at least 0.01 rad/s; steps: each jump complete
    before the next).  What the draw never uses (the fault ranges without drawn faults, the reference
    ranges beside a fixed reference, a mixture's own fault and reference fields) is not tied to anything.
    """
    what = f"Scenario {sc.name!r}"
    if sc.duration_s <= sc.envelope.initial_hold_s:
        raise ValueError(f"{what}: duration_s {sc.duration_s:g} s must exceed the envelope's initial_hold_s "
                         f"{sc.envelope.initial_hold_s:g} s (before it the boundary does not move)")  # fmt: skip
    if sc.mixture:
        for leaf in _mixture_leaves(sc):
            _check_onsets(leaf, sc.duration_s, f"{what}: its mixture entry {leaf.name!r}")
        return
    _check_onsets(sc, sc.duration_s, what)
    kinds, weights = sc.fault_kinds, sc.fault_kind_weights
    if weights and len(weights) != len(kinds):
        raise ValueError(f"{what}: fault_kind_weights {weights} must have one whole number per fault kind {kinds}")
    if _faults_drawn(sc) and not kinds:
        raise ValueError(f"{what}: fault_count {sc.fault_count} draws faults, but fault_kinds names no kind")
    if _faults_drawn(sc) and _any_kind_draw(sc):
        _check_any_kind_counts(sc, sc.fault_count[1])
    if sc.fixed_reference is not None:
        return
    ref_kinds = set(sc.reference_kinds)
    sines, steps = bool({"sine", "random"} & ref_kinds), "steps" in ref_kinds
    freq, rise, period = sc.reference_frequency_rad_s, sc.reference_step_rise_s, sc.reference_step_period_s
    if "random" in ref_kinds and freq[0] < 0.01:
        raise ValueError(f"{what}: reference_frequency_rad_s {freq} must start at 0.01 rad/s or above for the "
                         "'random' reference (a sum of sines)")  # fmt: skip
    if steps and period[0] < 2 * rise[1]:
        raise ValueError(f"{what}: reference_step_period_s {period} must be at least twice the longest "
                         f"reference_step_rise_s {rise}")  # fmt: skip
    _check_reference_rates(sc, sc.reference_amplitude_deg[1], freq[1] if sines else None, rise[0] if steps else None)


_PAPER_TRIM_DEG = -0.54  # the trim at α = 2.0° (docs/MODEL.md trim table)
PAPER_OFFSETS_DEG: tuple[float, ...] = (-15.0, -7.0, -3.0, 2.0, 5.0, 8.0)
"""The paper's six initial pitch errors x3(0) − θr(0) [deg] (minus signs restored, docs/CONTROLLER.md §8)."""

SUITES: dict[str, Scenario] = {
    "paper": Scenario(
        name="paper",
        theta_trim_deg=(_PAPER_TRIM_DEG, _PAPER_TRIM_DEG),
        initial_error_choices_deg=PAPER_OFFSETS_DEG,
        fixed_reference=ReferenceSpec("sine", 0.0, ((1.2 * DEG, 0.5, 0.0),)),
        fixed_faults=(FaultSpec(0, "loe", 3.0, 0.7),),
    ),
    "nominal": Scenario(name="nominal"),
    "loe": Scenario(name="loe", fault_count=(1, 2), fault_kinds=("loe",)),
    "stuck": Scenario(name="stuck", fault_count=(1, 1), fault_kinds=("stuck", "float"),
                      fault_kind_weights=(3, 1)),
    "compound": Scenario(
        name="compound",
        initial_error_deg=(-20.0, 20.0),
        fault_count=(1, 2),
        fault_kinds=("loe", "stuck", "float"),
        parameter_spread=0.2,
        icing_severity=(0.0, 0.3),
        turbulence=("moderate",),
        sensor_noise=True,
    ),
    "standard": Scenario(
        name="standard",
        mixture=(("nominal", 0.25), ("loe", 0.25), ("stuck", 0.2), ("compound", 0.3)),
    ),
}


def get_scenario(scenario: str | Scenario) -> Scenario:
    """A suite by name (``KeyError`` listing the known ones) or a :class:`Scenario` as is."""
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, str):
        raise ValueError(f"scenario must be a suite name {sorted(SUITES)} or a Scenario, got {scenario!r}")
    if scenario not in SUITES:
        raise KeyError(f"unknown scenario {scenario!r}; known: {sorted(SUITES)}")
    return SUITES[scenario]


OPTION_KEYS = (
    "initial_state",
    "initial_error_deg",
    "faults",
    "reference",
    "turbulence",
    "sensor_noise",
    "parameter_scale",
    "icing",
    "theta_trim_deg",
    "duration_s",
)
"""Keys accepted by ``reset(options=...)``."""


MAX_PARAMETER_SCALE = 3.0
"""Largest factor an option may apply to a coefficient (a threefold error is far beyond any
identification error; the trim check refuses whatever cannot be flown below it)."""
MAX_INITIAL_PITCH_RATE = 1.0
"""|q(0)| allowed in ``initial_state`` [rad/s] (57°/s: beyond it the aircraft is not flying)."""


def _opt_duration(value, max_duration_s: float) -> dict:
    return {"duration_s": check_real("option 'duration_s' [s]", value, 0.0, max_duration_s, low_open=True)}


def _opt_turbulence(value, _) -> dict:
    return {"turbulence": check_name("option 'turbulence'", value, tuple(TURBULENCE_LEVELS))}


def _opt_sensor_noise(value, _) -> dict:
    return {"sensor_noise": check_flag("option 'sensor_noise'", value)}


def _opt_icing(value, _) -> dict:
    if not isinstance(value, dict) or set(value) - {"severity", "ramp_s"}:
        raise ValueError(f"option 'icing' must be a dict with keys 'severity', 'ramp_s', got {value!r}")
    return {"icing": IcingSpec(check_real("option 'icing' severity", value.get("severity", 0.0), 0.0, 0.5),
                               check_real("option 'icing' ramp_s", value.get("ramp_s", 60.0), 0.0,
                                          low_open=True))}  # fmt: skip


def _opt_parameter_scale(value, _) -> dict:
    # the option replaces the drawn scale whole: coefficients it does not name get 1.0
    if not isinstance(value, dict):
        raise ValueError(f"option 'parameter_scale' must be a dict name -> factor, got {value!r}")
    bad = set(value) - set(COEFFICIENT_NAMES)
    if bad:
        raise KeyError(f"unknown coefficient(s) {sorted(bad, key=str)} in 'parameter_scale'; "
                       f"known: {list(COEFFICIENT_NAMES)}")  # fmt: skip
    scale = [1.0] * len(COEFFICIENT_NAMES)
    for name, factor in value.items():
        scale[COEFFICIENT_NAMES.index(name)] = check_real(f"parameter_scale[{name!r}]", factor, 0.0,
                                                          MAX_PARAMETER_SCALE, low_open=True)  # fmt: skip
    return {"parameter_scale": tuple(scale)}


def _opt_theta_trim(value, _) -> dict:
    return {"theta_trim_rad": check_real("option 'theta_trim_deg'", value, *THETA_TRIM_RANGE_DEG) * DEG}


_OPTION_VALIDATORS = {
    "duration_s": _opt_duration,
    "turbulence": _opt_turbulence,
    "sensor_noise": _opt_sensor_noise,
    "icing": _opt_icing,
    "parameter_scale": _opt_parameter_scale,
    "theta_trim_deg": _opt_theta_trim,
}
"""Options that stand alone: key → ``validator(value, max_duration_s) -> EpisodeSpec changes``.
The others (``reference``, ``initial_error_deg``, ``initial_state``, ``faults``) depend on the
trim or on each other and are applied after these by :func:`apply_options`."""


def _initial_state(value, theta_r0: float, limits: LossOfControlLimits) -> tuple[float, float, float, float]:
    x = check_real_array("option 'initial_state' [V, alpha, theta, q] (SI)", value, shape=(4,))
    V, a, th, q = (float(v) for v in x)
    check_real("initial_state V [m/s]", V, limits.min_airspeed_mps, limits.max_airspeed_mps)
    check_real("initial_state alpha [rad]", a, limits.min_alpha_deg * DEG, limits.max_alpha_deg * DEG)
    check_real("initial_state theta − θr(0) [rad]", th - theta_r0, -MAX_INITIAL_ERROR_DEG * DEG,
               MAX_INITIAL_ERROR_DEG * DEG)  # fmt: skip
    check_real("initial_state q [rad/s]", q, -MAX_INITIAL_PITCH_RATE, MAX_INITIAL_PITCH_RATE)
    return V, a, th, q


def _check_trim(tr, theta_trim: float, options: dict, actuator: ActuatorParams, limits: LossOfControlLimits) -> None:
    """Refuse options whose aircraft cannot be trimmed inside the travel and the credible region.

    The episode starts trimmed with its true coefficients; a ``parameter_scale`` (or an
    operating pitch) for which that trim needs a deflection beyond the stops, or lies outside
    the credible airspeed / angle-of-attack range, describes no aircraft the model can fly.
    """
    problems = []
    if not actuator.min_deflection_rad <= tr.delta <= actuator.max_deflection_rad:
        problems.append(f"elevator {tr.delta / DEG:.3g}° beyond the travel "
                        f"[{actuator.min_deflection_rad / DEG:g}, {actuator.max_deflection_rad / DEG:g}]°")  # fmt: skip
    if not limits.min_airspeed_mps < tr.V < limits.max_airspeed_mps:
        problems.append(f"airspeed {tr.V:.4g} m/s outside ({limits.min_airspeed_mps:g}, {limits.max_airspeed_mps:g})")
    if not limits.min_alpha_deg * DEG < tr.alpha < limits.max_alpha_deg * DEG:
        problems.append(f"angle of attack {tr.alpha / DEG:.3g}° outside "
                        f"({limits.min_alpha_deg:g}, {limits.max_alpha_deg:g})°")  # fmt: skip
    if problems:
        given = {k: options[k] for k in ("parameter_scale", "theta_trim_deg") if k in options}
        raise ValueError(f"no flyable trim at θ_trim = {theta_trim / DEG:.3g}° with {given or 'the drawn episode'}: "
                         + "; ".join(problems))


def apply_options(
    episode: EpisodeSpec,
    options: dict | None,
    rng: np.random.Generator,
    params: TwinOtterParams,
    actuator: ActuatorParams,
    limits: LossOfControlLimits,
    max_duration_s: float,
) -> EpisodeSpec:
    """Override fields of a sampled episode with ``reset`` options (docs/API.md), validating each.

    Each option replaces the drawn value whole: ``faults`` replaces the drawn faults (``[]``
    for none), ``parameter_scale`` the drawn coefficient errors (unnamed coefficients get 1.0).
    Options are applied after the draw, so an episode's random stream is the same with or
    without them.
    """
    if options is None:
        return episode
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be None or a dict, got {options!r:.80} ({type(options).__name__})")
    unknown = set(options) - set(OPTION_KEYS)
    if unknown:
        raise KeyError(f"unknown reset option(s) {sorted(unknown, key=str)}; allowed: {list(OPTION_KEYS)}")
    if not options:
        return episode
    if "initial_state" in options and "initial_error_deg" in options:
        raise ValueError("give at most one of the options 'initial_state' and 'initial_error_deg'")
    changes: dict = {}
    for key, validate in _OPTION_VALIDATORS.items():
        if key in options:
            changes.update(validate(options[key], max_duration_s))
    theta_trim = changes.get("theta_trim_rad", episode.theta_trim_rad)
    if "reference" in options:
        changes["reference"] = reference_from_dict(options["reference"], rng)
    reference = changes.get("reference", episode.reference)

    # the aircraft starts trimmed (true coefficients) unless an explicit state is given
    scale = changes.get("parameter_scale", episode.parameter_scale)
    tr = trim_scaled(theta_trim, params, np.asarray(scale))
    _check_trim(tr, theta_trim, options, actuator, limits)
    theta_r0 = reference.evaluate(0.0, theta_trim)[0].item()
    e0 = episode.initial_error_rad
    if "initial_error_deg" in options:
        e0 = check_real("option 'initial_error_deg'", options["initial_error_deg"], -MAX_INITIAL_ERROR_DEG,
                        MAX_INITIAL_ERROR_DEG) * DEG  # fmt: skip
    state = (tr.V, tr.alpha, theta_r0 + e0, 0.0)
    if "initial_state" in options:
        state = _initial_state(options["initial_state"], theta_r0, limits)
    changes["initial_state"] = tuple(float(s) for s in state)
    changes["trim_deflection_rad"] = tr.delta
    if "faults" in options:
        fl = options["faults"]
        if not isinstance(fl, (list, tuple)):
            raise ValueError(f"option 'faults' must be a list of fault dicts, got {fl!r}")
        if len(fl) > MAX_FAULTS:
            raise ValueError(f"at most {MAX_FAULTS} faults per episode, got {len(fl)}")
        travel = (actuator.min_deflection_rad, actuator.max_deflection_rad)
        changes["faults"] = tuple(fault_from_dict(f, travel) for f in fl)
        changes["rejected_fault_draws"] = 0  # the user's faults replace the drawn ones
    if "initial_error_deg" in options or "initial_state" in options:
        changes["rejected_initial_errors"] = 0
    return dataclasses.replace(episode, **changes)
