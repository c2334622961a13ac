"""The whole aircraft's batch (otter_gym.sixdof.batch): one aircraft and N agree bit for bit; trims hold."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jsbsim")  # the DHC-6 definition is read from the installed jsbsim package

from otter_gym.sixdof.atmosphere import isa_jit
from otter_gym.sixdof.batch import AircraftBatch
from otter_gym.sixdof.propulsion import propulsion_step_jit
from otter_gym.sixdof.rigid_body import rk4_step_jit
from otter_gym.sixdof.trim import trim


@pytest.fixture(scope="module")
def trimmed():
    b = AircraftBatch(1)
    return trim(b.rigid_body, b.propulsion, 67.0, 1524.0)


def _commands(rng, n, steps):
    """Random surface commands [rad] and throttles, some beyond the travel (the kernel clips)."""
    return rng.uniform(-0.5, 0.4, (steps, n, 5)), rng.uniform(0.2, 1.0, (steps, n, 2))


@pytest.mark.parametrize("n", [3, 300])  # the serial and the parallel kernel
def test_n_aircraft_equal_n_batches_of_one(trimmed, n):
    rng = np.random.default_rng(0)
    commands, throttle = _commands(rng, n, 50)
    big = AircraftBatch(n)
    big.start(trimmed)
    singles = [AircraftBatch(1) for _ in range(3)]
    for s in singles:
        s.start(trimmed)
    for k in range(50):
        big.step(commands[k], throttle[k])
        for j, s in enumerate(singles):
            s.step(commands[k, j:j + 1], throttle[k, j:j + 1])
    for j, s in enumerate(singles):
        assert np.array_equal(big.state[j], s.state[0])
        assert np.array_equal(big.engines[j], s.engines[0])
        assert np.array_equal(big.surfaces[j], s.surfaces[0])
    assert np.all(np.isfinite(big.state)) and np.all(big.lost == 0)


def test_the_batch_flies_the_checked_model(trimmed):
    """With the surfaces at their trim (no actuator motion), the batch's step is one propulsion frame and one
    RK4 step of the JSBSim-checked functions, exactly; and the trim holds (10 s, speed within 1e-6 m/s)."""
    b = AircraftBatch(1)
    b.start(trimmed)
    x, engines = trimmed.state.copy(), trimmed.engines.copy()
    out = np.zeros(7)
    for _ in range(1000):
        b.step(b.trim_commands, b.trim_throttle)
        rho, a, _, pressure = isa_jit(-x[2])
        propulsion_step_jit(engines, b.trim_throttle[0], 1.0, *x[3:6], *x[10:13], rho, a, pressure, b.dt, b.propulsion,
                            out)  # fmt: skip
        x = rk4_step_jit(x, trimmed.surfaces, out, b.rigid_body.body, b.rigid_body.tables, b.dt)
    assert np.array_equal(b.state[0], x)
    assert np.linalg.norm(x[3:6]) == pytest.approx(trimmed.airspeed_mps, abs=1e-6)
    assert x[2] == pytest.approx(trimmed.state[2], abs=1e-4)  # level: the height held within 0.1 mm


def test_surfaces_move_at_their_rate_and_stop_at_their_travel(trimmed):
    b = AircraftBatch(1)
    b.start(trimmed)
    commands = b.trim_commands.copy()
    commands[0, 4] = 1.0  # rudder command beyond its stop
    start = b.surfaces[0, 4]
    b.step(commands, b.trim_throttle)
    assert b.surfaces[0, 4] - start == pytest.approx(b.servo[0] * b.dt)  # rate-limited
    for _ in range(200):
        b.step(commands, b.trim_throttle)
    assert b.surfaces[0, 4] == b.travel[4, 1]


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="n must be"):
        AircraftBatch(0)
    with pytest.raises(ValueError, match="dt must be"):
        AircraftBatch(2, dt=0.0)
    b = AircraftBatch(2)
    with pytest.raises(ValueError, match=r"\(2, 5\)"):
        b.step(np.zeros((2, 4)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        b.step(np.full((2, 5), np.nan), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        b.step(np.zeros((2, 5)), np.full((2, 2), 1.5))


def test_surface_faults_act_on_their_own_surface(trimmed):
    """A jam holds its surface where it was at onset whatever the command; a loss of effectiveness scales its
    deflection; the other surfaces are untouched; a second batch without faults diverges only from the onset."""
    from otter_gym.faults import FaultSpec

    faulty, healthy = AircraftBatch(1), AircraftBatch(1)
    for b in (faulty, healthy):
        b.start(trimmed)
    faulty.set_faults(0, [FaultSpec(4, "stuck", 0.5), FaultSpec(2, "loe", 0.0, health=0.5)])
    commands = faulty.trim_commands.copy()
    commands[0, 4] += 0.1  # the rudder asked to move: the jam from t = 0.5 s stops it
    for k in range(100):
        for b in (faulty, healthy):
            b.step(commands, b.trim_throttle)
        if k == 60:  # after the onset
            held = faulty.applied[0, 4]
    assert faulty.applied[0, 4] == held != faulty.surfaces[0, 4]
    assert faulty.applied[0, 2] == pytest.approx(0.5 * faulty.surfaces[0, 2], rel=1e-15)
    assert np.array_equal(faulty.applied[0, [0, 1, 3]], faulty.surfaces[0, [0, 1, 3]])
    assert not np.array_equal(faulty.state, healthy.state)
    with pytest.raises(ValueError, match="surface"):
        faulty.set_faults(0, [FaultSpec(7, "loe", 0.0, health=0.5)])
    with pytest.raises(ValueError, match="kind"):
        faulty.set_faults(0, [FaultSpec(1, "gyro_bias", 0.0)])
