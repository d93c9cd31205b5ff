"""Loading never unpickles, and a training run writes nowhere but --out (and the cache).

The "pickle bomb" is a pickle whose __reduce__ creates a marker file when unpickled; each
test first proves the bomb works, then that crossllm refuses it and the marker never appears.
"""
from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from crossllm import CheckpointError, CrossModel, ModelLoadError
from crossllm.files import MANIFEST_NAME, sha256_file
from crossllm.training.checkpoint import WEIGHTS_NAME


class _Bomb:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))  # unpickling creates the marker file


@pytest.fixture
def bomb(tmp_path):
    marker = tmp_path / "MARKER"
    data = pickle.dumps(_Bomb(marker))
    pickle.loads(data)  # the bomb is live: unpickling it does create the marker
    assert marker.exists()
    marker.unlink()
    yield data
    assert not marker.exists(), "something unpickled the bomb"


def _hf_dir_with(tiny: Path, dest: Path, name: str, payload: bytes) -> Path:
    """A copy of a tiny HF model directory whose weights are replaced by ``payload``."""
    shutil.copytree(tiny, dest)
    for f in dest.glob("*.safetensors"):
        f.unlink()
    (dest / name).write_bytes(payload)
    return dest


def test_pickle_named_model_safetensors_is_refused(bomb, tiny_dir, tmp_path):
    d = _hf_dir_with(tiny_dir("t5"), tmp_path / "m", "model.safetensors", bomb)
    with pytest.raises(ModelLoadError, match=r"its \.safetensors weights are not valid safetensors"):
        CrossModel.from_pretrained(str(d))


@pytest.mark.parametrize("name", ["pytorch_model.bin", "model.pt"])
def test_pickled_weights_only_are_refused_before_opening(bomb, tiny_dir, tmp_path, name):
    d = _hf_dir_with(tiny_dir("t5"), tmp_path / "m", name, bomb)
    with pytest.raises(ModelLoadError, match=rf"pickled weights only \({name}\).*never unpickles"):
        CrossModel.from_pretrained(str(d))


def test_a_pickle_file_passed_as_the_model_is_refused(bomb, tmp_path):
    f = tmp_path / "checkpoint.pt"
    f.write_bytes(bomb)
    with pytest.raises(ModelLoadError, match="is a file; expected a model directory"):
        CrossModel.from_pretrained(str(f))


def _forge(ckpt: Path, payload: bytes) -> None:
    """Replace a checkpoint's weights and re-sign its manifest (as an attacker could)."""
    (ckpt / WEIGHTS_NAME).write_bytes(payload)
    manifest = json.loads((ckpt / MANIFEST_NAME).read_text())
    manifest[WEIGHTS_NAME] = {"size": len(payload), "sha256": sha256_file(ckpt / WEIGHTS_NAME)}
    (ckpt / MANIFEST_NAME).write_text(json.dumps(manifest))


def test_crossllm_checkpoint_holding_a_pickle_is_refused(bomb, tiny_dir, tmp_path):
    ckpt = CrossModel.from_pretrained(str(tiny_dir("t5"))).save_pretrained(tmp_path / "ckpt")
    _forge(ckpt, bomb)
    with pytest.raises(CheckpointError, match=r"is not a readable safetensors file.*never unpickles"):
        CrossModel.from_pretrained(str(ckpt))


def test_resume_from_a_checkpoint_holding_a_pickle_is_refused(bomb, tiny_dir, tmp_path):
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", "data.source=synthetic", "train.max_steps=2",
                             "train.batch_size=4", f"out={tmp_path / 'run'}", "train.device=cpu",
                             "model.action.hidden=16", "model.cmt.ff=32", "task.signals={execute: 1.0}"])
    t = Trainer(cfg, progress=False)
    t.fit()
    ckpt = tmp_path / "run" / "checkpoints" / "step-0000002"
    _forge(ckpt, bomb)
    with pytest.raises(CheckpointError, match="never unpickles"):
        Trainer(cfg, dataset=t.dataset, progress=False).fit(resume=True)


