"""Crashes and resume: a resumed run is the uninterrupted run; damaged checkpoints are
detected and skipped; a NaN stops training without touching the last good checkpoint; a
SIGKILL mid-epoch loses only the steps since the last checkpoint.

Bit-exact needs train.cache_lower=false (or a persisted train.cache_dir): the in-memory
cache of the frozen lower stack starts empty after a restart and is refilled from batches
padded differently, and T5's encoder states differ in the last bit with padding (~1e-6),
so with the default cache a resumed run matches to a tolerance (SIGKILL test, below)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

from crossllm import CheckpointError, CrossModel
from crossllm.training.checkpoint import verify
from crossllm.configuration.config import load_config
from crossllm.training.train import Trainer, TrainingError

SIGNALS = "task.signals={describe: 0.4, execute: 0.3, repeat_action: 0.3}"
NO_CACHE = "train.cache_lower=false"
# SIGKILL test, default cache: measured max weight difference 8e-6 after 20 resumed steps on
# AVX2 machines (losses 3e-7 relative), 1.2e-4 on a Zen 4 (AVX-512) one, the same before and
# after 2026-12-19's changes. Adam turns last-bit noise into up to ~lr-sized steps on weights
# whose gradient is near zero, so the margin is a tenth of the learning rate (3e-3): a resume
# that lost the optimizer state or the data order moves weights by whole steps.
WEIGHT_TOL, LOSS_TOL = 3e-4, 1e-5


def tiny(model_dir, out, steps: int, *extra):
    # synthetic: 1080 training samples / batch 8 = 135 steps an epoch; save_every 0.03 -> every 4 steps
    return load_config(None, [f"model.llm={model_dir}", "data.source=synthetic", f"train.max_steps={steps}",
                              "train.batch_size=8", "train.lr=3e-3", f"out={out}", "train.device=cpu",
                              "train.save_every=0.03", "model.action.hidden=32", "model.cmt.ff=64", SIGNALS,
                              *extra])


@pytest.fixture(scope="module")
def dataset():
    from crossllm.data import make_synthetic

    return make_synthetic()


def weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path / "model.safetensors"))


def assert_bit_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_resume_is_bit_exact_and_damaged_checkpoints_are_skipped(tiny_dir, tmp_path, dataset):
    model = tiny_dir("t5")
    straight = Trainer(tiny(model, tmp_path / "a", 16, NO_CACHE), dataset=dataset, progress=False).fit()
    first = Trainer(tiny(model, tmp_path / "b", 8, NO_CACHE), dataset=dataset, progress=False).fit()
    assert first.step == 8
    resumed = Trainer(tiny(model, tmp_path / "b", 16, NO_CACHE), dataset=dataset, progress=False).fit(resume=True)
    assert resumed.step == 16
    assert_bit_equal(weights(straight.final_checkpoint), weights(resumed.final_checkpoint))
    strip = lambda hist: [(h["step"], h["signal"], h["loss"]) for h in hist]  # noqa: E731
    assert strip(resumed.history) == strip(straight.history[8:])

    # truncate the newest checkpoint: it is named as damaged and the previous one is used
    ckpts = sorted((tmp_path / "a" / "checkpoints").iterdir())
    assert [p.name for p in ckpts] == ["step-0000008", "step-0000012", "step-0000016"]
    newest = ckpts[-1] / "model.safetensors"
    newest.write_bytes(newest.read_bytes()[:100])
    with pytest.raises(CheckpointError, match=r"step-0000016.*model\.safetensors is truncated or corrupted"):
        verify(ckpts[-1])
    with pytest.raises(CheckpointError, match="truncated or corrupted"):
        CrossModel.from_pretrained(str(ckpts[-1]))
    t = Trainer(tiny(model, tmp_path / "a", 16, NO_CACHE), dataset=dataset, progress=False)
    with pytest.warns(UserWarning, match=r"skipping damaged checkpoint.*step-0000016"):
        assert t.latest_checkpoint() == ckpts[1]
    want = weights(straight.final_checkpoint)
    with pytest.warns(UserWarning, match="skipping damaged checkpoint"):
        again = t.fit(resume=True)  # from step 12: the same weights as the straight run
    assert_bit_equal(want, weights(again.final_checkpoint))

    # resuming with other model settings is refused, naming the setting
    other = Trainer(tiny(model, tmp_path / "a", 20, "model.cmt.ff=128"), dataset=dataset, progress=False)
    with pytest.raises(CheckpointError, match=r"other model settings \(model\.\['cmt'\]\)"):
        other.fit(resume=True)


def test_nan_loss_stops_with_signal_and_batch_and_keeps_last_checkpoint(tiny_dir, tmp_path, dataset):
    t = Trainer(tiny(tiny_dir("t5"), tmp_path / "run", 12), dataset=dataset, progress=False)
    real = t.task.loss

    def poisoned(batch, *args):  # step 6 goes non-finite, as a diverging lr would
        loss, parts = real(batch, *args)
        if t.step == 5:
            return loss * float("nan"), {**parts, "loss": float("nan")}
        return loss, parts

    t.task.loss = poisoned
    with pytest.raises(TrainingError, match=r"non-finite loss .* at step 5 for signal '(describe|execute|"
                                            r"repeat_action)', training samples \[\d+(, \d+){7}\]; the last "
                                            r"checkpoint is untouched"):
        t.fit()
    ckpts = sorted((tmp_path / "run" / "checkpoints").iterdir())
    assert [p.name for p in ckpts] == ["step-0000004"]  # nothing written at or after the bad step
    assert not (tmp_path / "run" / "final").exists()
    verify(ckpts[0])
    m = CrossModel.from_pretrained(str(ckpts[0]))
    assert all(torch.isfinite(v).all() for v in m.trainable_state_dict().values())


def _cli(config: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "crossllm", "train", "--config", str(config), "--quiet", *extra]


@pytest.mark.slow
def test_sigkill_mid_epoch_then_resume_reaches_the_same_weights(tiny_dir, tmp_path):
    cfg = tiny(tiny_dir("t5"), tmp_path / "unused", 24)
    from crossllm.configuration.config import to_dict

    config = tmp_path / "run.yaml"
    config.write_text(yaml.safe_dump(to_dict(cfg)))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false"}
    killed, ref = tmp_path / "killed", tmp_path / "ref"
    # the uninterrupted reference runs alongside (one thread each, two cores)
    reference = subprocess.Popen(_cli(config, "--out", str(ref)), env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
    victim = subprocess.Popen(_cli(config, "--out", str(killed)), env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while not list((killed / "checkpoints").glob("step-*/manifest.json")):
        assert victim.poll() is None and time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(30) == -signal.SIGKILL
    assert not (killed / "final").exists(), "the run finished before it could be killed"
    done = sorted(p.name for p in (killed / "checkpoints").glob("step-*"))
    assert done and done[-1] < "step-0000024"

    r = subprocess.run(_cli(config, "--out", str(killed), "--resume"), env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert reference.wait(300) == 0, reference.stderr.read()[-3000:]
    want, got = weights(ref / "final"), weights(killed / "final")
    assert want.keys() == got.keys()
    worst = max(float((want[k] - got[k]).abs().max()) for k in want)
    print(f"killed after {done[-1]}; largest weight difference: {worst:.1e}")
    for k in want:
        torch.testing.assert_close(got[k], want[k], atol=WEIGHT_TOL, rtol=0)
    verify(killed / "final")
    # metrics.jsonl: each step once (the steps after the checkpoint were dropped and re-run)
    steps = lambda out: [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()  # noqa: E731
                         if "signal" in json.loads(x)]
    a, b = steps(ref), steps(killed)
    assert [x["step"] for x in b] == [x["step"] for x in a] == list(range(1, 25))
    for x, y in zip(a, b):
        assert x["signal"] == y["signal"] and abs(x["loss"] - y["loss"]) <= LOSS_TOL * max(1, x["loss"]), (x, y)
