"""Tests of the reference policy PPCFTC (otter_gym/policies/ppc_ftc.py) and its math."""

from __future__ import annotations

import ast
import dataclasses
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from _batching import assert_batch_equals_single

import otter_gym  # noqa: F401  (registers the env)
from otter_gym.envs import loss_reason
from otter_gym.levels import LEVELS
from otter_gym.observation import OBSERVATION_NAMES, ObsIndex
from otter_gym.performance import (
    fixed_time_advance,
    fixed_time_advance_jit,
    inverse_transform,
    performance_function,
    settling_time_bound_least,
    settling_time_bound_polyakov,
    settling_time_from,
    transform,
)
from otter_gym.policies import PPCFTC, PPCFTCConfig
from otter_gym.policies import ppc_ftc as mod
from otter_gym.scenarios import PAPER_OFFSETS_DEG
from otter_gym.units import DEG

PAPER_OFFSETS = PAPER_OFFSETS_DEG


@pytest.fixture(scope="module")
def paper_env():
    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper")
    yield env
    env.close()


def _run(env, policy, options, seed=0):
    """Closed loop; returns per-step arrays (time, error, bounds, cost, diagnostics)."""
    obs, info = env.reset(seed=seed, options=options)
    log = {k: [] for k in ("t", "e", "lo", "up", "cost", "z1", "z2", "alpha1", "alpha1_dot", "theta_hat",
                           "varpi_hat", "wait")}  # fmt: skip
    start = True
    while True:
        a, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        d = policy.diagnostics
        for key in ("z1", "z2", "alpha1", "alpha1_dot", "wait"):
            log[key].append(d[key][0])
        log["theta_hat"].append(policy.theta_hat[0])
        log["varpi_hat"].append(policy.varpi_hat[0])
        obs, _, term, trunc, info = env.step(a)
        log["t"].append(info["time"])
        log["e"].append(info["error"])
        log["lo"].append(info["bound_lower"])
        log["up"].append(info["bound_upper"])
        log["cost"].append(info["cost"])
        if term or trunc:
            break
    out = {k: np.asarray(v) for k, v in log.items()}
    out["loss"] = loss_reason(info["loss_of_control"])
    return out


# --- boundary functions and transformation ----------------------------------------------------


@pytest.mark.parametrize("lam_a, lam_b, iota_a, iota_b", [(0.12, 0.6, 2.3, 0.5), (0.1, 0.57, 2.3, 0.5),
                                                          (2.0, 0.3, 1.5, 0.5)])  # fmt: skip
def test_boundary_settling_time_bounds_hold(lam_a, lam_b, iota_a, iota_b):
    dt = 1e-3
    least = settling_time_bound_least(lam_a, lam_b, iota_a, iota_b)
    polyakov = settling_time_bound_polyakov(lam_a, lam_b, iota_a, iota_b)
    assert least <= polyakov
    # large η0 included: above η = 1 the step is taken in w = η^(1−ιa), where it is not stiff
    for eta0 in (1e4, 100.0, 20.0, 1.0, 0.05):
        eta, t = np.float64(eta0), 0.0
        while eta > 0.0:
            eta = fixed_time_advance(eta, dt, lam_a, lam_b, iota_a, iota_b)
            t += dt
            assert t < polyakov + 1.0, "boundary did not settle within the Polyakov bound"
        exact = settling_time_from(eta0, lam_a, lam_b, iota_a, iota_b)
        assert t <= least + dt
        assert abs(t - exact) <= 2 * dt + 1e-3 * exact
    # the compiled twin the controller runs is the same map
    for eta0 in (3.0, 0.4, 1e-3):
        ref = fixed_time_advance(eta0, 0.01, lam_a, lam_b, iota_a, iota_b)
        assert fixed_time_advance_jit(eta0, 0.01, lam_a, lam_b, iota_a, iota_b) == pytest.approx(float(ref), rel=1e-12)


