"""Baseline methods (cmt-lora, lora-early-fusion): base-LLM equivalence, LoRA on/off,
peft-format save/load, training, and the comparison command."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from crossllm.configuration.config import load_config
from crossllm.errors import ConfigError
from crossllm.methods import METHODS, CMTLoRAModel, EarlyFusionModel, method_names
from crossllm.model.modeling import CrossModel
from crossllm.training.train import Trainer

PROMPTS = ["describe: push red", "translate English to German: the robot pushes the cube now"]
TARGETS = ["push red", "der Roboter"]
LORA_METHODS = ["cmt-lora", "lora-early-fusion"]
METHOD_NAMES = ["cmt", *LORA_METHODS]  # the built-ins, in the order they register


def _base_logits(path, text, encoder_decoder: bool) -> torch.Tensor:
    import transformers as tf

    cls = tf.AutoModelForSeq2SeqLM if encoder_decoder else tf.AutoModelForCausalLM
    base = cls.from_pretrained(str(path)).eval()
    with torch.no_grad():
        return base(input_ids=text.input_ids, attention_mask=text.attention_mask, labels=text.labels).logits


def _llm_logits(m, text) -> torch.Tensor:
    with torch.no_grad():
        return m.llm(input_ids=text.input_ids, attention_mask=text.attention_mask, labels=text.labels).logits


def _perturb(m, seed: int = 0):
    """Random LoRA B (zero at init) and, for early fusion, a larger soft-prompt projection, so the
    adapter really changes the LLM; the CMT residual stays zero."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in m.llm.named_parameters():
            if ".lora_B." in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)
        if isinstance(m, EarlyFusionModel):
            m.fusion.proj.weight.mul_(20)
    return m.eval()


def test_registry_matches_config_and_from_pretrained_dispatches(tiny_dir):
    assert method_names()[:3] == METHOD_NAMES
    for name in METHOD_NAMES:
        m = CrossModel.from_pretrained(str(tiny_dir("llama")), method=name)
        assert type(m) is METHODS.get(name).model_cls and m.config.method == name
        assert type(m.config) is METHODS.get(name).config_cls
    with pytest.raises(ConfigError, match="model.method must be one of"):
        CrossModel.from_pretrained(str(tiny_dir("llama")), method="prefix-tuning")


@pytest.mark.parametrize("family,split", [("t5", 2), ("t5", 4), ("bart", 2), ("gpt2", 2), ("llama", 1), ("qwen2", 3)])
def test_fresh_cmt_lora_is_the_base_llm(family, split, tiny_dir):
    """Zero-init CMT residual and LoRA B = 0: logits and generation are the base LLM's."""
    m = CMTLoRAModel.from_pretrained(str(tiny_dir(family)), split=split).eval()
    rep = m.parameter_report()
    assert rep["lora"]["trainable"] > 0 and rep["llm"]["trainable"] == 0
    # LoRA sits only above the split: the cached lower stack stays frozen
    upper = m.adapter.upper_module_prefixes()
    lora_names = [n for n, _ in m.llm.named_parameters() if ".lora_" in n]
    assert lora_names and all(any(n.startswith(p) for p in upper) for n in lora_names)
    text = m.tokenize(PROMPTS, TARGETS)
    out = m(text, m.rest_action(2))
    ref = _base_logits(tiny_dir(family), text, m.is_encoder_decoder)
    valid = text.labels != -100 if m.is_encoder_decoder else text.attention_mask.bool()
    torch.testing.assert_close(out.logits[valid], ref[valid], atol=1e-5, rtol=0)
    fresh = CrossModel.from_pretrained(str(tiny_dir(family)), split=split)
    assert m.generate_text(PROMPTS, max_new_tokens=6) == fresh.generate_text(PROMPTS, max_new_tokens=6)


