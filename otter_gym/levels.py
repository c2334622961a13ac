"""Levels: the benchmark graded, so that a solved suite does not end what it can rank (docs/SCORING.md, "Levels").

A level is a prescribed envelope (:class:`~otter_gym.performance.EnvelopeSpec`) and a set of named suites
(:class:`~otter_gym.scenarios.Scenario`), all scored against that envelope:

* **Level 0** is :data:`otter_gym.scenarios.SUITES` as published, unchanged for good: ±0.5°, level 0's
  fault kinds (loss of effectiveness, jams, floats).  Its episodes, tables and models stand.
* **Level 1** tightens the envelope (±0.25° final, ±1° at a fault for 0.3 s, back within 3 s) and adds
  the fault kinds of the fault-tolerant flight-control literature at moderate sizes.
* **Level 2** tightens it further (±0.15°, ±0.75° for 0.2 s, back within 2 s) with the harder sizes:
  servos at 10–20°/s, c.g. shifts past the neutral point, the tail half gone, delays up to 0.1 s.

Levels 1 and 2 have the suites ``nominal``, ``loe`` (loss of effectiveness and degraded servos),
``stuck`` (a segment jammed, floating, range-limited, inverted or oscillating), ``damage`` (c.g. shift,
tail damage), ``sensor`` (gyro bias, drift and freeze, attitude bias, delay), ``compound`` (every kind,
1–3 faults, with coefficient errors, icing, turbulence and noise) and ``standard`` (their training mix).
Every episode is drawn so that the privileged oracle can fly it (the draw redraws what leaves too little
elevator or diverges too fast; ``otter-gym feasibility`` certifies episodes of every kind).  A level's
definition never changes once published: when methods close its headroom, the next level is added.

Example
-------
>>> from otter_gym.levels import LEVELS, level_suites
>>> level_suites(2)
('nominal', 'loe', 'stuck', 'compound', 'damage', 'sensor', 'standard')
>>> LEVELS[2].envelope.final_half_width_deg
0.15
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping
from dataclasses import dataclass

from .performance import EnvelopeSpec
from .scenarios import SUITES, Scenario

__all__ = ["LEVELS", "Level", "get_level", "level_scenario", "level_suites"]


@dataclass(frozen=True)
class Level:
    """One level: its envelope and its suites (a read-only mapping name → :class:`Scenario`)."""

    number: int
    envelope: EnvelopeSpec
    suites: Mapping[str, Scenario]
    summary: str


def _level(number: int, envelope: EnvelopeSpec, severity: dict, summary: str) -> Level:
    """Level ``number``'s suites: level 0's shape with ``envelope`` and the fault sizes of ``severity``."""
    common = dict(envelope=envelope, **severity)
    segment = ("loe", "degraded")
    surface_lost = ("stuck", "float", "range", "inversion", "oscillation")
    damage = ("cg_shift", "tail_damage")
    sensors = ("gyro_bias", "gyro_drift", "gyro_freeze", "attitude_bias", "delay")
    suites = {
        "nominal": Scenario(name="nominal", **common),
        "loe": Scenario(name="loe", fault_count=(1, 2), fault_kinds=segment, fault_kind_weights=(2, 1), **common),
        "stuck": Scenario(name="stuck", fault_count=(1, 1), fault_kinds=surface_lost,
                          fault_kind_weights=(3, 1, 2, 2, 2), **common),
        "compound": Scenario(
            name="compound",
            initial_error_deg=(-20.0, 20.0),
            fault_count=(1, 3),
            fault_kinds=("loe", *surface_lost, "degraded", *damage, *sensors),
            parameter_spread=0.2,
            icing_severity=(0.0, 0.3),
            turbulence=("moderate",),
            sensor_noise=True,
            **common,
        ),
        "damage": Scenario(name="damage", fault_count=(1, 1), fault_kinds=damage, turbulence=("light",), **common),
        "sensor": Scenario(name="sensor", fault_count=(1, 1), fault_kinds=sensors, sensor_noise=True, **common),
    }
    weights = {"nominal": 0.15, "loe": 0.15, "stuck": 0.15, "compound": 0.3, "damage": 0.1, "sensor": 0.15}
    suites["standard"] = Scenario(name="standard", envelope=envelope,
                                  mixture=tuple((suites[name], w) for name, w in weights.items()))  # fmt: skip
    return Level(number, envelope, types.MappingProxyType(suites), summary)


LEVELS: dict[int, Level] = {
    0: Level(0, EnvelopeSpec(), types.MappingProxyType(SUITES),
             "the published suites: ±0.5°, loss of effectiveness, jams and floats"),
    1: _level(
        1,
        EnvelopeSpec(final_half_width_deg=0.25, fault_half_width_deg=1.0, fault_hold_s=0.3, fault_settle_s=3.0),
        dict(range_half_width_deg=(2.0, 4.0), oscillation_amplitude_deg=(0.3, 1.0), oscillation_frequency_hz=(0.5, 2.0),
             degraded_rate_deg_s=(20.0, 30.0), degraded_time_constant_s=(0.03, 0.06), cg_shift_mac=(0.05, 0.15),
             cg_shift_ramp_s=(2.0, 5.0), stuck_max_offset_deg=6.0,
             tail_health=(0.6, 0.85), gyro_bias_deg_s=(0.1, 0.5), gyro_drift_deg_s2=(0.01, 0.05),
             attitude_bias_deg=(0.1, 0.3), delay_s=(0.02, 0.05), max_divergence_rate_s=0.5),
        "±0.25°; the literature's fault kinds at moderate sizes",
    ),
    2: _level(
        2,
        EnvelopeSpec(final_half_width_deg=0.15, fault_half_width_deg=0.75, fault_hold_s=0.2, fault_settle_s=2.0),
        dict(range_half_width_deg=(1.0, 3.0), oscillation_amplitude_deg=(0.5, 2.0), oscillation_frequency_hz=(0.5, 3.0),
             degraded_rate_deg_s=(10.0, 20.0), degraded_time_constant_s=(0.05, 0.1), cg_shift_mac=(0.1, 0.25),
             cg_shift_ramp_s=(1.0, 4.0), stuck_max_offset_deg=5.0,
             tail_health=(0.4, 0.7), gyro_bias_deg_s=(0.2, 1.0), gyro_drift_deg_s2=(0.02, 0.1),
             attitude_bias_deg=(0.2, 0.5), delay_s=(0.04, 0.1), max_divergence_rate_s=0.5),
        "±0.15°; servos at 10–20°/s, c.g. past the neutral point, the tail half gone, delays to 0.1 s",
    ),
}
"""Every level by number (docs/SCORING.md "Levels")."""



def get_level(level: int) -> Level:
    """The :class:`Level` numbered ``level`` (``ValueError`` naming the levels there are)."""
    if isinstance(level, bool) or not isinstance(level, int) or level not in LEVELS:
        raise ValueError(f"level must be one of {sorted(LEVELS)}, got {level!r}")
    return LEVELS[level]


def level_suites(level: int) -> tuple[str, ...]:
    """The names of level ``level``'s suites."""
    return tuple(get_level(level).suites)


def level_scenario(name: str, level: int) -> Scenario:
    """Level ``level``'s suite ``name`` (``KeyError`` listing that level's suites)."""
    suites = get_level(level).suites
    if not isinstance(name, str):
        raise ValueError(f"scenario must be a suite name {sorted(suites)} or a Scenario, got {name!r:.80}")
    if name not in suites:
        raise KeyError(f"unknown scenario {name!r} at level {level}; known: {sorted(suites)}")
    return suites[name]


def _check() -> None:
    """Every level's suites are scored against its envelope (a definition that drifted fails at import)."""
    for number, level in LEVELS.items():
        for name, sc in level.suites.items():
            if sc.envelope != level.envelope:  # pragma: no cover
                raise ImportError(f"level {number}'s suite {name!r} has another envelope than the level's")
    if dataclasses.asdict(LEVELS[0].envelope) != dataclasses.asdict(EnvelopeSpec()):  # pragma: no cover
        raise ImportError("level 0's envelope must be the published default")


_check()