def test_transform_inverse_is_identity():
    rng = np.random.default_rng(0)
    delta = rng.uniform(0.05, 5.0, 2000)
    z = rng.standard_normal(2000) * 10.0 ** rng.uniform(-6, 6, 2000)
    e = inverse_transform(z, delta)
    assert np.all(np.abs(e) < delta)
    np.testing.assert_allclose(transform(e, delta), z, rtol=1e-8, atol=1e-12)
    e2 = rng.uniform(-0.999, 0.999, 2000) * delta
    np.testing.assert_allclose(inverse_transform(transform(e2, delta), delta), e2, rtol=1e-9, atol=1e-14)


# --- exact derivative of the virtual control --------------------------------------------------


def test_alpha1_dot_matches_finite_differences_on_smooth_trajectory():
    """``virtual_control`` along an analytic trajectory (θ, θr, p, δ all smooth)."""
    k1 = 2.0

    def signals(t):
        thr_d, thr_dd = 0.01 * np.cos(0.5 * t), -0.005 * np.sin(0.5 * t)
        e = 0.2 * np.exp(-0.7 * t) * np.cos(1.3 * t) + 0.01
        e_d = 0.2 * np.exp(-0.7 * t) * (-0.7 * np.cos(1.3 * t) - 1.3 * np.sin(1.3 * t))
        q = thr_d + e_d
        p, p_d, p_dd = performance_function(t, 20 * DEG, DEG, 3.0)
        delta = 0.3 + 0.8 * np.exp(-t)
        return e / p, thr_d, thr_dd, q, p, p_d, p_dd, delta, -0.8 * np.exp(-t), 0.8 * np.exp(-t), k1

    t = np.linspace(0.05, 5.0, 400)
    t = t[np.abs(t - 3.0) > 1e-3]
    h = 1e-5
    _, ad = mod.virtual_control(*signals(t))
    fd = (mod.virtual_control(*signals(t + h))[0] - mod.virtual_control(*signals(t - h))[0]) / (2 * h)
    np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_alpha1_dot_matches_finite_differences_in_closed_loop(paper_env):
    """α̇1 computed by the policy vs central differences of its α1 along a closed-loop run."""
    pol = PPCFTC(paper_env)
    run = _run(paper_env, pol, {"initial_error_deg": 5.0, "faults": [], "duration_s": 8.0})
    a1, ad, e, dt = run["alpha1"], run["alpha1_dot"], run["e"], paper_env.unwrapped.dt
    fd = (a1[2:] - a1[:-2]) / (2 * dt)
    mid = ad[1:-1]
    # skip the kinks: a sign change of e (the active boundary switches) and the first steps
    sign = np.sign(e)
    smooth = (sign[:-2] == sign[1:-1]) & (sign[1:-1] == sign[2:]) & (run["wait"][1:-1] == 0)
    smooth[:5] = False
    assert smooth.sum() > 0.9 * len(smooth)
    scale = np.abs(mid[smooth]).max()
    err = np.abs(fd[smooth] - mid[smooth])
    assert err.max() < 0.02 * scale
    assert np.median(err) < 1e-3 * scale


# --- Lyapunov function ------------------------------------------------------------------------


def test_lyapunov_function_non_increasing_on_nominal_run():
    """V = ½c z1² + (δ2² − z2²)^(−½) + ½ϑ̃ᵀΓϑ⁻¹ϑ̃ + ϖ̃²/(2Γϖ) on a fault-free, exact-model run.

    The proof covers the plant of the control design: no servo lag.  With the env's 20 ms lag
    (unmodelled dynamics the adaptation partly absorbs) V still falls overall but rises in
    single steps, by up to ~1 % of V(0) with the default Γϑ; that is the classic robustness
    caveat of adaptive control, not a property this test asserts.  The paper's inner loop
    (``inner_loop="adaptive"``): the filter-based one has no such Lyapunov function.
    """
    from otter_gym.dynamics import ActuatorParams

    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper", actuator=ActuatorParams(servo_time_constant_s=0.0))
    pol = PPCFTC(env, config=PPCFTCConfig(inner_loop="adaptive", integral_gain=0.0))
    cfg = pol.config
    run = _run(env, pol, {"initial_error_deg": 0.3, "faults": [], "duration_s": 10.0})
    assert run["loss"] is None and pol.saturated_steps[0] == 0
    assert pol.excursions_e[0] == 0 and pol.excursions_z2[0] == 0 and pol.fault_detections[0] == 0
    th_err = run["theta_hat"] - pol.theta_nominal  # exact model: ϑ = nominal
    active = np.array(cfg.gamma_theta) > 0
    v_theta = 0.5 * np.sum(th_err[:, active] ** 2 / np.array(cfg.gamma_theta)[active], axis=1)
    w0 = run["varpi_hat"][:, 0] - 1.0  # healthy: 1/ζ = 1, no offset
    w1 = run["varpi_hat"][:, 1]
    v_barrier = (cfg.delta2_rad_s**2 - run["z2"] ** 2) ** -0.5 - 1.0 / cfg.delta2_rad_s
    V = (0.5 * cfg.lyapunov_weight * run["z1"] ** 2 + v_barrier + v_theta
         + w0**2 / (2 * cfg.gamma_varpi0) + w1**2 / (2 * cfg.gamma_varpi1))
    assert V[0] > 0
    assert V[-1] < 0.5 * V[0]
    assert np.all(np.diff(V) <= 1e-12 * V[0])  # non-increasing at every 10 ms step