@pytest.mark.parametrize("method", LORA_METHODS)
@pytest.mark.parametrize("family", ["t5", "gpt2", "llama"])
def test_disabled_adapter_is_the_base_llm(method, family, tiny_dir):
    m = _perturb(CrossModel.from_pretrained(str(tiny_dir(family)), split=2, method=method))
    text = m.tokenize(PROMPTS, TARGETS)
    ref = _base_logits(tiny_dir(family), text, m.is_encoder_decoder)
    assert not torch.allclose(_llm_logits(m, text), ref, atol=1e-3)  # the adapter changes the LLM
    with m.adapter_disabled():
        torch.testing.assert_close(_llm_logits(m, text), ref, atol=1e-5, rtol=0)
        if method == "cmt-lora":  # the whole CrossModel too (the CMT residual is still zero)
            valid = text.labels != -100 if m.is_encoder_decoder else text.attention_mask.bool()
            torch.testing.assert_close(m(text, m.rest_action(2)).logits[valid], ref[valid], atol=1e-5, rtol=0)
    assert not torch.allclose(_llm_logits(m, text), ref, atol=1e-3)  # and is back on afterwards


@pytest.mark.parametrize("method", LORA_METHODS)
def test_lora_checkpoint_round_trip_is_bit_exact_and_peft_loadable(method, tiny_dir, tmp_path):
    from peft import PeftModel
    from transformers import AutoModelForCausalLM

    m = _perturb(CrossModel.from_pretrained(str(tiny_dir("llama")), split=2, method=method))
    with torch.no_grad():
        for p in m.action_decoder.parameters():
            p.add_(0.01)
    out = m.save_pretrained(tmp_path / "ckpt")
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert files == ["README.md", "crossllm_config.json", "lora/adapter_config.json", "lora/adapter_model.safetensors",
                     "manifest.json", "model.safetensors"]
    # adapter-only: nothing of the frozen LLM is written
    n_trainable = sum(p.numel() for p in m.parameters() if p.requires_grad)
    assert (out / "model.safetensors").stat().st_size < 4 * n_trainable + 20_000
    r = CrossModel.from_pretrained(str(out))
    assert type(r) is type(m) and r.config.method == method
    sa, sb = m.trainable_state_dict(), r.trainable_state_dict()
    assert sa.keys() == sb.keys() and any(".lora_B." in k for k in sa)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    kw = dict(max_new_tokens=6, min_new_tokens=3)
    assert r.generate_text(PROMPTS, **kw) == m.generate_text(PROMPTS, **kw)
    act = [(np.tile(np.asarray(m.config.action.rest_pose), (5, 1)), np.zeros((5, 30)))]
    np.testing.assert_array_equal(r.act(["execute: push red"], act)[0], m.act(["execute: push red"], act)[0])
    # peft itself loads the lora/ folder onto the base LLM and computes the same adapted LLM
    base = AutoModelForCausalLM.from_pretrained(str(tiny_dir("llama"))).eval()
    pm = PeftModel.from_pretrained(base, str(out / "lora")).eval()
    text = m.tokenize(PROMPTS, TARGETS)
    with torch.no_grad():
        got = pm(input_ids=text.input_ids, attention_mask=text.attention_mask).logits
    torch.testing.assert_close(got, _llm_logits(m, text), atol=0, rtol=0)


@pytest.mark.parametrize("family", ["t5", "bart", "gpt2", "llama"])
def test_early_fusion_generation_agrees_with_forward(family, tiny_dir):
    """The first generated token is the forward pass's argmax (the training path), and left-padded
    batched generation equals one prompt at a time (the soft prompts sit after the padding)."""
    m = _perturb(EarlyFusionModel.from_pretrained(str(tiny_dir(family)), split=2))
    action = m.rest_action(2)
    if m.is_encoder_decoder:  # decoder position 0 predicts the first token
        logits = m(m.tokenize(PROMPTS, TARGETS), action).logits[:, 0]
    else:
        text = m.tokenize(PROMPTS)
        last = text.attention_mask.sum(1) - 1
        logits = m(text, action).logits[torch.arange(2), last]
    first = [m.tokenizer.decode([int(i)], skip_special_tokens=True).strip() for i in logits.argmax(-1)]
    assert m.generate_text(PROMPTS, max_new_tokens=1) == first
    kw = dict(max_new_tokens=6, min_new_tokens=4)
    batched = m.generate_text(PROMPTS, **kw)
    assert [m.generate_text([p], **kw)[0] for p in PROMPTS] == batched
    assert m.generate_text(PROMPTS, use_cache=False, **kw) == batched
    # the action reaches the language output through the soft prompts
    other = [(np.tile(np.asarray(m.config.action.rest_pose) + 40.0, (8, 1)), np.ones((8, 30)))] * 2
    text = m.tokenize(PROMPTS, TARGETS)
    assert not torch.allclose(m(text, action).logits, m(text, m.action_batch(other)).logits)


