"""``otter-gym benchmark`` refuses sizes no run can hold before it plans or allocates anything, refuses a list
option given with no name, and takes a job path that is not a file for a stale job (issue 27, items 2-5).

The command lines run in-process (``experiments.cli.main``) with the run itself replaced by a failure
(:func:`never_runs`): what must be refused is refused before it, in a fraction of a second, where the old
code planned 10**21 episodes (a list past 9 GB) or ran every suite."""

from __future__ import annotations

import contextlib
import itertools
import os
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_benchmark import _cfg, memo_evaluate  # noqa: F401 (memo_evaluate: a fixture used below)
from test_cli import _error

from experiments import benchmark as B
from experiments.cli import main
from experiments.common import canonical_json


@pytest.fixture
def never_runs(monkeypatch):
    """The benchmark's run (planning, jobs, tables) replaced by a test failure."""

    def run(cfg: B.BenchmarkConfig, argv, readme) -> int:
        pytest.fail(f"the benchmark ran ({cfg.episodes} episodes a suite in blocks of {cfg.block}, policies "
                    f"{cfg.policies}, levels {cfg.levels}, suites {cfg.suites}) instead of refusing its options")

    monkeypatch.setattr(B, "_run_and_report", run)


def _argv(tmp_path: Path, **names: list[str]) -> list[str]:
    """``otter-gym benchmark`` on a small run into ``tmp_path/b``, with ``--policies`` ... ``--block`` replaced
    by ``names`` (``episodes=["7"]``; ``suites=[]``: the option with no name)."""
    options = {"policies": ["pid"], "levels": ["0"], "suites": ["nominal"], "episodes": ["2"], "block": ["2"]}
    options.update(names)
    argv = ["benchmark", "--workers", "1", "--no-plots", "--out", str(tmp_path / "b")]
    for option, values in options.items():
        argv += [f"--{option}", *values]
    return argv


def test_episodes_past_the_seed_space_are_refused_before_anything_is_planned(capsys, tmp_path, never_runs):
    """Item 2: 2**70 episodes printed nothing and grew past 9 GB (the job list of 2**68 blocks)."""
    line = _error(capsys, _argv(tmp_path, episodes=["1180591620717411303424"], block=["4"]))
    assert "--episodes 1180591620717411303424 is too many" in line
    assert f"at most {B.MAX_EPISODES} episodes per suite" in line and "first test seeds are 1000000 apart" in line
    assert not (tmp_path / "b").exists()


def test_a_block_past_memory_is_refused_before_anything_is_planned(capsys, tmp_path, never_runs):
    """Item 3: a block of 10**9 episodes ended in an ArrayMemoryError traceback (48 GB for one array)."""
    line = _error(capsys, _argv(tmp_path, episodes=["1000000000"], block=["1000000000"]))
    assert "--episodes 1000000000 is too many" in line  # the first size past its limit
    line = _error(capsys, _argv(tmp_path, episodes=[str(B.MAX_EPISODES)], block=["1000000000"]))
    assert f"--block 1000000000 is too large: at most {B.MAX_BLOCK} episodes per job" in line
    assert "GB in each worker" in line and "same numbers" in line
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize(("option", "value"), [("episodes", "0"), ("episodes", "-3"), ("block", "0"),
                                               ("block", "-1")])  # fmt: skip
def test_non_positive_sizes_are_refused(capsys, tmp_path, never_runs, option, value):
    line = _error(capsys, _argv(tmp_path, **{option: [value]}))
    assert f"--{option} must be >= 1, got {value}" in line


def test_the_limits_follow_from_the_seed_layout_and_are_accepted(tmp_path, monkeypatch):
    """The largest run accepted: every episode's seed inside its suite's block, below the next suite's first
    seed, and no job larger than its block (a job allocates its block, never the total)."""
    firsts = sorted({*B.TEST_SEEDS.values(), *B.LEVEL_TEST_SEEDS.values()})
    assert B.MAX_EPISODES == min(b - a for a, b in itertools.pairwise(firsts)) == 1_000_000
    runs = []
    monkeypatch.setattr(B, "_run_and_report", lambda cfg, argv, readme: runs.append(cfg) or 0)
    argv = _argv(tmp_path, episodes=[str(B.MAX_EPISODES)], block=[str(B.MAX_BLOCK)])
    assert main(argv) == 0
    [cfg] = runs
    jobs = B.plan_jobs(cfg, cfg.policies)
    first = cfg.first_seed("nominal")
    assert len(jobs) == B.MAX_EPISODES // B.MAX_BLOCK and {j.episodes for j in jobs} == {B.MAX_BLOCK}
    assert jobs[-1].first_seed + jobs[-1].episodes == first + B.MAX_EPISODES == B.TEST_SEEDS["loe"]


