"""Bad input gets a clear error naming what is wrong and what is valid, never a deep traceback.

Every case below is tried through the Python API, and every one the CLI can give also
through ``crossllm``'s entry point. The messages are the documentation: ``python
tests/test_bad_input.py`` rewrites docs/errors.md from them; each case checks that its
message is in that file, and the CLI test runs the command lines parsed from that file, so
the page cannot drift from what users see. Property tests (hypothesis, with the fixed
profile of conftest.py: the same examples each run) check that random configs and random
data files give a valid result or our own error, nothing else.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import typing
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from crossllm import CheckpointError, ConfigError, CrossLLMError, CrossModel, ModelLoadError
from crossllm.configuration.config import RunConfig, from_dict, load_config, to_dict
from crossllm.data import DataError, load_dataset

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "errors.md"
TINY = "tiny-t5"  # how the tiny model's folder is written in docs/errors.md


# ----------------------------------------------------------------------------- the cases

@dataclass
class Case:
    id: str
    group: str
    tried: str  # what the user did, as shown in the doc
    expect: type  # a CrossLLMError subclass, or UserWarning for a warning
    match: str  # regex the message must match
    run: Callable[["World"], None]  # the Python API call that fails
    cli: str | None = None  # the same input through the CLI (None: an API-only input)
    prepare: Callable[["World"], None] | None = None  # files both need, made before either runs
    api: str | None = None  # API-only inputs: which call gets it, as the doc shows it


CASES: list[Case] = []


def case(group: str, tried: str, expect: type, match: str, cli: str | None = None,
         prepare: Callable[["World"], None] | None = None, api: str | None = None):
    """``cli``: the command line (``<tmp>`` and ``<tiny-t5>`` as in the doc, leading
    ``NAME=value`` words are environment variables); without one, ``api`` names the call."""
    assert (cli is None) != (api is None), "a case is either a CLI input or an API-only one"

    def deco(fn):
        CASES.append(Case(fn.__name__, group, tried, expect, match, fn, cli, prepare, api))
        return fn

    return deco


class World:
    """Where the cases run: a root folder, the tiny T5 model, a small valid CLANT copy."""

    def __init__(self, root: Path, tiny_t5: Path):
        self.root, self.tiny_t5 = root, tiny_t5
        self._clant = self._ckpt = None

    def dir(self, name: str) -> Path:
        d = self.root / name
        d.mkdir(parents=True, exist_ok=True)
        return d

    def clant(self, name: str) -> Path:
        """A fresh copy of an 8-sample CLANT folder (6 train, 2 test) to break."""
        from crossllm.data import make_synthetic, write_clant_layout
        from crossllm.data.types import ActionDataset

        if self._clant is None:
            full = make_synthetic()
            pick = full.train[:6] + full.test[:2]
            samples = [dataclasses.replace(s, index=i) for i, s in enumerate(pick)]
            self._clant = write_clant_layout(ActionDataset(samples[:6], samples[6:], "small"), self.root / "_clant")
        return Path(shutil.copytree(self._clant, self.root / name))

    def ckpt(self) -> Path:
        if self._ckpt is None:
            self._ckpt = CrossModel.from_pretrained(str(self.tiny_t5)).save_pretrained(self.root / "ckpt")
        return self._ckpt

    def normalise(self, message: str) -> str:
        return message.replace(str(self.tiny_t5), f"<{TINY}>").replace(str(self.root), "<tmp>")


def _cfg(*overrides: str) -> None:
    load_config(None, list(overrides))


# --- configs
@case("config", "`--set train.lrr=1e-4` (a typo)", ConfigError, r"train: unknown key\(s\) \['lrr'\]; valid keys: .*lr",
      cli='crossllm train --set train.lrr=1e-4')
def unknown_key(w):
    _cfg("train.lrr=1e-4")


@case("config", "`--set trian.lr=1e-4` (unknown section)", ConfigError, r"unknown key\(s\) \['trian'\]; valid keys: model",
      cli='crossllm train --set trian.lr=1e-4')
def unknown_section(w):
    _cfg("trian.lr=1e-4")


@case("config", "`--set train.lr=fast`", ConfigError, r"train\.lr: expected a number, got 'fast'",
      cli='crossllm train --set train.lr=fast')
def wrong_type_number(w):
    _cfg("train.lr=fast")


@case("config", "`--set train.batch_size=8.5`", ConfigError, r"train\.batch_size: expected an integer, got 8\.5",
      cli='crossllm train --set train.batch_size=8.5')
def wrong_type_integer(w):
    _cfg("train.batch_size=8.5")


@case("config", "`--set train.cache_lower=maybe`", ConfigError, r"expected true/false, got 'maybe'",
      cli='crossllm train --set train.cache_lower=maybe')
def wrong_type_bool(w):
    _cfg("train.cache_lower=maybe")


@case("config", "`--set train.lr=-1e-4`", ConfigError, r"train\.lr must be > 0, got -0\.0001",
      cli='crossllm train --set train.lr=-1e-4')
def negative_lr(w):
    _cfg("train.lr=-1e-4")


@case("config", "`--set train.lr=.nan`", ConfigError, r"train\.lr: expected a finite number",
      cli='crossllm train --set train.lr=.nan')
def nan_lr(w):
    _cfg("train.lr=.nan")


@case("config", "`--set train.seed=-1`", ConfigError, r"train\.seed must be in \[0, 2\*\*32\)",
      cli='crossllm train --set train.seed=-1')
def negative_seed(w):
    _cfg("train.seed=-1")


@case("config", "`--set train.device=tpu`", ConfigError, r"train\.device must be one of auto, cpu, cuda",
      cli='crossllm train --set train.device=tpu')
def unknown_device(w):
    _cfg("train.device=tpu")


@case("config", "`--set model.split=0`", ConfigError, r"model\.split must be >= 1, got 0",
      cli='crossllm train --set model.split=0')
def split_zero(w):
    _cfg("model.split=0")


@case("config", "split 9 on a model with 4 encoder blocks", ConfigError, r"split=9 is out of range .* valid: 1\.\.4",
      cli='crossllm info <tiny-t5> --split 9')
def split_out_of_range(w):
    CrossModel.from_pretrained(str(w.tiny_t5), split=9)


@case("config", "`--set model.dtype=int8`", ConfigError, r"model\.dtype must be float32, bfloat16 or float16",
      cli='crossllm train --set model.dtype=int8')
def unknown_dtype(w):
    _cfg("model.dtype=int8")


@case("config", "`--set model.method=prefix-tuning`", ConfigError, r"model\.method must be one of cmt, ",
      cli='crossllm train --set model.method=prefix-tuning')
def unknown_method(w):
    _cfg("model.method=prefix-tuning")


@case("config", "`task.signals` summing to 1.1", ConfigError, r"probabilities must sum to 1, they sum to 1\.1",
      cli="crossllm train --set 'task.signals={translate: 0.5, describe: 0.6}'")
def probabilities_not_one(w):
    _cfg("task.signals={translate: 0.5, describe: 0.6}")


@case("config", "`task.signals` with a negative probability", ConfigError, r"probabilities must be >= 0",
      cli="crossllm train --set 'task.signals={translate: 1.5, describe: -0.5}'")
def negative_probability(w):
    _cfg("task.signals={translate: 1.5, describe: -0.5}")


@case("config", "`task.signals={dance: 1.0}`", ConfigError, r"unknown signal\(s\) \['dance'\]; valid: translate, describe",
      cli="crossllm train --set 'task.signals={dance: 1.0}'")
def unknown_signal(w):
    _cfg("task.signals={dance: 1.0}")


@case("config", "`--set task.preset=fast`", ConfigError, r"task\.preset must be one of paper, original-code",
      cli='crossllm train --set task.preset=fast')
def unknown_preset(w):
    _cfg("task.preset=fast")


@case("config", "`--set task.name=chess`", ConfigError, r"task\.name: unknown task 'chess'; known: nico, translation",
      cli='crossllm train --set task.name=chess')
def unknown_task(w):
    from crossllm.training.train import build

    build(load_config(None, ["task.name=chess"]))


@case("config", "task `translation` with the describe signal", CrossLLMError,
      r"task 'translation' has no signal\(s\) \['describe'\]; valid: translate",
      cli="crossllm train --llm <tiny-t5> --data synthetic --set task.name=translation --set 'task.signals={translate: 0.5, describe: 0.5}' --set train.device=cpu --out <tmp>/run")
def signal_not_in_task(w):
    from crossllm.data import make_synthetic
    from crossllm.training.train import Trainer

    cfg = load_config(None, ["task.name=translation", "task.signals={translate: 0.5, describe: 0.5}",
                             f"model.llm={w.tiny_t5}", "train.device=cpu", f"out={w.root / 'run'}"])
    Trainer(cfg, dataset=make_synthetic(), progress=False)


@case("config", "`--set train.lr` (no value)", ConfigError, r"override 'train\.lr' is not of the form key=value",
      cli='crossllm train --set train.lr')
def override_without_value(w):
    _cfg("train.lr")


@case("config", "`--set task.signals={translate: 1` (broken YAML)", ConfigError, r"the value is not valid YAML",
      cli="crossllm train --set 'task.signals={translate: 1'")
def override_bad_yaml(w):
    _cfg("task.signals={translate: 1")


@case("config", "`--config` a file that does not exist", ConfigError, r"config file '<tmp>/nope\.yaml' does not exist",
      cli='crossllm train --config <tmp>/nope.yaml')
def config_missing(w):
    load_config(w.root / "nope.yaml")


def _broken_yaml(w):
    (w.root / "broken.yaml").write_text("train: {lr: [1e-4\n")


def _yaml_list(w):
    (w.root / "list.yaml").write_text("- train\n- lr\n")


@case("config", "`--config` a file that is not YAML", ConfigError, r"is not valid YAML",
      cli='crossllm train --config <tmp>/broken.yaml', prepare=_broken_yaml)
def config_not_yaml(w):
    load_config(w.root / "broken.yaml")


@case("config", "`--config` a YAML list", ConfigError, r"expected a mapping of sections \(model, data, task, train, out\)",
      cli='crossllm train --config <tmp>/list.yaml --set train.lr=1e-4', prepare=_yaml_list)
def config_a_list(w):
    load_config(w.root / "list.yaml", ["train.lr=1e-4"])


# --- data
DATA_INFO = "crossllm data info --data <tmp>/{}"


@case("data", "`--data` a folder that does not exist", DataError, r"data directory not found: <tmp>/nowhere \(valid --data values",
      cli=DATA_INFO.format("nowhere"))
def data_missing_dir(w):
    load_dataset(w.root / "nowhere")


@case("data", "`CROSSLLM_DATA` pointing nowhere", DataError, r"CROSSLLM_DATA=<tmp>/gone is not a directory; run `crossllm data fetch`",
      cli="CROSSLLM_DATA=<tmp>/gone crossllm data info")
def data_env_missing(w):
    old = os.environ.get("CROSSLLM_DATA")
    os.environ["CROSSLLM_DATA"] = str(w.root / "gone")
    try:
        load_dataset(None)
    finally:
        os.environ.pop("CROSSLLM_DATA") if old is None else os.environ.__setitem__("CROSSLLM_DATA", old)


def _no_vision(w):
    shutil.rmtree(w.clant("no-vision") / "vision_train")


@case("data", "a CLANT copy without `vision_train/`", DataError, r"missing folder: <tmp>/no-vision/vision_train",
      cli=DATA_INFO.format("no-vision"), prepare=_no_vision)
def data_missing_folder(w):
    load_dataset(w.root / "no-vision")


def _nine_columns(w):
    f = w.clant("columns") / "behavior_train" / "target0000.txt"
    f.write_text("\n".join(" ".join(line.split()[:9]) for line in f.read_text().splitlines()))


@case("data", "a joints file with 9 columns", DataError, r"behavior_train/target0000\.txt, line 1: expected 10 columns, got 9",
      cli=DATA_INFO.format("columns"), prepare=_nine_columns)
def data_wrong_columns(w):
    load_dataset(w.root / "columns")


def _a_nan(w):
    f = w.clant("nan") / "behavior_train" / "target0001.txt"
    lines = f.read_text().splitlines()
    row = lines[2].split()
    row[3] = "nan"
    lines[2] = " ".join(row)
    f.write_text("\n".join(lines))


@case("data", "a joints file with a NaN", DataError, r"target0001\.txt, line 3: non-finite value nan in column 4",
      cli=DATA_INFO.format("nan"), prepare=_a_nan)
def data_nan(w):
    load_dataset(w.root / "nan")


def _a_word(w):
    f = w.clant("word") / "vision_train" / "target0002.txt"
    lines = f.read_text().splitlines()
    lines[0] = "zero " + " ".join(lines[0].split()[1:])
    f.write_text("\n".join(lines))


@case("data", "a vision file with a word in it", DataError, r"vision_train/target0002\.txt, line 1: not a number: 'zero'",
      cli=DATA_INFO.format("word"), prepare=_a_word)
def data_not_a_number(w):
    load_dataset(w.root / "word")


def _short_vision(w):
    f = w.clant("lengths") / "vision_train" / "target0000.txt"
    f.write_text("\n".join(f.read_text().splitlines()[:-5]))


@case("data", "joints and vision of different lengths", DataError,
      r"length mismatch: .*behavior_train/target0000\.txt has \d+ time steps, .*vision_train/target0000\.txt has \d+",
      cli=DATA_INFO.format("lengths"), prepare=_short_vision)
def data_length_mismatch(w):
    load_dataset(w.root / "lengths")


def _empty_description(w):
    f = w.clant("empty") / "language_train" / "target0003.txt"
    lines = f.read_text().splitlines()
    lines[1] = "   "
    f.write_text("\n".join(lines))


@case("data", "an empty description line", DataError, r"language_train/target0003\.txt, line 2: empty description",
      cli=DATA_INFO.format("empty"), prepare=_empty_description)
def data_empty_description(w):
    load_dataset(w.root / "empty")


def _empty_sentence(w):
    (w.clant("sentence") / "translate_test" / "target0006.txt").write_text("\n")


@case("data", "an empty sentence file", DataError, r"translate_test/target0006\.txt is empty; expected one sentence",
      cli=DATA_INFO.format("sentence"), prepare=_empty_sentence)
def data_empty_sentence(w):
    load_dataset(w.root / "sentence")


@case("data", "a prompt longer than `data.max_language_tokens` (warning)", UserWarning,
      r"input of \d+ tokens truncated to 8 \(data\.max_language_tokens\)",
      api="CrossModel.tokenize(prompts, max_len=8); a warning, training and evaluation go on")
def data_long_sentence(w):
    cfg = load_config(None, ["data.max_language_tokens=8"])
    m = CrossModel.from_pretrained(str(w.tiny_t5))
    m.tokenize(["translate English to German: the robot pushes the red cube to the left"],
               max_len=cfg.data.max_language_tokens)


@case("data", "`data.max_language_tokens=64` beyond GPT-2's position table (warning)", UserWarning,
      r"data\.max_language_tokens=64 exceeds what gpt2 \(n_positions=128\) can take; inputs and targets are "
      r"truncated to 63 tokens",
      api="crossllm.training.train.build(config); a warning, training goes on")
def data_beyond_positions(w):
    from crossllm.data import make_synthetic
    from crossllm.testing import build_tiny_llm
    from crossllm.training.train import build

    gpt2 = build_tiny_llm("gpt2", w.root / "gpt2")
    build(load_config(None, [f"model.llm={gpt2}", "data.max_language_tokens=64"]), dataset=make_synthetic())


# --- models and checkpoints
@case("model", "a model folder that does not exist", ModelLoadError, r"model path '<tmp>/no-model' does not exist",
      cli="crossllm info <tmp>/no-model")
def model_missing(w):
    CrossModel.from_pretrained(str(w.root / "no-model"))


def _empty_model_dir(w):
    w.dir("empty-model")


@case("model", "a folder without `config.json`", ModelLoadError, r"has no config\.json: not a Hugging Face model directory",
      cli="crossllm info <tmp>/empty-model", prepare=_empty_model_dir)
def model_no_config(w):
    CrossModel.from_pretrained(str(w.root / "empty-model"))


@case("model", "a hub id, offline and not cached", ModelLoadError,
      r"model 'some-org/not-cached' is not in the local Hugging Face cache and the hub cannot be reached",
      cli="HF_HUB_OFFLINE=1 crossllm info some-org/not-cached")
def model_offline(w):
    old = os.environ.get("HF_HUB_OFFLINE")
    os.environ["HF_HUB_OFFLINE"] = "1"
    try:
        CrossModel.from_pretrained("some-org/not-cached")
    finally:
        os.environ.pop("HF_HUB_OFFLINE") if old is None else os.environ.__setitem__("HF_HUB_OFFLINE", old)


def _bert(w):
    import transformers as tf

    from crossllm.testing import build_tokenizer

    d = w.root / "bert"
    cfg = tf.BertConfig(vocab_size=64, hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                        intermediate_size=16, is_decoder=True)
    tf.BertLMHeadModel(cfg).save_pretrained(d)
    build_tokenizer(False).save_pretrained(d)


@case("model", "an unsupported architecture (BERT)", ConfigError,
      r"unsupported architecture 'bert' \(BertLMHeadModel\); registered families: .*register_adapter",
      cli="crossllm info <tmp>/bert", prepare=_bert)
def model_unsupported(w):
    CrossModel.from_pretrained(str(w.root / "bert"))


@case("model", "a checkpoint loaded onto a different base LLM", CheckpointError,
      r"was trained on base LLM '<tiny-t5>' .*; the given base '<tmp>/t5-wide' differs .*'hidden_size': 48",
      api="CrossModel.from_pretrained(checkpoint, llm=other_base); the CLI has no option to swap the base")
def model_other_base(w):
    from crossllm.testing import build_tiny_llm

    wide = build_tiny_llm("t5", w.root / "t5-wide", hidden=48)
    CrossModel.from_pretrained(str(w.ckpt()), llm=str(wide))


def _checkpoint(w):
    w.ckpt()


@case("model", "a checkpoint loaded with another split", CheckpointError, r"was trained with split=4; got split=2",
      cli="crossllm info <tmp>/ckpt --split 2", prepare=_checkpoint)
def model_other_split(w):
    CrossModel.from_pretrained(str(w.ckpt()), split=2)


def _future_checkpoint(w):
    from crossllm.files import MANIFEST_NAME, sha256_file
    from crossllm.training.checkpoint import CONFIG_NAME

    d = Path(shutil.copytree(w.ckpt(), w.root / "future"))
    meta = json.loads((d / CONFIG_NAME).read_text())
    meta.update(format_version=99, crossllm_version="9.0.0")
    (d / CONFIG_NAME).write_text(json.dumps(meta))
    manifest = json.loads((d / MANIFEST_NAME).read_text())  # written consistently by that newer version
    manifest[CONFIG_NAME] = {"size": (d / CONFIG_NAME).stat().st_size, "sha256": sha256_file(d / CONFIG_NAME)}
    (d / MANIFEST_NAME).write_text(json.dumps(manifest))


@case("model", "a checkpoint from a newer crossllm", CheckpointError,
      r"was written by crossllm 9\.0\.0 \(format 99\); this crossllm reads formats up to 1: upgrade crossllm",
      cli="crossllm info <tmp>/future", prepare=_future_checkpoint)
def model_newer_format(w):
    CrossModel.from_pretrained(str(w.root / "future"))


def _truncated_checkpoint(w):
    f = Path(shutil.copytree(w.ckpt(), w.root / "truncated")) / "model.safetensors"
    f.write_bytes(f.read_bytes()[:64])


@case("model", "a checkpoint whose weights were truncated", CheckpointError,
      r"model\.safetensors is truncated or corrupted \(size 64, expected \d+\)",
      cli="crossllm info <tmp>/truncated", prepare=_truncated_checkpoint)
def model_truncated(w):
    CrossModel.from_pretrained(str(w.root / "truncated"))


def _checkpoint_without_manifest(w):
    (Path(shutil.copytree(w.ckpt(), w.root / "no-manifest")) / "manifest.json").unlink()


@case("model", "a checkpoint without its manifest (an interrupted copy)", CheckpointError,
      r"has no manifest\.json: incomplete or not written by crossllm",
      cli="crossllm info <tmp>/no-manifest", prepare=_checkpoint_without_manifest)
def model_no_manifest(w):
    CrossModel.from_pretrained(str(w.root / "no-manifest"))


# ----------------------------------------------------------------------------- running them

def run_case(c: Case, w: World) -> tuple[str, str]:
    """(kind, message): the class that was raised ("warning" for a warning) and its
    normalised message, after checking both."""
    if c.prepare is not None:
        c.prepare(w)
    if c.expect is UserWarning:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            c.run(w)
        hits = [str(x.message) for x in caught if re.search(c.match, w.normalise(str(x.message)))]
        assert hits, f"{c.id}: no warning matching {c.match!r}; got {[str(x.message) for x in caught]}"
        return "warning", w.normalise(hits[0])
    try:
        c.run(w)
    except CrossLLMError as e:  # anything else propagates: a test failure with its traceback
        assert isinstance(e, c.expect), f"{c.id}: {type(e).__name__}, expected {c.expect.__name__}: {e}"
        message = w.normalise(str(e))
        assert re.search(c.match, message), f"{c.id}: {message!r} does not match {c.match!r}"
        return type(e).__name__, message
    raise AssertionError(f"{c.id}: no error raised")


def render(results: list[tuple[Case, tuple[str, str]]]) -> str:
    groups = {"config": "Configs", "data": "Data", "model": "Models and checkpoints"}
    out = ["# Errors and warnings", "",
           "Each bad input below was tried by `tests/test_bad_input.py`, and the message is the one it got",
           "(generated: `python tests/test_bad_input.py` rewrites this page; the tests fail when a message",
           f"is not found here). `<tmp>` stands for a temporary folder, `<{TINY}>` for a tiny test model.",
           "Every error is a `crossllm.CrossLLMError` (`ConfigError`, `DataError`, `ModelLoadError`,",
           "`CheckpointError`, `TrainingError`); the CLI prints it as `error: <message>` and exits with",
           "status 2, without a traceback.", "",
           "Under each input, `CLI:` is the command line that gives it (leading `NAME=value` words set",
           "environment variables); `tests/test_bad_input.py` parses this page and runs each one through",
           "`crossllm`'s entry point, checking the exit status, the message and that no traceback is shown.",
           "`API:` marks an input the CLI cannot give (or a warning): it names the Python call, and the",
           "message is checked through that call.", ""]
    for g, title in groups.items():
        out += [f"## {title}", ""]
        for c, (kind, message) in results:
            if c.group == g:
                how = f"CLI: `{c.cli}`" if c.cli is not None else f"API: `{c.api}`"
                out += [f"**{c.tried}** → {kind}", "", how, "", "```text", message, "```", ""]
    out += ["## Checked elsewhere", "",
            "Written by hand from the tests named (they check the wording with a pattern):", "",
            "- a non-finite loss stops training: `non-finite loss ({...}) at step S for signal '...', training",
            "  samples [...]; the last checkpoint is untouched. Lower train.lr or check the data.`",
            "  (tests/test_resume.py)",
            "- `--resume` with other `model.*` settings than the checkpoint's: `--resume: '...' was trained",
            "  with other model settings (model.['cmt']); resume with the same model.* config or train into",
            "  a new --out` (tests/test_resume.py)",
            "- a damaged checkpoint is skipped with a warning `skipping damaged checkpoint: ...` and the",
            "  previous one is used (tests/test_resume.py)",
            "- pickled weights only (`pytorch_model.bin`, `model.pt`): `'...' has pickled weights only",
            "  (pytorch_model.bin) and no .safetensors file; crossllm never unpickles ...`; a pickle renamed",
            "  to `model.safetensors` fails the safetensors parser: `... is not a readable safetensors file",
            "  (...); crossllm loads safetensors only and never unpickles .bin/.pt files`",
            "  (tests/test_security.py)",
            "- `train.batch_size` not a multiple of the number of processes: `train.batch_size=B must be a",
            "  multiple of the number of processes (N): each rank takes an equal share of every global",
            "  batch` (multi-process only; not run in the tests)", ""]
    return "\n".join(out)


@pytest.fixture(scope="module")
def world(tmp_path_factory, tiny_dir):
    return World(tmp_path_factory.mktemp("bad-input"), tiny_dir("t5"))


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_gets_a_clear_error(c, world):
    _, message = run_case(c, world)
    assert "Traceback" not in message
    doc = DOC.read_text() if DOC.is_file() else ""
    assert f"```text\n{message}\n```" in doc, f"docs/errors.md is stale: run python tests/test_bad_input.py ({c.id})"


# ----------------------------------------------------------------------------- the CLI, from the doc

@dataclass
class DocEntry:
    tried: str
    kind: str  # the error class, or "warning"
    how: str  # "CLI" or "API"
    command: str  # the command line (CLI) or the call (API)
    message: str


_ENTRY = re.compile(r"^\*\*(?P<tried>.+?)\*\* → (?P<kind>\w+)\n\n(?P<how>CLI|API): `(?P<command>[^`\n]+)`\n\n"
                    r"```text\n(?P<message>.*?)\n```$", re.M | re.S)


def doc_entries(text: str | None = None) -> list[DocEntry]:
    """The documented bad inputs of docs/errors.md (its sections before "Checked elsewhere")."""
    text = DOC.read_text() if text is None else text
    body = text.split("\n## Checked elsewhere", 1)[0]
    return [DocEntry(**m.groupdict()) for m in _ENTRY.finditer(body)]


DOC_ENTRIES = doc_entries() if DOC.is_file() else []
CLI_ENTRIES = [e for e in DOC_ENTRIES if e.how == "CLI"]
CASE_BY_TRIED = {c.tried: c for c in CASES}


def test_doc_lists_exactly_the_cases():
    """Every case is in the doc, once, with its CLI command or API call, and nothing else is."""
    body = DOC.read_text().split("\n## Checked elsewhere", 1)[0]
    assert len(DOC_ENTRIES) == body.count("\n**"), "docs/errors.md: an entry does not parse (format: see render())"
    assert len(DOC_ENTRIES) == len(CASES) >= 40
    assert [e.tried for e in DOC_ENTRIES] == [c.tried for c in sorted(CASES, key=lambda c: ("config", "data", "model")
                                                                    .index(c.group))]
    for e in DOC_ENTRIES:
        c = CASE_BY_TRIED[e.tried]
        assert (e.how, e.command) == (("CLI", c.cli) if c.cli is not None else ("API", c.api)), e.tried
    assert len(CLI_ENTRIES) >= 40  # only inputs the CLI cannot give are API-only


@pytest.fixture(scope="module")
def cli_world(tmp_path_factory, tiny_dir):
    """Its own folder: the cases' files are made again, apart from the API cases' ones."""
    return World(tmp_path_factory.mktemp("bad-input-cli"), tiny_dir("t5"))


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60]


@pytest.mark.parametrize("entry", CLI_ENTRIES, ids=[_slug(e.tried) for e in CLI_ENTRIES])
def test_documented_bad_input_through_the_cli(entry, cli_world, monkeypatch, capsys):
    """The doc's command line through ``crossllm``'s entry point (crossllm.cli:main, in this
    process): exit status 2, stderr exactly ``error: <the documented message>``, no traceback."""
    import shlex

    from crossllm.cli import main

    w = cli_world
    c = CASE_BY_TRIED[entry.tried]
    if c.prepare is not None:
        c.prepare(w)
    words = shlex.split(entry.command.replace("<tmp>", str(w.root)).replace(f"<{TINY}>", str(w.tiny_t5)))
    while "=" in words[0]:  # NAME=value before the command: the environment
        name, value = words.pop(0).split("=", 1)
        monkeypatch.setenv(name, value)
    assert words[0] == "crossllm", entry.command
    cwd = w.root / f"cwd-{c.id}"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # relative defaults (runs/default) stay in the temporary folder
    monkeypatch.setattr(sys, "argv", words)
    with pytest.raises(SystemExit) as exit_:
        main()
    out, err = capsys.readouterr()
    assert exit_.value.code == 2, (out, err)
    assert "Traceback" not in err + out
    assert w.normalise(err) == f"error: {entry.message}\n", err
    assert sum(line.startswith("error:") for line in err.splitlines()) == 1


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    script = Path(sys.executable).with_name("crossllm")  # the installed console script
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "crossllm"]
    return subprocess.run([*cmd, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, message", [
    (["train", "--set", "train.lrr=1"], "error: train: unknown key(s) ['lrr']; valid keys:"),
    (["train", "--config", "missing.yaml"], "error: config file 'missing.yaml' does not exist"),
    (["train", "--data", "nowhere", "--llm", "{tiny}", "--out", "run"], "error: data directory not found: nowhere"),
    (["info", "./no-such-model"], "error: model path './no-such-model' does not exist"),
])
def test_cli_prints_the_message_and_exits_2(args, message, tiny_dir, tmp_path):
    """The real executable, in a subprocess (relative paths, as users type them)."""
    r = _cli(*[a.format(tiny=tiny_dir("t5")) for a in args], cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr[-2000:])
    assert message in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert [x for x in r.stderr.splitlines() if x.startswith("error:")] == [r.stderr.strip()]  # one line


def test_cli_app_called_directly_raises_our_error():
    """typer's runner calls the app without main(): the error object arrives unprinted."""
    from typer.testing import CliRunner

    from crossllm.cli import app

    result = CliRunner().invoke(app, ["train", "--set", "train.lr=-1"])
    assert isinstance(result.exception, ConfigError) and "train.lr must be > 0" in str(result.exception)


