"""The DHC-6's two PT6A-27 turboprops and constant-speed propellers, as JSBSim's model files define them.

Read from the installed ``jsbsim`` package beside the aircraft file (``Engines/PT6A-27.xml``,
``Engines/Propeller.xml``) and stepped once per frame with JSBSim's own discrete updates
(``FGTurboProp::Calculate``/``Run`` and ``FGPropeller::Calculate``/``GetPowerRequired``), in SI units:

1. the gas generator's speed N1 [%] approaches ``idle + throttle·(max − idle)`` exponentially
   (time constants ``n1idle_max_delay`` up, 2.4 times that down); the electronic torque limiter
   (IELU) backs the throttle off while the shaft torque exceeds its limit;
2. shaft power = ``EnginePowerRPM_N1(engine rpm, N1) · EnginePowerVC(P, V_e)``, at most the rated power;
3. the governor moves the blade angle by ``−(rpm_set − rpm)·dt`` [deg] toward the set speed
   (``advance`` 1 = the maximum), within its pitch range;
4. ``C_T(J, pitch)`` and ``C_P(J, pitch)`` with their blade-number factors and tip-Mach corrections
   give the thrust ``C_T ρ n² D⁴`` and the power absorbed ``C_P ρ n³ D⁵``; the excess torque
   accelerates the propeller (its inertia ``ixx``);
5. force: the thrust along body x at each propeller; moment: ``r × F``, the reaction torque
   ``−P/ω`` about x and the gyroscopic ``ω_b × (I_p ω, 0, 0)``.

An engine failure (its state's ``failed`` flag) takes its shaft power to 0 at once: the propeller
windmills, its governor on the fine-pitch stop, and drags.  Not modelled (none acts in flight with the
engines running): start-up, cutoff's spool-down, reverse and beta range, feathering, fuel, and temperatures.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from ..jit_utils import PURE
from ..units import FT_LBF, HP, INCH, KT, PSF, SLUG_FT2
from .aerodynamics import PackedTables, interpolate2, lookup1, lookup2, pack_tables, search
from .atmosphere import R_AIR
from .definition import DHC6Definition, Table, _table, check_unit

__all__ = ["ENGINE_STATE_NAMES", "PropulsionTables", "load_propulsion", "propulsion_step_jit"]

ENGINE_STATE_NAMES = ("n1_pct", "propeller_rpm", "blade_angle_deg", "throttle_limited", "ielu_active",
                      "shaft_torque_nm", "failed")  # fmt: skip
E_N1, E_RPM, E_PITCH, E_THROTTLE, E_IELU, E_TORQUE, E_FAILED = range(7)
N_ENGINE_STATE = 7


@dataclass(frozen=True)
class PropulsionDefinition:
    """The engine and propeller files' constants and tables (SI, rpm, degrees of blade angle)."""

    idle_n1: float
    max_n1: float
    n1_delay_s: float
    max_power_w: float
    ielu_max_torque_nm: float
    power_vc: Table
    """``EnginePowerVC``: factor by (pressure [psf], equivalent airspeed [kt]) (JSBSim's units)."""
    power_rpm_n1: Table
    """``EnginePowerRPM_N1``: shaft power [hp] by (engine rpm, N1 [%])."""
    diameter_m: float
    ixx_kgm2: float
    gear_ratio: float
    ct_factor: float
    cp_factor: float
    min_pitch_deg: float
    max_pitch_deg: float
    min_rpm: float
    max_rpm: float
    c_thrust: Table
    c_power: Table
    ct_mach: Table
    cp_mach: Table
    spin: float
    """The sign of the propellers' angular momentum along body x: JSBSim's ``Sense`` (1, clockwise seen from
    behind) times −1 for a propeller file of version > 1.0 (``FGPropeller``'s ``Sense_multiplier``)."""


def _value(root: ET.Element, key: str, unit: str | None = None) -> float:
    el = root.find(key)
    if el is None or el.text is None:
        raise ValueError(f"the DHC-6 propulsion definition has no <{key}>")
    check_unit(el, f"<{key}>", unit)
    return float(el.text)


