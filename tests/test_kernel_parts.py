"""The kernel-parts timing (experiments/kernel_parts.py): its edits apply to the kernel as it is."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import kernel_parts


def test_every_edit_applies_exactly_once_to_the_kernel_source():
    """If the kernel's text changes under an edit, the timing must refuse, not time the whole kernel twice."""
    assert kernel_parts.check_parts() == tuple(kernel_parts.PARTS)


def test_an_unknown_part_or_a_stale_edit_is_refused(monkeypatch):
    with pytest.raises(KeyError, match=r"unknown kernel part.*known"):
        kernel_parts.check_parts(("rk5",))
    monkeypatch.setitem(kernel_parts.PARTS, "faults", (("u1 = apply_faults_jit(no such text)", "u1 = p1"),))
    with pytest.raises(ValueError, match="'faults': its edit no longer applies"):
        kernel_parts.check_parts(("faults",))


@pytest.mark.slow
def test_a_small_run_times_the_whole_kernel_and_a_part():
    """The real path on 32 aircraft: two kernels compiled from source, uncached (about a minute since the
    levels' fault kinds grew the kernel: slow; the part removal itself is checked above without compiling)."""
    res = kernel_parts.time_parts(n=32, steps=2, repeats=1, parts=("faults",))
    assert res["whole_ns"] > 0 and np.isfinite(res["parts_ns"]["faults"]) and set(res["parts_ns"]) == {"faults"}
