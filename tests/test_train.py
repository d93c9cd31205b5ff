"""Training lowers every signal's loss, is reproducible, and writes loadable checkpoints."""
from __future__ import annotations

import json

import pytest
import torch

from crossllm.config import load_config
from crossllm.modeling import CrossModel
from crossllm.train import Trainer


def tiny_cfg(model_dir, out, *extra):
    return load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", "train.max_steps=60",
                              "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                              "model.action.hidden=32", "model.cmt.ff=64", "task.preset=original-code", *extra])


# enough translate steps to pull the h-vector loss down while the other signals train W
MIX = "task.signals={translate: 0.5, describe: 0.125, execute: 0.125, repeat_action: 0.125, repeat_language: 0.125}"


def _lowers_every_signal(cfg, dataset=None):
    """With the paper's random residual init the translate h-vector loss starts high too (a
    zero-init residual starts it at exactly 0, where it can only rise)."""
    t = Trainer(cfg, dataset=dataset, progress=False)
    before = t.evaluate_losses("train", max_samples=32)
    t.fit()
    after = t.evaluate_losses("train", max_samples=32)
    assert set(before) == {"translate", "describe", "execute", "repeat_action", "repeat_language"}
    for signal in before:
        assert after[signal]["loss"] < before[signal]["loss"], (signal, before[signal], after[signal])
    return t


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_short_run_lowers_every_signal_loss(family, tiny_dir, tmp_path):
    t = _lowers_every_signal(tiny_cfg(tiny_dir(family), tmp_path / "run", "model.cmt.residual_init=random",
                                          MIX, "train.max_steps=80"))
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert sum("signal" in x for x in lines) == 80 and any("eval" in x for x in lines)
    assert t.cache is not None and t.cache.hits > 0  # the frozen stack was reused


@pytest.mark.slow
def test_short_run_on_real_clant_lowers_every_signal_loss(clant_path, tiny_dir, tmp_path):
    _lowers_every_signal(tiny_cfg(tiny_dir("t5"), tmp_path / "run", f"data.source={clant_path}",
                                  "model.cmt.residual_init=random", MIX, "train.max_steps=80"))


def test_same_seed_same_losses(tiny_dir, tmp_path):
    runs = []
    for name in ("a", "b"):
        t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / name, "train.max_steps=12"), progress=False)
        runs.append([(h["signal"], h["loss"]) for h in t.fit().history])
    assert runs[0] == runs[1]
    t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / "c", "train.max_steps=12", "train.seed=1"), progress=False)
    assert [(h["signal"], h["loss"]) for h in t.fit().history] != runs[0]


def test_checkpoints_load_and_keep_last(tiny_dir, tmp_path):
    cfg = tiny_cfg(tiny_dir("t5"), tmp_path / "run", "train.max_steps=10", "train.save_every=0.03",  # 4 of 135 steps per epoch
                   "train.keep_last=2")
    t = Trainer(cfg, progress=False)
    r = t.fit()
    ckpts = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert ckpts == ["step-0000008", "step-0000010"]
    m = CrossModel.from_pretrained(str(r.final_checkpoint))
    for k, v in t.model.trainable_state_dict().items():
        assert torch.equal(m.trainable_state_dict()[k], v), k
    # the normalisers fitted on the training data travel with the checkpoint
    assert m.normalizers.to_dict() == t.model.normalizers.to_dict()
    assert m.normalizers.source == "train"


def test_loss_modes(tiny_dir, tmp_path):
    for mode in ("decoder", "h_vector"):
        t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / mode, "train.max_steps=4", f"train.loss={mode}"),
                    progress=False)
        b = t.task.batch("describe", "train", [0, 1], None)
        assert b.language_loss == ("ce" if mode == "decoder" else "mse_text")
        tr = t.task.batch("translate", "train", [0, 1], None)
        assert tr.language_loss == ("ce" if mode == "decoder" else "mse")
        assert (tr.targets is not None) == (mode == "decoder")
        t.fit()
