"""Known-answer tests of the plant (docs/MODEL.md, tests/data/plant_known_answers.json)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.optimize import root

from otter_gym.dynamics import (
    COEFFICIENT_NAMES,
    ActuatorParams,
    TwinOtterParams,
    control_design_terms,
    derivatives,
    integrate,
    linearize,
    rk4_step,
    trim,
    trim_scaled,
)
from otter_gym.units import DEG

P = TwinOtterParams()


# derivatives, trims and a trajectory computed by an implementation independent of this one
# (a copy of tests/data/plant_known_answers.json, so the tests run from any clone)
KA = json.loads((Path(__file__).resolve().parent / "data" / "plant_known_answers.json").read_text())


def test_derivatives_match_independent_implementation():
    for case in KA["derivatives"]:
        assert_allclose(derivatives(case["state"], case["deflections"], P), case["derivative"], rtol=1e-10, atol=1e-12)


def test_derivatives_batched_equals_one_by_one():
    xs = np.array([c["state"] for c in KA["derivatives"]])
    us = np.array([c["deflections"] for c in KA["derivatives"]])
    batched = derivatives(xs, us, P)
    assert batched.shape == xs.shape
    for x, u, row in zip(xs, us, batched):
        assert_allclose(row, derivatives(x, u, P), rtol=0, atol=0)


def test_trims_match_known_answers():
    for case in KA["trims_q0_equal_segments"]:
        tr = trim(case["theta"], P)
        assert_allclose([tr.V, tr.alpha, tr.delta], [case["V"], case["alpha"], case["delta"]], rtol=1e-6)


@pytest.mark.parametrize(
    "theta_deg, V, alpha_deg, delta_deg",
    [(-0.54, 77.5, 2.0, -1.37), (0.0, 75.7, 2.23, -1.51), (1.55, 70.5, 3.0, -2.00), (4.44, 61.0, 5.0, -3.49)],
)
def test_trims_match_model_table_within_one_percent(theta_deg, V, alpha_deg, delta_deg):
    tr = trim(theta_deg * DEG, P)
    assert_allclose([tr.V, tr.alpha / DEG, tr.delta / DEG], [V, alpha_deg, delta_deg], rtol=0.01)
    # it is a trim: all derivatives vanish
    assert_allclose(derivatives([tr.V, tr.alpha, theta_deg * DEG, 0.0], [tr.delta, tr.delta], P), 0.0, atol=1e-9)


def test_closed_form_trim_agrees_with_scipy_root():
    theta = 1.0 * DEG

    def residual(z):
        V, alpha, delta = z
        f = derivatives([V, alpha, theta, 0.0], [delta, delta], P)
        return [f[0], f[1], f[3]]

    sol = root(residual, [70.0, 0.03, -0.02], method="hybr", options={"xtol": 1e-13})
    assert sol.success
    tr = trim(theta, P)
    assert_allclose([tr.V, tr.alpha, tr.delta], sol.x, rtol=1e-9)


def test_trim_scaled_equals_trim_of_scaled_params():
    scale = np.linspace(0.85, 1.15, 14)
    names = ["Cx1", "Cx2", "Cx3", "Cx4", "Cz1", "Cz2", "Cz3", "Cz4", "Cz5", "Cm1", "Cm2", "Cm3", "Cm4", "Cm5"]
    slow = trim(0.5 * DEG, P.scaled(dict(zip(names, scale))))
    fast = trim_scaled(0.5 * DEG, P, scale)
    assert_allclose(fast, slow, rtol=1e-12)


def test_trim_arrays_and_bad_input():
    th = np.array([-0.54, 0.0, 1.55]) * DEG
    tr = trim(th, P)
    assert tr.V.shape == (3,)
    assert_allclose(tr.V[1], trim(0.0, P).V)
    with pytest.raises(ValueError, match="finite"):
        trim(float("nan"), P)


@pytest.mark.parametrize(
    "theta_deg, sp, ph", [(-0.54, (3.44, 0.75), (0.134, 0.15)), (0.0, (3.37, 0.73), (0.139, 0.14)),
                          (1.55, (3.15, 0.69), (0.154, 0.12)), (4.44, (2.80, 0.61), (0.191, 0.08))]
)  # fmt: skip
def test_linearisation_modes_match_model_table(theta_deg, sp, ph):
    modes = linearize(theta_deg * DEG, P).modes()
    assert_allclose(modes["short_period"], sp, rtol=0.02)
    assert_allclose(modes["phugoid"], ph, rtol=0.05, atol=0.005)


def _forces(x, u):
    """Fx, Fz written out from docs/MODEL.md, independently of otter_gym.dynamics."""
    V, a, th, q = x
    delta = P.d[0] * u[0] + P.d[1] * u[1]
    qs = 0.5 * P.rho * V * V * P.S
    cx = P.Cx1 * a + P.Cx2 * a * a + P.Cx3 + P.Cx4 * delta
    cz = P.Cz1 * a + P.Cz2 * a * a + P.Cz3 + P.Cz4 * delta + P.Cz5 * q
    return qs * cx + P.Tx - P.m * P.g * math.sin(th), qs * cz + P.Tz + P.m * P.g * math.cos(th)


def test_body_axis_consistency_far_from_trim():
    """Integrate (u, w, θ, q) with u̇ = Fx/m − q w, ẇ = Fz/m + q u and compare V, α (docs/MODEL.md).

    Far from trim Fx is large, which tells the sign in α̇ apart; the flipped sign must fail."""
    x0 = np.array([80.0, 8.0 * DEG, 15.0 * DEG, 0.2])
    u = np.array([-8.0 * DEG, -8.0 * DEG])
    assert abs(_forces(x0, u)[0]) > 3e3  # genuinely far from trim (Fx ≈ 0.1 m g)

    def body(t, z):
        uu, ww, th, q = z
        x = [math.hypot(uu, ww), math.atan2(ww, uu), th, q]
        fx, fz = _forces(x, u)
        return [fx / P.m - q * ww, fz / P.m + q * uu, q, derivatives(x, u, P)[3]]

    def flipped(t, x):
        f = derivatives(x, u, P)
        fx, fz = _forces(x, u)
        f[1] = x[3] + (fx * math.sin(x[1]) + fz * math.cos(x[1])) / (P.m * x[0])
        return f

    z0 = [x0[0] * math.cos(x0[1]), x0[0] * math.sin(x0[1]), x0[2], x0[3]]
    opts = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-12}
    sb = solve_ivp(body, (0, 3), z0, **opts).y[:, -1]
    sm = solve_ivp(lambda t, x: derivatives(x, u, P), (0, 3), x0, **opts).y[:, -1]
    sf = solve_ivp(flipped, (0, 3), x0, **opts).y[:, -1]
    body_va = [math.hypot(sb[0], sb[1]), math.atan2(sb[1], sb[0])]
    assert_allclose(sm[:2], body_va, rtol=1e-7)
    assert abs(sf[1] - body_va[1]) > 1e-3


def test_rk4_matches_dop853_after_20_s():
    tr = trim(0.0, P)
    x0 = np.array([tr.V, tr.alpha, 3.0 * DEG, 0.05])
    u = np.array([tr.delta - 1.0 * DEG, tr.delta])
    ref = solve_ivp(lambda t, x: derivatives(x, u, P), (0, 20), x0, method="DOP853", rtol=1e-12, atol=1e-12)
    ours = integrate(x0, u, 20.0, 0.01, P)[-1]
    assert abs(ours[2] - ref.y[2, -1]) <= 1e-6
    assert_allclose(ours, ref.y[:, -1], rtol=1e-6, atol=1e-7)


def test_open_loop_trajectory_known_answer():
    traj = KA["open_loop_trajectory"]
    states = integrate(traj["initial_state"], traj["deflections"], traj["t"][-1], 0.01, P)
    step = round((traj["t"][1] - traj["t"][0]) / 0.01)
    assert_allclose(states[::step], traj["states"], rtol=1e-8, atol=1e-9)


def test_jit_and_numpy_rk4_agree():
    from otter_gym.dynamics import rk4_jit

    x = np.array([70.0, 0.05, 0.02, -0.03])
    u = np.array([-0.02, -0.03])
    delta = P.d[0] * u[0] + P.d[1] * u[1]
    a = rk4_step(x, u, 0.01, P, alpha_gust=0.004)
    b = rk4_jit(*x, delta, 0.004, P.physical_array(), P.coefficient_array(), 0.01)
    assert_allclose(a, b, rtol=1e-14)


def test_control_design_form_reproduces_pitch_acceleration():
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.uniform(55, 90, 50), rng.uniform(-0.1, 0.2, 50), rng.uniform(-0.2, 0.2, 50),
                         rng.uniform(-0.3, 0.3, 50)])  # fmt: skip
    u = rng.uniform(-0.3, 0.2, (50, 2))
    phi, theta_vec, b = control_design_terms(x[:, 0], x[:, 1], x[:, 3], P)
    delta = P.d[0] * u[:, 0] + P.d[1] * u[:, 1]
    assert b < 0
    assert_allclose(phi @ theta_vec + b * x[:, 0] ** 2 * delta, derivatives(x, u, P)[:, 3], rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"m": -1.0}, "m must be > 0"), ({"S": 0.0}, "S must be > 0"), ({"Iy": float("nan")}, "finite"),
     ({"Cm4": 0.5}, "Cm4"), ({"d": (0.7, 0.4)}, "sum"), ({"rho": float("inf")}, "finite")],
)  # fmt: skip
def test_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TwinOtterParams(**kwargs)


def test_scaled_rejects_unknown_coefficient():
    with pytest.raises(KeyError, match="Cq9"):
        P.scaled({"Cq9": 1.1})


def test_actuator_mapping_round_trip_and_validation():
    act = ActuatorParams()
    a = np.linspace(-1, 1, 11)
    d = act.to_deflection(a)
    assert_allclose(d[0], -26 * DEG)
    assert_allclose(d[-1], 14 * DEG)
    assert d[5] == 0.0
    assert_allclose(act.to_action(d), a)
    with pytest.raises(ValueError, match="rate_limit"):
        ActuatorParams(rate_limit_rad_s=0.0)
    with pytest.raises(ValueError, match="travel"):
        ActuatorParams(min_deflection_rad=0.1)


def test_a_second_process_reuses_the_compiled_integrator(tmp_path):
    """numba keys the disk cache of a closure by its pickled captured values; a captured compiled
    function pickles differently in every process, so such a function was compiled again, and left
    one more cache file, in every new process.  Two processes: the second adds no cache file."""
    script = ("import numpy as np\n"
              "from otter_gym.dynamics import TwinOtterParams, rk4_jit\n"
              "P = TwinOtterParams()\n"
              "print(rk4_jit(70.0, 0.05, 0.02, -0.03, -0.05, 0.0, P.physical_array(), P.coefficient_array(), 0.01))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    outputs, counts = [], []
    for _ in range(2):
        run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
        outputs.append(run.stdout)
        counts.append(len(list(tmp_path.rglob("*.nbc"))))
    assert counts[0] >= 1  # the cache is in use at all
    assert counts[1] == counts[0]
    assert outputs[0] == outputs[1]


def test_sincos_is_within_one_ulp_of_libm_and_propagates_non_finite_input():
    """The kernel's arithmetic-only sin/cos (vectorisable, unlike a libm call) against numpy's libm."""
    from otter_gym.jit_utils import SINCOS_RANGE_RAD, sincos

    rng = np.random.default_rng(11)
    x = np.concatenate([np.linspace(-7.0, 7.0, 200_001),  # every quadrant boundary the plant's angles reach
                        np.arange(-64, 65) * (np.pi / 4),  # the reduction's switch points themselves
                        rng.uniform(-SINCOS_RANGE_RAD, SINCOS_RANGE_RAD, 100_000), [0.0, -0.0, 1e-300, -1e-300]])
    s, c = sincos(x)
    ulp_s = np.spacing(np.abs(np.sin(x)).clip(np.finfo(float).tiny))
    ulp_c = np.spacing(np.abs(np.cos(x)).clip(np.finfo(float).tiny))
    # within 1 ulp of the value, or a few ulp of 1 where the result is near 0 (absolute accuracy)
    assert np.all(np.abs(s - np.sin(x)) <= np.maximum(ulp_s, 4 * np.spacing(1.0))), np.max(np.abs(s - np.sin(x)))
    assert np.all(np.abs(c - np.cos(x)) <= np.maximum(ulp_c, 4 * np.spacing(1.0))), np.max(np.abs(c - np.cos(x)))
    assert np.all(np.abs(s) <= 1.0) and np.all(np.abs(c) <= 1.0)
    # scalars (the compiled code's path) give the same numbers as arrays
    for v in (0.3, -2.9, 1234.5):
        assert sincos(v) == (sincos(np.array([v]))[0][0], sincos(np.array([v]))[1][0])
    with np.errstate(invalid="ignore"):
        bad = sincos(np.array([np.nan, np.inf, -np.inf]))
    assert np.isnan(bad[0]).all() and np.isnan(bad[1]).all()


def test_the_batched_rk4_block_equals_rk4_step_and_leaves_inactive_aircraft_alone():
    """otter_gym.envs.kernel._integrate_block (the vector env's vectorised integrator) against the
    numpy rk4_step, aircraft by aircraft, bit for bit; an inactive aircraft's row is not touched."""
    from otter_gym.envs import kernel as K

    rng = np.random.default_rng(5)
    n = 37  # not a multiple of the vector width: the loop's remainder is exercised too
    x = np.column_stack([rng.uniform(55, 90, n), rng.uniform(-0.1, 0.2, n), rng.uniform(-0.3, 0.3, n),
                         rng.uniform(-0.3, 0.3, n)])  # fmt: skip
    u = rng.uniform(-0.3, 0.2, (n, 2))
    gust = rng.normal(0.0, 2.0, n)
    ice = np.where(rng.random(n) < 0.5, 1.0, rng.uniform(0.7, 1.0, n))
    scale = rng.uniform(0.8, 1.2, (n, len(P.coefficient_array())))
    coef = P.coefficient_array()[None, :] * scale
    active = rng.random(n) < 0.8
    work = [x[:, k].copy() for k in range(4)]
    delta = P.d[0] * u[:, 0] + P.d[1] * u[:, 1]
    K._integrate_block(*work, delta, ice, gust, np.ascontiguousarray(coef.T), active,
                       tuple(float(v) for v in P.physical_array()), 0.01)  # fmt: skip
    got = np.column_stack(work)
    iced = np.array(K._ICED)
    for i in range(n):
        if not active[i]:
            assert np.array_equal(got[i], x[i])
            continue
        c = np.where(iced, coef[i] * ice[i], coef[i])
        p = dataclasses.replace(P, **dict(zip(COEFFICIENT_NAMES, c)))
        assert np.array_equal(got[i], rk4_step(x[i], u[i], 0.01, p, alpha_gust=gust[i] / x[i, 0])), i


def test_the_batched_rk4_loop_compiles_to_vector_instructions():
    """The reason for otter_gym.jit_utils.sincos and the work rows' layout: LLVM vectorises the RK4
    loop (4 aircraft per instruction).  A libm call, a checked division or a second array view of
    the same rows in that loop would silently make it scalar again, about 4× slower."""
    import numba

    from otter_gym.envs import kernel as K

    fresh = numba.njit(error_model="numpy")(K._integrate_block.py_func)  # the disk cache can't be inspected
    row = np.zeros(8)
    fresh(row, row.copy(), row.copy(), row.copy(), row.copy(), row.copy(), row.copy(), np.zeros((14, 8)),
          np.zeros(8, dtype=np.bool_), tuple(float(v) for v in P.physical_array()), 0.01)  # fmt: skip
    ir = fresh.inspect_llvm(fresh.signatures[0])
    assert re.search(r"<\d+ x double>", ir), "the RK4 loop was not vectorised"
    assert "@llvm.sin.f64" not in ir and "@llvm.cos.f64" not in ir