@pytest.mark.parametrize("family", ["gpt2", "llama"])
def test_early_fusion_keeps_the_decoder_attention_sink(family, tiny_dir):
    """Decoder-only: the soft prompts follow the first token, so its split state (the attention
    sink) is the frozen LLM's, while every later text position sees the action."""
    m = EarlyFusionModel.from_pretrained(str(tiny_dir(family)), split=2).eval()
    text = m.tokenize(PROMPTS)
    with torch.no_grad():
        out = m(text, m.rest_action(2), logits=False)
    torch.testing.assert_close(out.hidden[:, 0], out.lower[:, 0], atol=1e-6, rtol=0)
    later = text.attention_mask[:, 1:].bool()
    assert ((out.hidden[:, 1:] - out.lower[:, 1:]).abs().amax(-1)[later] > 1e-4).all()


def _tiny_run(model_dir, out, method, *extra):
    return load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", "train.max_steps=20",
                              "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                              "model.action.hidden=32", "model.cmt.ff=64", "task.preset=original-code",
                              f"model.method={method}", *extra])


@pytest.mark.parametrize("method,family", [("cmt", "llama"), ("cmt-lora", "llama"), ("lora-early-fusion", "llama"),
                                           ("cmt-lora", "t5"), ("lora-early-fusion", "t5")])
def test_every_method_trains_and_lowers_its_loss(method, family, tiny_dir, tmp_path):
    t = Trainer(_tiny_run(tiny_dir(family), tmp_path / "run", method, "model.split=2"), progress=False)
    assert t.model.config.method == method
    before = t.evaluate_losses("train", max_samples=16)
    result = t.fit()
    after = t.evaluate_losses("train", max_samples=16)
    for signal in before:  # translate's pose starts held exactly by the new policy head: nothing to lower
        if before[signal]["action"] > 0:
            assert after[signal]["loss"] < before[signal]["loss"], (signal, before[signal], after[signal])
    if method != "cmt":  # LoRA trained (B starts at zero) and the checkpoint rebuilds the method
        assert any(float(p.detach().abs().max()) > 0 for n, p in t.model.llm.named_parameters() if ".lora_B." in n)
        r = CrossModel.from_pretrained(str(result.final_checkpoint))
        assert type(r) is type(t.model)
        for k, v in t.model.trainable_state_dict().items():
            assert torch.equal(v, r.trainable_state_dict()[k]), k


def test_compare_config_guards_the_shared_budget(tmp_path):
    from crossllm.training.compare import load_compare_config

    cfg = load_compare_config(None, ["run.train.max_steps=5", "per_method.cmt-lora=[train.lr=1e-4]"])
    assert cfg.method_run("cmt-lora", tmp_path).train.lr == 1e-4
    assert cfg.method_run("cmt", tmp_path).train.lr == cfg.run.train.lr
    assert cfg.method_run("cmt", tmp_path).train.max_steps == 5
    with pytest.raises(ConfigError, match="shared budget"):
        load_compare_config(None, ["per_method.cmt-lora=[train.max_steps=50]"])
    with pytest.raises(ConfigError, match="unknown"):
        load_compare_config(None, ["methods=[cmt, adapters]"])
    with pytest.raises(ConfigError, match="not in methods"):
        load_compare_config(None, ["methods=[cmt]", "per_method.cmt-lora=[train.lr=1e-4]"])


