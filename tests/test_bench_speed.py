"""The speed benchmark's timing helper (the timings themselves are measured, never asserted)."""

from __future__ import annotations

from experiments.bench_speed import _best_interleaved


def test_runs_of_a_figure_and_its_reference_alternate_and_the_best_of_each_is_kept():
    calls: list[str] = []
    ours = iter([3.0, 1.0, 2.0])
    reference = iter([5.0, 6.0, 4.0])

    def a() -> float:
        calls.append("a")
        return next(ours)

    def b() -> float:
        calls.append("b")
        return next(reference)

    assert _best_interleaved(a, b, repeats=3) == (1.0, 4.0)
    assert calls == ["a", "b", "a", "b", "a", "b"]  # a slow spell hits both sides of the ratio
