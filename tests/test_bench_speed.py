"""The speed benchmark's helpers and self-check (the timings themselves are measured, never asserted)."""

from __future__ import annotations

import pytest

from experiments import bench_speed as B


def test_runs_of_a_figure_and_its_reference_alternate_and_every_run_is_kept():
    calls: list[str] = []
    ours = iter([3.0, 1.0, 2.0])
    reference = iter([5.0, 6.0, 4.0])

    def a() -> float:
        calls.append("a")
        return next(ours)

    def b() -> float:
        calls.append("b")
        return next(reference)

    assert B._interleaved(a, b, repeats=3) == [[3.0, 1.0, 2.0], [5.0, 6.0, 4.0]]
    assert calls == ["a", "b", "a", "b", "a", "b"]  # a slow spell hits both sides of the ratio


def test_summary_and_the_spread_of_the_rounds_ratios():
    assert B.summary([3.0, 1.0, 2.0, 10.0]) == {"median": 2.5, "min": 1.0, "max": 10.0, "n": 4}
    # rounds: the ratio of each round's medians; the deviation is the farthest round from their median
    samples = {"o": [[2.0, 2.2, 1.8], [4.0, 4.0, 4.0], [2.0, 2.0, 2.0]], "r": [[4.0], [4.0], [5.0]]}
    assert B.round_ratios(samples, "o", "r") == pytest.approx([0.5, 1.0, 0.4])
    assert B.deviation([0.5, 1.0, 0.4]) == pytest.approx(1.0)  # 1.0 is twice the median 0.5
    assert B.deviation([1.0, 1.1, 0.9]) == pytest.approx(0.1)
    # one round of each (both sides interleaved in one process): the ratios of the sample pairs
    assert B.round_ratios({"o": [[1.0, 3.0]], "r": [[2.0, 2.0]]}, "o", "r") == [0.5, 1.5]


def _fabricated(closed: float = 3.0, light: float = 7.5, random: float = 6.5, cartpole_4096: float = 14.0) -> dict:
    """A run's samples as the plan names them: trim-hold 7.8 M/s at N=4096, CartPole 14 (two rounds)."""
    two = lambda x: [[x, x], [x, x]]  # noqa: E731
    return {"ours_hold_512": two(5.5), "ours_random_512": two(5.0), "ours_hold_4096": two(7.8),
            "ours_random_4096": two(random), "ours_hold_light_4096": two(light),
            "ours_random_light_4096": two(random + 0.4), "ours_closed_loop_4096": two(closed), "cartpole_512": two(4.6),
            "cartpole_4096": two(cartpole_4096), "ours_single": two(7.9), "ours_sync_64": two(0.05),
            "cartpole_single": two(10.8)}  # fmt: skip


def test_a_consistent_run_has_no_contradiction():
    assert B.contradictions(_fabricated(), (512, 4096), 0.15) == []


@pytest.mark.parametrize(
    ("change", "keys", "why"),
    [
        ({"closed": 8.0}, ("ours_closed_loop_4096", "ours_hold_4096"), "closed loop"),
        ({"light": 5.0}, ("ours_hold_light_4096", "ours_hold_4096"), "light_info slower"),
        ({"random": 9.5}, ("ours_random_4096", "ours_hold_4096"), "random actions"),
        ({"cartpole_4096": 3.0}, ("cartpole_4096", "cartpole_512"), "CartPole's vector env slower"),
    ],
)
def test_the_contradiction_detector_flags_a_fabricated_impossible_run(change, keys, why):
    found = B.contradictions(_fabricated(**change), (512, 4096), 0.15)
    assert len(found) == 1 and found[0][0] == keys and why in found[0][1]


def test_self_check_marks_the_figures_of_a_contradiction_and_a_spread_ratio():
    cfg = B.SpeedConfig(vector_sizes=(512, 4096))
    figs, jobs = B.plan(cfg)
    samples = _fabricated(closed=9.0)
    samples = {k: v for k, v in samples.items() if any(k in (f.ours, f.reference) for f in figs)}
    samples["ours_hold_512"] = [[5.5], [5.5], [8.0]]  # one round 45 % above the others
    samples["cartpole_512"] = [[4.6], [4.6], [4.6]]
    issues = B.self_check(figs, samples, cfg.vector_sizes, cfg.tolerance)
    assert any("ratio spread" in why for why in issues["hold_512"])
    assert any("closed loop" in why for why in issues["closed_loop_4096"])
    assert any("closed loop" in why for why in issues["hold_4096"])
    assert issues["random_4096"] == [] and issues["single"] == []
    # a rerun measures again exactly the figures' own jobs, ours and the reference's
    assert set(B._jobs_of(["hold_512"], figs, jobs)) == {"ours_hold_512", "cartpole_512"}


