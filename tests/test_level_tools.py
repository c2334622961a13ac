"""The levels' tools on small budgets: the calibration run (resumable) and the fault figures."""

from __future__ import annotations

import json

import pytest

from experiments import calibrate_levels, fault_figures
from otter_gym.levels import level_suites


def test_calibration_writes_every_cell_and_a_rerun_skips_them(tmp_path, capsys):
    out = tmp_path / "calibration.json"
    args = ["--levels", "1", "--policies", "pid", "--episodes", "2", "--draws", "3", "--out", str(out)]
    assert calibrate_levels.main(args) == 0
    cells = json.loads(out.read_text())["cells"]
    suites = [s for s in level_suites(1) if s != "standard"]
    assert sorted(cells) == sorted([f"L1/{s}/pid" for s in suites] + [f"L1/{s}/rejection" for s in suites])
    assert all(0.0 <= cells[f"L1/{s}/pid"]["success"] <= 1.0 for s in suites)
    assert all(0.0 <= cells[f"L1/{s}/rejection"] < 1.0 for s in suites)
    table = capsys.readouterr().out
    assert "| pid |" in table and "rejected fault sets" in table
    cells["L1/nominal/pid"]["success"] = -1.0  # a rerun reads the cells back and measures nothing again
    out.write_text(json.dumps({"config": {}, "cells": cells}))
    assert calibrate_levels.main(args) == 0
    assert json.loads(out.read_text())["cells"]["L1/nominal/pid"]["success"] == -1.0


@pytest.mark.parametrize(("args", "match"), [(["--seed", "1000000"], "tuning seed"),
                                             (["--episodes", "0"], "--episodes"),
                                             (["--policies", "nosuch"], "unknown policy")])  # fmt: skip
def test_calibration_refuses_test_seeds_and_bad_sizes(tmp_path, args, match):
    with pytest.raises((ValueError, KeyError), match=match):
        calibrate_levels.main([*args, "--out", str(tmp_path / "c.json")])


def test_a_fault_figure_shows_the_oracle_inside_and_is_written(tmp_path, capsys):
    assert fault_figures.main(["--out", str(tmp_path), "--kinds", "inversion"]) == 0
    assert (tmp_path / "fault_inversion.png").stat().st_size > 0 and (tmp_path / "fault_kinds.png").exists()
    assert "oracle: inside" in capsys.readouterr().out  # the privileged bound flies the inverted segment
