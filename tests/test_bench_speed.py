"""The speed benchmark's timing helper (the timings themselves are measured, never asserted)."""

from __future__ import annotations

import pytest

from experiments.bench_speed import _best_interleaved, main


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


@pytest.mark.parametrize("flag", ["--repeats", "--vector-repeats"])
@pytest.mark.parametrize("value", ["0", "-2", "three"])
def test_bad_repeat_counts_are_refused_by_name(flag, value, capsys):
    with pytest.raises(SystemExit) as err:
        main([flag, value, "--output", "/nonexistent/never-written.json"])
    assert err.value.code == 2  # argparse's usage error, before any timing runs
    message = capsys.readouterr().err
    assert flag in message and "integer >= 1" in message
