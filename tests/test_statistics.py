"""Intervals of the benchmark tables: hierarchical bootstrap, paired differences, Wilson."""

from __future__ import annotations

import math

import numpy as np
import pytest

from otter_gym.scoring import confidence_interval, hierarchical_bootstrap, paired_difference

REPS = 200
N_BOOT = 500


def _width(c):
    return c[2] - c[1]


def _coverage(seed: int, interval, truth: float) -> float:
    """Share of REPS repetitions whose interval ``interval(rng, i)`` contains ``truth``."""
    rng = np.random.default_rng(seed)
    hits = 0
    for i in range(REPS):
        _, lo, hi = interval(rng, i)
        hits += lo <= truth <= hi
    return hits / REPS


def test_episode_bootstrap_covers_the_true_mean():
    def interval(rng, i):
        return hierarchical_bootstrap([rng.normal(5.0, 2.0, size=30)], n_boot=N_BOOT, rng=i)

    assert _coverage(1, interval, 5.0) >= 0.85


def test_hierarchical_bootstrap_covers_the_true_mean_over_seeds_and_episodes():
    def interval(rng, i):
        seed_means = rng.normal(0.0, 1.0, size=12)  # each training seed has its own mean
        return hierarchical_bootstrap([m + rng.normal(0.0, 1.0, size=15) for m in seed_means], n_boot=N_BOOT, rng=i)

    assert _coverage(2, interval, 0.0) >= 0.85


def test_paired_difference_covers_the_true_difference():
    def interval(rng, i):
        episode = rng.normal(0.0, 3.0, size=40)  # what the episode does to every policy
        a = episode + rng.normal(0.5, 1.0, size=40)
        b = episode + rng.normal(0.0, 1.0, size=40)
        return paired_difference(a, b, n_boot=N_BOOT, rng=i)

    assert _coverage(3, interval, 0.5) >= 0.85


def test_hierarchical_paired_difference_covers_the_true_difference():
    def interval(rng, i):
        episode = rng.normal(0.0, 3.0, size=30)
        seed_effect = rng.normal(0.5, 0.5, size=10)  # the learned policy's training seeds differ
        a = episode[None, :] + seed_effect[:, None] + rng.normal(0.0, 1.0, size=(10, 30))
        b = episode + rng.normal(0.0, 1.0, size=30)
        return paired_difference(a, b, n_boot=N_BOOT, rng=i)

    assert _coverage(4, interval, 0.5) >= 0.85


def test_hierarchical_interval_is_wider_than_the_pooled_one_when_seeds_differ():
    rng = np.random.default_rng(5)
    values = [rng.normal(m, 1.0, size=50) for m in (0.0, 2.0, 4.0, 1.0)]
    hier = hierarchical_bootstrap(values)
    pooled = hierarchical_bootstrap([np.concatenate(values)])  # as if every episode were independent
    t_pooled = confidence_interval(np.concatenate(values))
    assert hier[0] == pytest.approx(pooled[0]) == pytest.approx(float(np.concatenate(values).mean()))
    assert _width(hier) > 2 * _width(pooled)
    assert _width(hier) > 2 * _width(t_pooled)


def test_hierarchical_paired_interval_is_wider_than_the_one_of_the_seed_means():
    rng = np.random.default_rng(6)
    episode = rng.normal(0.0, 2.0, size=40)
    a = episode[None, :] + np.array([[0.0], [1.0], [2.0]]) + rng.normal(0.0, 0.3, size=(3, 40))
    b = episode + rng.normal(0.0, 0.3, size=40)
    hier = paired_difference(a, b)
    flat = paired_difference(a.mean(axis=0), b)
    assert hier[0] == pytest.approx(flat[0])
    assert _width(hier) > 2 * _width(flat)


def test_paired_interval_is_narrower_than_the_unpaired_one_for_correlated_data():
    rng = np.random.default_rng(7)
    episode = rng.normal(10.0, 3.0, size=60)
    a = episode + rng.normal(0.3, 0.5, size=60)
    b = episode + rng.normal(0.0, 0.5, size=60)
    assert np.corrcoef(a, b)[0, 1] > 0.9
    paired = paired_difference(a, b)
    ia, ib = hierarchical_bootstrap([a]), hierarchical_bootstrap([b])
    unpaired = math.hypot(_width(ia), _width(ib))  # independent samples: the widths add in quadrature
    assert paired[0] == pytest.approx(a.mean() - b.mean())
    assert _width(paired) < 0.5 * unpaired


