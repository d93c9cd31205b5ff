"""The CLI is a thin layer: it trains the quickstart config end to end and reports errors cleanly."""
from __future__ import annotations

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from crossllm.cli import app
from crossllm.model.modeling import CrossModel

runner = CliRunner()
TINY = ["--set", "model.action.hidden=32", "--set", "model.cmt.ff=64", "--set", "train.device=cpu"]


def test_train_quickstart_end_to_end(tiny_dir, tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["train", "--config", "quickstart", "--llm", str(tiny_dir("llama")), "--split", "2",
                              "--data", "synthetic", "--max-steps", "6", "--batch-size", "4", "--out", str(out),
                              "--quiet", *TINY])
    assert res.exit_code == 0, res.output
    assert "trained 6 steps" in res.output
    # then it shows what the model does: a row per signal and sample, and the eval command
    table = [line for line in res.output.splitlines() if line.startswith("| ") and "signal" not in line]
    assert {line.split("|")[1].strip() for line in table} == {"translate", "describe", "execute", "repeat_action",
                                                               "repeat_language"}
    assert f"crossllm eval --checkpoint {out / 'final'}" in res.output
    m = CrossModel.from_pretrained(str(out / "final"))
    assert m.config.split == 2 and m.config_model_type == "llama"
    assert (out / "metrics.jsonl").is_file() and (out / "config.yaml").is_file()
    assert len(m.generate_text(["describe:"], max_new_tokens=3)) == 1


@pytest.mark.parametrize("command", [[], ["train"], ["eval"], ["compare"], ["data", "fetch"], ["info"]])
def test_help_is_complete(command):
    res = runner.invoke(app, [*command, "--help"])
    assert res.exit_code == 0
    if command == ["train"]:
        for flag in ("--config", "--llm", "--split", "--data", "--epochs", "--batch-size", "--out", "--resume", "--set"):
            assert flag in res.output
    if not command:
        for sub in ("train", "eval", "compare", "data", "info"):
            assert sub in res.output


def test_errors_are_one_line_messages_not_tracebacks(tmp_path):
    cmd = [sys.executable, "-m", "crossllm", "train", "--llm", str(tmp_path / "missing"), "--data", "synthetic",
           "--out", str(tmp_path / "o")]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert "error: model path" in res.stderr and "does not exist" in res.stderr
    assert "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "-m", "crossllm", "train", "--set", "train.lr=-1", "--data", "synthetic"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "train.lr must be > 0" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("family", ["llama", "t5"])
def test_train_without_config_trains_the_recipe(tiny_dir, tmp_path, family):
    """``crossllm train --llm X``: the recipe (crossllm/configuration/recipe.yaml), for either kind of LLM."""
    import yaml

    from crossllm import load_config

    res = runner.invoke(app, ["train", "--llm", str(tiny_dir(family)), "--data", "synthetic", "--max-steps", "1",
                              "--batch-size", "2", "--out", str(tmp_path / "run"), "--quiet", "--no-show", *TINY])
    assert res.exit_code == 0, res.output
    ran = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    recipe = load_config("recipe")
    assert ran["task"]["signals"] == recipe.task.signals and ran["model"]["cmt"]["null_baseline"] is True
    assert ran["model"]["action"]["decoder"] == "policy" and ran["train"]["lr"] == recipe.train.lr


def _data_info(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """``crossllm data info ARGS`` through the entry point (crossllm.cli:main, which turns our
    errors into exit status 2): (exit status, stdout, stderr)."""
    from crossllm.cli import main

    monkeypatch.setattr(sys, "argv", ["crossllm", "data", "info", *args])
    code = 0
    try:
        main()
    except SystemExit as e:
        code = e.code or 0
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def fresh_machine(tmp_path, monkeypatch):
    """No CLANT anywhere crossllm looks: $CROSSLLM_DATA unset, an empty cache."""
    monkeypatch.delenv("CROSSLLM_DATA", raising=False)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path / "empty-cache"))
    return tmp_path / "empty-cache" / "CLANT"


def test_data_info_without_clant_says_training_uses_the_synthetic_set(fresh_machine, monkeypatch, capsys):
    """A fresh machine: `crossllm train` (data.source auto) trains on the synthetic set, and
    `crossllm data info` says so, where it looked for CLANT and how to get it; no error."""
    from crossllm.configuration.config import RECIPE, load_config

    assert load_config(RECIPE).data.source == "auto"  # what `crossllm train` without --data uses
    for args in ([], ["--data", "auto"]):
        code, out, err = _data_info(monkeypatch, capsys, *args)
        assert code == 0 and err == "", (out, err)
        assert "no CLANT directory found" in out and "$CROSSLLM_DATA (not set)" in out and str(fresh_machine) in out
        assert "data.source auto" in out and "synthetic: 1080 train / 360 test samples (generated, no files)" in out
        assert "crossllm data fetch" in out and "--data DIR" in out and "CROSSLLM_DATA=DIR" in out


def test_data_info_names_the_clant_folder_training_would_read(fresh_machine, tmp_path, monkeypatch, capsys):
    from crossllm.data import make_synthetic, write_clant_layout

    write_clant_layout(make_synthetic(seed=0, n_arrangements=4), fresh_machine)  # as `crossllm data fetch` puts it
    code, out, err = _data_info(monkeypatch, capsys)
    assert code == 0 and "no CLANT" not in out and "synthetic data set" not in out
    assert out.strip().startswith("clant: ") and f"(root: {fresh_machine})" in out
    code, out, _ = _data_info(monkeypatch, capsys, "--data", "synthetic")
    assert code == 0 and out.strip() == "synthetic: 1080 train / 360 test samples (generated, no files)"


def test_data_info_fails_on_a_real_error_naming_it(fresh_machine, tmp_path, monkeypatch, capsys):
    """An explicit --data that is missing or not CLANT-shaped, an explicit 'clant' with none to
    be found, a $CROSSLLM_DATA pointing nowhere: exit 2, one line saying what is wrong."""
    (tmp_path / "not-clant").mkdir()
    for args, env, message in [
            (["--data", str(tmp_path / "nowhere")], None, f"data directory not found: {tmp_path / 'nowhere'}"),
            (["--data", str(tmp_path / "not-clant")], None, f"missing file: {tmp_path / 'not-clant'}"),
            (["--data", "clant"], None, "CLANT data not found; tried $CROSSLLM_DATA (not set)"),
            ([], str(tmp_path / "gone"), f"CROSSLLM_DATA={tmp_path / 'gone'} is not a directory")]:
        if env is not None:
            monkeypatch.setenv("CROSSLLM_DATA", env)
        code, out, err = _data_info(monkeypatch, capsys, *args)
        assert code == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, (args, out, err)
        assert "Traceback" not in err + out