def test_the_table_marks_a_suspect_figure_and_names_the_host():
    res = {"host": {"cpu": "Some CPU", "cores": 2, "logical_cpus": 2, "vector_isa": "avx2", "python": "3.11",
                    "numpy": "2", "gymnasium": "1", "numba": "0.68",
                    "threads": {"threading_layer": "omp", "num_threads": 2, "llvm_cpu": "znver3"}},
           "figures": {"hold_4096": {"label": "vector env N=4096, trim-hold", "unit": "M steps/s",
                                     "ours": B.summary([7.0, 8.0]), "reference": B.summary([14.0]),
                                     "reference_label": "CartPole native", "ratio": B.summary([0.5, 0.57]),
                                     "ratio_text": "CartPole's rate", "suspect": ["the closed loop ..."]}},
           "load": {"others_cpu_share": 0.4, "load_average_at_start": 2.0, "wall_s": 60.0}}  # fmt: skip
    text = B.report(res)
    assert "Some CPU" in text and "threading layer omp, 2 threads" in text and "avx2" in text
    assert "**suspect**" in text and "warning: hold_4096" in text and "not idle" in text
    assert "7.50 (7.00–8.00)" in text


def test_the_plan_names_every_vector_size_and_its_reference():
    figs, jobs = B.plan(B.SpeedConfig(vector_sizes=(64, 4096)))
    keys = {f.key for f in figs}
    assert {"hold_64", "random_4096", "hold_light_4096", "closed_loop_4096", "reset_4096", "single"} <= keys
    assert all(jobs[f.ours]["side"] == "ours" for f in figs)
    assert all(jobs[f.reference]["side"] == "reference" for f in figs if f.reference)
    # a figure and its reference are sampled in turn in one group (N=64 with CartPole at 64)
    assert all(jobs[f.ours]["group"] == jobs[f.reference]["group"] for f in figs if f.reference)
    assert all(f.vector for f in figs if f.key.startswith(("hold", "random")))


def test_the_whole_aircraft_plan_and_its_jobs_run():
    """--env TwinOtter-v0: every job names the env; no light_info; the reset at N = 512; each kind of job runs
    on a tiny budget (numbers not asserted)."""
    pytest.importorskip("jsbsim")
    figs, jobs = B.plan(B.SpeedConfig(env=B.WHOLE_AIRCRAFT_ENV, scenario="compound", vector_sizes=(2, 4096)))
    keys = {f.key for f in figs}
    assert {"single", "hold_2", "random_4096", "sync_64", "reset_512", "closed_loop_4096"} <= keys
    assert not any("light" in k for k in keys)
    assert all(j["env_id"] == B.WHOLE_AIRCRAFT_ENV for j in jobs.values())
    tiny = {"ours_single": {**jobs["ours_single"], "steps": 3},
            "ours_hold_2": {**jobs["ours_hold_2"], "steps": 3},
            "ours_random_2": {**jobs["ours_random_2"], "steps": 3},
            "ours_closed_loop_2": {**jobs["ours_closed_loop_4096"], "n": 2, "steps": 3}}  # fmt: skip
    out = B.run_jobs(tiny, repeats=1, quiet=False)
    assert set(out["samples"]) == set(tiny) and all(v[0] > 0 for v in out["samples"].values())


@pytest.mark.parametrize("argv, what", [(["--env", "TwinOtter-v0", "--scenario", "standard"], "suites are"),
                                        (["--env", "TwinOtter-v0", "--ppo"], "pitch env only"),
                                        (["--env", "TwinOtter"], "invalid choice")])  # fmt: skip
def test_bad_env_options_are_refused_by_name(argv, what, capsys):
    with pytest.raises(SystemExit) as err:
        B.main([*argv, "--output", "/nonexistent/never-written.json"])
    assert err.value.code == 2 and what in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--repeats", "--rounds"])