# --- information the controller may use -----------------------------------------------------


def test_observation_has_no_fault_entry():
    for name in OBSERVATION_NAMES:
        assert not any(word in name.lower() for word in ("fault", "health", "stuck", "float", "loe"))


def test_policy_module_imports_no_fault_scenario_or_env_code():
    src = pathlib.Path(mod.__file__).read_text()
    tree = ast.parse(src)
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [(node.module or "")] + [a.name for a in node.names]
        for n in names:
            assert not any(bad in n for bad in ("faults", "scenarios", "envs")), n
    assert ".episode" not in src and ".scenario" not in src
    code = ("import sys, otter_gym.policies.ppc_ftc; "
            "print([m for m in sys.modules if m.startswith(('otter_gym.faults', 'otter_gym.scenarios', "
            "'otter_gym.envs'))])")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --- configuration ------------------------------------------------------------------------------


def test_bad_config_values_raise_value_error_naming_the_field():
    for field, value in (("k1", -1.0), ("kappa", 1.0), ("iota_b", 1.5), ("p_inf_rad", 1.0),
                         ("gamma_theta", (1.0, 2.0)), ("varpi0_init", 0.5), ("guard_eps", 0.0)):  # fmt: skip
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(PPCFTCConfig(), **{field: value})
    with pytest.raises(ValueError, match="preset"):
        PPCFTC(gym.make("otter_gym/TwinOtterPitch-v0"), preset="nope")


def test_paper_preset_maps_section5_values(paper_env):
    c = PPCFTC(paper_env, preset="paper").config
    assert (c.k1, c.k2, c.tp_s, c.varpi0_init) == (1.3, 2.05, 0.5, 2.1)
    assert c.p0_rad == pytest.approx(20 * DEG) and c.p_inf_rad == pytest.approx(6 * DEG)
    assert c.gamma_theta == (0.12, 0.05, 0.65, 0.01) and c.theta_hat0 == (0.0, 0.0, 0.05, 0.0)


# --- batching ---------------------------------------------------------------------------------


def test_batch_equals_single_episodes():
    """One batched policy on the vector env (parallel kernel) == single policies on single envs."""
    batch, singles = assert_batch_equals_single(PPCFTC, n=300, seed=123, steps=250, picks=(0, 7, 151, 299))
    for pol, i in zip(singles, (0, 7, 151, 299)):
        assert np.array_equal(pol.theta_hat[0], batch.theta_hat[i])


# --- the paper scenario -----------------------------------------------------------------------


@pytest.mark.parametrize("e0", PAPER_OFFSETS_DEG)
def test_paper_offsets_succeed(paper_env, e0):
    pol = PPCFTC(paper_env)
    run = _run(paper_env, pol, {"initial_error_deg": e0})
    assert run["loss"] is None
    ss = np.abs(run["e"][run["t"] >= 16.0 - 1e-9]).max() / DEG
    assert ss <= 0.001  # achieved: 0.0008° (the done-when of the reference's rebuild)
    assert np.all(np.isfinite(run["theta_hat"])) and np.all(np.isfinite(run["varpi_hat"]))
    assert run["cost"].max() == 0.0


