"""The command line refuses bad input with one `error:` line and exit code 2, never a traceback,
and before any work (every case runs in-process in a fraction of a second)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.train import CONFIG_DIR, REQUIRED_HYPERPARAMETERS

FAST_EVAL = ["--suite", "nominal", "--episodes", "1", "--num-envs", "1"]
FAST_TRAIN = ["--algo", "ppo", "--timesteps", "64", "--n-envs", "8", "--eval-every", "0", "--no-progress-bar",
              "--no-tensorboard"]  # fmt: skip


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Run every command in a scratch folder: a default output path lands there, not in the repository."""
    monkeypatch.chdir(tmp_path)


def _error(capsys, argv: list[str]) -> str:
    """The one `error:` line of ``otter-gym ARGV``, which must exit with code 2 and no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and lines[0].startswith(f"otter-gym {argv[0]}: error: "), err
    return lines[0]


def test_evaluate_refuses_a_negative_seed(capsys, tmp_path):
    line = _error(capsys, ["evaluate", "--seed", "-5", *FAST_EVAL, "--out", str(tmp_path / "ev")])
    assert "--seed must be >= 0" in line and "-5" in line
    assert not (tmp_path / "ev").exists()


@pytest.mark.parametrize("where", ["the file", "below the file"])
def test_evaluate_refuses_an_out_that_is_a_file(capsys, tmp_path, where):
    (tmp_path / "afile").write_text("")
    out = tmp_path / "afile" if where == "the file" else tmp_path / "afile" / "sub"
    line = _error(capsys, ["evaluate", *FAST_EVAL, "--out", str(out)])
    assert f"--out {out}" in line and "not a folder" in line


def test_evaluate_refuses_zero_envs(capsys, tmp_path):
    line = _error(capsys, ["evaluate", "--suite", "nominal", "--episodes", "1", "--num-envs", "0", "--out",
                           str(tmp_path / "ev")])  # fmt: skip
    assert "--num-envs must be >= 1, got 0" in line


@pytest.mark.parametrize(("content", "says"), [
    ("algo: ppo\nn_envs: [8\n", "is not valid YAML: expected ',' or ']'"),
    ("algo: ppo\n  n_envs: 8\n bad: indent\n", "is not valid YAML"),
    ("- algo\n- ppo\n", "must hold a mapping of hyperparameters (`key: value` lines), got a YAML list"),
    ("just a string\n", "got a YAML str"),
    ("", "got an empty file"),
    (b"\xff\xfe\x00binary", "not a text (YAML) file"),
])  # fmt: skip
def test_train_refuses_hyperparameters_that_are_not_a_yaml_mapping(capsys, tmp_path, content, says):
    path = tmp_path / "hp.yaml"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    line = _error(capsys, ["train", *FAST_TRAIN, "--hyperparameters", str(path), "--out", str(tmp_path / "run")])
    assert f"--hyperparameters {path}" in line and says in line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("name", "says"), [("folder", "is a folder, not a YAML file"), ("nope.yaml", "no such file")])
def test_train_refuses_hyperparameters_that_are_no_file(capsys, tmp_path, name, says):
    (tmp_path / "folder").mkdir()
    line = _error(capsys, ["train", *FAST_TRAIN, "--hyperparameters", str(tmp_path / name)])
    assert str(tmp_path / name) in line and says in line


def test_train_names_the_file_the_missing_key_and_the_required_ones(capsys, tmp_path):
    text = (CONFIG_DIR / "ppo.yaml").read_text()
    path = tmp_path / "hp.yaml"
    path.write_text("\n".join(line for line in text.splitlines() if not line.startswith(("gamma:", "n_steps:"))))
    line = _error(capsys, ["train", *FAST_TRAIN, "--hyperparameters", str(path), "--out", str(tmp_path / "run")])
    assert f"--hyperparameters {path} lacks the required keys n_steps, gamma;" in line
    assert all(k in line for k in REQUIRED_HYPERPARAMETERS)
    # residual training needs its scale too; n_envs and n_timesteps may come from the command line
    text = (CONFIG_DIR / "ppo-residual.yaml").read_text()
    path.write_text("\n".join(line for line in text.splitlines()
                              if not line.startswith(("residual_scale:", "n_envs:", "n_timesteps:"))))  # fmt: skip
    line = _error(capsys, ["train", *FAST_TRAIN[2:], "--algo", "ppo-residual", "--hyperparameters", str(path),
                           "--out", str(tmp_path / "run")])  # fmt: skip
    assert "lacks the required key residual_scale;" in line and "residual_scale" in line.split("needs")[1]


def _sb3_like_zip(path: Path) -> None:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", "{}" * 2000)
        z.writestr("policy.pth", b"\0" * 4000)


@pytest.mark.parametrize("damage", ["not a zip", "truncated", "no vecnormalize"])
def test_train_resume_names_a_garbage_checkpoint_and_says_to_delete_it(capsys, tmp_path, damage):
    ckpts = tmp_path / "run" / "checkpoints"
    ckpts.mkdir(parents=True)
    _sb3_like_zip(ckpts / "model_1024_steps.zip")  # an older, intact checkpoint
    (ckpts / "model_vecnormalize_1024_steps.json").write_bytes(b"\x80\x04N.")
    newest = ckpts / "model_2048_steps.zip"
    if damage == "not a zip":
        newest.write_text("garbage")
    else:
        _sb3_like_zip(newest)
        if damage == "truncated":
            newest.write_bytes(newest.read_bytes()[:3000])  # a run killed while writing it
    if damage != "no vecnormalize":
        (ckpts / "model_vecnormalize_2048_steps.json").write_bytes(b"\x80\x04N.")
    line = _error(capsys, ["train", *FAST_TRAIN, "--out", str(tmp_path / "run"), "--resume"])
    assert f"--resume: checkpoint {newest}" in line
    assert "delete it and model_vecnormalize_2048_steps.json to resume from model_1024_steps.zip" in line
    if damage == "no vecnormalize":
        assert "has no model_vecnormalize_2048_steps.json beside it" in line
    else:
        assert "truncated or not a zip file" in line


def test_train_refuses_an_empty_out(capsys, tmp_path):
    line = _error(capsys, ["train", *FAST_TRAIN, "--out", ""])
    assert "--out must name a folder, got an empty string" in line
    assert not (tmp_path / "runs").exists()  # the default folder was not used instead


def test_train_refuses_an_out_that_is_a_file(capsys, tmp_path):
    (tmp_path / "afile").write_text("")
    line = _error(capsys, ["train", *FAST_TRAIN, "--out", str(tmp_path / "afile")])
    assert "exists and is not a folder" in line


@pytest.mark.parametrize(("folder", "label"), [
    ("/run", "run"), ("/tmp/run", "tmp-run"), ("/a/b/c/d", "b-c-d"), ("runs/ppo/seed0/best", "ppo-seed0-best"),
])  # fmt: skip
def test_a_run_folders_results_stay_inside_out_however_shallow_its_path(folder, label):
    """evaluate writes into --out / label: a label carrying the root "/" would put them at the filesystem's root."""
    from pathlib import PurePosixPath

    from experiments.evaluate import folder_label

    got = folder_label(PurePosixPath(folder))
    assert got == label and (PurePosixPath("/results") / got).is_relative_to("/results")
