"""The benchmark runner: quick run end to end, cache and resume after a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments import benchmark as B

ROOT = Path(__file__).resolve().parents[1]


def _cfg(tmp_path, **kw) -> B.BenchmarkConfig:
    base = dict(policies=("pid",), suites=("paper", "loe"), episodes=4, block=2, workers=1, out=str(tmp_path),
                plots=False)  # fmt: skip
    base.update(kw)
    return B.BenchmarkConfig(**base)


def test_quick_benchmark_cli_writes_tables(tmp_path):
    out = tmp_path / "quick"
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "benchmark", "--quick", "--policies", "pid", "lqr",
                        "--workers", "1", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                       timeout=600, env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    assert r.returncode == 0, r.stderr
    md = (out / "results.md").read_text()
    assert "| pid | compound |" in md and "| lqr | paper | 6 |" in md
    raw = json.loads((out / "results.json").read_text())["raw"]
    assert len(raw["pid"]["loe"]) == 8 and len(raw["pid"]["paper"]) == 6
    assert (out / "success_violation.png").stat().st_size > 0 and (out / "trajectories.png").exists()


def test_cache_reruns_only_missing_jobs(tmp_path):
    cfg = _cfg(tmp_path)
    jobs = B.plan_jobs(cfg, cfg.policies)
    assert len(jobs) == 6 + 2
    assert len(B.run_jobs(cfg, jobs, progress=False)) == len(jobs)
    assert B.run_jobs(cfg, jobs, progress=False) == []
    B.job_path(cfg, jobs[3]).unlink()
    B.job_path(cfg, jobs[-1]).write_text("{ half a file")  # a corrupt file counts as missing
    assert B.run_jobs(cfg, jobs, progress=False) == [jobs[3], jobs[-1]]
    # results do not depend on how the episodes were cut into jobs
    agg = B.aggregate(cfg, jobs)
    cfg2 = _cfg(tmp_path / "other", block=4)
    jobs2 = B.plan_jobs(cfg2, cfg2.policies)
    B.run_jobs(cfg2, jobs2, progress=False)
    agg2 = B.aggregate(cfg2, jobs2)
    a = [r["iae_deg_s"] for r in agg["raw"]["pid"]["loe"]]
    b = [r["iae_deg_s"] for r in agg2["raw"]["pid"]["loe"]]
    assert a == b


def test_killed_benchmark_resumes_with_only_the_missing_jobs(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "experiments.cli", "benchmark", "--policies", "pid", "--suites", "nominal", "loe",
           "--episodes", "40", "--block", "4", "--workers", "1", "--no-plots", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    jobs_dir = out / "jobs"
    deadline = time.time() + 300
    while time.time() < deadline and len(list(jobs_dir.rglob("*.json"))) < 3:
        if proc.poll() is not None:
            pytest.fail("benchmark finished before it could be interrupted")
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(list(jobs_dir.rglob("*.json")))
    assert 3 <= done_before < 20
    assert not (out / "results.md").exists()  # no table from a partial run
    for f in jobs_dir.rglob("*.json"):  # every job file that exists is complete (written by rename)
        assert json.loads(f.read_text())["results"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "MPLBACKEND": "Agg"})  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert f"{20 - done_before} of 20 jobs computed" in r.stdout


def test_ray_backend_gives_the_same_results_as_local(tmp_path):
    pytest.importorskip("ray")
    import ray

    local = _cfg(tmp_path / "local", suites=("loe",))
    remote = _cfg(tmp_path / "ray", suites=("loe",), backend="ray")
    jobs = B.plan_jobs(local, local.policies)
    B.run_jobs(local, jobs, progress=False)
    try:
        assert B.run_jobs(remote, jobs, progress=False) == jobs
    finally:
        ray.shutdown()
    a = B.aggregate(local, jobs)["raw"]["pid"]["loe"]
    b = B.aggregate(remote, jobs)["raw"]["pid"]["loe"]
    assert [r["iae_deg_s"] for r in a] == [r["iae_deg_s"] for r in b]
