"""Model cards and the Hub: the card's content, the evaluation section, a push and a load by
repo id through a local stand-in for the Hub, and the offline errors."""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from crossllm import CrossModel
from crossllm.training import card as card_mod
from crossllm.training.checkpoint import add_evaluation, verify
from crossllm.errors import ModelLoadError


@pytest.fixture()
def tiny_model(tiny_dir):
    torch.manual_seed(0)
    return CrossModel.from_pretrained(str(tiny_dir("llama")), split=1)


def _front_matter(text: str) -> dict:
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n")[1])


def test_every_checkpoint_carries_a_model_card(tiny_model, tiny_dir, tmp_path):
    path = tiny_model.save_pretrained(tmp_path / "ckpt")
    card = (path / "README.md").read_text()
    front = _front_matter(card)
    assert front["library_name"] == "crossllm"
    assert "base_model" not in front  # a local path is no Hub model page
    assert f"A frozen `{tiny_dir('llama')}`" in card
    meta = {**json.loads((path / "crossllm_config.json").read_text())}
    meta["base"]["name"] = "smollm2-135m-instruct"
    assert _front_matter(card_mod.model_card(meta))["base_model"] == "HuggingFaceTB/SmolLM2-135M-Instruct"
    meta["base"]["name"] = "google/flan-t5-small"
    assert _front_matter(card_mod.model_card(meta))["base_model"] == "google/flan-t5-small"
    assert "cmt" in front["tags"] and "split-1" in front["tags"]
    assert "datasets" not in front  # saved outside a training run: the data set is not known
    trainable = sum(p.numel() for p in tiny_model.parameters() if p.requires_grad)
    assert f"{trainable:,}" in card and "after block 1 of" in card and "`cmt`" in card
    verify(path)  # the card is not part of the weights' manifest


def _trained_card(tiny_dir, out: Path, source: str) -> tuple[dict, str]:
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", f"data.source={source}", "train.max_steps=1",
                             "train.batch_size=8", f"out={out}", "train.device=cpu", "model.action.hidden=32",
                             "model.cmt.ff=64"])
    final = Trainer(cfg, progress=False).fit().final_checkpoint
    card = (final / "README.md").read_text()
    return _front_matter(card), card


def test_a_run_on_a_clant_folder_names_clant_never_the_folder(tiny_dir, tmp_path):
    """--data DIR: the Hub reads ``datasets:`` as data set ids, so the card names the data set
    that folder held (CLANT), and the folder's path appears nowhere in the front matter."""
    from crossllm.data import make_synthetic, write_clant_layout

    folder = write_clant_layout(make_synthetic(seed=0, n_arrangements=4), tmp_path / "my-data" / "CLANT")
    front, card = _trained_card(tiny_dir, tmp_path / "run", str(folder))
    assert front["datasets"] == ["CLANT"]
    assert str(folder) not in card.split("---\n")[1]


def test_a_run_on_synthetic_data_lists_no_data_set(tiny_dir, tmp_path, monkeypatch):
    """data.source=auto on a machine without CLANT trains on the synthetic set: no data set of
    the Hub's, so none is listed (the card said CLANT)."""
    monkeypatch.delenv("CROSSLLM_DATA", raising=False)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path / "empty-cache"))
    with pytest.warns(UserWarning, match="using the synthetic data set"):
        front, card = _trained_card(tiny_dir, tmp_path / "run", "auto")
    assert "datasets" not in front
    assert "data `synthetic`" in card  # the body says which


def test_the_card_of_an_older_checkpoint_names_clant_only_where_its_source_did(tiny_model, tmp_path):
    """A checkpoint from before the trainer recorded its data set has only data.source."""
    meta = json.loads((tiny_model.save_pretrained(tmp_path / "ckpt") / "crossllm_config.json").read_text())
    for source, datasets in [(None, ["CLANT"]), ("clant", ["CLANT"]), ("synthetic", None), ("auto", None),
                             (str(tmp_path / "some" / "folder"), None)]:
        front = _front_matter(card_mod.model_card({**meta, "run": {"data": {"source": source}}}))
        assert front.get("datasets") == datasets, source
    for name, datasets in [("clant", ["CLANT"]), ("clant-compositional", ["CLANT"]), ("synthetic", None),
                           ("shaped-synthetic", None), (None, None)]:
        front = _front_matter(card_mod.model_card({**meta, "run": {"data": {"source": "clant"}},
                                                   "dataset": {"name": name}}))
        assert front.get("datasets") == datasets, name


