"""``otter-gym learning-curves``: run folders found and read, the references flown on the runs' validation
episodes and cached, one figure per level with runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from experiments import learning_curves as LC
from experiments.train import CONFIG_DIR, VALIDATION_SEED, validation_suite

EPISODES = 4


def _run(folder: Path, seed: int, steps, success, level: int = 1, **changed) -> Path:
    hp = yaml.safe_load((CONFIG_DIR / "rl-ftc.yaml").read_text()) | changed
    folder.mkdir(parents=True)
    (folder / "validation_curve.json").write_text(json.dumps(
        [{"timesteps": t, "success": s, "iae_deg_s": 1.0} for t, s in zip(steps, success, strict=True)]))
    (folder / "config.json").write_text(json.dumps({"config": {"algo": "rl-ftc", "seed": seed, "level": level,
                                                               "eval_episodes": EPISODES}, "hyperparameters": hp}))
    return folder


def test_band_is_median_and_range_on_the_shortest_runs_scorings():
    a = LC.Curve("ppo", 0, 0, 4, np.array([1.0, 2.0, 3.0]), np.array([0.2, 0.4, 0.6]), Path("a"), {})
    b = LC.Curve("ppo", 0, 1, 4, np.array([1.0, 2.5]), np.array([0.0, 1.0]), Path("b"), {})
    c = LC.Curve("ppo", 0, 2, 4, np.array([1.0, 2.0, 4.0]), np.array([0.5, 0.5, 0.5]), Path("c"), {})
    steps, mid, lo, hi = LC.band([a, b, c])
    assert steps.tolist() == [1.0, 2.5]  # b ends first; a and c interpolated there (0.5 both)
    assert np.allclose(mid, [0.2, 0.5]) and np.allclose(lo, [0.0, 0.5]) and np.allclose(hi, [0.5, 1.0])


def test_learners_from_scratch_and_corrections_of_the_reference_get_a_panel_each(tmp_path):
    def curve(algo, seed):
        return LC.Curve(algo, 1, seed, 4, np.array([1.0, 2.0]), np.array([0.1, 0.2]), Path(algo), {})

    groups = {"ppo": [curve("ppo", 0), curve("ppo", 1)], "rl-ftc": [curve("rl-ftc", 0)],
              "ppo-residual": [curve("ppo-residual", 0)], "sac": [curve("sac", 0)]}  # fmt: skip
    panels = LC.split_panels(groups)
    assert [(title, sorted(g)) for title, g in panels] == [("from scratch", ["ppo", "sac"]),
                                                           ("a correction of ppc-ftc", ["ppo-residual", "rl-ftc"])]
    assert [title for title, _ in LC.split_panels({"rl-ftc": groups["rl-ftc"]})] == ["a correction of ppc-ftc"]
    refs = {"oracle": 1.0, "pid": 0.7, "ppc-ftc": 0.75}
    LC.plot_level(1, [c for cs in groups.values() for c in cs], refs, 4, tmp_path / "two.png")
    LC.plot_level(1, groups["ppo"], refs, 4, tmp_path / "one.png")
    from PIL import Image

    two, one = (Image.open(tmp_path / f).size for f in ("two.png", "one.png"))
    assert two[0] > 1.8 * one[0] and two[1] == one[1]  # two panels side by side, one as wide as one panel


def test_runs_are_found_once_labelled_by_their_recipe_and_plotted_with_the_references(tmp_path, monkeypatch, capsys):
    import baselines
    from otter_gym.evaluation import evaluate

    root = tmp_path / "runs"
    first = _run(root / "rl-ftc" / "seed0", 0, [100, 200], [0.5, 0.6])
    _run(root / "rl-ftc" / "seed1", 1, [100, 200, 300], [0.55, 0.5, 0.7])
    kwargs = yaml.safe_load((CONFIG_DIR / "rl-ftc.yaml").read_text())["policy_kwargs"] | {"log_std_init": -4.0}
    _run(root / "hist" / "seed0", 0, [100], [0.4], history_steps=16, policy_kwargs=kwargs)
    _run(root / "L2" / "seed0", 0, [100], [0.3], level=2)
    (root / "copy").mkdir()  # a shipped model copied from seed 0: the same run
    for f in ("validation_curve.json", "config.json"):
        (root / "copy" / f).write_bytes((first / f).read_bytes())
    (root / "broken").mkdir()
    (root / "broken" / "validation_curve.json").write_text("[{")
    out = tmp_path / "figures"

    assert LC.main([str(root), "--levels", "0", "1", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "skipped" in said and "broken" in said and "level 0: no runs" in said
    assert (out / "learning_curves_level1.png").stat().st_size > 10_000
    assert not (out / "learning_curves_level0.png").exists() and not (out / "learning_curves_level2.png").exists()
    cache = json.loads((out / LC.CACHE_FILE).read_text())
    curves = cache["curves"]["L1"]
    assert sorted((c["seed"], c["final_success"]) for c in curves) == [(0, 0.4), (0, 0.6), (1, 0.7)]
    labels = {LC._label(c, {}) for c in LC.find_curves([root], log=lambda _: None) if c.level == 1}
    assert labels == {"rl-ftc", "rl-ftc (history_steps 16, log_std_init -4.0)"}
    (refs,) = cache["references"].values()
    assert set(refs) == set(LC.REFERENCES)
    pid = evaluate(lambda env: baselines.make("pid", env), validation_suite(1), EPISODES, VALIDATION_SEED,
                   progress=False, level=1)  # fmt: skip
    assert refs["pid"] == np.mean([r["success"] for r in pid])
    # a rerun flies nothing again
    monkeypatch.setattr("otter_gym.evaluation.evaluate", lambda *a, **k: pytest.fail("the references were cached"))
    assert LC.main([str(root), "--levels", "1", "--out", str(out)]) == 0


def test_bad_roots_and_levels_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        LC.main([str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "not a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        LC.main([str(tmp_path), "--levels", "7"])
    assert exc.value.code == 2
    assert LC.main([str(tmp_path), "--levels", "1", "--out", str(tmp_path / "o")]) == 1  # no runs: nothing written


def test_the_default_roots_are_those_that_exist(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        LC.main(["--out", "o"])
    assert exc.value.code == 2 and "none of the default roots" in capsys.readouterr().err
    (tmp_path / "runs").mkdir()  # baselines/models is not here: runs alone is searched
    assert LC.main(["--levels", "1", "--out", "o"]) == 1
    assert "no runs under runs " in capsys.readouterr().out


def test_the_corrections_panel_zooms_on_the_reference_and_labels_what_lies_beyond():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def curve(algo, success):
        return LC.Curve(algo, 2, 0, 4, np.array([1.0, 2.0]), np.array(success), Path(algo), {})

    groups = {"rl-ftc": [curve("rl-ftc", [0.62, 0.64])], "rl-ftc (dagger)": [curve("rl-ftc", [0.01, 0.0])]}
    fig, ax = plt.subplots()
    LC._panel(ax, groups, {"oracle": 1.0, "ppc-ftc": 0.633, "lqr": 0.41}, {k: "C0" for k in groups}, zoom=True)
    lo, hi = ax.get_ylim()
    assert 0.55 < lo < 0.62 and 0.64 < hi < 0.7  # fitted to the curve near ppc-ftc's line
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "rl-ftc (dagger): 1 seed (below the axis)" in labels and "rl-ftc: 1 seed" in labels
    assert "oracle (privileged) 1.000 (above the axis)" in labels and "lqr 0.410 (below the axis)" in labels
    plt.close(fig)