@pytest.mark.parametrize("name", ["compare.yaml", "compare-quick.yaml"])
def test_shipped_compare_configs_load(name):
    from pathlib import Path

    from crossllm.training.compare import load_compare_config

    cfg = load_compare_config(Path(__file__).resolve().parents[1] / "configs" / name)
    runs = [cfg.method_run(m, "x") for m in cfg.methods]
    assert [r.model.method for r in runs] == cfg.methods and sorted(cfg.methods) == sorted(METHOD_NAMES)
    budget = {(r.train.max_steps, r.train.epochs, r.train.batch_size, r.train.seed, r.model.llm) for r in runs}
    assert len(budget) == 1  # equal budgets and seeds


def test_compare_command_table_is_recomputed_from_its_predictions(tiny_dir, tmp_path, monkeypatch):
    """Every number checked is recomputed here from what the methods generated (captured from
    the evaluator), then found, formatted, in results.json and table.md."""
    import math

    from PIL import Image

    import crossllm.training.compare as compare
    from crossllm.evaluation.metrics import normalize_text
    from crossllm.evaluation.runner import Evaluator
    from crossllm.evaluation.signals_eval import stop_kwargs

    runs, bases = [], []
    real_evaluate, real_base = Evaluator.evaluate, compare._base_outputs

    def evaluate(self, model):
        result = real_evaluate(self, model)
        runs.append(result.runs)
        return result

    def base_outputs(*args):
        bases.append(real_base(*args))
        return bases[-1]

    monkeypatch.setattr(Evaluator, "evaluate", evaluate)
    monkeypatch.setattr(compare, "_base_outputs", base_outputs)
    llm = tiny_dir("llama")
    overrides = [f"run.model.llm={llm}", "run.model.split=2", "run.data.source=synthetic", "run.train.max_steps=3",
                 "run.train.batch_size=8", "run.train.device=cpu", "run.model.action.hidden=16",
                 "run.model.cmt.ff=32", "eval.limit=4", "eval.batch_size=4", "eval.signals=[translate, execute]"]
    table = compare.compare_command(None, overrides, out=tmp_path / "cmp", progress=False)
    res = json.loads((tmp_path / "cmp" / "results.json").read_text())
    assert list(res["methods"]) == list(METHOD_NAMES) and len(runs) == 3
    # the base LLM's translations: computed once (same for every method), and they are what a
    # fresh (zero-init) CrossModel, i.e. the unsplit LLM, generates
    assert len(bases) == 1
    translate = runs[0][("translate", "test")]
    fresh = CrossModel.from_pretrained(str(llm), split=2).eval()
    assert fresh.generate_text(translate.prompts, max_new_tokens=translate.max_new_tokens,
                               **stop_kwargs(fresh)) == bases[0]
    lo, hi = res["data"]["splits"]["test"]["joint_range_deg"]
    assert (lo, hi) == (-100.0, 100.0)  # the synthetic set's global range

    rows = {}
    for line in table.read_text().splitlines():
        if line.startswith("| ") and not line.startswith("| metric"):
            label, *cells = [c.strip() for c in line.strip("|").split("|")]
            rows[label] = cells
    n_train = res["data"]["train_samples"]
    assert n_train == 1080  # the synthetic set
    for col, (method, method_runs) in enumerate(zip(METHOD_NAMES, runs)):
        r = res["methods"][method]
        tr, ex = method_runs[("translate", "test")], method_runs[("execute", "test")]
        assert tr.prompts == translate.prompts and len(tr.outputs) == 4 and len(ex.predicted) == 4
        # translate retention: share of outputs identical to the base LLM's
        same = sum(normalize_text(a) == normalize_text(b) for a, b in zip(tr.outputs, bases[0])) / 4
        ret = r["scores"]["translate_retention"]["test"]
        assert ret["n"] == 4 and ret["crossmodel_vs_unsplit"]["exact_match"] == same
        assert rows["translate retention: identical to base LLM %"][col] == f"{100 * same:.1f}"
        # execute: pooled NRMSE over steps 1..T-1 and the split's range; the share of empty texts
        sq = np.concatenate([((p[1:] - t[1:]) ** 2).ravel() for p, t in zip(ex.predicted, ex.target)])
        nrmse = 100 * math.sqrt(sq.mean()) / (hi - lo)
        got = r["scores"]["execute"]["test"]
        assert got["action"]["nrmse"] == pytest.approx(nrmse, rel=1e-9) and got["n"] == 4
        assert rows["execute: NRMSE %"][col] == f"{nrmse:.2f}"
        assert ex.outputs is None and "language" not in got  # the policy head's execute has no text
        # the robustness baseline is the training phrasing: execute's own trajectories
        assert r["scores"]["robustness"]["test"]["baseline"]["nrmse"] == pytest.approx(nrmse, rel=1e-9)
        assert len(r["scores"]["robustness"]["test"]["patterns"]) == 9
        # cost rows: what training reports and the model's own trainable parameters
        ckpt = CrossModel.from_pretrained(str(tmp_path / "cmp" / method / "final"))
        assert type(ckpt) is METHODS.get(method).model_cls
        n_trainable = sum(p.numel() for p in ckpt.parameters() if p.requires_grad)
        assert r["parameters"]["total"]["trainable"] == n_trainable
        assert rows["trainable parameters"][col] == f"{n_trainable:,}"
        assert r["training"]["steps"] == 3 and r["training"]["epochs"] == pytest.approx(3 * 8 / n_train)
        assert rows["epochs trained"][col] == f"{3 * 8 / n_train:.2f}"
    assert rows["of which LoRA"] == ["–"] + [f"{res['methods'][m]['parameters']['lora']['trainable']:,}"
                                               for m in METHOD_NAMES[1:]]
    assert res["methods"]["cmt-lora"]["parameters"]["lora"]["trainable"] > 0
    # the chart: one panel per group of rows (language, NRMSE, reading the action: execute's
    # command following, retention, parameters, time)
    assert "execute: command following %" in rows
    with Image.open(tmp_path / "cmp" / "comparison.png") as img:
        assert img.format == "PNG" and img.size == (round((3.6 * 6 + 2) * 110), round(4.8 * 110))


