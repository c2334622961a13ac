"""References, turbulence and the envelope's closed form: exact derivatives and statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from otter_gym.disturbances import TURBULENCE_LEVELS, dryden_filter
from otter_gym.performance import (
    envelope_rates,
    fixed_time_advance,
    fixed_time_decay_closed_form,
    settling_time_bound_least,
    settling_time_from,
)
from otter_gym.references import reference_from_dict
from otter_gym.units import DEG


@pytest.mark.parametrize(
    "spec",
    [
        {"kind": "constant", "offset_deg": 1.5},
        {"kind": "sine", "amplitude_deg": 1.2, "frequency_rad_s": 0.5, "phase_rad": 0.3},
        {"kind": "steps", "amplitude_deg": 2.0, "period_s": 3.0, "rise_time_s": 1.0},
        {"kind": "steps", "times_s": [1.0, 4.0], "values_deg": [3.0, -1.0], "rise_time_s": 0.5},
        {"kind": "random", "amplitude_deg": 2.0, "max_frequency_rad_s": 1.0, "components": 4},
    ],
)
def test_reference_derivatives_are_exact(spec):
    ref = reference_from_dict(spec, np.random.default_rng(0))
    t = np.linspace(0.0, 20.0, 4001)
    r, rd, rdd = ref.evaluate(t, theta_trim=0.01)
    h = 1e-5
    rp, rdp, _ = ref.evaluate(t + h, 0.01)
    rm, rdm, _ = ref.evaluate(t - h, 0.01)
    # θ̈r is continuous but its derivative jumps at the start and end of each smoothed step,
    # where a central difference is first-order only: leave those instants out of the check
    knots = np.array([k for tj, _ in ref.steps for k in (tj, tj + ref.rise_time_s)])
    smooth = np.all(np.abs(t[:, None] - knots[None, :]) > 2 * h, axis=1) if len(knots) else np.ones_like(t, bool)
    assert_allclose(rd, (rp - rm) / (2 * h), atol=1e-8)
    assert_allclose(rdd[smooth], ((rdp - rdm) / (2 * h))[smooth], atol=1e-6)
    assert np.max(np.abs(r - 0.01)) <= ref.max_excursion_rad() + 1e-12


def test_steps_reach_their_levels():
    ref = reference_from_dict({"kind": "steps", "times_s": [1.0, 4.0], "values_deg": [3.0, -1.0],
                               "rise_time_s": 0.5}, np.random.default_rng(0))  # fmt: skip
    r, _, _ = ref.evaluate(np.array([0.9, 2.0, 5.0]))
    assert_allclose(r / DEG, [0.0, 3.0, -1.0], atol=1e-12)


@pytest.mark.parametrize("level", ["light", "moderate", "severe"])
def test_dryden_stationary_std_is_sigma(level):
    sigma = TURBULENCE_LEVELS[level]
    f = dryden_filter(sigma, 0.01, 75.0)
    assert math.isclose(f.stationary_std(), sigma, rel_tol=1e-9)
    rng = np.random.default_rng(0)
    s = np.linalg.cholesky(f.P0) @ rng.standard_normal((2, 400))  # 400 independent chains
    w = []
    for _ in range(3000):
        s = f.Ad @ s + f.Ld @ rng.standard_normal((2, 400))
        w.append(f.C @ s)
    assert math.isclose(np.std(w), sigma, rel_tol=0.03)


def test_envelope_closed_form_solves_its_ode_and_meets_the_bound():
    lam_a, lam_b = envelope_rates(8.0, 1.5 * DEG)
    assert math.isclose(settling_time_bound_least(lam_a, lam_b, 1.5, 0.5), 8.0, rel_tol=1e-12)
    eta0 = 0.6
    t = np.linspace(0, 9, 9001)
    eta = fixed_time_decay_closed_form(eta0, t, lam_a, lam_b)
    d = np.gradient(eta, t)
    live = eta[1:-1] > 1e-4
    rhs = -lam_a * eta**1.5 - lam_b * eta**0.5
    assert_allclose(d[1:-1][live], rhs[1:-1][live], rtol=2e-3, atol=1e-6)
    t_settle = t[np.argmax(eta == 0.0)]
    assert t_settle <= 8.0
    assert math.isclose(t_settle, settling_time_from(eta0, lam_a, lam_b, 1.5, 0.5), abs_tol=2e-3)
    # the RK4 integrator in y = η^(1/2) agrees with the closed form
    e = eta0
    for _ in range(300):
        e = fixed_time_advance(e, 0.01, lam_a, lam_b, 1.5, 0.5)
    assert_allclose(e, fixed_time_decay_closed_form(eta0, 3.0, lam_a, lam_b), rtol=1e-6)


def test_the_kernels_closed_form_from_its_constants_is_the_closed_form_exactly():
    """The env's kernel evaluates the boundary from constants computed once per episode and skips
    the ``tan`` once converged: bit for bit the compiled closed form it used to call for every
    step (the episodes did not change), and numpy's array form to round-off."""
    from otter_gym.performance import closed_form_from_phase_jit, closed_form_jit, closed_form_phase_jit

    lam_a, lam_b = envelope_rates(7.5, 1.5 * DEG)
    for eta0 in (0.0, 1e-6, 0.02, 0.3, 2.0):
        phase0, omega, ratio = closed_form_phase_jit(eta0, lam_a, lam_b)
        t = np.linspace(0.0, 12.0, 241)
        expected = fixed_time_decay_closed_form(eta0, t, lam_a, lam_b)
        got = np.array([closed_form_from_phase_jit(phase0, omega, ratio, ti) for ti in t])
        assert_array_equal(got, [closed_form_jit(eta0, ti, lam_a, lam_b) for ti in t])
        assert_allclose(got, expected, rtol=1e-13, atol=0.0)
        assert expected[-1] == 0.0 and (eta0 == 0.0 or expected[0] > 0.0)