def test_estimates_stay_in_projection_box_on_compound_batch():
    from otter_gym.envs import TwinOtterPitchVectorEnv

    venv = TwinOtterPitchVectorEnv(num_envs=64, scenario="compound")
    pol = PPCFTC(venv, config=PPCFTCConfig(inner_loop="adaptive"))
    obs, _ = venv.reset(seed=5)
    box = pol.theta_box
    for _ in range(600):
        a, _ = pol.predict(obs)
        assert np.all(np.isfinite(a))
        obs = venv.step(a)[0]
        th, w = pol.theta_hat, pol.varpi_hat
        assert np.all(th >= box[0]) and np.all(th <= box[1])
        assert np.all(w[:, 0] >= 1.0) and np.all(w[:, 0] <= pol.config.varpi0_max)
        assert np.all(np.abs(w[:, 1]) <= pol.config.varpi1_max_rad)


def test_first_call_mid_episode_starts_inside_its_own_bound(paper_env):
    """Built (or reset) mid-episode, the controller scales e by p at that time, not p(0)."""
    from otter_gym.dynamics import ActuatorParams

    obs, _ = paper_env.reset(seed=0, options={"initial_error_deg": 1.0})
    hold = np.full(2, ActuatorParams().to_action(-1.37 * DEG))
    for _ in range(400):  # 4 s of open-loop trim hold: the clock of a fresh policy starts at t = 4 s
        obs, *_ = paper_env.step(hold)
    pol = PPCFTC(paper_env)
    lo, up = None, None
    obs_first = obs.copy()
    for _ in range(20):
        a, _ = pol.predict(obs)
        if lo is None:
            lo, up = pol.own_bounds()
        obs, *_ = paper_env.step(a)
    # the fresh controller puts e at the fraction κ of the bound on its side (global initialisation)
    e0 = float(obs_first[ObsIndex.ERROR])
    side = up[0] if e0 >= 0 else -lo[0]
    assert abs(e0) / side == pytest.approx(pol.config.kappa, rel=0.05)
    assert pol.excursions_e[0] == 0  # never clamped at its own bound


# --- the monitor, the filter, the packing ------------------------------------------------------


def test_fault_at_two_seconds_is_detected_and_the_error_reconverges():
    """The deadlock of the first version: a fault before the clock reached Tp was never relaxed.

    A segment jammed at +6° at t = 2 s (before Tp = 3 s, while the initial transient of an 8°
    error still runs): the monitor must declare it, and the error must come back inside
    the final nominal envelope and stay there with no clamp of its own bound in the last 4 s.
    """
    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper")
    pol = PPCFTC(env)
    faults = [{"segment": 0, "kind": "stuck", "onset_s": 2.0, "angle_deg": 6.0}]
    run = _run(env, pol, {"initial_error_deg": 8.0, "faults": faults, "duration_s": 12.0})
    assert run["loss"] is None
    assert pol.fault_detections[0] >= 1
    assert 2.0 <= pol.detection_time[0] <= 3.0
    late = run["t"] >= 8.0 - 1e-9
    assert np.abs(run["e"][late]).max() < 0.5 * DEG
    assert run["cost"].max() == 0.0


def test_filter_estimate_settles_to_zero_on_the_exact_nominal_model():
    """No noise, no fault, the exact nominal plant without servo lag: the unknown acceleration d̂
    the filter estimates stays near 0 once the start transient has passed."""
    from otter_gym.dynamics import ActuatorParams

    env = gym.make("otter_gym/TwinOtterPitch-v0", scenario="paper", actuator=ActuatorParams(servo_time_constant_s=0.0))
    pol = PPCFTC(env)
    obs, _ = env.reset(seed=0, options={"initial_error_deg": 0.0, "faults": [], "duration_s": 4.0})
    d_hat = []
    for _ in range(300):
        a, _ = pol.predict(obs)
        obs, *_ = env.step(a)
        d_hat.append(pol.accel_hat[0])
    # the reference's sine is flown on the nominal model: only the lag-free actuator model differs
    assert np.abs(d_hat[50:]).max() < 0.02  # rad/s², vs b V² · 1° ≈ 0.4 rad/s²