def test_compare_resumes_reusing_what_is_done(tiny_dir, tmp_path, monkeypatch):
    """A second run of the same comparison trains and evaluates nothing; with another evaluation
    config it only evaluates (a finished run is not trained again), and the cost it reports,
    read from the run's metrics.jsonl, is the first run's."""
    import crossllm.training.compare as compare
    from crossllm.evaluation.runner import Evaluator
    from crossllm.training.train import Trainer

    llm = tiny_dir("llama")
    overrides = [f"run.model.llm={llm}", "run.model.split=2", "run.data.source=synthetic", "run.train.max_steps=3",
                 "run.train.batch_size=8", "run.train.device=cpu", "run.model.action.hidden=16",
                 "run.model.cmt.ff=32", "eval.limit=4", "eval.batch_size=4", "eval.signals=[execute]",
                 "eval.robustness=false", "methods=[cmt]"]
    out = tmp_path / "cmp"
    compare.compare_command(None, overrides, out=out, progress=False)
    first = json.loads((out / "results.json").read_text())["methods"]["cmt"]
    assert first["training"]["steps"] == 3 and first["training"]["resumed"] == 0
    lines = (out / "cmt" / "metrics.jsonl").read_text()

    def refuse(*args, **kwargs):
        raise AssertionError("a kept result was recomputed")

    with monkeypatch.context() as m:
        m.setattr(Trainer, "train_step", refuse)
        m.setattr(Evaluator, "evaluate", refuse)
        compare.compare_command(None, overrides, out=out, progress=False)
    assert json.loads((out / "results.json").read_text())["methods"]["cmt"] == first

    evaluated = []
    real = Evaluator.evaluate
    with monkeypatch.context() as m:
        m.setattr(Trainer, "train_step", refuse)
        m.setattr(Evaluator, "evaluate", lambda self, model: evaluated.append(1) or real(self, model))
        compare.compare_command(None, overrides[:-4] + ["eval.limit=2", "eval.signals=[execute]",
                                                        "eval.robustness=false", "methods=[cmt]"],
                                out=out, progress=False)
    again = json.loads((out / "results.json").read_text())["methods"]["cmt"]
    assert evaluated == [1] and again["scores"]["execute"]["test"]["n"] == 2
    assert again["training"] == first["training"]
    assert (out / "cmt" / "metrics.jsonl").read_text() == lines