def _decay_probe():
    """A compiled caller of decay_at_jit, as the kernels call it (t = n·dt, then the hold)."""
    import numba

    from otter_gym.performance import decay_at_jit

    @numba.njit
    def probe(phase0, omega, ratio, hold, dt, n, table, key):
        return decay_at_jit(phase0, omega, ratio, hold, max(n * dt - hold, 0.0), n, table, key)

    return probe


@pytest.mark.parametrize("eta0, hold, max_steps", [(0.3, 0.5, 2000), (2.0, 0.0, 2000), (0.0, 0.5, 2000),
                                                    (0.3, 0.5, 40)])  # fmt: skip
def test_a_decay_table_is_the_closed_form_at_every_step_bit_for_bit(eta0, hold, max_steps):
    """The side of an envelope away from e(0) read from a table (performance.decay_by_step) is the closed form
    computed at each step, bit for bit: on the table, after it (converged: 0), for other constants (computed) and,
    for a table cut short of convergence (max_steps 40), after its end (computed)."""
    from otter_gym.performance import (
        DK_CONVERGED,
        DK_LENGTH,
        closed_form_from_phase_jit,
        closed_form_phase_jit,
        decay_by_step,
    )

    dt = 0.01
    lam_a, lam_b = envelope_rates(3.0, 1.5 * DEG)
    phase0, omega, ratio = closed_form_phase_jit(eta0, lam_a, lam_b)
    table, key = decay_by_step(phase0, omega, ratio, hold, dt, max_steps)
    assert key[DK_CONVERGED] == (max_steps == 2000) and key[DK_LENGTH] == len(table)
    probe = _decay_probe()
    for n in range(0, 600):
        want = closed_form_from_phase_jit(phase0, omega, ratio, max(n * dt - hold, 0.0))
        assert probe(phase0, omega, ratio, hold, dt, n, table, key) == want, n
        # other constants than the table's: computed, not read
        other = closed_form_from_phase_jit(phase0 * 0.9, omega, ratio, max(n * dt - hold, 0.0))
        assert probe(phase0 * 0.9, omega, ratio, hold, dt, n, table, key) == other, n
    assert (eta0 == 0.0 or table[0] > 0.0) and (max_steps == 40 or table[-1] == 0.0)


@pytest.mark.parametrize("kwargs", [{"max_steps": 0}, {"max_steps": 2.5}, {"dt": 0.0}, {"phase0": math.nan},
                                    {"omega": math.inf}])  # fmt: skip
def test_a_decay_table_refuses_bad_constants(kwargs):
    from otter_gym.performance import decay_by_step

    args = {"phase0": 0.7, "omega": 0.2, "ratio": 0.16, "hold_s": 0.5, "dt": 0.01, "max_steps": 100} | kwargs
    with pytest.raises(ValueError, match="decay_by_step"):
        decay_by_step(**args)
