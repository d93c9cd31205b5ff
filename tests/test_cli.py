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
