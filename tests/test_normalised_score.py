"""The envelope score of an episode and the normalised score, PID = 0 and oracle = 100, with its
paired interval (docs/SCORING.md, "Envelope score" and "Normalised score")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from otter_gym.scoring import (
    METRICS,
    EpisodeRecord,
    metric_bounds,
    normalized_score,
    normalized_score_interval,
    score_episode,
)
from otter_gym.units import DEG

DT = 0.01
STEPS = 2000  # a 20 s episode


def _record(error_deg, lower_deg=-2.0, upper_deg=2.0, steps: int = STEPS, loss: str | None = None) -> EpisodeRecord:
    """An episode of ``steps`` scheduled steps that flew ``len(error_deg)`` of them (all, unless
    ``loss``), in a constant envelope."""
    e = np.asarray(error_deg, dtype=np.float64) * DEG
    n = len(e)
    return EpisodeRecord(
        time=np.arange(n + 1) * DT, error=np.concatenate([e[:1], e]), bound_lower=np.full(n + 1, lower_deg * DEG),
        bound_upper=np.full(n + 1, upper_deg * DEG), action=np.zeros((n, 2)), deflection_cmd=np.zeros((n, 2)),
        final_half_width=0.5 * DEG, duration_s=steps * DT, loss_of_control=loss)  # fmt: skip


def _score(*args, **kwargs) -> float:
    return score_episode(_record(*args, **kwargs))["envelope_score"]


def test_envelope_score_is_one_only_without_error_and_falls_as_the_error_grows():
    assert "envelope_score" in METRICS and metric_bounds("envelope_score") == (-1.0, 1.0)
    assert _score(np.zeros(STEPS)) == 1.0
    shares = (0.0, 0.1, 0.5, 0.9, 1.0, 3.0)  # of the 2° side
    scores = [_score(np.full(STEPS, 2.0 * c)) for c in shares]
    assert scores == pytest.approx([1.0, 0.9, 0.5, 0.1, 0.0, 0.0])
    assert all(a > b for a, b in itertools.pairwise(scores[:5]))  # strictly, inside the envelope
    assert _score(np.full(STEPS, 1e-3)) < 1.0
    # the side on the error's side: -0.5° of a 1° lower side and +2° of a 4° upper side both use half
    assert _score(np.full(STEPS, -0.5), lower_deg=-1.0, upper_deg=4.0) == pytest.approx(0.5)
    assert _score(np.full(STEPS, 2.0), lower_deg=-1.0, upper_deg=4.0) == pytest.approx(0.5)


def test_envelope_score_ranks_two_successful_episodes_by_how_close_they_track():
    wave = np.sin(np.linspace(0.0, 20.0, STEPS))
    close, loose = score_episode(_record(0.2 * wave)), score_episode(_record(1.6 * wave))
    assert close["success"] == loose["success"] == 1.0
    assert close["envelope_score"] > loose["envelope_score"] > 0.0


def test_a_loss_of_control_scores_below_any_episode_flown_to_the_end():
    worst_completed = score_episode(_record(np.full(STEPS, 30.0)))  # 15 times the envelope, all the way
    assert worst_completed["success"] == 0.0 and worst_completed["envelope_score"] == 0.0
    late = _score(np.zeros(STEPS - 100), loss="pitch")  # perfect for 19 s, then lost
    early = _score(np.zeros(100), loss="pitch")
    assert -1.0 <= early < late < worst_completed["envelope_score"]
    assert late == pytest.approx((STEPS - 100) / STEPS - 1.0)  # the steps not flown count 0
    assert early == pytest.approx(100 / STEPS - 1.0)
    # of two losses at the same time, the closer flying scores higher
    assert _score(np.full(1000, 1.0), loss="pitch") < _score(np.full(1000, 0.2), loss="pitch")


def test_envelope_score_is_bounded_and_orders_completed_above_lost():
    rng = np.random.default_rng(0)
    for _ in range(40):
        flown = int(rng.integers(1, STEPS + 1))
        lost = flown < STEPS or rng.random() < 0.2
        e = rng.normal(0.0, rng.choice([0.1, 1.0, 10.0]), size=flown)
        s = _score(e, lower_deg=-rng.uniform(0.5, 5.0), upper_deg=rng.uniform(0.5, 5.0), loss="alpha" if lost else None)
        assert (-1.0 <= s < 0.0) if lost else (0.0 <= s <= 1.0)


def test_normalised_score_puts_pid_at_0_and_the_oracle_at_100():
    assert normalized_score(0.93, x_pid=0.93, x_oracle=1.0) == 0.0
    assert normalized_score(1.0, x_pid=0.93, x_oracle=1.0) == 100.0
    assert normalized_score(0.8, 0.7, 0.9) == pytest.approx(50.0)
    assert normalized_score(0.6, 0.7, 0.9) == pytest.approx(-50.0)  # worse than PID
    assert normalized_score([0.7, 0.9, 1.0], 0.7, 0.9) == pytest.approx([0.0, 100.0, 150.0])


@pytest.mark.parametrize(("pid", "oracle"), [(1.0, 1.0), (0.9, 0.8), (math.nan, 1.0), (0.5, math.inf)])
def test_anchors_that_define_no_scale_raise(pid, oracle):
    with pytest.raises(ValueError, match=r"define no scale.*x_oracle > x_pid"):
        normalized_score(0.95, pid, oracle)
    with pytest.raises(ValueError, match="define no scale"):
        normalized_score_interval([0.95, 0.95], [pid, pid], [oracle, oracle], n_boot=50)


def _anchors(n: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    difficulty = rng.uniform(0.0, 0.3, size=n)  # what each episode does to every policy
    pid = 0.6 - difficulty + rng.normal(0.0, 0.02, size=n)
    oracle = pid + rng.uniform(0.1, 0.3, size=n)
    return pid, oracle


def test_normalised_interval_of_the_anchors_and_of_a_policy_halfway():
    pid, oracle = _anchors()
    assert normalized_score_interval(pid, pid, oracle) == (0.0, 0.0, 0.0)
    assert normalized_score_interval(oracle, pid, oracle) == pytest.approx((100.0, 100.0, 100.0))
    assert normalized_score_interval((pid + oracle) / 2, pid, oracle) == pytest.approx((50.0, 50.0, 50.0))
    rng = np.random.default_rng(1)
    x = pid + rng.uniform(0.0, 1.0, size=len(pid)) * (oracle - pid)
    score, lo, hi = normalized_score_interval(x, pid, oracle)
    assert score == pytest.approx(normalized_score(x.mean(), pid.mean(), oracle.mean()))
    assert lo < score < hi and hi - lo < 30.0
    assert normalized_score_interval(x, pid, oracle, rng=3) == normalized_score_interval(x, pid, oracle, rng=3)


def test_normalised_interval_aligns_episodes_by_key_and_refuses_other_episodes():
    pid, oracle = _anchors()
    x = (pid + 2 * oracle) / 3
    keys = list(range(100, 100 + len(pid)))
    order = np.random.default_rng(2).permutation(len(pid))
    shuffled = normalized_score_interval(x, pid[order], oracle[order], keys, [keys[i] for i in order],
                                         [keys[i] for i in order])  # fmt: skip
    assert shuffled == pytest.approx(normalized_score_interval(x, pid, oracle))
    with pytest.raises(ValueError, match="same episodes"):
        normalized_score_interval(x, pid[:-1], oracle)
    with pytest.raises(ValueError, match="none of them"):
        normalized_score_interval(x, pid, oracle, keys_x=keys)


def test_anchors_apart_on_one_episode_only_give_an_open_interval():
    pid = np.ones(200)
    pid[17] = 0.0  # PID fails one episode of 200, the oracle none: the scale is one episode
    score, lo, hi = normalized_score_interval(np.ones(200), pid, np.ones(200))
    assert score == 100.0 and (lo, hi) == (-math.inf, math.inf)


def test_strata_keep_each_suites_episodes_in_every_resample():
    # two suites, every episode of a suite alike: drawn within each suite the score cannot move;
    # drawn over both, the mix of the suites (and with it the score) changes from resample to resample
    suite = np.repeat(["loe", "stuck"], 10)
    pid = np.where(suite == "loe", 0.0, 0.5)
    oracle = np.where(suite == "loe", 1.0, 0.7)
    x = np.where(suite == "loe", 0.5, 0.7)
    stratified = normalized_score_interval(x, pid, oracle, strata=suite)
    pooled = normalized_score_interval(x, pid, oracle)
    assert stratified == pytest.approx((stratified[0],) * 3) and stratified[0] == pytest.approx(100 * 0.35 / 0.6)
    assert pooled[0] == pytest.approx(stratified[0]) and pooled[2] - pooled[1] > 5.0
    with pytest.raises(ValueError, match="strata has 3 labels for 20 episodes"):
        normalized_score_interval(x, pid, oracle, strata=["a", "b", "c"])


def test_training_seeds_that_disagree_widen_the_interval():
    pid, oracle = _anchors(n=60)
    seeds = np.stack([pid + f * (oracle - pid) for f in (0.1, 0.5, 0.9)])  # three training seeds
    hier = normalized_score_interval(seeds, pid, oracle)
    flat = normalized_score_interval(seeds.mean(axis=0), pid, oracle)
    assert hier[0] == pytest.approx(flat[0]) == pytest.approx(50.0)
    assert flat[2] - flat[1] < 1e-9 < 10.0 < hier[2] - hier[1]