def test_plan_jobs_checks_the_sizes_before_it_makes_a_job(tmp_path, monkeypatch):
    """The same limits when the benchmark is driven from Python (a BenchmarkConfig, no command line)."""

    def no_job(*args, **kwargs):
        pytest.fail("a job was made before the sizes were checked")

    monkeypatch.setattr(B, "Job", no_job)
    refused = ((2**70, 4, "episodes 1180591620717411303424 is too many"),
               (1_000_001, 4, "episodes 1000001 is too many"), (10**9, 10**9, "episodes 1000000000 is too many"),
               (10, 10_001, "block 10001 is too large"), (0, 4, "episodes must be >= 1, got 0"),
               (4, 0, "block must be >= 1, got 0"))  # fmt: skip
    for episodes, block, says in refused:
        with pytest.raises(ValueError, match=says):
            B.plan_jobs(_cfg(tmp_path, suites=("nominal",), episodes=episodes, block=block), ["pid"])


def test_out_of_memory_is_an_error_line_not_a_traceback(capsys, monkeypatch):
    """A size this machine cannot hold (within the limits, with many workers, say) still ends in one line."""

    def allocate(argv):
        raise MemoryError("Unable to allocate 48.4 GiB for an array with shape (1000000000, 13)")

    monkeypatch.setattr(B, "main", allocate)
    assert main(["benchmark"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.startswith("otter-gym benchmark: error: out of memory (Unable to allocate 48.4 GiB") and "--help" in err


@pytest.mark.parametrize(("option", "a_name"), [("suites", "'loe'"), ("policies", "'ppc-ftc'"), ("levels", "0")])
def test_a_list_option_with_no_name_is_refused(capsys, tmp_path, never_runs, option, a_name):
    """Item 4: ``--suites`` with no name exited 0 with "0 of 0 jobs" and wrote empty tables."""
    line = _error(capsys, _argv(tmp_path, **{option: []}))
    assert f"--{option} was given no name; name one or more of [" in line and a_name in line
    assert f"or leave --{option} out for every one" in line
    assert not (tmp_path / "b").exists()


@contextlib.contextmanager
def _unblocked_readers(fifo: Path) -> Iterator[None]:
    """While the block runs, whoever opens ``fifo`` to read it is let go at once (a writer opens it and closes
    it: the reader reads nothing): code that reads a job's named pipe fails this test instead of hanging it."""
    done = threading.Event()

    def let_go() -> None:
        while not done.wait(0.02):
            try:
                if not stat.S_ISFIFO(os.lstat(fifo).st_mode):
                    return  # replaced by the job file: nothing to unblock any more
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # fails (ENXIO) until a reader waits
            except OSError:
                continue

    thread = threading.Thread(target=let_go, name="fifo-writer", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


@pytest.mark.parametrize("kind", ["a directory", "a named pipe"])
def test_a_job_path_that_is_not_a_file_is_a_stale_job(tmp_path, memo_evaluate, kind):  # noqa: F811
    """Item 5: a job file replaced by a directory ended in an IsADirectoryError traceback (the atomic rename onto
    it); a named pipe would have been read, waiting for a writer, forever."""
    cfg = _cfg(tmp_path, suites=("loe",), episodes=2, block=2)
    [job] = B.plan_jobs(cfg, cfg.policies)
    B.run_jobs(cfg, [job], progress=False)
    right = B.load_job(cfg, job)
    path = B.job_path(cfg, job)
    path.unlink()
    if kind == "a directory":
        path.mkdir()
        (path / "notes.txt").write_text("someone's")
    else:
        os.mkfifo(path)
    with _unblocked_readers(path), pytest.warns(B.StaleJobWarning) as caught:
        assert B.load_job(cfg, job) is None
        assert B.run_jobs(cfg, [job], progress=False) == [job]
    [warning] = [w for w in caught if "recomputing" in str(w.message)]
    message = str(warning.message)
    assert message.startswith(f"{path}: not a job file but {kind}")
    assert path.is_file() and canonical_json(B.load_job(cfg, job)) == canonical_json(right)
    if kind == "a directory":  # moved aside, not deleted, and the warning says where
        assert f"moved to {path.name}.stale when the job is written" in message
        assert (path.with_name(f"{path.name}.stale") / "notes.txt").read_text() == "someone's"
