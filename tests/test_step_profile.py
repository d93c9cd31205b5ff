"""benchmarks/step_profile.py attributes a training step's forward and backward time to the
model's parts (the docs' step-composition tables come from it)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from crossllm.configuration.config import load_config
from crossllm.training.train import Trainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import step_profile  # noqa: E402


def _trainer(model_dir, out) -> Trainer:
    cfg = load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", "train.batch_size=8",
                             f"out={out}", "train.device=cpu", "model.action.hidden=32", "model.cmt.ff=64"])
    return Trainer(cfg, progress=False)


@pytest.mark.parametrize("family", ["t5", "llama"])
def test_every_part_gets_its_forward_and_backward(family, tiny_dir, tmp_path):
    trainer = _trainer(tiny_dir(family), tmp_path / "run")
    step_profile.label_parts(trainer)
    result = step_profile.profile_signal(trainer, "describe", warmup=1, steps=2)
    parts = {row["part"]: row for row in result["parts"]}
    assert set(parts) == set(step_profile.PARTS)
    # every trained part runs both ways; a backward node sent to the wrong part (or to
    # "other") would leave one of these at zero
    for name in ("action encoder", "CMT", "action decoder", "upper stack"):
        assert parts[name]["forward_ms"] > 0 and parts[name]["backward_ms"] > 0, (name, parts[name])
    if family == "llama":  # the decoder-only head is its own part (T5's is inside HF's decoder call)
        assert parts["LM head"]["forward_ms"] > 0 and parts["LM head"]["backward_ms"] > 0
    assert parts["optimizer"]["forward_ms"] > 0 and parts["optimizer"]["backward_ms"] == 0
    assert sum(r["share"] for r in result["parts"]) == pytest.approx(1.0)
    assert parts["other"]["share"] < 0.5  # nearly everything lands in a named part
    assert result["profiled_s_per_step"] > 0 and result["s_per_step"] > 0


def test_an_op_without_a_node_does_not_take_the_next_nodes_backward():
    """detach_ and views report the sequence number the next node gets: that node's backward
    belongs to the op that made it (the large product, not the small layer's detach)."""
    lin = torch.nn.Linear(256, 256)
    big = torch.randn(256, 8192, requires_grad=True)
    x = torch.randn(64, 256)
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        with torch.profiler.record_function(step_profile.LABEL + "CMT"):
            y = lin(x)
            y.detach().detach_()
        with torch.profiler.record_function(step_profile.LABEL + "action encoder"):
            z = y @ big
        z.sum().backward()
    parts = step_profile.attribute(prof.events())
    assert parts["CMT"]["backward"] > 0
    # the product's backward (two 64 x 256 x 8192 products) is far larger than the layer's
    assert parts["action encoder"]["backward"] > 3 * parts["CMT"]["backward"], parts


def test_step_ab_times_both_setups_on_the_same_batches(tiny_dir, tmp_path, monkeypatch):
    """benchmarks/step_ab.py: each setup steps in turn, on the same draws, with its own overrides."""
    import step_ab

    drawn = {"a": [], "b": []}
    bptt = {"a": set(), "b": set()}
    plain = Trainer.train_step

    def spy(self):
        out = plain(self)
        setup = "b" if self.cfg.train.mixed_precision == "bf16" else "a"
        drawn[setup].append(out["signal"])
        bptt[setup].add((self.model.action_decoder.bptt, self.model.action_decoder.by_length))
        return out

    monkeypatch.setattr(Trainer, "train_step", spy)
    common = [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "train.batch_size=8",
              "model.action.hidden=32", "model.cmt.ff=64",  # the LSTM decoder's backward is what is timed
              "model.action.decoder=lstm", "task.protocol=recorded"]
    report = step_ab.main(["--steps", "2", "--warmup", "1", "--signal", "describe", "--signal", "translate",
                           *[f"--a={o}" for o in common], *[f"--b={o}" for o in common],
                           "--b", "train.mixed_precision=bf16", "--a-decoder-autograd",
                           "--a-decoder-full-length"])
    assert drawn["a"] == drawn["b"] == ["describe"] * 3 + ["translate"] * 3
    assert bptt == {"a": {(False, False)}, "b": {(True, True)}}
    assert [r["signal"] for r in report["signals"]] == ["describe", "translate"]
    for row in report["signals"]:
        assert len(row["a_times"]) == len(row["b_times"]) == 2 and row["ratio"] > 0
        assert len(row["a_cpu_times"]) == len(row["b_cpu_times"]) == 2 and row["cpu_ratio"] > 0
    assert report["mix"]["a_s_per_step"] > 0 and report["mix"]["b_s_per_step"] > 0


def test_decoder_bptt_benchmark_times_each_setup_in_turn(monkeypatch):
    """benchmarks/decoder_bptt.py: the hand-written backward runs in exactly the BPTT half."""
    import decoder_bptt

    from crossllm.action.bptt import DecoderRecurrence

    calls = []
    plain = DecoderRecurrence.backward
    monkeypatch.setattr(DecoderRecurrence, "backward", staticmethod(lambda ctx, g: calls.append(1) or plain(ctx, g)))
    monkeypatch.setattr(decoder_bptt, "matmul_rate", lambda: 1e9)
    report = decoder_bptt.main(["--batch", "3", "--steps", "4", "--pairs", "2"])
    assert len(calls) == 1 + 2  # the warm-up and each pair's BPTT run; none for autograd's
    (row,) = report["rows"]
    assert row["batch"] == 3 and row["ratio"] > 0 and row["cpu_ratio"] > 0


def test_decoder_benchmark_by_length_runs_rows_to_their_own_length_only_in_b(monkeypatch):
    """benchmarks/decoder_bptt.py --compare by-length: lengths drawn from the training split;
    A runs every row to the longest, B stops each row at its own; both the hand-written backward."""
    import decoder_bptt

    from crossllm.action.bptt import DecoderRecurrence
    from crossllm.data import load_dataset

    dataset = load_dataset("synthetic")
    lengths = {len(s.joints) - 1 for s in dataset.split("train")}
    assert len(lengths) > 1  # else the comparison shows nothing
    seen = []
    plain = DecoderRecurrence.apply
    monkeypatch.setattr(DecoderRecurrence, "apply", lambda *a: seen.append(a[6]) or plain(*a))
    monkeypatch.setattr(decoder_bptt, "load_data", lambda: (dataset, "synthetic"))
    monkeypatch.setattr(decoder_bptt, "matmul_rate", lambda: 1e9)
    report = decoder_bptt.main(["--compare", "by-length", "--batch", "6", "--pairs", "2"])
    assert len(seen) == 2 * (1 + 2)
    full, stopping = seen[0::2], seen[1::2]  # A, B in turn
    assert all(set(active) == {6} for active in full)
    assert all(len(s) == len(f) and max(s) == 6 and min(s) < 6 for f, s in zip(full, stopping))
    assert all(max(lengths) >= len(f) >= min(lengths) for f in full)
    (row,) = report["rows"]
    assert report["lengths_from"] == "synthetic" and row["ratio"] > 0 and row["cpu_ratio"] > 0