def _named_table(root: ET.Element, name: str) -> Table:
    for el in root.iter("table"):
        if el.get("name") == name:
            if el.find("independentVar") is None:  # an internal table: JSBSim's layout without variable names
                rows = [line.split() for line in el.find("tableData").text.strip().splitlines()]
                if len(rows[0]) == 2 and all(len(r) == 2 for r in rows):
                    m = np.array(rows, dtype=np.float64)
                    return Table((name,), (m[:, 0].copy(),), m[:, 1].copy())
                cols = np.array(rows[0], dtype=np.float64)
                body = np.array(rows[1:], dtype=np.float64)
                return Table((name + ":row", name + ":column"), (body[:, 0].copy(), cols), body[:, 1:].copy())
            return _table(el)
    for fn in root.iter("function"):
        if fn.get("name") == name:
            return _table(fn.find("table"))
    raise ValueError(f"the DHC-6 propulsion definition has no table {name!r}")


def load_propulsion(d: DHC6Definition) -> PropulsionDefinition:
    """The engine and propeller of ``d`` (the files JSBSim's ``DHC6.xml`` names, beside it)."""
    aircraft = ET.parse(d.path).getroot()
    engines = aircraft.find("propulsion").findall("engine")
    files = {(e.get("file"), e.find("thruster").get("file")) for e in engines}
    if len(files) != 1:
        raise ValueError(f"{d.path}: the engines differ, which this model assumes they do not")
    (engine_file, thruster_file), = files
    here = Path(d.path).parent / "Engines"
    eng = ET.parse(here / f"{engine_file}.xml").getroot()
    prop = ET.parse(here / f"{thruster_file}.xml").getroot()
    if eng.tag != "turboprop_engine" or prop.tag != "propeller":
        raise ValueError(f"{d.path}: a {eng.tag} with a {prop.tag}; this model is a turboprop's propeller")
    return PropulsionDefinition(
        idle_n1=_value(eng, "idlen1"), max_n1=_value(eng, "maxn1"), n1_delay_s=_value(eng, "n1idle_max_delay"),
        max_power_w=_value(eng, "maxpower", "HP") * HP,
        ielu_max_torque_nm=_value(eng, "ielumaxtorque", "FT*LB") * FT_LBF,
        power_vc=_named_table(eng, "EnginePowerVC"), power_rpm_n1=_named_table(eng, "EnginePowerRPM_N1"),
        diameter_m=_value(prop, "diameter", "IN") * INCH, ixx_kgm2=_value(prop, "ixx", "SLUG*FT2") * SLUG_FT2,
        gear_ratio=_value(prop, "gearratio"), ct_factor=_value(prop, "ct_factor"), cp_factor=_value(prop, "cp_factor"),
        min_pitch_deg=_value(prop, "minpitch"), max_pitch_deg=_value(prop, "maxpitch"), min_rpm=_value(prop, "minrpm"),
        max_rpm=_value(prop, "maxrpm"), c_thrust=_named_table(prop, "C_THRUST"), c_power=_named_table(prop, "C_POWER"),
        ct_mach=_named_table(prop, "CT_MACH"), cp_mach=_named_table(prop, "CP_MACH"),
        spin=_sense(engines[0].find("thruster")) * (-1.0 if float(prop.get("version", "1.0")) > 1.0 else 1.0),
    )  # fmt: skip


def _sense(thruster: ET.Element) -> float:
    el = thruster.find("sense")
    if el is not None and el.text is not None and float(el.text) < 0.0:
        raise ValueError("a propeller turning anticlockwise: this model reproduces JSBSim's clockwise ones only")
    return 1.0


# the propulsion tables, in PackedTables order
T_VC, T_RN, T_CT, T_CP, T_CTM, T_CPM = range(6)
PropulsionTables = PackedTables
"""The propulsion's tables (T_*) and constants (P_*; the propellers' positions from P_POSITIONS) packed."""

