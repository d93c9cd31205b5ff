"""Training lowers every signal's loss, is reproducible, and writes loadable checkpoints."""
from __future__ import annotations

import dataclasses
import json
import math

import pytest
import torch

from crossllm.configuration.config import load_config
from crossllm.model.modeling import CrossModel
from crossllm.training.train import Trainer


def tiny_cfg(model_dir, out, *extra):
    return load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", "train.max_steps=60",
                              "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                              "model.action.hidden=32", "model.cmt.ff=64", "task.preset=original-code", *extra])


# PTAE's protocol: execute trains its text too, and the LSTM decoder's first output is not exact
RECORDED = ("task.protocol=recorded", "model.action.decoder=lstm")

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


@pytest.mark.parametrize("mode, translate, others", [("mixed", "mse", "ce"), ("decoder", "ce", "ce"),
                                                   ("h_vector", "mse", "mse_text")])
def test_loss_modes_pick_their_language_loss_and_train(mode, translate, others, tiny_dir, tmp_path):
    """mixed: the h-vector MSE on translate, cross-entropy elsewhere; decoder: cross-entropy
    everywhere (translate against the reference translation); h_vector: MSE everywhere
    (translate against its own frozen states, the others against the frozen states of the
    target text)."""
    t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / mode, "train.max_steps=4", f"train.loss={mode}",
                         "model.cmt.residual_init=random", *RECORDED), progress=False)
    tr = t.task.batch("translate", "train", [0, 1], None)
    assert tr.language_loss == translate
    assert tr.targets == (tr.references if mode == "decoder" else None)
    for signal in ("describe", "execute", "repeat_action", "repeat_language"):
        b = t.task.batch(signal, "train", [0, 1], None, variant=0)
        assert b.language_loss == others, signal
        if others == "mse_text":  # T5 echoes the target: its frozen states are the goal
            assert b.targets is None and b.hidden_targets == [f"translate English to English: {x}" for x in b.references]
        else:
            assert b.targets == b.references and b.hidden_targets is None
    t.model.eval()
    for signal in t.signals:  # every mode gives every signal a finite, positive loss
        _, parts = t.task.loss(t.task.batch(signal, "train", [0, 1, 2], None, variant=0))
        assert all(math.isfinite(v) for v in parts.values()) and parts["language"] > 0 and parts["action"] > 0, parts
    t.model.train()
    history = [t.train_step() for _ in range(3)]
    assert all(math.isfinite(h["loss"]) and h["loss"] > 0 for h in history), history


# ----------------------------------------------------------------------------- loss values

@pytest.fixture(scope="module")
def built(tiny_dir, tmp_path_factory):
    """``built(family, *overrides) -> (model, task)`` in eval mode (no dropout)."""
    from crossllm.training.train import build

    def get(family, *extra):
        _, model, task = build(tiny_cfg(tiny_dir(family), tmp_path_factory.mktemp("b"), *extra))
        return model.eval(), task

    return get


def _forward(model, batch):
    text = model.tokenize(batch.prompts, batch.targets)
    with torch.no_grad():
        return text, model(text, batch.action, logits=False)


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_ce_language_loss_is_the_llms_own_loss(family, built):
    """A fresh CrossModel is the unsplit LLM, so its language cross-entropy on describe is
    what HF's model computes from the same labels (mean over the target tokens only)."""
    model, task = built(family)
    b = task.batch("describe", "train", [0, 1, 2, 3], None, variant=0)
    with torch.no_grad():
        _, parts = task.loss(b)
        text = model.tokenize(b.prompts, b.targets)
        ref = model.llm(input_ids=text.input_ids, attention_mask=text.attention_mask, labels=text.labels).loss
    assert (text.labels != -100).sum() < text.attention_mask.sum()  # padding / prompt are not labels
    assert parts["language"] == pytest.approx(float(ref), rel=1e-5)


def test_h_vector_mse_is_zero_for_a_fresh_model_and_the_mean_squared_residual_otherwise(built):
    model, task = built("t5")
    b = task.batch("translate", "train", [0, 1, 2], None)
    assert b.language_loss == "mse"
    with torch.no_grad():
        assert task.loss(b)[1]["language"] == 0.0  # zero-init residual: the states are the frozen ones
        model.cmt.residual.weight.normal_(0, 0.3, generator=torch.Generator().manual_seed(0))
        _, parts = task.loss(b)
    text, out = _forward(model, b)
    valid = text.attention_mask.bool()
    want = ((out.hidden - out.lower) ** 2)[valid].mean()  # over valid tokens and all features
    assert parts["language"] == pytest.approx(float(want), rel=1e-5) and parts["language"] > 0


def test_hidden_text_mse_matches_the_frozen_states_of_the_target_text(built):
    model, task = built("t5", "train.loss=h_vector")
    b = task.batch("describe", "train", [0, 1], None, variant=0)
    assert b.language_loss == "mse_text"
    with torch.no_grad():
        assert task.loss(b)[1]["language"] > 0  # "describe:" is not the echo of the description
        same = dataclasses.replace(b, hidden_targets=list(b.prompts))
        assert task.loss(same)[1]["language"] == 0.0  # a fresh model's states are the prompt's own