@pytest.mark.parametrize("value", ["0", "-2", "three"])
def test_bad_repeat_counts_are_refused_by_name(flag, value, capsys):
    with pytest.raises(SystemExit) as err:
        B.main([flag, value, "--output", "/nonexistent/never-written.json"])
    assert err.value.code == 2  # argparse's usage error, before any timing runs
    message = capsys.readouterr().err
    assert flag in message and "integer >= 1" in message


def test_a_tolerance_outside_0_1_is_refused(capsys):
    with pytest.raises(SystemExit) as err:
        B.main(["--tolerance", "1.5"])
    assert err.value.code == 2 and "(0, 1)" in capsys.readouterr().err


def test_the_measuring_process_runs_its_jobs_in_process():
    """The child's job runner on a tiny budget (what ``--child`` runs; numbers not asserted)."""
    jobs = {"cartpole_8": {"kind": "vector", "env": "cartpole", "n": 8, "steps": 3},
            "cartpole_reset_8": {"kind": "reset", "env": "cartpole", "n": 8}}  # fmt: skip
    out = B.run_jobs(jobs, repeats=2)
    assert set(out["samples"]) == set(jobs) and all(len(v) == 2 for v in out["samples"].values())
    assert "OMP_WAIT_POLICY" in out["threads"] and 0.0 <= out["quiesce_max_s"] <= 0.5


def test_quiesce_waits_for_a_running_thread_to_stop():
    """A thread that spins for 50 ms is waited for (Linux: the states in /proc/self/task)."""
    import sys
    import threading
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("the thread states come from /proc")
    started = threading.Event()

    def spin() -> None:
        started.set()
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.05:
            pass

    t = threading.Thread(target=spin)
    t.start()
    started.wait()
    waited = B.quiesce(timeout_s=2.0)
    t.join()
    assert 0.02 < waited < 1.0 and B._other_threads_running() == 0


class _FakeKernel:
    """A kernel whose calls take ``parallel_s`` on numba's threads and ``single_s`` on one, on a fake clock."""

    def __init__(self, parallel_s: float, single_s: float) -> None:
        self.now = 0.0
        self.parallel_s, self.single_s = parallel_s, single_s
        self.single_calls = 0

    def clock(self) -> float:
        return self.now

    def __call__(self) -> int:
        import numba

        single = numba.get_num_threads() == 1
        self.single_calls += single
        self.now += self.single_s if single else self.parallel_s
        return 7


def test_the_thread_governor_leaves_a_parallel_kernel_that_is_slower_than_one_thread_and_comes_back():
    import numba

    from otter_gym.jit_utils import ThreadGovernor

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread: the governor just calls")
    threads = numba.get_num_threads()
    numba.set_num_threads(2)
    try:
        busy = _FakeKernel(parallel_s=8e-3, single_s=2e-3)  # another process holds a core
        gov = ThreadGovernor(clock=busy.clock)
        assert all(gov.call(busy) == 7 for _ in range(ThreadGovernor.BASE_INTERVAL))
        assert gov.single and gov.switches == 1 and numba.get_num_threads() == 2  # its threads restored
        busy.parallel_s = 1e-3  # the machine is idle again: the next trial of the threads wins
        for _ in range(2 * ThreadGovernor.BASE_INTERVAL):
            gov.call(busy)
        assert not gov.single and gov.switches == 2
        # idle: every trial confirms the threads, and the tries thin out (about one in a thousand calls at last)
        idle = _FakeKernel(parallel_s=1e-3, single_s=2e-3)
        gov = ThreadGovernor(clock=idle.clock)
        for _ in range(5000):
            gov.call(idle)
        assert not gov.single and gov.switches == 0 and idle.single_calls <= 10
    finally:
        numba.set_num_threads(threads)


def test_the_parallel_kernel_gives_the_same_bits_on_one_thread_as_on_all():
    """What lets the governor choose: a batch stepped on one thread equals one stepped on numba's threads."""
    import gymnasium as gym
    import numba
    import numpy as np

    import otter_gym

    n = 256  # the parallel kernel's threshold
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (40, n, 2))
    runs = []
    for threads in (numba.get_num_threads(), 1):
        env = gym.make_vec(otter_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", scenario="compound")
        saved = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            obs, _ = env.reset(seed=5)
            out = [obs]
            for a in actions:
                obs, reward, term, trunc, _ = env.step(a)
                out += [obs, reward, term, trunc]
        finally:
            numba.set_num_threads(saved)
            env.close()
        runs.append(out)
    assert all(np.array_equal(x, y) for x, y in zip(*runs))