(P_IDLE_N1, P_N1_RANGE, P_DELAY, P_MAX_POWER, P_IELU, P_D, P_IXX, P_GEAR, P_CTF, P_CPF, P_MIN_PITCH, P_MAX_PITCH,
 P_MIN_RPM, P_MAX_RPM, P_RHO_SL, P_SPIN, P_N_ENGINES, P_CT_CP_SHARED) = range(18)  # fmt: skip
P_POSITIONS = 18  # then each propeller's (x, y, z) from the CG in body axes [m]
SEA_LEVEL_DENSITY = 2116.228 * PSF / (R_AIR * 288.15)
"""JSBSim's standard-day sea-level density [kg/m³] (its sea-level pressure, 2116.228 psf), by which it defines
the equivalent airspeed that ``EnginePowerVC`` reads."""


def propulsion_tables(d: DHC6Definition, pd: PropulsionDefinition) -> PropulsionTables:
    """The constants and tables of ``pd`` (and the propellers' positions in ``d``) for compiled code."""

    positions = np.array([d.structural_to_body(r) for r in d.engine_positions_m])
    k = np.zeros(P_POSITIONS + positions.size)
    k[P_IDLE_N1], k[P_N1_RANGE], k[P_DELAY] = pd.idle_n1, pd.max_n1 - pd.idle_n1, pd.n1_delay_s
    k[P_MAX_POWER], k[P_IELU], k[P_D], k[P_IXX] = pd.max_power_w, pd.ielu_max_torque_nm, pd.diameter_m, pd.ixx_kgm2
    k[P_GEAR], k[P_CTF], k[P_CPF] = pd.gear_ratio, pd.ct_factor, pd.cp_factor
    k[P_MIN_PITCH], k[P_MAX_PITCH], k[P_MIN_RPM], k[P_MAX_RPM] = (pd.min_pitch_deg, pd.max_pitch_deg, pd.min_rpm,
                                                                 pd.max_rpm)  # fmt: skip
    k[P_RHO_SL] = SEA_LEVEL_DENSITY
    k[P_SPIN] = pd.spin
    k[P_N_ENGINES] = len(positions)
    # 1.0 where C_THRUST and C_POWER have the same breakpoints (then one search serves both)
    k[P_CT_CP_SHARED] = float(all(np.array_equal(a, b) for a, b in zip(pd.c_thrust.breakpoints,
                                                                         pd.c_power.breakpoints)))  # fmt: skip
    k[P_POSITIONS:] = positions.ravel()
    tables = (pd.power_vc, pd.power_rpm_n1, pd.c_thrust, pd.c_power, pd.ct_mach, pd.cp_mach)
    return pack_tables([(*t.breakpoints, t.data) for t in tables], k)


# The steps of a frame, shared by propulsion_step_jit and otter_gym.sixdof.lanes.propulsion_lanes_jit (one arithmetic):
# their ``k`` is the propulsion's constants, PropulsionTables.k or the same values as a tuple.


@numba.njit(cache=True, inline="always")
def seek_factors_jit(dt, k):
    """``FGTurboProp::ExpSeek``'s factors over a frame ``dt``: (upward ``1 − e^(−dt/τ)``, downward
    ``e^(−dt/(2.4 τ))``), τ the engine's ``n1idle_max_delay`` (the same for every engine and frame)."""
    delay = k[P_DELAY]
    return 1.0 - math.exp(-dt / delay), math.exp(-dt / (2.4 * delay))


@numba.njit(cache=True, inline="always")
def _exp_seek(v, target, up, down):
    """``FGTurboProp::ExpSeek``: an exponential approach, slower downwards (:func:`seek_factors_jit`)."""
    if v > target:
        return (v - target) * down + target
    if v < target:
        return (target - v) * up + v
    return v