def test_action_loss_is_the_mean_squared_error_over_valid_steps(built):
    model, task = built("t5")
    by_length = {}
    for i, s in enumerate(task.samples("train")):
        by_length.setdefault(len(s.joints), i)
    assert len(by_length) >= 3  # trajectories of different lengths: padding in the batch
    b = task.batch("execute", "train", sorted(by_length.values()), None, variant=0)
    with torch.no_grad():
        _, parts = task.loss(b)
    _, out = _forward(model, b)
    valid = b.action_mask.bool()
    want = ((out.joints - b.action_target) ** 2)[valid].mean()  # padding steps never count
    assert parts["action"] == pytest.approx(float(want), rel=1e-5)


def test_alpha_and_beta_weight_the_two_losses(built):
    model, task = built("t5", "train.alpha=0.25", "train.beta=3", *RECORDED)
    b = task.batch("describe", "train", [0, 1, 2], None, variant=0)
    with torch.no_grad():
        total, parts = task.loss(b)
    assert parts["language"] > 0 and parts["action"] > 0
    assert float(total) == pytest.approx(0.25 * parts["language"] + 3 * parts["action"], rel=1e-6)
    assert parts["loss"] == float(total)
    task.cfg.train.alpha, task.cfg.train.beta = 0.0, 1.0
    with torch.no_grad():
        assert float(task.loss(b)[0]) == pytest.approx(parts["action"], rel=1e-6)  # no language term at all


# ----------------------------------------------------------------------------- schedule, clip, stopping

@pytest.mark.parametrize("schedule, expected", [
    # warm-up of 4 steps: (step + 1) / 4, then the schedule over the 10 remaining steps
    ("constant", {0: 0.25, 1: 0.5, 3: 1.0, 4: 1.0, 9: 1.0, 13: 1.0}),
    ("linear", {0: 0.25, 2: 0.75, 3: 1.0, 4: 1.0, 6: 0.8, 9: 0.5, 13: 0.1, 14: 0.0}),
    ("cosine", {0: 0.25, 3: 1.0, 4: 1.0, 9: 0.5, 14: 0.0,
                6: 0.5 * (1 + math.cos(math.pi * 0.2)), 11: 0.5 * (1 + math.cos(math.pi * 0.7))}),
])
def test_lr_schedule_values(schedule, expected):
    from crossllm.configuration.config import TrainConfig
    from crossllm.training.train import _lr_factor

    cfg = TrainConfig(warmup_steps=4, schedule=schedule)
    for step, factor in expected.items():
        assert _lr_factor(cfg, step, 14) == pytest.approx(factor, abs=1e-12), (schedule, step)
    assert _lr_factor(TrainConfig(schedule="cosine"), 0, 10) == 1.0  # no warm-up: starts at the full lr


def test_trainer_applies_the_schedule_to_the_optimiser(tiny_dir, tmp_path):
    t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / "run", "train.max_steps=6", "train.warmup_steps=2",
                         "train.schedule=linear", "train.lr=1e-3"), progress=False)
    seen = []
    step = t.optimizer.step

    def record(*a, **kw):
        seen.append(t.optimizer.param_groups[0]["lr"])
        return step(*a, **kw)

    t.optimizer.step = record
    history = [t.train_step() for _ in range(6)]
    # warm-up 0.5, 1.0; then linear over the 4 remaining steps: 1, 0.75, 0.5, 0.25
    want = [5e-4, 1e-3, 1e-3, 7.5e-4, 5e-4, 2.5e-4]
    assert seen == pytest.approx(want) and [h["lr"] for h in history] == pytest.approx(want)


@pytest.mark.parametrize("clip", [0.0, 0.01])
def test_gradient_clipping_bounds_the_global_norm(clip, tiny_dir, tmp_path):
    t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / "run", f"train.grad_clip={clip}",
                         "model.cmt.residual_init=random", "task.signals={describe: 1.0}"), progress=False)
    params = [p for p in t.model.parameters() if p.requires_grad]
    norms = []
    step = t.optimizer.step

    def record(*a, **kw):  # the norm the optimiser receives, after any clipping
        norms.append(float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.grad)
                                                                  for p in params if p.grad is not None]))))
        return step(*a, **kw)

    t.optimizer.step = record
    for _ in range(3):
        t.train_step()
    if clip:
        assert norms == pytest.approx([clip] * 3, rel=1e-4)  # these gradients are far larger than 0.01
    else:
        assert min(norms) > 0.1  # unclipped: the raw norm, well above the clip tested


def test_epochs_stop_after_ceil_epochs_times_steps_per_epoch(tiny_dir, tmp_path):
    t = Trainer(tiny_cfg(tiny_dir("t5"), tmp_path / "run", "train.max_steps=null", "train.epochs=0.05"),
                progress=False)
    assert t.n_train == 1080 and t.steps_per_epoch == 135  # ceil(1080 / 8)
    assert t.total_steps == math.ceil(0.05 * 135) == 7  # 6.75 steps: the partial step runs
    r = t.fit()
    assert r.step == len(r.history) == 7 and r.epoch == pytest.approx(7 * 8 / 1080)
    assert sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir()) == ["step-0000007"]
