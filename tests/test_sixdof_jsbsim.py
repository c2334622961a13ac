"""The whole-aircraft model against JSBSim itself (issue 30): the same DHC-6 file, flown by both.

Tolerances, and why they are what they are:

- every aerodynamic term, and the forces and moments: to rounding (1e-9 of the reference quantity),
  because both evaluate the same tables the same way; mass, CG and inertia to 1e-7 and 1e-6 (JSBSim's
  slug is 1/32.174049 lb, this package's the exact SI one);
- the atmosphere: relative 1e-5 (JSBSim's sea-level pressure is 2116.228 psf, 101 325.5 Pa, not
  101 325 Pa);
- 10 s doublets: JSBSim integrates over a rotating, oblate Earth with Adams–Bashforth (set to its
  third-order scheme here) and takes α̇ from the previous frame; this model integrates RK4 over a
  flat Earth with the apparent gravity of the start (the equator, heading north: no Coriolis).
  Angles agree within 0.1°, speed within 0.05 m/s, height within 0.5 m, rates within 0.01 rad/s
  (their only larger difference is the frame after each step of a surface).
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim")

from experiments.sixdof_figures import EARTH_RATE, trimmed_jsbsim  # noqa: E402
from otter_gym.sixdof import load_dhc6  # noqa: E402
from otter_gym.sixdof.aerodynamics import aero_forces_moments  # noqa: E402
from otter_gym.sixdof.atmosphere import isa  # noqa: E402
from otter_gym.sixdof.definition import jsbsim_aircraft_file  # noqa: E402
from otter_gym.sixdof.propulsion import load_propulsion, propulsion_tables  # noqa: E402
from otter_gym.sixdof.rigid_body import RigidBody  # noqa: E402
from otter_gym.sixdof.trim import linearise, modes, trim  # noqa: E402
from otter_gym.units import FT, INCH, LBF, SLUG, SLUG_FT2  # noqa: E402


def _fdm():
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_model("DHC6")
    return fdm


@pytest.fixture(scope="module")
def dhc6():
    return load_dhc6()


@pytest.fixture(scope="module")
def fdm():
    return _fdm()


def _set_state(fdm, rng):
    """A random airborne state and random surface commands; returns nothing (read back from fdm)."""
    fdm["ic/h-sl-ft"] = rng.uniform(0, 15000)
    fdm["ic/u-fps"] = rng.uniform(100, 300)
    fdm["ic/v-fps"] = rng.uniform(-30, 30)
    fdm["ic/w-fps"] = rng.uniform(-20, 60)
    for axis, rate in zip("pqr", rng.uniform(-0.5, 0.5, 3)):
        fdm[f"ic/{axis}-rad_sec"] = rate
    for surface, cmd in zip(("elevator", "aileron", "rudder"), rng.uniform(-1, 1, 3)):
        fdm[f"fcs/{surface}-cmd-norm"] = cmd
    # twice: JSBSim's induced drag uses the lift of its previous frame (aero/cl-squared)
    fdm.run_ic()
    fdm.run_ic()


def _jsbsim_inputs(fdm) -> dict:
    return dict(u=fdm["velocities/u-fps"] * FT, v=fdm["velocities/v-fps"] * FT, w=fdm["velocities/w-fps"] * FT,
                p=fdm["velocities/p-aero-rad_sec"], q=fdm["velocities/q-aero-rad_sec"],
                r=fdm["velocities/r-aero-rad_sec"], alphadot=fdm["aero/alphadot-rad_sec"],
                rho=fdm["atmosphere/rho-slugs_ft3"] * SLUG / FT**3, sound_speed=fdm["atmosphere/a-fps"] * FT,
                de=fdm["fcs/elevator-pos-rad"], da=fdm["fcs/left-aileron-pos-rad"], dr=fdm["fcs/rudder-pos-rad"],
                flap_deg=fdm["fcs/flap-pos-deg"], ct=fdm["systems/propulsion/thrust-coefficient"])  # fmt: skip


def test_mass_properties_equal_jsbsims(dhc6, fdm):
    fdm["ic/h-sl-ft"] = 5000
    fdm["ic/u-fps"] = 200
    fdm.run_ic()
    assert dhc6.mass_kg == pytest.approx(fdm["inertia/mass-slugs"] * SLUG, rel=1e-7)
    np.testing.assert_allclose(dhc6.cg_m, [fdm[f"inertia/cg-{k}-in"] * INCH for k in "xyz"], rtol=1e-9, atol=1e-12)
    j = dhc6.inertia_kgm2 / SLUG_FT2
    # JSBSim's properties: the diagonal, ixz = J[0, 2] itself, ixy and iyz negated (FGMassBalance::GetIxz)
    expect = {(0, 0): fdm["inertia/ixx-slugs_ft2"], (1, 1): fdm["inertia/iyy-slugs_ft2"],
              (2, 2): fdm["inertia/izz-slugs_ft2"], (0, 2): fdm["inertia/ixz-slugs_ft2"],
              (0, 1): -fdm["inertia/ixy-slugs_ft2"], (1, 2): -fdm["inertia/iyz-slugs_ft2"]}  # fmt: skip
    for (a, b), value in expect.items():
        assert j[a, b] == pytest.approx(value, rel=1e-6, abs=1e-6), (a, b)
        assert j[b, a] == j[a, b]


@pytest.mark.parametrize("h_ft", [0.0, 2500.0, 10000.0, 25000.0, 36089.0, 45000.0, 60000.0])
def test_atmosphere_equals_jsbsims(fdm, h_ft):
    fdm["ic/h-sl-ft"] = h_ft
    fdm["ic/u-fps"] = 200
    fdm.run_ic()
    rho, a, t, p = isa(h_ft * FT)
    assert rho == pytest.approx(fdm["atmosphere/rho-slugs_ft3"] * SLUG / FT**3, rel=1e-5)
    assert a == pytest.approx(fdm["atmosphere/a-fps"] * FT, rel=1e-9)
    assert t == pytest.approx(fdm["atmosphere/T-R"] / 1.8, rel=1e-9)
    assert p == pytest.approx(fdm["atmosphere/P-psf"] * LBF / FT**2, rel=1e-5)


def test_every_term_equals_jsbsims_own_value(dhc6):
    """Each aerodynamic term of the file, evaluated here from JSBSim's own inputs, equals JSBSim's value
    (flaps in motion too: the terms that read them)."""
    fdm = _fdm()
    rng = np.random.default_rng(1)
    fdm["ic/h-sl-ft"], fdm["ic/u-fps"] = 5000, 200
    fdm.run_ic()
    checked = set()
    for flap_cmd in (0.0, 1.0):
        fdm["fcs/flap-cmd-norm"] = flap_cmd
        for _ in range(12):
            for _ in range(60):  # the flaps travel while JSBSim flies (a state set at run_ic holds them)
                fdm.run()
            _set_state(fdm, rng)
            qs = fdm["aero/qbar-psf"] * fdm["metrics/Sw-sqft"]
            length = {"ROLL": fdm["metrics/bw-ft"], "YAW": fdm["metrics/bw-ft"], "PITCH": fdm["metrics/cbarw-ft"]}
            for name, term in dhc6.terms.items():
                factor = term.value * math.prod(fdm[p] for p in term.properties)
                if term.table is not None:
                    factor *= term.table(*(fdm[v] for v in term.table.variables))
                value = factor * qs * length.get(term.axis, 1.0)
                assert value == pytest.approx(fdm[name], rel=1e-9, abs=1e-9 * qs), name
                checked.add(name)
    assert checked == set(dhc6.terms)
    assert fdm["fcs/flap-pos-deg"] > 5.0  # the flapped terms were met away from 0


def test_forces_and_moments_equal_jsbsims(dhc6, fdm):
    """Body-axis aerodynamic force and moment about the CG at 60 random states, surfaces and rates (flaps up)."""
    rng = np.random.default_rng(0)
    fdm["fcs/flap-cmd-norm"] = 0.0
    for _ in range(60):
        _set_state(fdm, rng)
        assert fdm["fcs/flap-pos-deg"] == 0.0
        ours = aero_forces_moments(dhc6, **_jsbsim_inputs(fdm))
        theirs = np.array([fdm[f"forces/fb{k}-aero-lbs"] * LBF for k in "xyz"]
                          + [fdm[f"moments/{k}-aero-lbsft"] * LBF * FT for k in "lmn"])  # fmt: skip
        qs = fdm["aero/qbar-psf"] * LBF / FT**2 * dhc6.wing_area_m2
        scale = qs * np.array([1.0, 1.0, 1.0, dhc6.span_m, dhc6.chord_m, dhc6.span_m])
        np.testing.assert_allclose((ours - theirs) / scale, 0.0, atol=1e-9)


TOLERANCE = np.array([0.05, *[0.1 * math.pi / 180] * 2, *[0.01] * 3, *[0.1 * math.pi / 180] * 3, 0.5])
"""10 s open loop: V [m/s]; α, β [rad]; p, q, r [rad/s]; φ, θ, ψ [rad]; h [m] (the module docstring says why)."""
OBSERVED = ("V", "alpha", "beta", "p", "q", "r", "phi", "theta", "psi", "h")


@pytest.mark.parametrize("case", ["elevator", "aileron", "rudder", "throttle"])
def test_open_loop_flights_follow_jsbsim(case):
    """From JSBSim's trim at 130 kt, 5000 ft, 10 s of both (experiments.sixdof_figures.fly): a doublet (±0.15 of
    travel, 1 s each way) with JSBSim's propulsive force, moment and thrust coefficient as this model's input; and
    the whole model with its own engines, the left throttle to 1 and the right to 0.3 at t = 1 s (asymmetric
    thrust, the start of an engine-out case)."""
    from experiments.sixdof_figures import fly

    _, ours, theirs, engines = fly(case)
    assert np.all(np.isfinite(ours))
    moved = {"elevator": 4, "aileron": 3, "rudder": 5, "throttle": 5}[case]  # the input did move the aircraft
    assert np.ptp(theirs[:, moved]) > 0.02
    err = np.abs(ours - theirs).max(axis=0)
    assert np.all(err <= TOLERANCE), {n: (float(e), float(t)) for n, e, t in zip(OBSERVED, err, TOLERANCE) if e > t}
    if case == "throttle":
        assert engines["n1"] < 1e-3 and engines["rpm"] < 5e-3 and engines["thrust"] < 1e-2, engines


TRIMS = [(100.0, 2000.0), (130.0, 5000.0), (150.0, 8000.0)]  # true airspeed [kt], altitude [ft]


@pytest.fixture(scope="module")
def propulsion(dhc6):
    return propulsion_tables(dhc6, load_propulsion(dhc6))


def _trims(dhc6, propulsion, kts, h_ft):
    fdm = trimmed_jsbsim(kts, h_ft, speed="vt-kts")
    apparent_g = fdm["accelerations/gravity-ft_sec2"] * FT - EARTH_RATE**2 * fdm["position/radius-to-vehicle-ft"] * FT
    body = RigidBody(dhc6, gravity_mps2=apparent_g)
    # JSBSim trims with its turboprops giving no power (FGTurboProp's trim phase): no reaction torque
    ours = trim(body, propulsion, fdm["velocities/vt-fps"] * FT, fdm["position/h-sl-ft"] * FT, reaction_torque=False)
    return fdm, body, ours


@pytest.mark.parametrize("kts, h_ft", TRIMS)
def test_trims_equal_jsbsims(dhc6, propulsion, kts, h_ft):
    """JSBSim's full trim (do_simple_trim 1: α, throttle, elevator, bank, aileron, rudder) and this model's."""
    fdm, _, ours = _trims(dhc6, propulsion, kts, h_ft)
    deg = math.pi / 180
    assert ours.alpha == pytest.approx(fdm["aero/alpha-rad"], abs=0.005 * deg)  # JSBSim's trim tolerance
    assert ours.theta == pytest.approx(fdm["attitude/theta-rad"], abs=0.005 * deg)
    assert ours.phi == pytest.approx(fdm["attitude/phi-rad"], abs=0.005 * deg)
    assert ours.elevator == pytest.approx(fdm["fcs/elevator-pos-rad"], abs=1e-4)
    assert ours.aileron == pytest.approx(fdm["fcs/left-aileron-pos-rad"], abs=1e-4)
    assert ours.rudder == pytest.approx(fdm["fcs/rudder-pos-rad"], abs=1e-4)
    assert ours.throttle == pytest.approx(fdm["fcs/throttle-cmd-norm[0]"], abs=1e-3)
    assert ours.engine.rpm == pytest.approx(fdm["propulsion/engine[0]/propeller-rpm"], rel=1e-3)
    assert ours.engine.thrust_n == pytest.approx(fdm["propulsion/engine[0]/thrust-lbs"] * LBF, rel=1e-3)


@pytest.mark.parametrize("kts, h_ft", TRIMS)
def test_linear_modes_equal_jsbsims(dhc6, propulsion, kts, h_ft):
    """The five classical modes of this model's linearisation and of JSBSim's FGLinearization, at its trims:
    within 1 % (short period, Dutch roll, roll subsidence) and 5 % (phugoid, spiral; JSBSim's linearisation
    keeps the altitude, whose density gradient moves the phugoid, and linearises its propellers its own way)."""
    fdm, body, ours = _trims(dhc6, propulsion, kts, h_ft)
    lin = jsbsim.FGLinearization(fdm)
    rpm = ours.engine.rpm
    theirs = modes(lin.system_matrix, lin.x_names, {"Vt": ours.airspeed_mps / FT, "Rpm0": rpm, "Rpm1": rpm})
    mine = modes(linearise(body, propulsion, ours), scale={"V": ours.airspeed_mps, "rpm_left": rpm, "rpm_right": rpm})
    tolerance = {"short_period": 0.01, "dutch_roll": 0.01, "roll_subsidence": 0.01, "phugoid": 0.05, "spiral": 0.05}
    for name, rel in tolerance.items():
        assert abs(mine[name] - theirs[name]) <= rel * abs(theirs[name]), (name, mine[name], theirs[name])
    assert theirs["spiral"].real > 0 and mine["spiral"].real > 0  # a slowly divergent spiral, in both


def test_trim_outside_the_flight_envelope_is_refused(dhc6, propulsion):
    body = RigidBody(dhc6)
    with pytest.raises(ValueError, match="too fast for the engines"):
        trim(body, propulsion, 100.0, 1524.0)
    with pytest.raises(ValueError, match="torque limiter"):
        trim(body, propulsion, 80.0, 1524.0)
    with pytest.raises(ValueError, match="too slow"):
        trim(body, propulsion, 38.0, 1524.0)
    with pytest.raises(ValueError, match="airspeed_mps"):
        trim(body, propulsion, -5.0, 1524.0)


def test_a_changed_definition_is_refused(tmp_path):
    src = jsbsim_aircraft_file()
    shutil.copytree(src.parent, tmp_path / "DHC6")
    path = tmp_path / "DHC6" / "DHC6.xml"
    text = path.read_text()
    path.write_text(text.replace("<property>fcs/rudder-pos-rad</property>\n                    <value>-0.1250</value>",
                                 "<property>fcs/rudder-pos-rad</property>\n"
                                 "                    <property>aero/beta-rad</property>\n"
                                 "                    <value>-0.1250</value>", 1))  # fmt: skip
    with pytest.raises(ValueError, match="Cndr"):
        load_dhc6(path)
    path.write_text(text.replace('<function name="aero/coefficient/Cnda">', '<function name="aero/coefficient/Cnx">'))
    with pytest.raises(ValueError, match="Cnx"):
        load_dhc6(path)
    path.write_text(text.replace('<wingarea unit="FT2">', '<wingarea unit="M2">'))
    with pytest.raises(ValueError, match="wing area in M2"):
        load_dhc6(path)
    with pytest.raises(FileNotFoundError, match="no DHC-6 definition"):
        load_dhc6(tmp_path / "missing.xml")


def test_bad_inputs_are_named(dhc6):
    with pytest.raises(ValueError, match="finite"):
        aero_forces_moments(dhc6, u=float("nan"), v=0.0, w=0.0, rho=1.2, sound_speed=340.0)
    with pytest.raises(ValueError, match="airspeed"):
        aero_forces_moments(dhc6, u=0.0, v=0.0, w=0.0, rho=1.2, sound_speed=340.0)
    with pytest.raises(ValueError, match="altitude"):
        isa(30000.0)
    with pytest.raises(ValueError, match="keys"):
        dhc6.table("aero/coefficient/CLalpha")(0.0, 1.0)
    with pytest.raises(KeyError, match="no table"):
        dhc6.table("aero/coefficient/CYb")