def test_eval_metrics_go_into_the_card_and_replace_earlier_ones(tiny_model, tmp_path):
    path = tiny_model.save_pretrained(tmp_path / "ckpt")
    add_evaluation(path, "| metric | value |\n|---|---:|\n| describe | 12.5 |")
    add_evaluation(path, "| metric | value |\n|---|---:|\n| describe | 97.5 |")
    card = (path / "README.md").read_text()
    assert "97.5" in card and "12.5" not in card and "Not evaluated yet" not in card
    assert card.count(card_mod.EVAL_BEGIN) == card.count(card_mod.EVAL_END) == 1
    verify(path)
    (path / "README.md").unlink()  # a checkpoint from before cards: eval writes one
    add_evaluation(path, "| describe | 50.0 |")
    assert "50.0" in (path / "README.md").read_text()
    assert _front_matter((path / "README.md").read_text())["library_name"] == "crossllm"


class _LocalHub:
    """What push_to_hub and from_pretrained(repo_id) call of huggingface_hub, on a folder."""

    def __init__(self, root: Path, monkeypatch):
        import huggingface_hub

        from crossllm.model import loading

        self.root = root
        hub = self

        class Api:
            def __init__(self, token=None):
                pass

            def create_repo(self, repo_id, private=None, exist_ok=False):
                (hub.root / repo_id).mkdir(parents=True, exist_ok=exist_ok)

            def upload_folder(self, repo_id, folder_path, revision=None, commit_message=""):
                shutil.copytree(folder_path, hub.root / repo_id, dirs_exist_ok=True)
                return type("Commit", (), {"commit_url": f"local://{repo_id}"})()

        def hf_hub_download(repo_id, filename, revision=None, local_files_only=False):
            from huggingface_hub.errors import RepositoryNotFoundError

            f = hub.root / repo_id / filename
            if not f.is_file():
                raise RepositoryNotFoundError(f"{repo_id} not found")
            return str(f)

        def snapshot_download(repo_id, revision=None, local_files_only=False, ignore_patterns=None):
            return str(hub.root / repo_id)

        monkeypatch.setattr(huggingface_hub, "HfApi", Api)
        monkeypatch.setattr(huggingface_hub, "hf_hub_download", hf_hub_download)
        monkeypatch.setattr(huggingface_hub, "snapshot_download", snapshot_download)
        monkeypatch.setattr(loading, "hub_reachable", lambda timeout=3.0: True)


def test_push_to_hub_and_load_by_repo_id(tiny_model, tmp_path, monkeypatch):
    with torch.no_grad():  # weights that differ from a fresh model's
        for p in tiny_model.parameters():
            if p.requires_grad:
                p.add_(0.01 * torch.randn_like(p))
    hub = _LocalHub(tmp_path / "hub", monkeypatch)
    assert tiny_model.push_to_hub("someone/tiny-crossllm") == "local://someone/tiny-crossllm"
    pushed = hub.root / "someone" / "tiny-crossllm"
    assert 'CrossModel.from_pretrained("someone/tiny-crossllm")' in (pushed / "README.md").read_text()
    assert not (pushed / "training_state.safetensors").exists()
    loaded = CrossModel.from_pretrained("someone/tiny-crossllm")
    act = [(np.tile(np.asarray(tiny_model.config.action.rest_pose), (5, 1)), np.ones((5, 30)))]
    np.testing.assert_array_equal(loaded.act(["execute: push red"], act)[0], tiny_model.act(["execute: push red"], act)[0])
    prompts = ["describe:", "repeat language: pull blue"]
    assert loaded.generate_text(prompts, max_new_tokens=5) == tiny_model.generate_text(prompts, max_new_tokens=5)


def test_offline_push_and_load_fail_fast_and_say_why(tiny_model, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    t0 = time.time()
    with pytest.raises(ModelLoadError, match="cannot push to 'someone/tiny': the Hugging Face Hub cannot be reached"):
        tiny_model.push_to_hub("someone/tiny")
    with pytest.raises(ModelLoadError, match="is not in the local Hugging Face cache and the hub cannot be reached"):
        CrossModel.from_pretrained("someone/not-cached-crossllm")
    assert time.time() - t0 < 30
    with pytest.raises(ValueError, match="repo_id must look like 'owner/name'"):
        tiny_model.push_to_hub("no-owner")
