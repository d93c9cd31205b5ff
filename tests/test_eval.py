"""`crossllm eval`: files and schema of an end-to-end evaluation, metric hand checks, inputs."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from crossllm.evaluation.common import EvaluationError, select_indices
from crossllm.evaluation.robustness import DEFAULT_PATTERNS, load_patterns, render
from crossllm.evaluation.checkpoints import training_wall_time
from crossllm.evaluation.runner import evaluate, evaluate_command

SIGNALS = ("translate", "describe", "execute", "repeat_action", "repeat_language")
LIMIT = 4


@pytest.fixture(scope="module")
def tiny_run(tiny_dir, tmp_path_factory):
    """A 4-step training run of a tiny T5 on synthetic data, checkpoints at steps 2 and 4."""
    from crossllm.config import load_config
    from crossllm.train import train

    out = tmp_path_factory.mktemp("run")
    # 1080 training samples / batch 8 = 135 steps per epoch; save_every 0.015 epochs = 2 steps
    cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", "data.source=synthetic", "train.max_steps=4",
                             "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                             "model.action.hidden=32", "model.cmt.ff=64", "train.save_every=0.015"])
    train(cfg, progress=False)
    return out


@pytest.fixture(scope="module")
def evaluated(tiny_run, tmp_path_factory):
    from typer.testing import CliRunner

    from crossllm.cli import app

    out = tmp_path_factory.mktemp("eval")
    res = CliRunner().invoke(app, ["eval", "--checkpoint", str(tiny_run), "--split", "both", "--robustness",
                                   "--limit", str(LIMIT), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out, json.loads((out / "metrics.json").read_text())


def _share(x):
    assert 0.0 <= x <= 1.0, x


def _bleu(b):
    assert set(b) == {"corpus", "sentence_mean"}
    assert all(0.0 <= v <= 100.0 + 1e-9 for v in b.values()), b


def test_eval_writes_every_file_with_the_documented_schema(evaluated):
    out, m = evaluated
    pngs = ["curves.png", "robustness_test.png", "robustness_train.png"] + [
        f"trajectories_{s}_{p}.png" for s in ("execute", "repeat_action") for p in ("train", "test")]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert set(m["files"]) == set(pngs) | {"metrics.json", "report.md", "predictions.jsonl"}
    assert set(m) == {"schema_version", *SIGNALS, "translate_retention", "robustness", "parameters", "checkpoint",
                      "data", "training", "evaluation", "checkpoints", "files"}
    for signal in SIGNALS:
        for split in ("train", "test"):
            e = m[signal][split]
            assert e["n"] == LIMIT
            lang = e["language"]
            _share(lang["empty_share"])
            if signal in ("execute", "repeat_action"):
                assert lang["target"] == "empty" and set(lang) == {"target", "empty_share"}
                assert set(e["judge"]) == {"n", "action_ok", "successful", "perfect"}
                for k in ("action_ok", "successful", "perfect"):
                    _share(e["judge"][k])
            else:
                assert lang["target"] == "text" and "judge" not in e
                _share(lang["sentence_accuracy"])
                _bleu(lang["bleu2"])
            assert e["action"]["nrmse"] > 0 and e["action"]["nrmse_padded"] > 0
    for split in ("train", "test"):
        r = m["translate_retention"][split]
        for key in ("crossmodel_vs_unsplit", "crossmodel_vs_reference", "unsplit_vs_reference"):
            _share(r[key]["exact_match"])
            _bleu(r[key]["bleu2"])
        rob = m["robustness"][split]
        assert list(rob["patterns"]) == list(DEFAULT_PATTERNS)
        for row in [rob["baseline"], *rob["patterns"].values()]:
            assert row["n"] == LIMIT and row["nrmse"] >= 0
            for k in ("action_ok", "successful", "perfect"):
                _share(row[k])
        # the baseline pattern is the training phrasing: the same numbers as the execute signal
        assert rob["baseline"]["nrmse"] == pytest.approx(m["execute"][split]["action"]["nrmse"], rel=1e-9)
        assert m["data"]["splits"][split]["joint_range_deg"] == [-100.0, 100.0]
    assert [c["step"] for c in m["checkpoints"]] == [2, 4] and m["checkpoint"]["step"] == 4
    assert m["parameters"]["llm"]["trainable"] == 0 and m["parameters"]["total"]["trainable"] > 0
    t = m["training"]
    assert t["train_samples"] == 1080 and t["samples_seen"] == 32 and t["wall_time_s"] > 0
    assert m["evaluation"]["wall_time_s"] > 0
    report = (out / "report.md").read_text()
    for heading in ("## Parameters", "## Training", "## Signals (test)", "## Translate retention",
                    "## Robustness (test, execute)", "## Over checkpoints (test)"):
        assert heading in report
    assert "| `Would you please {verb} the {colour} cube` |" in report


def test_describe_accuracy_equals_a_hand_computation_over_the_generated_strings(evaluated):
    out, m = evaluated
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    for split in ("train", "test"):
        desc = [r for r in rows if r["signal"] == "describe" and r["split"] == split]
        assert len(desc) == LIMIT
        hand = np.mean([" ".join(r["output"].split()) == " ".join(r["target"].split()) for r in desc])
        assert m["describe"][split]["language"]["sentence_accuracy"] == pytest.approx(hand, abs=1e-12)
        execute = [r for r in rows if r["signal"] == "execute" and r["split"] == split]
        empty = np.mean([r["output"].strip() == "" for r in execute])
        assert m["execute"][split]["language"]["empty_share"] == pytest.approx(empty, abs=1e-12)


@pytest.fixture(scope="module")
def fresh(tiny_dir):
    from crossllm.action_io import Normalizers
    from crossllm.data import fit_normalizers, make_synthetic
    from crossllm.modeling import CrossModel

    ds = make_synthetic(n_arrangements=4)  # 36 train / 12 test samples
    norms = Normalizers.from_fitted(fit_normalizers(ds), "train")
    model = CrossModel.from_pretrained(str(tiny_dir("t5")), normalizers=norms, action={"hidden": 32},
                                       cmt={"ff": 64}).eval()
    return model, ds


def test_accuracy_counts_whitespace_normalised_exact_matches(fresh, monkeypatch):
    model, ds = fresh
    idx = select_indices(len(ds.test), None)
    outputs = []
    for k, s in enumerate(ds.test[i] for i in idx):  # right / right with odd spacing / a synonym / wrong
        canonical, synonym = s.descriptions[0].replace("-", " "), s.descriptions[1].replace("-", " ")
        outputs.append([canonical, f"  {canonical.replace(' ', '   ')} ", synonym, "wrong"][k % 4])
    queue = list(outputs)

    def fake_generate(prompts, actions=None, max_new_tokens=32, **_):
        return [queue.pop(0) for _ in prompts]

    monkeypatch.setattr(model, "generate_text", fake_generate)
    got = evaluate(model, ds, split="test", signals=["describe"], batch_size=5, progress=False)
    lang = got["describe"]["test"]["language"]
    assert lang["sentence_accuracy"] == pytest.approx(6 / 12)
    assert lang["sentence_accuracy_any_variant"] == pytest.approx(9 / 12)


def test_fresh_model_retains_translation_exactly_and_a_changed_one_does_not(fresh):
    model, ds = fresh
    got = evaluate(model, ds, split="test", signals=["translate"], limit=6, progress=False)
    assert got["translate_retention"]["test"]["crossmodel_vs_unsplit"]["exact_match"] == 1.0
    g = torch.Generator().manual_seed(0)
    saved = model.cmt.residual.weight.detach().clone()
    try:
        with torch.no_grad():  # a random residual: the CMT now changes what the upper stack sees
            model.cmt.residual.weight.copy_(torch.randn(saved.shape, generator=g) * 0.5)
        changed = evaluate(model, ds, split="test", signals=["translate"], limit=6, progress=False)
    finally:
        with torch.no_grad():
            model.cmt.residual.weight.copy_(saved)
    assert changed["translate_retention"]["test"]["crossmodel_vs_unsplit"]["exact_match"] < 1.0


def test_pattern_files_and_rendering(tmp_path):
    assert len(DEFAULT_PATTERNS) == 9
    assert render("{Verb} the {colour} cube", "slide-to-left", "red") == "Slide to left the red cube"
    assert render("{Alt}", "slide-to-right", "blue") == "Move blue to the right"
    assert render("{Colour} {verb}", "push", "red") == "Red push"
    f = tmp_path / "patterns.txt"
    f.write_text("# mine\n\nKindly {verb} {colour}\n{Alt}, please\n")
    assert load_patterns(f) == ["Kindly {verb} {colour}", "{Alt}, please"]
    f.write_text("Kindly {verb} the {color}\n")
    with pytest.raises(EvaluationError, match=r"patterns.txt:1.*\['color'\].*valid: \{verb\}"):
        load_patterns(f)
    f.write_text("no placeholder here\n")
    with pytest.raises(EvaluationError, match="has no placeholder"):
        load_patterns(f)
    with pytest.raises(EvaluationError, match="does not exist"):
        load_patterns(tmp_path / "missing.txt")


def test_bad_arguments_name_what_is_valid(fresh, tmp_path):
    model, ds = fresh
    with pytest.raises(EvaluationError, match="valid: test, train, both"):
        evaluate(model, ds, split="dev")
    with pytest.raises(EvaluationError, match="unknown signal.*'explain'.*valid: translate, describe"):
        evaluate(model, ds, signals=["describe,explain"])
    with pytest.raises(EvaluationError, match="--limit must be >= 1"):
        evaluate(model, ds, limit=0)
    with pytest.raises(EvaluationError, match="neither a crossllm checkpoint"):
        evaluate_command(str(tmp_path))


def test_sample_selection_and_training_wall_time(tmp_path):
    assert select_indices(10, None) == list(range(10))
    assert select_indices(10, 3) == [0, 4, 9]  # evenly spread, not the first three
    assert select_indices(4, 99) == [0, 1, 2, 3]
    log = tmp_path / "metrics.jsonl"
    # a run resumed after step 3: "time" restarts from 0 in the second segment
    times = [(1, 1.0), (2, 2.0), (3, 3.0), (4, 0.5), (5, 1.5)]
    log.write_text("\n".join(json.dumps({"step": s, "time": t}) for s, t in times) + "\n"
                   + json.dumps({"step": 5, "eval": {}}) + "\n")
    assert training_wall_time(tmp_path, 5) == 4.5
    assert training_wall_time(tmp_path, 3) == 3.0
    assert training_wall_time(tmp_path / "nothing", 3) is None


def test_judge_built_from_the_data_set_accepts_its_references_and_rejects_neighbours():
    from crossllm.data import make_synthetic
    from crossllm.evaluation.judge import SampleContext
    from crossllm.evaluation.signals_eval import make_judge

    judge, why = make_judge(make_synthetic(n_arrangements=4))
    assert why is None and len(judge.references) == 12
    for code, ref in judge.references.items():
        assert judge.judge(ref, SampleContext(code)).perfect, code
    wrong = judge.judge(judge.references["PUSH-M"], SampleContext("PUSH-L"))
    assert not wrong.action_ok and not wrong.successful
