"""Your own policy in the benchmark: the import path, the results file and ``otter-gym compare``.

The policy is the code block of docs/own-policy.md itself, so the page cannot drift from what works.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import baselines
import otter_gym
from experiments import benchmark, compare, evaluate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def own_policy(tmp_path, monkeypatch):
    """``my_policy.py`` written from the first python block of docs/own-policy.md, importable."""
    page = (ROOT / "docs" / "own-policy.md").read_text()
    code = re.search(r"```python\n(.*?)```", page, re.S).group(1)
    (tmp_path / "my_policy.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    for name in ("my_policy", "not_a_policy"):  # another test's module of the same name, from its own folder
        monkeypatch.delitem(sys.modules, name, raising=False)
    return tmp_path


def _evaluate(policy: str, out: Path, *extra: str) -> dict:
    assert evaluate.main(["--policy", policy, "--suite", "faults", "--level", "2", "--episodes", "6",
                          "--num-envs", "6", "--out", str(out), *extra]) == 0  # fmt: skip
    return json.loads((out / policy.replace(":", "-") / "episodes.json").read_text())


def test_the_documented_policy_is_scored_and_compared_with_the_reference(own_policy, capsys):
    mine = _evaluate("my_policy:PitchPID", own_policy / "results")
    ref = _evaluate("ppc-ftc", own_policy / "results")
    assert mine["format"] == compare.RESULTS_FORMAT and mine["level"] == 2
    assert mine["env_code"] == ref["env_code"] == benchmark.env_code_version()
    assert set(mine["results"]) == {"loe", "stuck", "compound", "damage", "sensor"}
    assert [e["seed"] for e in mine["results"]["loe"]] == list(range(5_000_000, 5_000_006))
    capsys.readouterr()
    a = own_policy / "results" / "my_policy-PitchPID" / "episodes.json"
    b = own_policy / "results" / "ppc-ftc" / "episodes.json"
    assert compare.main([str(a), str(b), "--json", str(own_policy / "cmp.json")]) == 0
    assert "Δ my_policy:PitchPID − ppc-ftc" in capsys.readouterr().out
    rows = {r["suite"]: r for r in json.loads((own_policy / "cmp.json").read_text())["suites"]}
    for suite, row in rows.items():
        sa = np.mean([e["success"] for e in mine["results"][suite]])
        sb = np.mean([e["success"] for e in ref["results"][suite]])
        assert row["episodes"] == 6 and row["success"]["a"] == pytest.approx(sa)
        assert row["success"]["delta"][0] == pytest.approx(sa - sb)  # paired on the same seeds
        low, high = row["success"]["delta"][1:]
        assert low <= sa - sb <= high


def test_compare_refuses_what_cannot_be_paired(own_policy):
    ref = _evaluate("ppc-ftc", own_policy / "r")
    path = own_policy / "r" / "ppc-ftc" / "episodes.json"

    def variant(name: str, change) -> Path:
        data = json.loads(path.read_text())
        change(data)
        p = own_policy / f"{name}.json"
        p.write_text(json.dumps(data))
        return p

    other_code = variant("code", lambda d: d.update(env_code="0.0.0+other"))
    other_level = variant("level", lambda d: d.update(level=1))
    other_seeds = variant("seeds", lambda d: [e.update(seed=e["seed"] + 100) for v in d["results"].values() for e in v])
    other_episode = variant("episode", lambda d: d["results"]["loe"][0]["episode"].update(initial_error_deg=1.0))
    old = variant("old", lambda d: d.pop("format"))
    twice = variant("twice", lambda d: d["results"]["loe"].append(d["results"]["loe"][0]))
    a = compare.load_results(path)
    for p, match in ((other_code, "different env code"), (other_level, "level 1"),
                     (other_seeds, "no episode in common"), (other_episode, "flew different episodes")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            compare.pair(a, compare.load_results(p))
    with pytest.raises(ValueError, match="format None"):
        compare.load_results(old)
    with pytest.raises(ValueError, match="a seed appears twice"):
        compare.load_results(twice)
    with pytest.raises(ValueError, match="is a folder"):
        compare.load_results(own_policy / "r")
    assert ref["level"] == 2


def test_bad_import_paths_and_policies_are_named(own_policy):
    env = gym.make(otter_gym.ENV_ID)
    (own_policy / "not_a_policy.py").write_text("CONSTANT = 3\n\ndef factory(env):\n    return object()\n")
    cases = (("no_such_module:Thing", "cannot import module 'no_such_module'"),
             ("my_policy:Missing", "has no attribute 'Missing'.*PitchPID"),
             ("not_a_policy:CONSTANT", "is a int, not a policy class"),
             ("not_a_policy:factory", "built a object with no predict"))  # fmt: skip
    for name, match in cases:
        with pytest.raises(ValueError, match=match):
            baselines.make(name, env)
        with pytest.raises(ValueError, match=match):
            evaluate.policy_factory(name)
    with pytest.raises(KeyError, match="or an import path"):
        baselines.make("no-such-name", env)
    (own_policy / "model.zip").write_bytes(b"PK")
    with pytest.raises(ValueError, match="factory of your own"):
        evaluate.policy_factory(str(own_policy / "model.zip"))


def test_benchmark_rows_for_an_import_path_and_its_cache_follow_the_source(own_policy):
    cfg = benchmark.BenchmarkConfig(policies=("my_policy:PitchPID", "ppc-ftc"), suites=("loe",), levels=(0,),
                                    episodes=4, block=4, workers=1, out=str(own_policy / "b"))  # fmt: skip
    jobs = benchmark.plan_jobs(cfg, cfg.policies)
    assert [j.policy for j in jobs] == ["my_policy:PitchPID", "ppc-ftc"]
    before = jobs[0].fingerprint(cfg)
    source = own_policy / "my_policy.py"
    source.write_text(source.read_text().replace("kp=15.0", "kp=14.0"))
    assert jobs[0].fingerprint(cfg) != before  # an edited policy is scored again
    assert jobs[1].fingerprint(cfg) == jobs[1].fingerprint(cfg)
    assert benchmark.main(["--policies", "my_policy:PitchPID", "ppc-ftc", "--levels", "0", "--suites", "loe",
                           "--episodes", "4", "--block", "4", "--workers", "1", "--out", str(own_policy / "b"),
                           "--no-plots"]) == 0  # fmt: skip
    table = (own_policy / "b" / "results.md").read_text()
    assert re.search(r"\| my_policy:PitchPID \| loe \| 4 \|", table)
    # otter-gym compare reproduces the benchmark's paired difference from two results files of the same episodes
    delta = json.loads((own_policy / "b" / "results.json").read_text())["summary"]["my_policy:PitchPID"]["loe"]
    for policy in ("my_policy:PitchPID", "ppc-ftc"):
        assert evaluate.main(["--policy", policy, "--suite", "loe", "--episodes", "4", "--seed",
                              str(benchmark.TEST_SEEDS["loe"]), "--out", str(own_policy / "e")]) == 0  # fmt: skip
    a, b = (compare.load_results(own_policy / "e" / name / "episodes.json")
            for name in ("my_policy-PitchPID", "ppc-ftc"))
    _, rows = compare.compare(a, b)
    assert rows[0]["success"]["delta"] == pytest.approx(delta["vs_reference"]["success"])
    assert rows[0]["iae_deg_s"]["delta"] == pytest.approx(delta["vs_reference"]["iae_deg_s"])