@pytest.mark.parametrize("level", sorted(LEVELS))
def test_relaxation_follows_each_levels_scored_fault_relaxation(level):
    """The design flown at each level's envelope: the relaxation closes like the scored one, and the final
    and the relaxed own bounds stay inside the scored ones (docs/CONTROLLER.md §10)."""
    spec = LEVELS[level].envelope
    cfg = PPCFTC(gym.make("otter_gym/TwinOtterPitch-v0", level=level)).design
    assert cfg.relax_settle_s == pytest.approx(spec.fault_settle_s - spec.fault_hold_s)
    assert cfg.relax_knee_rad == pytest.approx(spec.knee_deg * DEG)
    assert max(cfg.alpha_upper, cfg.alpha_lower) * cfg.p_inf_rad < spec.final_half_width_deg * DEG
    assert (max(cfg.alpha_upper, cfg.alpha_lower) + cfg.relax_max_eta) * cfg.p_inf_rad < spec.fault_half_width_deg * DEG


def test_level0_flies_todays_numbers_to_the_bit():
    """At level 0 every envelope ratio is 1.0 exactly, the design is the default config (the values it had
    before the envelope became an input, written out) and the packed kernel parameters equal the
    unscaled config's bit for bit (tests/test_levels.py's fingerprint flies them)."""
    assert mod.envelope_ratios(mod.LEVEL0_ENVELOPE) == (1.0, 1.0, 1.0, 1.0)
    env = gym.make("otter_gym/TwinOtterPitch-v0")
    pol = PPCFTC(env)
    d = pol.design
    assert (d.p_inf_rad, d.alpha_upper, d.alpha_lower, d.lyapunov_weight, d.integral_band_rad) == (
        1.0 * DEG, 0.32, 0.28, 3.0e-5, 0.1 * DEG)
    assert (d.relax_min_eta, d.relax_max_eta, d.relax_other_eta, d.relax_settle_s, d.relax_knee_rad) == (
        1.0, 1.5, 1.0, 5.5, 1.5 * DEG)
    assert dataclasses.replace(d, envelope_scaled=True) == pol.config == PPCFTCConfig()
    as_given = PPCFTC(env, config=PPCFTCConfig(envelope_scaled=False))
    assert pol._k.tolist() == as_given._k.tolist() and pol._kc.tolist() == as_given._kc.tolist()


def test_level2s_own_final_bound_is_inside_its_half_width():
    """Flown at level 2 (±0.15°), the controller's own bound settles to (−α̲ p∞, ᾱ p∞) with p∞ = 0.3°:
    +0.096°/−0.084°, inside ±0.15° (level 0's numbers would sit at +0.32°/−0.28°, outside it)."""
    w = LEVELS[2].envelope.final_half_width_deg * DEG
    env = gym.make_vec("otter_gym/TwinOtterPitch-v0", num_envs=4, vectorization_mode="vector_entry_point",
                       scenario="nominal", level=2)  # fmt: skip
    pol = PPCFTC(env)
    obs, _ = env.reset(seed=100_000)
    for _ in range(400):  # 4 s, past Tp = 3 s
        obs, *_ = env.step(pol.predict(obs)[0])
    lower, upper = pol.own_bounds()
    quiet = pol.fault_detections == 0
    assert quiet.any()
    np.testing.assert_allclose(upper[quiet], 0.32 * 0.3 * DEG, rtol=1e-12)
    np.testing.assert_allclose(lower[quiet], -0.28 * 0.3 * DEG, rtol=1e-12)
    assert np.all(upper[quiet] < w) and np.all(lower[quiet] > -w)


