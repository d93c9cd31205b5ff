"""Every method through the seams the code around it uses: a checkpoint of each (built-ins and
one registered at run time, examples/custom_method.py) trains, reloads and shows in ``crossllm info``."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from crossllm.cli import app
from crossllm.configuration.config import load_config
from crossllm.configuration.method_registry import METHODS
from crossllm.model.modeling import CrossModel
from crossllm.training.train import train

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
runner = CliRunner()


def _trained(llm, out, method, *extra):
    cfg = load_config(None, [f"model.llm={llm}", "model.split=2", "data.source=synthetic", "train.max_steps=2",
                             "train.batch_size=4", "train.lr=3e-3", "train.device=cpu", "train.probe_size=0",
                             "model.action.hidden=16", "model.cmt.ff=32", f"model.method={method}", f"out={out}",
                             *extra])
    return train(cfg, progress=False)


def _info(path) -> str:
    res = runner.invoke(app, ["info", str(path)])
    assert res.exit_code == 0, res.output
    return res.output


@pytest.fixture
def custom_method(monkeypatch):
    """examples/custom_method.py, imported into a copy of the registry (restored afterwards)."""
    monkeypatch.setattr(METHODS, "_items", dict(METHODS._items))
    monkeypatch.syspath_prepend(str(EXAMPLES))  # for its _tiny helper
    spec = importlib.util.spec_from_file_location("custom_method_example", EXAMPLES / "custom_method.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("method", ["cmt", "cmt-lora", "lora-early-fusion"])
def test_info_shows_a_checkpoint_of_every_method(method, tiny_dir, tmp_path):
    result = _trained(tiny_dir("llama"), tmp_path / "run", method)
    out = _info(result.final_checkpoint)
    assert f"method {method}" in out and "total" in out
    assert ("lora" in out) == (method != "cmt")  # LoRA's weights get their own row
    assert ("CMT width" in out) == (method != "lora-early-fusion")


def test_a_method_registered_at_run_time_trains_reloads_and_shows(custom_method, tiny_dir, tmp_path):
    # repeat action: the action decoder reads the CMT's output of the (gained) observed motion
    result = _trained(tiny_dir("llama"), tmp_path / "run", "cmt-gain", "model.gain.init=0.5",
                      "task.signals={repeat_action: 1.0}")
    assert result.step == 2
    model = CrossModel.from_pretrained(str(result.final_checkpoint))
    assert type(model) is custom_method.GainCMTModel and model.config.gain.init == 0.5
    assert model.action_gain.requires_grad and model.action_gain.item() != 0.5  # it trained
    assert "method cmt-gain, CMT width" in _info(result.final_checkpoint)


def test_the_model_module_loads_no_method_until_a_model_is_built(tiny_dir, tmp_path):
    """``import crossllm.model.modeling`` imports no method; ``CrossModel.from_pretrained`` on the base
    class still finds every built-in (the registry imports them on its first lookup)."""
    import subprocess

    code = ("import sys, crossllm.model.modeling as m\n"
            "before = sorted(k for k in sys.modules if k.startswith('crossllm.methods'))\n"
            f"model = m.CrossModel.from_pretrained({str(tiny_dir('llama'))!r}, split=2, method='cmt-lora')\n"
            "print(before, type(model).__name__)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split()[-2:] == ["[]", "CMTLoRAModel"]
