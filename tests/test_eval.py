"""`crossllm eval`: files and schema of an end-to-end evaluation, metric hand checks, inputs."""
from __future__ import annotations

import json
from pathlib import Path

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
    from crossllm.configuration.config import load_config
    from crossllm.training.train import train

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
    res = CliRunner().invoke(app, ["eval", "--checkpoint", str(tiny_run), "--split", "both", "--robustness", "--unseen-words",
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
    pngs = ["curves.png", "progress.png", "robustness_test.png", "robustness_train.png"] + [
        f"{kind}_{s}_{p}.png" for kind in ("trajectories", "hand_paths")
        for s in ("execute", "repeat_action") for p in ("train", "test")]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert set(m["files"]) == set(pngs) | {"metrics.json", "report.md", "predictions.jsonl"}
    assert m["schema_version"] == 2
    assert set(m) == {"schema_version", *SIGNALS, "translate_retention", "robustness", "unseen_words",
                      "parameters", "checkpoint", "data", "training", "evaluation", "checkpoints", "files"}
    for signal in SIGNALS:
        for split in ("train", "test"):
            e = m[signal][split]
            assert e["n"] == LIMIT
            # execute from the scene is the policy head's trajectory alone: it has no text
            lang = e.get("language") or {"target": "none"}
            assert (signal == "execute") == (lang["target"] == "none"), signal
            if signal != "execute":
                _share(lang["empty_share"])
            sens = e.get("sensitivity")
            if signal in ("describe", "repeat_action"):
                assert set(sens) == {"n", "action_sensitivity", "distinct_outputs"}
                assert 1 <= sens["distinct_outputs"] <= LIMIT and 0 <= sens["n"] <= LIMIT
                if sens["n"]:
                    _share(sens["action_sensitivity"])
            elif signal == "execute":
                assert set(sens) == {"n", "command_following", "trajectory_change"}
                if sens["n"]:
                    _share(sens["command_following"])
                    assert sens["trajectory_change"] >= 0
            else:
                assert sens is None
            if signal in ("execute", "repeat_action"):
                assert signal == "execute" or (lang["target"] == "empty" and set(lang) == {"target", "empty_share"})
                assert set(e["judge"]) == {"n", "action_ok", "successful", "perfect"}
                for k in ("action_ok", "successful", "perfect"):
                    _share(e["judge"][k])
            else:
                assert lang["target"] == "text" and "judge" not in e
                _share(lang["sentence_accuracy"])
                _bleu(lang["bleu2"])
            # an untrained policy head holds the first pose: exact where the target does too
            assert e["action"]["nrmse"] >= 0 and e["action"]["nrmse_padded"] >= 0
            if signal in ("execute", "repeat_action"):  # a whole motion's target: never held exactly
                assert e["action"]["nrmse"] > 0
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
    budget = dict(m["evaluation"]["token_budget"])
    assert budget.pop("cap") >= 8 and budget == {"per_row": "reference tokens + margin", "margin": 8, "empty_target": 2}
    report = (out / "report.md").read_text()
    for heading in ("## Parameters", "## Training", "## Signals (test)", "## Translate retention",
                    "## Robustness (test, execute)", "## Over checkpoints (test)"):
        assert heading in report
    assert "| action sensitivity % | distinct outputs | command following % | trajectory change % |" in report
    assert "| `Would you please {verb} the {colour} cube` |" in report
    assert "![hand_paths_execute_test.png](hand_paths_execute_test.png)" in report
    assert "## Unseen words (test, execute)" in report
    words = m["unseen_words"]["test"]
    assert {"colour", "verb", "colour (control)", "verb (control)"} == set(words["summary"])
    for row in words["words"]:
        _share(row["action_ok"]), _share(row["successful"])
        assert row["word"] in row["example"] and row["n"] >= 1


def test_eval_puts_its_table_into_the_checkpoint_card(evaluated, tiny_run):
    from crossllm.training.checkpoint import verify

    out, m = evaluated
    final = Path(m["checkpoint"]["path"])
    card = (final / "README.md").read_text()
    assert card.startswith("---\nlibrary_name: crossllm\n") and "Not evaluated yet" not in card
    row = next(line for line in card.splitlines() if line.startswith("| execute |"))
    nrmse = f"{m['execute']['test']['action']['nrmse']:.2f}"
    assert nrmse in row.split(" | ")
    verify(final)  # the weights' manifest still holds


def test_describe_accuracy_equals_a_hand_computation_over_the_generated_strings(evaluated):
    out, m = evaluated
    rows = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
    for split in ("train", "test"):
        desc = [r for r in rows if r["signal"] == "describe" and r["split"] == split]
        assert len(desc) == LIMIT
        hand = np.mean([" ".join(r["output"].split()) == " ".join(r["target"].split()) for r in desc])
        assert m["describe"][split]["language"]["sentence_accuracy"] == pytest.approx(hand, abs=1e-12)
        # execute through the policy head has no text: nothing is generated, nothing scored
        assert not [r for r in rows if r["signal"] == "execute" and r["split"] == split]
        assert "language" not in m["execute"][split]


@pytest.fixture(scope="module")
def fresh(tiny_dir):
    from crossllm.action.io import Normalizers
    from crossllm.data import fit_normalizers, make_synthetic
    from crossllm.model.modeling import CrossModel

    ds = make_synthetic(n_arrangements=4)  # 36 train / 12 test samples
    norms = Normalizers.from_fitted(fit_normalizers(ds), "train")
    model = CrossModel.from_pretrained(str(tiny_dir("t5")), normalizers=norms, action={"hidden": 32},
                                       cmt={"ff": 64}).eval()
    return model, ds


def _nico_task(model, ds):
    import crossllm.tasks  # noqa: F401
    from crossllm.configuration.config import RunConfig
    from crossllm.tasks import TASKS

    return TASKS.get("nico")(RunConfig(model=model.config), ds, model)


def _sample_of(model, ds, signal: str, frames: str = "all"):
    """``sample_of(actions) -> test positions``: which test sample each row of an ActionBatch is
    (describe / repeat action: the whole action; execute: its first frame, i.e. the scene)."""
    task = _nico_task(model, ds)
    idx = list(range(len(ds.test)))
    b = task.batch(signal, "test", idx, None, variant=0)

    def key(a, r):
        n = int(a.lengths[r]) if frames == "all" else 1
        return a.features[r, :n].cpu().numpy().tobytes()

    table = {key(b.action, i): i for i in idx}
    if frames == "all":
        assert len(table) == len(idx)  # every sample's action is distinct
    return lambda actions: [table[key(actions, r)] for r in range(len(actions))]


def _fake_generate(model, ds, text_of):
    """A describe ``generate_text`` whose output for each row is ``text_of(test position of its
    action)``: a deterministic function of the action input, whatever the batching."""
    sample_of = _sample_of(model, ds, "describe")

    def generate(prompts, actions=None, max_new_tokens=32, **_):
        return [text_of(i) for i in sample_of(actions)]

    return generate


def _canonical(s):
    return s.descriptions[0].replace("-", " ")


def _hand_partner(keys, p):
    """The nearest later position (cyclically) with another key, else p."""
    n = len(keys)
    return next(((p + k) % n for k in range(1, n) if keys[(p + k) % n] != keys[p]), p)


def test_accuracy_counts_whitespace_normalised_exact_matches(fresh, monkeypatch):
    model, ds = fresh
    outputs = []
    for k, s in enumerate(ds.test):  # right / right with odd spacing / a synonym / wrong
        canonical, synonym = _canonical(s), s.descriptions[1].replace("-", " ")
        outputs.append([canonical, f"  {canonical.replace(' ', '   ')} ", synonym, "wrong"][k % 4])
    monkeypatch.setattr(model, "generate_text", _fake_generate(model, ds, outputs.__getitem__))
    got = evaluate(model, ds, split="test", signals=["describe"], batch_size=5, progress=False)
    lang = got["describe"]["test"]["language"]
    assert lang["sentence_accuracy"] == pytest.approx(6 / 12)
    assert lang["sentence_accuracy_any_variant"] == pytest.approx(9 / 12)
    # sensitivity by hand: with its partner's action a sample gets the partner's output
    keys = [_canonical(s) for s in ds.test]
    partner = [_hand_partner(keys, p) for p in range(len(keys))]
    norm = lambda t: " ".join(t.split())  # noqa: E731
    changed = [norm(outputs[p]) != norm(outputs[q]) for p, q in enumerate(partner) if q != p]
    sens = got["describe"]["test"]["sensitivity"]
    assert sens["n"] == len(changed) == 12
    assert sens["action_sensitivity"] == pytest.approx(np.mean(changed))
    assert sens["distinct_outputs"] == len({norm(o) for o in outputs})


def test_constant_describe_outputs_have_zero_action_sensitivity(fresh, monkeypatch):
    """A collapsed action pathway: the same text whatever the action. BLEU / accuracy can look
    fine (one in a few samples is right); only the sensitivity shows it."""
    model, ds = fresh
    common = _canonical(ds.test[0])
    monkeypatch.setattr(model, "generate_text", _fake_generate(model, ds, lambda i: common))
    got = evaluate(model, ds, split="test", signals=["describe"], progress=False)["describe"]["test"]
    assert got["language"]["sentence_accuracy"] > 0  # the constant is right for some samples
    assert got["sensitivity"] == {"n": 12, "action_sensitivity": 0.0, "distinct_outputs": 1}


def test_outputs_that_read_the_action_have_full_sensitivity(fresh, monkeypatch):
    model, ds = fresh
    monkeypatch.setattr(model, "generate_text", _fake_generate(model, ds, lambda i: _canonical(ds.test[i])))
    got = evaluate(model, ds, split="test", signals=["describe"], progress=False)["describe"]["test"]
    assert got["language"]["sentence_accuracy"] == 1.0
    assert got["sensitivity"] == {"n": 12, "action_sensitivity": 1.0,
                                  "distinct_outputs": len({_canonical(s) for s in ds.test})}
    # only the verb read from the action: changes only where the partner's verb differs
    monkeypatch.setattr(model, "generate_text", _fake_generate(model, ds, lambda i: ds.test[i].verb))
    got = evaluate(model, ds, split="test", signals=["describe"], progress=False)["describe"]["test"]
    keys = [_canonical(s) for s in ds.test]
    hand = np.mean([ds.test[p].verb != ds.test[_hand_partner(keys, p)].verb for p in range(12)])
    assert 0 < hand < 1 and got["sensitivity"]["action_sensitivity"] == pytest.approx(hand)


def test_command_following_of_a_perfect_and_of_a_command_blind_executor(fresh, monkeypatch):
    from crossllm.evaluation.judge import expected_action
    from crossllm.evaluation.signals_eval import reference_trajectories

    model, ds = fresh
    refs = reference_trajectories(ds)
    scene_of = _sample_of(model, ds, "execute", frames="first")

    def perfect(prompts, actions=None, **_):  # does what the words say, in the scene it sees
        out = []
        for r, (prompt, i) in enumerate(zip(prompts, scene_of(actions))):
            words = prompt.split(": ", 1)[1].split()
            code = expected_action("-".join(words[:-1]), words[-1], ds.test[i].arrangement)
            out.append(refs[code][: int(actions.out_lengths[r])].astype(np.float64))
        return out

    monkeypatch.setattr(model, "act", perfect)
    got = evaluate(model, ds, split="test", signals=["execute"], progress=False)["execute"]["test"]
    sens = got["sensitivity"]
    assert sens["n"] >= 6 and sens["command_following"] == 1.0 and sens["trajectory_change"] > 1.0

    def blind(prompts, actions=None, **_):  # ignores the command
        return [np.zeros((int(n), 10)) for n in actions.out_lengths]

    monkeypatch.setattr(model, "act", blind)
    sens = evaluate(model, ds, split="test", signals=["execute"], progress=False)["execute"]["test"]["sensitivity"]
    assert sens["trajectory_change"] == 0.0


def test_evaluation_generates_only_what_it_scores(fresh, monkeypatch):
    """execute / repeat action (empty target): 2 tokens; robustness patterns: no text at all;
    describe / repeat action: the signal's own pass + the swapped pass, nothing more."""
    model, ds = fresh
    calls: list[tuple[int, int]] = []

    def counting(prompts, actions=None, max_new_tokens=32, **_):
        calls.append((len(prompts), max_new_tokens if isinstance(max_new_tokens, int) else tuple(max_new_tokens)))
        return [""] * len(prompts)

    monkeypatch.setattr(model, "generate_text", counting)
    seen = {}
    for signal in ("describe", "execute", "repeat_action"):
        calls.clear()
        evaluate(model, ds, split="test", signals=[signal], robustness=signal == "execute", batch_size=5,
                 progress=False)
        seen[signal] = list(calls)
    # describe: each row's budget is its own reference + 8 (the first call holds every row)
    own = sorted(len(model.tokenizer(_canonical(s), add_special_tokens=False)["input_ids"]) + 8 for s in ds.test)
    assert len(set(own)) > 1 and sorted(seen["describe"][0][1]) == own, (own, seen["describe"])
    assert seen["execute"] == []  # the policy head's execute has no text to generate
    assert {t for _, t in seen["repeat_action"]} == {2}
    assert sum(n for n, _ in seen["describe"]) == 2 * 12  # own outputs + swapped actions
    assert sum(n for n, _ in seen["repeat_action"]) == 2 * 12


def test_robustness_patterns_reuse_the_action_encodings_with_equal_metrics(fresh, monkeypatch):
    """The 9 patterns and the baseline run the same samples' actions: inside an evaluation
    each chunk is encoded once, and every number equals that of an evaluation that does not
    reuse them (also when the kept encodings overflow their byte budget)."""
    import contextlib

    import crossllm.methods.cmt.model as cmt_model

    model, ds = fresh
    calls = []
    real = model.action_encoder.forward
    monkeypatch.setattr(model.action_encoder, "forward", lambda *a, **k: calls.append(1) or real(*a, **k))
    from crossllm.configuration.config import RunConfig, TaskConfig

    # the recorded protocol: no second, side-by-side execute pass beside the patterns' counts
    kw = dict(split="test", signals=["execute"], robustness=True, batch_size=5, progress=False,
              run_cfg=RunConfig(model=model.config, task=TaskConfig(protocol="recorded")))
    reused = evaluate(model, ds, **kw)
    encoded = len(calls)
    monkeypatch.setattr(cmt_model, "MEMO_BYTES", 1)  # every new batch evicts the one before
    calls.clear()
    assert evaluate(model, ds, **kw) == reused
    evicted = len(calls)
    monkeypatch.setattr(type(model), "action_encodings_reused", lambda self: contextlib.nullcontext())
    calls.clear()
    assert evaluate(model, ds, **kw) == reused
    assert encoded * 4 <= len(calls) and encoded < evicted, (encoded, evicted, len(calls))


def test_generation_stops_once_every_row_has_ended(fresh):
    """An LLM that says EOS at once: one decoder step per batch, not max_new_tokens."""
    model, ds = fresh
    from crossllm.evaluation.signals_eval import run_signal

    task = _nico_task(model, ds)
    calls = [0]
    hook = model.llm.lm_head.register_forward_hook(lambda *a: calls.__setitem__(0, calls[0] + 1))
    bias = model.llm.lm_head.register_forward_hook(
        lambda mod, inp, out: out + 1e4 * torch.nn.functional.one_hot(
            torch.tensor(model.tokenizer.eos_token_id), out.shape[-1]).to(out.dtype))
    saved = model.llm.generation_config.eos_token_id
    try:
        for eos in (saved, None):  # None: a generation config without EOS gets the tokenizer's
            model.llm.generation_config.eos_token_id = eos
            calls[0] = 0
            run = run_signal(model, task, "translate", "test", list(range(12)), 6, max_new_tokens=40, progress=False)
            assert run.outputs == [""] * 12 and calls[0] == 2, (eos, calls[0])  # 2 batches x 1 step
    finally:
        model.llm.generation_config.eos_token_id = saved
        hook.remove()
        bias.remove()


def test_length_sorted_batches_keep_the_sample_order(fresh):
    from crossllm.evaluation.signals_eval import length_order, run_signal

    model, ds = fresh
    task = _nico_task(model, ds)
    idx = [11, 0, 5, 3, 8, 1, 9]
    run = run_signal(model, task, "translate", "test", idx, 3, max_new_tokens=6, progress=False)
    lengths = [len(model.tokenizer(p)["input_ids"]) for p in run.prompts]
    assert len(set(lengths)) > 1 and length_order(model, run.prompts) != list(range(len(idx)))
    one = [run_signal(model, task, "translate", "test", [i], 1, max_new_tokens=6, progress=False) for i in idx]
    assert run.prompts == [r.prompts[0] for r in one]
    assert run.outputs == [r.outputs[0] for r in one]
    for a, t, r in zip(run.predicted, run.target, one):
        np.testing.assert_allclose(a, r.predicted[0], atol=1e-4)
        np.testing.assert_array_equal(t, r.target[0])


def test_progress_plot_draws_the_metrics_json_numbers(evaluated, tmp_path):
    from crossllm.evaluation.plots import plot_progress

    out, m = evaluated
    assert "progress.png" in m["files"] and len(m["checkpoints"]) == 2
    drawn = plot_progress(m["checkpoints"], ["train", "test"], tmp_path / "p.png")
    for split in ("train", "test"):
        def pts(*path):
            return [(float(c["step"]), _dig(c, split, path)) for c in m["checkpoints"]]

        assert drawn[split]["describe_accuracy_any_variant"] == pts("describe", "language",
                                                                     "sentence_accuracy_any_variant")
        got = drawn[split].get("describe_action_sensitivity", [])
        want = [p for p in pts("describe", "sensitivity", "action_sensitivity") if p[1] is not None]
        assert got == want
        assert drawn[split]["translate_identical"] == [
            (float(c["step"]), c["translate_retention"][split]["crossmodel_vs_unsplit"]["exact_match"])
            for c in m["checkpoints"]]
        bleu = drawn[split]["translate_bleu2"]
        assert [s for s, _ in bleu] == [float(c["step"]) for c in m["checkpoints"]]
        retained = [c["translate_retention"][split]["crossmodel_vs_unsplit"] for c in m["checkpoints"]]
        assert [v for _, v in bleu] == pytest.approx([r["bleu2"]["corpus"] / 100 for r in retained])
    assert [s for s, _ in drawn["test"]["translate_identical"]] == [2.0, 4.0]


def _dig(checkpoint, split, path):
    signal, *rest = path
    value = checkpoint[signal][split]
    for k in rest:
        value = value[k]
    return value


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