# ----------------------------------------------------------------------------- properties

SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.sampled_from(["cmt", "t5", "paper", "train", "float32", "cpu", "nico", "translate", "1e-4"]))
KEYS_ANY = st.one_of(st.text(max_size=6), st.integers(-3, 3), st.booleans())  # YAML keys need not be text
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(KEYS_ANY, inner, max_size=4)),
                      max_leaves=8)


def _section(cls) -> st.SearchStrategy:
    """Dicts with a random subset of ``cls``'s keys (typed near-valid or random values) and
    sometimes an unknown key."""
    hints = typing.get_type_hints(cls)
    options = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            options[f.name] = _section(tp)
        else:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            near = {"int": st.integers(-3, 300), "float": st.floats(-2, 2), "bool": st.booleans()}
            kind = next((k for k in near if k in str(tp)), None)
            options[f.name] = st.one_of(st.just(default), VALUES, *([near[kind]] if kind else []))
    known = st.fixed_dictionaries({}, optional=options)
    return st.one_of(known, st.tuples(known, KEYS_ANY, VALUES).map(
        lambda t: {**t[0], t[1]: t[2]}), VALUES)


@given(data=_section(RunConfig))
def test_any_config_dict_is_a_valid_runconfig_or_a_configerror(data):
    try:
        cfg = from_dict(RunConfig, data).validate()
    except ConfigError as e:
        assert str(e)
        return
    assert isinstance(cfg, RunConfig)
    assert abs(sum(cfg.task.probabilities().values()) - 1) < 1e-6
    # a valid config survives the trip through YAML (what out/config.yaml stores)
    assert from_dict(RunConfig, yaml.safe_load(yaml.safe_dump(to_dict(cfg)))).validate() == cfg


