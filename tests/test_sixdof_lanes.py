"""A block's RK4 and engines (otter_gym.sixdof.lanes) are the aircraft's own (rigid_body.rk4_into_jit,
propulsion.propulsion_step_jit) bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jsbsim")  # the DHC-6 definition is read from the installed jsbsim package

from otter_gym.sixdof import lanes
from otter_gym.sixdof import propulsion as P
from otter_gym.sixdof.aerodynamics import ICING_TERMS, N_K, TAIL_DAMAGE_TERMS, PackedTables, pack_tables
from otter_gym.sixdof.atmosphere import isa_jit
from otter_gym.sixdof.batch import AircraftBatch, CoefficientFault
from otter_gym.sixdof.rigid_body import N_STATE, X_Q0, X_Q3, rk4_step_jit
from otter_gym.sixdof.trim import trim


@pytest.fixture(scope="module")
def batch():
    return AircraftBatch(1)


@pytest.fixture(scope="module")
def trimmed(batch):
    return trim(batch.rigid_body, batch.propulsion, 67.0, 1524.0)


def _spread(rng, batch, trimmed, m):
    """m states around the trim and far from it: α and β across and beyond the tables' ends (held there),
    rates, attitudes, altitudes; surfaces across their travel; each lane its own constants (the faults' terms
    scaled)."""
    x = np.tile(trimmed.state, (m, 1))
    speed = rng.uniform(20.0, 110.0, m)
    alpha = rng.uniform(-0.6, 0.9, m)
    beta = rng.uniform(-0.5, 0.5, m)
    x[:, 3] = speed * np.cos(alpha) * np.cos(beta)
    x[:, 4] = speed * np.sin(beta)
    x[:, 5] = speed * np.sin(alpha) * np.cos(beta)
    x[:, 10:13] = rng.normal(0.0, 0.5, (m, 3))
    q = rng.normal(0.0, 1.0, (m, 4))
    x[:, X_Q0:X_Q3 + 1] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 2] = -rng.uniform(0.0, 4000.0, m)
    surfaces = np.zeros((m, 4))
    surfaces[:, :3] = rng.uniform(-0.5, 0.4, (m, 3))
    held = np.tile(trimmed.propulsion, (m, 1)) * rng.uniform(0.0, 2.0, (m, 7))
    k = np.tile(batch.rigid_body.tables.k, (m, 1))
    for j in TAIL_DAMAGE_TERMS + ICING_TERMS:
        k[:, j] *= rng.uniform(0.3, 1.0, m)
    return x, surfaces, held, k


def _lanes_step(batch, x, surfaces, held, k, h):
    """One RK4 step of the m ≤ LANES aircraft through a block's scratch."""
    m = len(x)
    s = np.full(lanes.N_ROWS * lanes.PITCH, np.nan)  # (whatever the scratch held before: not read)
    rows = lambda r, n: s[r * lanes.PITCH:(r + n) * lanes.PITCH].reshape(n, lanes.PITCH)[:, :m]  # noqa: E731
    rows(lanes.R_X, N_STATE)[:] = x.T
    rows(lanes.R_AIN, 4)[:] = surfaces.T
    rows(lanes.R_HELD, 7)[:] = held.T
    rows(lanes.R_K, N_K)[:] = k.T
    air = np.array([isa_jit(-xi[2])[:2] for xi in x])
    rows(lanes.R_RHO, 1)[0], rows(lanes.R_SOUND, 1)[0] = air[:, 0], air[:, 1]
    lanes.rk4_lanes_jit(s, m, batch.rigid_body.body, batch.rigid_body.tables, h)
    return rows(lanes.R_Y, N_STATE).T.copy()