# An audit hook records every write the Python side makes (open for writing, mkdir, rename,
# remove); the Rust/C writers (safetensors, tokenizers) are covered by a before/after listing
# of the working directory, HOME and TMPDIR.
AUDIT = r'''
import os, sys
log = os.open(sys.argv.pop(1), os.O_WRONLY | os.O_CREAT | os.O_APPEND)
WRITE = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
def hook(event, args):
    paths = ()
    if event == "open" and isinstance(args[0], (str, bytes)):
        mode, flags = args[1], args[2]
        if (isinstance(mode, str) and set(mode) & set("wax+")) or (mode is None and flags & WRITE):
            paths = (args[0],)
    elif event in ("os.mkdir", "os.remove", "os.rmdir", "shutil.rmtree", "tempfile.mkdtemp", "tempfile.mkstemp"):
        paths = (args[0],)
    elif event in ("os.rename", "os.link", "os.symlink"):
        paths = (args[0], args[1])
    for p in paths:
        if isinstance(p, (str, bytes)):
            os.write(log, os.fsencode(os.path.abspath(os.fsdecode(p))) + b"\n")
sys.addaudithook(hook)
from crossllm.cli import main
sys.argv = ["crossllm", *sys.argv[1:]]
main()
'''


def _listing(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def test_training_writes_only_under_out_and_the_cache(tiny_dir, tmp_path):
    work, home, tmp = tmp_path / "cwd", tmp_path / "home", tmp_path / "tmp"
    for d in (work, home, tmp):
        d.mkdir()
    script, log = tmp_path / "audit.py", tmp_path / "writes.log"
    script.write_text(AUDIT)
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("HF_HOME", "XDG_", "TRANSFORMERS_CACHE", "TORCHINDUCTOR_CACHE_DIR"))}
    env.update(HOME=str(home), TMPDIR=str(tmp), OMP_NUM_THREADS="1", HF_HUB_OFFLINE="1",
               TOKENIZERS_PARALLELISM="false")
    model = tiny_dir("t5")
    before = _listing(model)
    r = subprocess.run([sys.executable, str(script), str(log), "train", "--llm", str(model), "--data", "synthetic",
                        "--out", "run", "--max-steps", "3", "--batch-size", "4", "--quiet",
                        "--set", "train.cache_dir=cache", "--set", "train.save_every=0.003",
                        "--set", "model.action.hidden=16", "--set", "model.cmt.ff=32",
                        "--set", "task.signals={describe: 1.0}"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    out, cache = work / "run", work / "cache"
    # relative paths are resolved against the working directory and reported
    assert f"writing to {out} and the cache {cache}" in r.stdout
    assert (out / "final" / MANIFEST_NAME).is_file() and any(cache.iterdir())
    writes = sorted(set(log.read_text().split()))
    assert writes, "the audit hook saw no writes at all"
    # The one exception: importing torch._dynamo (accelerate does) makes an empty compile-cache
    # folder $TMPDIR/torchinductor_$USER, after Python's tempfile probed $TMPDIR with a file it
    # removes again (set TORCHINDUCTOR_CACHE_DIR to move it). Nothing else is left there.
    inductor = [p for p in tmp.iterdir() if p.name.startswith("torchinductor_")]
    assert _listing(tmp) == {p.name for p in inductor} and all(not list(p.iterdir()) for p in inductor)
    allowed = (str(out) + os.sep, str(cache) + os.sep, str(tmp) + os.sep)
    stray = [w for w in writes if not (w + os.sep).startswith(allowed) and w != os.devnull]
    assert not stray, stray
    assert {p.split(os.sep)[0] for p in _listing(work)} == {"run", "cache"}
    assert _listing(home) == set()
    assert _listing(model) == before