KEYS = ["train.lr", "train.batch_size", "model.split", "task.signals", "train", "model.cmt.heads", "out",
        "data.source", "x.y", "", "train.lr.x"]


@given(overrides=st.lists(st.tuples(st.sampled_from(KEYS), st.text(max_size=12)).map("=".join), max_size=4))
def test_any_override_strings_give_a_valid_runconfig_or_a_configerror(overrides):
    try:
        assert isinstance(load_config(None, overrides), RunConfig)
    except ConfigError as e:
        assert str(e)


TOKENS = st.one_of(st.floats(width=32).map(repr), st.integers(-10**6, 10**6).map(str),
                   st.sampled_from(["nan", "inf", "-inf", "1e40", "abc", "#", "1,2", "0x1F", "1_0", "\t", "\x00"]),
                   st.text(max_size=3))
LINES = st.lists(TOKENS, max_size=12).map(" ".join)
CONTENT = st.one_of(st.lists(LINES, max_size=6).map("\n".join).map(str.encode), st.binary(max_size=64),
                    st.integers(1, 5).flatmap(lambda n: st.lists(st.lists(st.floats(-1e3, 1e3), min_size=n,
                                                                           max_size=n), min_size=1, max_size=4)
                                              .map(lambda rows: "\n".join(" ".join(map(repr, r)) for r in rows)
                                                   .encode())))