def test_an_explicit_config_is_kept_and_read_as_level0_values():
    """A config given is never changed: its envelope-dependent fields are level-0 values (scaled at level 2),
    or flown as given with envelope_scaled=False; the paper's values are flown as given."""
    env2 = gym.make("otter_gym/TwinOtterPitch-v0", level=2)
    cfg = PPCFTCConfig(p_inf_rad=0.5 * DEG, max_rate_rad_s=10 * DEG)
    pol = PPCFTC(env2, config=cfg)
    assert pol.config is cfg and cfg.p_inf_rad == 0.5 * DEG
    assert pol.design.p_inf_rad == pytest.approx(0.15 * DEG) and pol.design.max_rate_rad_s == 10 * DEG
    assert pol._k[mod.K_PINF] == pol.design.p_inf_rad
    fixed = dataclasses.replace(cfg, envelope_scaled=False)
    assert PPCFTC(env2, config=fixed).design is fixed
    assert PPCFTC(env2, config=fixed)._k[mod.K_PINF] == 0.5 * DEG
    assert PPCFTC(env2, preset="paper").design == PPCFTCConfig.paper()
    with pytest.raises(ValueError, match="envelope must be an EnvelopeSpec"):
        cfg.at_envelope({"final_half_width_deg": 0.15})


def test_kernel_parameters_are_packed_by_name():
    from otter_gym.policies.adaptive_core import KC_NAMES, N_KC, pack_fields

    env = gym.make("otter_gym/TwinOtterPitch-v0")
    pol = PPCFTC(env)
    assert pol._k.size == mod.N_K == len(mod.K_NAMES) and pol._kc.size == N_KC == len(KC_NAMES)
    assert pol._k[mod.K_NAMES.index("arm_time_s")] == pol.config.arm_time_s
    assert pol._k[mod.K_RMAX] == pol.config.max_rate_rad_s
    with pytest.raises(KeyError, match="extra"):
        pack_fields(pol.config, ("k1",), {"extra": 1.0}, ())
    with pytest.raises(AttributeError, match="no_such_field"):
        pack_fields(pol.config, ("no_such_field",))


def test_inner_loop_is_validated():
    with pytest.raises(ValueError, match="inner_loop"):
        PPCFTCConfig(inner_loop="pid")


def test_the_adaptive_family_shares_one_core_config():
    """PPCFTCConfig extends AdaptiveCoreConfig and re-declares none of its fields (one home for
    the shared tuning); the PPC-family baselines subclass the same base policy."""
    import baselines
    from otter_gym.policies.adaptive_core import AdaptiveBackstepping, AdaptiveCoreConfig

    core = {f.name for f in dataclasses.fields(AdaptiveCoreConfig)}
    assert issubclass(PPCFTCConfig, AdaptiveCoreConfig)
    assert not core & set(PPCFTCConfig.__annotations__)
    assert {f.name: f.default for f in dataclasses.fields(PPCFTCConfig) if f.name in core} == {
        f.name: f.default for f in dataclasses.fields(AdaptiveCoreConfig)}
    env = gym.make("otter_gym/TwinOtterPitch-v0")
    for name in ("ppc-ftc", "ppc-classic", "ppc-fixed-bound", "abs-ftc"):
        pol = baselines.make(name, env)
        assert isinstance(pol, AdaptiveBackstepping) and isinstance(pol.config, AdaptiveCoreConfig)


def test_each_laws_batch_loops_call_its_own_step_and_cache_beside_it():
    """``batch_loops`` copies one loop per law: the copy must call that law's step (a shared copy
    would run one law's code for all) and keep its disk cache beside the law's module, named by
    it (two laws under one cache name would load each other's machine code)."""
    import importlib
    import os

    names = set()
    laws = {"otter_gym.policies.ppc_ftc": lambda m: (m._control_kernel_serial, m._control_kernel_parallel),
            "baselines.abs_ftc": lambda m: m.AdaptiveBacksteppingFTC._KERNELS,
            "baselines.ppc_classic": lambda m: m.PPCClassic._KERNELS,
            "baselines.ppc_fixed_bound": lambda m: m.PPCFixedBound._KERNELS}  # fmt: skip
    for module, loops_of in laws.items():
        law = importlib.import_module(module)
        loops = loops_of(law)
        for loop in loops:
            assert loop.py_func.__globals__["_step"].py_func is law._step_core
            assert loop.py_func.__module__ == module
            assert os.path.samefile(loop._cache._cache_path, pathlib.Path(law.__file__).parent / "__pycache__")
            names.add(loop._cache._impl._filename_base)
    assert len(names) == 8