def test_identical_inputs_give_a_zero_width_difference():
    x = np.array([1.0, 2.0, np.nan, 4.0])
    assert paired_difference(x, x.copy()) == (0.0, 0.0, 0.0)
    seeds = np.array([[1.0, 2.0, 3.0], [2.0, 2.5, 1.0]])
    assert paired_difference(seeds, seeds.copy()) == (0.0, 0.0, 0.0)
    # the same values in another order, aligned by their keys
    assert paired_difference([1.0, 2.0, 3.0], [3.0, 1.0, 2.0], keys_a=[10, 11, 12], keys_b=[12, 10, 11]) == (
        0.0, 0.0, 0.0)  # fmt: skip


def test_a_constant_shift_gives_that_difference_with_zero_width():
    x = np.arange(10.0)
    mean, lo, hi = paired_difference(x + 0.25, x)
    assert mean == pytest.approx(0.25) and lo == pytest.approx(0.25) and hi == pytest.approx(0.25)


def test_misaligned_inputs_raise_a_clear_error():
    with pytest.raises(ValueError, match=r"same episodes.*a has 3 episodes, b has 2"):
        paired_difference([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"1 episode\(s\) only in a \(e.g. \[2\]\), 1 only in b \(e.g. \[5\]\)"):
        paired_difference([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], keys_a=[0, 1, 2], keys_b=[0, 1, 5])
    with pytest.raises(ValueError, match="repeat"):
        paired_difference([1.0, 2.0], [1.0, 2.0], keys_a=[0, 0], keys_b=[0, 1])
    with pytest.raises(ValueError, match="2 episodes but 3 episode keys"):
        paired_difference([1.0, 2.0], [1.0, 2.0], keys_a=[0, 1, 2], keys_b=[0, 1])
    with pytest.raises(ValueError, match="both keys_a and keys_b"):
        paired_difference([1.0, 2.0], [1.0, 2.0], keys_a=[0, 1])
    with pytest.raises(ValueError, match="shape"):
        paired_difference(np.zeros((2, 2, 2)), np.zeros(2))


def test_non_finite_episodes_are_dropped_pairwise():
    a = [1.0, np.nan, 3.0, 5.0]
    b = [0.0, 5.0, np.nan, 4.0]  # episodes 1 and 2 are undefined for one policy each
    mean, lo, hi = paired_difference(a, b)
    assert mean == pytest.approx(1.0) and lo == pytest.approx(1.0) and hi == pytest.approx(1.0)
    assert all(math.isnan(v) for v in paired_difference([np.nan, 1.0], [2.0, np.nan]))


def test_hierarchical_bootstrap_drops_non_finite_values_and_empty_seeds():
    mean, lo, hi = hierarchical_bootstrap([[1.0, np.nan, 3.0], [np.nan, np.nan], [2.0, math.inf]])
    assert mean == pytest.approx(2.0) and 1.0 <= lo <= mean <= hi <= 3.0
    assert all(math.isnan(v) for v in hierarchical_bootstrap([[np.nan]]))
    assert all(math.isnan(v) for v in hierarchical_bootstrap([]))
    # one seed with one value: nothing to resample
    assert hierarchical_bootstrap([[0.7]]) == (0.7, 0.7, 0.7)


def test_bootstrap_is_deterministic_given_a_seed_and_clipped_to_bounds():
    rng = np.random.default_rng(8)
    values = [rng.random(20) for _ in range(3)]
    assert hierarchical_bootstrap(values, rng=3) == hierarchical_bootstrap(values, rng=3)
    assert hierarchical_bootstrap(values, rng=3) != hierarchical_bootstrap(values, rng=4)
    a, b = rng.random(20), rng.random(20)
    assert paired_difference(a, b, rng=5) == paired_difference(a, b, rng=5)
    _, lo, hi = hierarchical_bootstrap([[0.0, 0.0, 0.0, 1.0]], bounds=(0.1, 0.9))
    assert lo >= 0.1 and hi <= 0.9
    with pytest.raises(ValueError, match="n_boot"):
        hierarchical_bootstrap(values, n_boot=0)
    with pytest.raises(ValueError, match="confidence"):
        paired_difference(a, b, confidence=1.5)


def test_single_policy_success_rates_keep_wilson_intervals():
    mean, lo, hi = confidence_interval([1.0] * 8, binary=True)
    assert (mean, hi) == (1.0, 1.0) and lo == pytest.approx(0.6756, abs=1e-4)