@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:  # module-scoped: hypothesis reruns the body, not the fixture
    return tmp_path_factory.mktemp("hypothesis")


@given(content=CONTENT, n_cols=st.integers(1, 5))
def test_any_matrix_file_loads_or_gives_a_dataerror(scratch, content, n_cols):
    from crossllm.data.clant import read_matrix

    path = scratch / "matrix.txt"
    path.write_bytes(content)
    try:
        arr = read_matrix(path, n_cols)
    except DataError as e:
        assert str(path) in str(e)  # names the file
        return
    assert arr.dtype == np.float32 and arr.ndim == 2 and arr.shape[1] == n_cols and len(arr) >= 1
    assert np.isfinite(arr).all()


@given(content=st.one_of(st.lists(st.text(max_size=10), max_size=6).map("\n".join).map(str.encode),
                         st.binary(max_size=40)))
def test_any_description_file_loads_or_gives_a_dataerror(scratch, content):
    from crossllm.data.clant import _read_descriptions

    path = scratch / "language.txt"
    path.write_bytes(content)
    try:
        lines = _read_descriptions(path)
    except DataError as e:
        assert str(path) in str(e)
        return
    assert len(lines) == 4 and all(line and line == line.strip() for line in lines)


# ----------------------------------------------------------------------------- docs/errors.md

if __name__ == "__main__":  # regenerate docs/errors.md from the messages the cases get
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    warnings.simplefilter("ignore")
    from crossllm.testing import build_tiny_llm

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        w = World(root / "cases", build_tiny_llm("t5", root / "tiny-t5"))
        w.root.mkdir()
        DOC.parent.mkdir(exist_ok=True)
        DOC.write_text(render([(c, run_case(c, w)) for c in CASES]))
    print(f"wrote {DOC} ({len(CASES)} cases)")