@numba.njit(cache=True, inline="always")
def engine_control_jit(throttle, n1, limited, ielu_active, torque, up, down, dt, k):
    """``FGTurboProp::Calculate``'s throttle and N1 over a frame: the IELU backs the throttle off while the last
    frame's shaft ``torque`` exceeds its limit; N1 seeks its target.  Returns the engine's next (``limited``
    throttle, ``ielu_active``, N1) (its state's ``throttle_limited``, ``ielu_active``, ``n1_pct``)."""
    throttle_pos = throttle
    if k[P_IELU] > 0.0:
        if abs(torque) > k[P_IELU] and throttle_pos >= limited:
            throttle_pos = limited - 0.1 * dt
            ielu_active = 1.0
        elif ielu_active != 0.0 and throttle_pos >= limited:
            throttle_pos = limited + 0.05 * dt
            ielu_active = 1.0
        else:
            ielu_active = 0.0
        limited = throttle_pos
    return limited, ielu_active, _exp_seek(n1, k[P_IDLE_N1] + throttle_pos * k[P_N1_RANGE], up, down)


@numba.njit(cache=True, inline="always")
def shaft_power_jit(rpm, n1, p_psf, ve_kts, t):
    """An engine's shaft power [W] at the propeller speed ``rpm`` and N1 [%] (``FGTurboProp::Run``)."""
    return shaft_power_from_jit(lookup2(t, T_RN, rpm * t.k[P_GEAR], n1), lookup2(t, T_VC, p_psf, ve_kts), t.k)


@numba.njit(cache=True, inline="always")
def shaft_power_from_jit(rpm_n1_hp, vc_factor, k):
    """:func:`shaft_power_jit` from its tables' values: ``EnginePowerRPM_N1`` [hp] and ``EnginePowerVC``'s factor."""
    power_hp = rpm_n1_hp * vc_factor
    return min(power_hp * HP, k[P_MAX_POWER])


@numba.njit(cache=True, inline="always")
def governor_jit(pitch, rpm, advance, dt, k):
    """The blade angle [deg] after a frame of the constant-speed governor (``FGPropeller::Calculate``)."""
    if rpm > 200.0:
        pitch -= (k[P_MIN_RPM] + (k[P_MAX_RPM] - k[P_MIN_RPM]) * advance - rpm) * dt
    return min(max(pitch, k[P_MIN_PITCH]), k[P_MAX_PITCH])


@numba.njit(cache=True, inline="always")
def propeller_inputs_jit(rpm, vel, sound_speed, k):
    """(tip Mach number, advance ratio J) of a propeller at ``rpm`` in the axial air speed ``vel`` [m/s]: the
    inputs of its tables."""
    d = k[P_D]
    rps = rpm / 60.0
    tip_mach = math.sqrt((rps * d * math.pi) ** 2 + vel * vel) / sound_speed
    return tip_mach, vel / (d * rps) if rps > 0.01 else vel / d


@numba.njit(cache=True, inline="always")
def propeller_from_values_jit(rpm, rho, ct_table, cp_table, ct_mach, cp_mach, k):
    """:func:`propeller_jit` from its tables' values (``C_THRUST``, ``C_POWER``, ``CT_MACH``, ``CP_MACH``)."""
    d = k[P_D]
    rps = rpm / 60.0
    cp = cp_table * k[P_CPF] * cp_mach
    local_rps = max(rps, 0.01)
    required = cp * local_rps * local_rps * local_rps * d ** 5 * rho
    ct = ct_table * k[P_CTF] * ct_mach
    return ct * rps * rps * d ** 4 * rho, ct, required


@numba.njit(cache=True, inline="always")
def propeller_jit(rpm, pitch, vel, rho, sound_speed, t):
    """``(thrust [N], C_T, power absorbed [W])`` of a propeller at ``rpm``, blade angle ``pitch`` [deg] and
    axial air speed ``vel`` [m/s] (``FGPropeller::Calculate``, ``GetPowerRequired``)."""
    tip_mach, jadv = propeller_inputs_jit(rpm, vel, sound_speed, t.k)
    r, rf = search(t, T_CT, 0, jadv)
    c, cf = search(t, T_CT, 1, pitch)
    cp_table = interpolate2(t, T_CP, r, rf, c, cf) if t.k[P_CT_CP_SHARED] != 0.0 else lookup2(t, T_CP, jadv, pitch)
    return propeller_from_values_jit(rpm, rho, interpolate2(t, T_CT, r, rf, c, cf), cp_table,
                                     lookup1(t, T_CTM, tip_mach), lookup1(t, T_CPM, tip_mach), t.k)  # fmt: skip