@pytest.mark.parametrize("m", [1, 13, lanes.LANES])
def test_a_block_steps_each_aircraft_as_the_aircraft_alone(batch, trimmed, m):
    rng = np.random.default_rng(m)
    x, surfaces, held, k = _spread(rng, batch, trimmed, m)
    got = _lanes_step(batch, x, surfaces, held, k, 0.01)
    t = batch.rigid_body.tables
    for i in range(m):
        want = rk4_step_jit(x[i], surfaces[i], held[i], batch.rigid_body.body, PackedTables(t.blob, t.index, k[i]),
                            0.01)  # fmt: skip
        assert np.array_equal(got[i], want), i
    assert np.all(np.isfinite(got))


def test_a_lane_that_turns_non_finite_leaves_the_others_alone(batch, trimmed):
    rng = np.random.default_rng(5)
    x, surfaces, held, k = _spread(rng, batch, trimmed, 8)
    x[3, 3:6] = 0.0  # no airspeed: the aerodynamics divide by zero
    got = _lanes_step(batch, x, surfaces, held, k, 0.01)
    assert not np.all(np.isfinite(got[3]))
    ok = np.arange(8) != 3
    alone = _lanes_step(batch, x[ok], surfaces[ok], held[ok], k[ok], 0.01)
    assert np.array_equal(got[ok], alone)


def test_a_lost_aircraft_stops_and_the_batch_goes_on(trimmed):
    """Substeps on a block: an aircraft whose state turns non-finite keeps its last finite state and is flagged;
    the others fly on as they would alone."""
    big = AircraftBatch(3, substeps=2)
    big.start(trimmed)
    big.state[1, 3:6] = 0.0
    alone = [AircraftBatch(1, substeps=2) for _ in range(2)]
    for a in alone:
        a.start(trimmed)
    commands = np.tile(big.trim_commands[:1], (3, 1)) + 0.01
    for _ in range(5):
        big.step(commands, big.trim_throttle)
        for a in alone:
            a.step(commands[:1], a.trim_throttle)
    assert big.lost.tolist() == [0, 1, 0]
    assert np.array_equal(big.state[1, 3:6], np.zeros(3))
    # its surfaces moved one substep a step (in the substep that failed), none after it: as one substep of that
    # length would move them
    one = AircraftBatch(1, dt=big.dt / 2)
    one.start(trimmed)
    for _ in range(5):
        one.step(commands[1:2], one.trim_throttle)
    assert np.array_equal(big.surfaces[1], one.surfaces[0])
    assert not np.array_equal(big.surfaces[0], big.surfaces[1])
    assert np.array_equal(big.state[0], alone[0].state[0]) and np.array_equal(big.state[2], alone[1].state[0])


@pytest.mark.parametrize("axis", [[0.0, 0.0, 1.0], [1.0, 0.5, 2.0], [0.0]])
def test_tables_need_ascending_breakpoints(axis):
    data = np.zeros(len(axis))
    with pytest.raises(ValueError, match="strictly ascending"):
        pack_tables([(np.array(axis), data)], np.zeros(N_K))


def _engines_spread(rng, batch, trimmed, m):
    """m aircraft's engines around the trim and far from it: N1 above and below its target, the propeller from
    stopped (the governor's rpm > 200 and the shaft's ω > 0.01 branches) to overspeed, the blade angle beyond its
    stops, the torque limiter active, inactive and tripped, failed engines; throttles over [0, 1]; air and body
    velocities and rates spread as for the RK4."""
    x, _, _, _ = _spread(rng, batch, trimmed, m)
    engines = np.tile(trimmed.engines, (m, 1, 1))
    engines[:, :, P.E_N1] *= rng.uniform(0.6, 1.4, (m, 2))
    engines[:, :, P.E_RPM] = rng.choice([0.0, 150.0, 1000.0, 2200.0, 2600.0], (m, 2)) * rng.uniform(0.9, 1.1, (m, 2))
    engines[:, :, P.E_PITCH] = rng.uniform(-5.0, 95.0, (m, 2))
    engines[:, :, P.E_THROTTLE] = rng.uniform(0.0, 1.0, (m, 2))
    engines[:, :, P.E_IELU] = rng.choice([0.0, 1.0], (m, 2))
    limit = batch.propulsion.k[P.P_IELU]
    engines[:, :, P.E_TORQUE] = rng.choice([-1.0, 1.0], (m, 2)) * limit * rng.uniform(0.5, 1.5, (m, 2))
    engines[:, :, P.E_FAILED] = rng.uniform(size=(m, 2)) < 0.25
    throttle = rng.uniform(0.0, 1.0, (m, 2))
    throttle[::5] = engines[::5, :, P.E_THROTTLE]  # at the limiter's throttle exactly (its >= branches)
    return x, engines, throttle


