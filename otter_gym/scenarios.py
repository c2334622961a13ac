"""Scenarios: distributions over episodes, the named suites, and ``reset`` options.

A :class:`Scenario` describes how episodes are drawn (operating point, initial tracking
error, reference, faults, parameter uncertainty and drift, turbulence, sensor noise) and the
scored envelope (:class:`EnvelopeSpec`, ``docs/SCORING.md``).  ``Scenario.sample``
turns it into a concrete :class:`EpisodeSpec` using only the generator it is given (the env's
``np_random``), and :func:`apply_options` overrides fields of that episode from the
``reset(options=...)`` dict of ``docs/API.md``.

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
import math
from dataclasses import dataclass, field

import numpy as np

from .disturbances import ICING_COEFFICIENTS, TURBULENCE_LEVELS, IcingSpec
from .dynamics import COEFFICIENT_NAMES, ActuatorParams, TwinOtterParams, trim_scaled
from .faults import FAULT_KINDS, MAX_FAULTS, FaultSpec, fault_from_dict
from .references import ReferenceSpec, reference_from_dict
from .units import DEG
from .validation import check_flag, check_name, check_real, check_real_array

__all__ = [
    "OPTION_KEYS",
    "PAPER_OFFSETS_DEG",
    "SUITES",
    "EnvelopeSpec",
    "EpisodeSpec",
    "LossOfControlLimits",
    "Scenario",
    "apply_options",
    "elevator_authority",
    "get_scenario",
    "stuck_reachable_range",
]

MAX_INITIAL_ERROR_DEG = 30.0
MAX_FAULT_DRAWS = 1000
"""Draws (fault sets, initial errors) for one episode before the generator gives up: a
scenario that cannot produce a flyable episode is a configuration error, raised as such."""
INITIAL_RESPONSE_S = 0.2
"""Time the aircraft, starting at rest with a rate-limited elevator, needs before its pitch
rate follows a command (q̇ ≈ 10 rad/s² per rad of elevator at 40°/s: ~2°/s after 0.2 s)."""
_INITIAL_RESPONSE_TIMES = np.linspace(0.0, INITIAL_RESPONSE_S, 9)  # where the drift is checked


_HOLD_FIELDS = ("initial_hold_s", "fault_hold_s")  # the only EnvelopeSpec fields that may be 0


@dataclass(frozen=True)
class EnvelopeSpec:
    """The scored error envelope (docs/SCORING.md); the same for every policy.

    ``upper(t) = w + η̄(t)``, ``lower(t) = −(w + η̲(t))`` with the fixed-time boundary of
    docs/CONTROLLER.md §1 (p ≡ 1, ᾱ = α̲ = w, exponents (3/2, 1/2), closed form in
    :func:`otter_gym.performance.fixed_time_decay_closed_form`).
    """

    final_half_width_deg: float = 0.5
    """w: final half-width of each side."""
    initial_fraction: float = 0.8
    """κ: e(0) starts at this fraction of its side, so the side's initial half-width is |e(0)|/κ."""
    initial_other_side_deg: float = 2.0
    """Initial half-width of the side opposite e(0) (at least w)."""
    settle_s: float = 8.0
    """Uniform settling-time bound of the initial boundary (from any e(0))."""
    fault_half_width_deg: float = 2.0
    """At each fault onset each side widens to at least this half-width ..."""
    fault_hold_s: float = 0.5
    """... holds that width this long after the onset (the post-fault hold) ..."""
    fault_settle_s: float = 6.0
    """... and returns to w within this time of the onset (uniform bound, hold included)."""
    knee_deg: float = 1.5
    """η at which the fast and the finite-time terms of the decay are equal (shape)."""
    initial_hold_s: float = 0.5
    """The initial boundary stays at its initial width this long before it starts to converge.

    Why: the aircraft starts with q = 0 and the elevator needs ~0.6 s at the 40°/s rate
    limit to reach full travel.  A boundary that starts shrinking at t = 0 (≈ 27°/s for
    e(0) = −15°) cannot be met by any policy for |e(0)| ≳ 11° — not even full deflection
    from t = 0 (worst margin 1.10 at 15°, 1.23 at 20°).  0.5 s (about the elevator's time to
    full travel) makes the start feasible for every admissible |e(0)| ≤ 30° (0.3 s fails at
    30°: margin 1.01 to 1.07; tests/test_env.py) and leaves the 8 s convergence bound intact."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or f.name in _HOLD_FIELDS)):
                raise ValueError(f"EnvelopeSpec.{f.name} must be a finite number > 0, got {v!r}")
        if not 0 <= self.initial_hold_s < self.settle_s:
            raise ValueError(f"EnvelopeSpec.initial_hold_s must be in [0, settle_s), got {self.initial_hold_s}")
        if not 0 <= self.fault_hold_s < self.fault_settle_s:
            raise ValueError(f"EnvelopeSpec.fault_hold_s must be in [0, fault_settle_s), got {self.fault_hold_s}")
        if not self.initial_fraction < 1:
            raise ValueError(f"EnvelopeSpec.initial_fraction must be < 1, got {self.initial_fraction}")

    def describe(self) -> str:
        """The envelope in words, built from the fields (the benchmark header states it)."""
        return (
            f"final half-width ±{self.final_half_width_deg:g}° each side; initially |e(0)|/{self.initial_fraction:g}"
            f" on the side of e(0) and the larger of {self.initial_other_side_deg:g}° and the final width on the"
            f" other, held for {self.initial_hold_s:g} s, then converging in fixed time within {self.settle_s:g} s"
            f" of t = 0; at each fault onset each side widens to at least {self.fault_half_width_deg:g}°, holds"
            f" that width for {self.fault_hold_s:g} s and returns to the final width within"
            f" {self.fault_settle_s:g} s of the onset"
        )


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
    dj, do = d[segment], d[1 - segment]
    lo = (delta_trim * sum(d) - do * (act.max_deflection_rad - margin_rad)) / dj
    hi = (delta_trim * sum(d) - do * (act.min_deflection_rad + margin_rad)) / dj
    return max(lo, act.min_deflection_rad), min(hi, act.max_deflection_rad)


def elevator_authority(
    faults: tuple[FaultSpec, ...], hold_position_rad: float, d: tuple[float, float], act: ActuatorParams
) -> tuple[float, float]:
    """The effective elevator ``δ = d1 u1 + d2 u2`` [rad] reachable once every fault is in place.

    Each segment contributes ``d_j·h_j·[δ_min, δ_max]`` (h_j the product of its
    loss-of-effectiveness healths) or, once jammed or floating, ``d_j`` times its fixed
    position (a jam without an angle holds where it was: ``hold_position_rad``, the trim).
    """
    lo = hi = 0.0
    for seg in (0, 1):
        gain, fixed = 1.0, None
        for f in sorted((f for f in faults if f.segment == seg), key=lambda f: f.onset_s):
            if f.kind == "loe":
                gain *= f.health
                fixed = None if fixed is None else fixed * f.health
            elif f.kind == "stuck":
                gain, fixed = 0.0, hold_position_rad if f.angle_rad is None else f.angle_rad
            else:
                gain, fixed = 0.0, 0.0
        base = fixed if fixed is not None else 0.0
        lo += d[seg] * (base + gain * act.min_deflection_rad)
        hi += d[seg] * (base + gain * act.max_deflection_rad)
    return lo, hi


Range = tuple[float, float]


@dataclass(frozen=True)
class Scenario:
    """A distribution over episodes.  Ranges are uniform ``(low, high)``; degrees where named."""

    name: str
    duration_s: float = 20.0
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
        self._check_fault_kinds()
        if not self.mixture:
            return
        if not isinstance(self.mixture, (tuple, list)):
            raise ValueError(f"Scenario.mixture must be a tuple of (scenario, weight) pairs, got {self.mixture!r}")
        entries = []
        for k, pair in enumerate(self.mixture):
            if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
                raise ValueError(f"Scenario.mixture[{k}] must be a (scenario, weight) pair, got {pair!r}")
            sub, weight = pair
            if isinstance(sub, str):
                known = globals().get("SUITES")  # None while the module builds SUITES itself
                if known is not None and sub not in known:
                    raise KeyError(f"Scenario.mixture[{k}]: unknown suite {sub!r}; known: {sorted(known)}, "
                                   "or give a Scenario")  # fmt: skip
            elif not isinstance(sub, Scenario):
                raise ValueError(f"Scenario.mixture[{k}] must name a suite or be a Scenario, got {sub!r}")
            weight = check_real(f"Scenario.mixture[{k}] weight", weight, 0.0)
            if weight <= 0:
                raise ValueError(f"Scenario.mixture[{k}] weight must be > 0, got {weight}")
            entries.append((sub, weight))
        object.__setattr__(self, "mixture", tuple(entries))

    def _check_fault_kinds(self) -> None:
        kinds, weights = tuple(self.fault_kinds), tuple(self.fault_kind_weights)
        for kind in kinds:
            check_name(f"Scenario {self.name!r} fault_kinds entry", kind, FAULT_KINDS)
        if len(set(kinds)) != len(kinds):
            raise ValueError(f"Scenario {self.name!r}: fault_kinds {kinds} repeats a kind; "
                             "give fault_kind_weights instead")  # fmt: skip
        if weights and len(weights) != len(kinds):
            raise ValueError(f"Scenario {self.name!r}: fault_kind_weights {weights} must have one whole "
                             f"number per fault kind {kinds}")  # fmt: skip
        for w in weights:
            if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1:
                raise ValueError(f"Scenario {self.name!r}: fault_kind_weights must be whole numbers >= 1, "
                                 f"got {weights}")  # fmt: skip
        object.__setattr__(self, "fault_kinds", kinds)
        object.__setattr__(self, "fault_kind_weights", tuple(int(w) for w in weights))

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
        """Draw one episode with ``rng`` (the env's ``np_random``)."""
        if self.mixture:
            subs = [sub for sub, _ in self.mixture]
            w = np.array([w for _, w in self.mixture])
            pick = subs[int(rng.choice(len(subs), p=w / w.sum()))]
            # a mixture's own duration and envelope apply to every episode it draws
            ep = (SUITES[pick] if isinstance(pick, str) else pick).sample(rng, params, actuator)
            return dataclasses.replace(ep, duration_s=self.duration_s, envelope=self.envelope)
        theta_trim = rng.uniform(*self.theta_trim_deg) * DEG
        reference = self.fixed_reference or self._sample_reference(rng)
        e0, rejected_e0 = self._sample_initial_error(rng, reference)
        scale = np.ones(len(COEFFICIENT_NAMES))
        if self.parameter_spread > 0:
            scale = rng.uniform(1 - self.parameter_spread, 1 + self.parameter_spread, size=scale.size)
        icing = IcingSpec(float(rng.uniform(*self.icing_severity)), self.icing_ramp_s)
        turbulence = str(self.turbulence[int(rng.integers(len(self.turbulence)))])
        tr = trim_scaled(theta_trim, params, scale)
        rejected = 0
        if self.fixed_faults:
            faults = list(self.fixed_faults)
        else:
            needed = self._trim_range(theta_trim, reference, icing, params, scale)
            margin = self.min_elevator_margin_deg * DEG
            for rejected in range(MAX_FAULT_DRAWS):  # noqa: B007 (the count is reported)
                faults = self._sample_faults(rng, params, actuator, tr.delta)
                lo, hi = elevator_authority(tuple(faults), tr.delta, params.d, actuator)
                if lo + margin <= needed[0] and needed[1] <= hi - margin:
                    break
            else:
                raise ValueError(
                    f"scenario {self.name!r}: no fault set in {MAX_FAULT_DRAWS} draws leaves "
                    f"{self.min_elevator_margin_deg}° of elevator authority; widen its fault ranges"
                )
        theta0 = reference.evaluate(0.0, theta_trim)[0].item() + e0
        return EpisodeSpec(
            scenario=self.name,
            theta_trim_rad=float(theta_trim),
            initial_state=(tr.V, tr.alpha, float(theta0), 0.0),
            trim_deflection_rad=tr.delta,
            reference=reference,
            faults=tuple(faults),
            parameter_scale=tuple(float(s) for s in scale),
            icing=icing,
            turbulence=turbulence,
            sensor_noise=self.sensor_noise,
            duration_s=self.duration_s,
            envelope=self.envelope,
            rejected_fault_draws=rejected,
            rejected_initial_errors=rejected_e0,
        )

    def _sample_initial_error(self, rng: np.random.Generator, reference: ReferenceSpec) -> tuple[float, int]:
        """e(0) [rad] and how many draws were rejected.

        The aircraft starts at rest (q = 0) and its rate-limited elevator needs about
        :data:`INITIAL_RESPONSE_S` to build up a pitch rate, while the envelope's initial
        side is only |e(0)|/κ.  A draw whose error the reference alone would carry beyond
        that side within that time (e(t) = e(0) − (θr(t) − θr(0)) with θ held) cannot be met
        by any controller (seen: e(0) = −0.69°, θ̇r(0) = 2.3°/s), so it is drawn again.
        """
        r = reference.evaluate(_INITIAL_RESPONSE_TIMES)[0]
        drift = r - r[0]
        kappa = self.envelope.initial_fraction
        w = self.envelope.final_half_width_deg * DEG
        for rejected in range(MAX_FAULT_DRAWS):
            if self.initial_error_choices_deg:
                e0 = float(rng.choice(self.initial_error_choices_deg)) * DEG
            else:
                e0 = float(rng.uniform(*self.initial_error_deg)) * DEG
            side = max(abs(e0) / kappa, w)
            held = e0 - drift  # the error if the aircraft could not respond at all
            if not np.any(np.sign(e0 or 1.0) * held >= side):
                return e0, rejected
        raise ValueError(f"scenario {self.name!r}: no initial error in {MAX_FAULT_DRAWS} draws suits its reference")

    def _trim_range(self, theta_trim, reference, icing, params, scale) -> tuple[float, float]:
        """Lowest and highest trim deflection [rad] over the reference's pitch range, with
        and without the icing reached at the end of the episode (trim is monotone in θ)."""
        excursion = reference.max_excursion_rad()
        iced = scale.copy()
        loss = icing.severity * min(self.duration_s / icing.ramp_s, 1.0)
        for name in ICING_COEFFICIENTS:
            iced[COEFFICIENT_NAMES.index(name)] *= 1.0 - loss
        deltas = [trim_scaled(theta_trim + side * excursion, params, coef).delta
                  for side in (-1.0, 1.0) for coef in (scale, iced)]  # fmt: skip
        return min(deltas), max(deltas)

    def _sample_reference(self, rng: np.random.Generator) -> ReferenceSpec:
        kind = self.reference_kinds[int(rng.integers(len(self.reference_kinds)))]
        amp = float(rng.uniform(*self.reference_amplitude_deg))
        freq = float(rng.uniform(*self.reference_frequency_rad_s))
        if kind == "constant":
            d = {"kind": "constant", "offset_deg": float(rng.uniform(-amp, amp))}
        elif kind == "sine":
            d = {"kind": "sine", "amplitude_deg": amp, "frequency_rad_s": freq,
                 "phase_rad": float(rng.uniform(0, 2 * math.pi))}  # fmt: skip
        elif kind == "steps":
            d = {"kind": "steps", "amplitude_deg": amp, "period_s": float(rng.uniform(*self.reference_step_period_s)),
                 "rise_time_s": float(rng.uniform(*self.reference_step_rise_s))}  # fmt: skip
        else:
            d = {"kind": "random", "amplitude_deg": amp, "max_frequency_rad_s": freq, "components": 3}
        return reference_from_dict(d, rng)

    def _sample_faults(self, rng, params, actuator, delta_trim) -> list[FaultSpec]:
        n = int(rng.integers(self.fault_count[0], self.fault_count[1] + 1))
        segments = rng.permutation(2)[: min(n, 2)]
        faults: list[FaultSpec] = []
        structural = False  # at most one stuck/float per episode: the other surface must remain usable
        for seg in segments:
            kind = self._draw_fault_kind(rng, structural_allowed=not structural)
            onset = float(rng.uniform(*self.fault_onset_s))
            if kind == "loe":
                faults.append(FaultSpec(int(seg), "loe", onset, float(rng.uniform(*self.loe_health))))
            elif kind == "stuck":
                structural = True
                if rng.uniform() < self.stuck_hold_probability:
                    faults.append(FaultSpec(int(seg), "stuck", onset, angle_rad=None))
                else:
                    lo, hi = stuck_reachable_range(int(seg), delta_trim, params.d, actuator,
                                                    self.stuck_angle_margin_deg * DEG)
                    faults.append(FaultSpec(int(seg), "stuck", onset, angle_rad=float(rng.uniform(lo, hi))))
            else:
                structural = True
                faults.append(FaultSpec(int(seg), "float", onset))
        return faults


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


THETA_TRIM_RANGE_DEG = (-3.0, 6.0)
"""Operating pitch angles an option may ask for: within it the nominal aircraft trims inside the
travel and the credible airspeed range (above ≈ 9° the nominal model has no trim at all)."""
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