@numba.njit(cache=True, inline="always")
def shaft_jit(rpm, power, required, dt, k):
    """The shaft over a frame: (reaction torque on the airframe [N·m], next rpm, the propeller's angular momentum
    along body x [kg·m²/s]); the excess of the shaft ``power`` over the ``required`` accelerates it."""
    omega = rpm / 60.0 * 2.0 * math.pi
    torque = -power / max(0.01, omega)  # the reaction on the airframe (Sense = 1)
    excess = (power - required) / omega if omega > 0.01 else power - required
    rpm_next = max((rpm / 60.0 + excess / k[P_IXX] / (2.0 * math.pi) * dt) * 60.0, 0.0)
    return torque, rpm_next, k[P_SPIN] * k[P_IXX] * omega


@numba.njit(cache=True, inline="always")
def equivalent_airspeed_kts(vt, rho, k):
    """JSBSim's ``velocities/ve-kts``, which ``EnginePowerVC`` reads."""
    return vt * math.sqrt(rho / k[P_RHO_SL]) / KT


@numba.njit(**PURE)
def propulsion_step_jit(engines, throttle, advance, u, v, w, p, q, r, rho, sound_speed, pressure_pa, dt, t, out):
    """One frame of both engines (module docstring): updates ``engines`` (engines × :data:`ENGINE_STATE_NAMES`)
    in place and writes ``out = [X, Y, Z, L, M, N, C_T]`` (body axes, about the CG; C_T summed).
    :func:`otter_gym.sixdof.lanes.propulsion_lanes_jit` is the same arithmetic for a block of aircraft."""
    k = t.k
    for j in range(7):
        out[j] = 0.0
    ve_kts = equivalent_airspeed_kts(math.sqrt(u * u + v * v + w * w), rho, k)
    p_psf = pressure_pa / PSF
    vc_factor = lookup2(t, T_VC, p_psf, ve_kts)
    up, down = seek_factors_jit(dt, k)
    for e in range(engines.shape[0]):
        s = engines[e]
        y, z = k[P_POSITIONS + 3 * e + 1], k[P_POSITIONS + 3 * e + 2]
        # the engine (FGTurboProp::Calculate, then Run)
        rpm = s[E_RPM]
        s[E_THROTTLE], s[E_IELU], s[E_N1] = engine_control_jit(throttle[e], s[E_N1], s[E_THROTTLE], s[E_IELU],
                                                               s[E_TORQUE], up, down, dt, k)  # fmt: skip
        # a failed engine gives no power; its propeller windmills, the governor at the fine-pitch stop
        power = 0.0 if s[E_FAILED] != 0.0 else shaft_power_from_jit(lookup2(t, T_RN, rpm * k[P_GEAR], s[E_N1]),
                                                                    vc_factor, k)  # fmt: skip
        # the propeller (FGPropeller::Calculate, GetPowerRequired): the governor first, then the blade's forces
        s[E_PITCH] = governor_jit(s[E_PITCH], rpm, advance, dt, k)
        thrust, ct, required = propeller_jit(rpm, s[E_PITCH], u + (q * z - r * y), rho, sound_speed, t)
        torque, s[E_RPM], h = shaft_jit(rpm, power, required, dt, k)
        s[E_TORQUE] = torque
        # thrust along body x at (x, y, z): r × (T, 0, 0) = (0, z T, −y T); torque about x; ω_b × (h, 0, 0)
        out[0] += thrust
        out[3] += torque
        out[4] += z * thrust + r * h
        out[5] += -y * thrust - q * h
        out[6] += ct
    return 0