@pytest.mark.parametrize("m", [1, 13, lanes.LANES])
def test_a_blocks_engines_are_each_aircrafts_own(batch, trimmed, m):
    rng = np.random.default_rng(100 + m)
    x, engines, throttle = _engines_spread(rng, batch, trimmed, m)
    air = np.array([isa_jit(-xi[2]) for xi in x])
    s = np.full(lanes.N_ROWS * lanes.PITCH, np.nan)  # (whatever the scratch held before: not read)
    rows = lambda r, n: s[r * lanes.PITCH:(r + n) * lanes.PITCH].reshape(n, lanes.PITCH)[:, :m]  # noqa: E731
    rows(lanes.R_X, N_STATE)[:] = x.T
    rows(lanes.R_RHO, 1)[0], rows(lanes.R_SOUND, 1)[0], rows(lanes.R_PRESSURE, 1)[0] = air[:, 0], air[:, 1], air[:, 3]
    rows(lanes.R_THROTTLE, 2)[:] = throttle.T
    rows(lanes.R_ENGINE, 2 * P.N_ENGINE_STATE)[:] = engines.reshape(m, -1).T
    lanes.propulsion_lanes_jit(s, m, batch.propulsion, 1.0, 0.01)
    got_engines = rows(lanes.R_ENGINE, 2 * P.N_ENGINE_STATE).T.reshape(m, 2, P.N_ENGINE_STATE)
    got_held = rows(lanes.R_HELD, 7).T
    for i in range(m):
        e, out = engines[i].copy(), np.empty(7)
        P.propulsion_step_jit(e, throttle[i], 1.0, *x[i, 3:6], *x[i, 10:13], air[i, 0], air[i, 1], air[i, 3], 0.01,
                            batch.propulsion, out)  # fmt: skip
        assert np.array_equal(got_engines[i], e), i
        assert np.array_equal(got_held[i], out), i
    assert np.all(np.isfinite(got_held))
    # the spread reached the branches it is there for
    assert (engines[:, :, P.E_FAILED].any() and (engines[:, :, P.E_RPM] < 200.0).any()) or m == 1


def test_a_block_flies_an_aircrafts_coefficient_faults_and_its_clean_restart_as_it_alone():
    """The block keeps a clean aircraft's constants in its rows from step to step: an aircraft flown clean, then
    damaged, then clean again flies each of those episodes as it would alone (the aircraft-by-aircraft path)."""
    big, alone = AircraftBatch(8), AircraftBatch(1)
    tr = trim(big.rigid_body, big.propulsion, 67.0, 1524.0)
    damage = [CoefficientFault("tail_damage", 0.05, 0.6)]
    commands = np.tile(big.trim_commands[:1] + 0.01, (8, 1))
    for episode in range(3):
        big.start(tr)
        alone.start(tr)
        if episode == 1:
            big.set_coefficient_faults(np.array([2]), damage)
            alone.set_coefficient_faults(np.array([0]), damage)
        for _ in range(20):
            big.step(commands, big.trim_throttle)
            alone.step(commands[:1], alone.trim_throttle)
        assert np.array_equal(big.state[2], alone.state[0]), episode
        assert np.array_equal(big.engines[2], alone.engines[0]), episode
    assert np.array_equal(big.state[2], big.state[3])  # clean again: as its clean neighbour
