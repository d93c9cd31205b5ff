"""What the chunk decoder reads of the command (``model.action.command_pool``): the last
token, the mean, or a learned attention over the prompt's tokens (issue 39: rephrased commands)."""
from __future__ import annotations

import pytest
import torch

from crossllm import load_config
from crossllm.action.command_pool import AttentionPool, pool_command
from crossllm.data import make_synthetic
from crossllm.errors import ConfigError
from crossllm.training.train import build


def _states():
    torch.manual_seed(0)
    states = torch.randn(2, 5, 8)
    mask = torch.tensor([[0, 1, 1, 1, 0], [1, 1, 1, 1, 1]], dtype=torch.bool)  # row 0: padded both sides
    return states, mask


def test_last_and_mean_read_only_the_prompt():
    states, mask = _states()
    assert torch.equal(pool_command(states, mask, "last")[0], states[0, 3])
    assert torch.equal(pool_command(states, mask, "last")[1], states[1, 4])
    torch.testing.assert_close(pool_command(states, mask, "mean")[0], states[0, 1:4].mean(0))


def test_the_attention_pool_starts_as_the_mean_and_ignores_padding():
    states, mask = _states()
    pool = AttentionPool(8)
    pool.fit(states, mask)
    z = (states - pool.token_mean) / pool.token_std
    torch.testing.assert_close(pool(states, mask)[0], z[0, 1:4].mean(0))  # zero score: the mean
    with torch.no_grad():
        pool.score.weight.normal_()
    base = pool(states, mask)
    padded = states.clone()
    padded[0, 0] += 100.0
    padded[0, 4] -= 100.0
    torch.testing.assert_close(pool(padded, mask), base)  # padding is never read
    weights = pool.weights(states, mask)
    assert weights[0, 0] == 0 and weights[0, 4] == 0
    torch.testing.assert_close(weights.sum(-1), torch.ones(2))
    assert not torch.allclose(weights[1], torch.full((5,), 0.2))  # a learned score moves the weights


@pytest.fixture(scope="module")
def attending(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "model.action.decoder=chunk",
                             "model.action.chunk_slots=3", "model.action.chunk_colours=6",
                             "model.action.chunk_verbs=4", "model.action.command_pool=attention",
                             "model.cmt.residual_init=random"])
    return build(cfg, dataset=make_synthetic(n_arrangements=4))


def test_the_attention_pool_is_fit_trained_and_saved(attending, tmp_path):
    from crossllm.model.factory import load_checkpoint
    dataset, model, task = attending
    pool = model.command_pool
    assert not torch.equal(pool.token_std, torch.ones_like(pool.token_std))  # fit on the training commands
    assert torch.equal(model.action_decoder.command_std, torch.ones_like(model.action_decoder.command_std))
    with torch.no_grad():
        pool.score.weight.normal_(std=0.5)  # as if trained: a round trip must keep what it reads
    batch = task.batch("execute", "train", list(range(4)), torch.Generator().manual_seed(0))
    total, _ = task.loss(batch)
    model.zero_grad()
    total.backward()
    assert pool.score.weight.grad.abs().sum() > 0  # the execute loss trains which tokens are read
    model.eval()
    commands = ["push red", "Would you please push the red cube"]
    first = [(s.joints[:1], s.vision[:1]) for s in dataset.split("test")[:2]]
    before = model.execute(commands, first)
    model.save_pretrained(tmp_path / "ckpt")
    loaded = load_checkpoint(tmp_path / "ckpt").eval()
    for a, b in zip(before, loaded.execute(commands, first)):
        assert a.shape == b.shape and torch.allclose(torch.as_tensor(a), torch.as_tensor(b), atol=1e-5)


def test_an_unknown_pool_names_the_valid_ones(tiny_dir):
    with pytest.raises(ConfigError, match="last, mean, attention"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.command_pool=max"])


@pytest.mark.parametrize("family", ["llama", "t5"])
def test_a_command_layer_pools_that_blocks_frozen_states_once_per_prompt(tiny_dir, family):
    cfg = load_config(None, [f"model.llm={tiny_dir(family)}", "data.source=synthetic", "model.action.decoder=chunk",
                             "model.action.chunk_slots=3", "model.action.chunk_colours=6",
                             "model.action.chunk_verbs=4", "model.action.command_pool=mean",
                             "model.action.command_layer=1", "model.cmt.residual_init=random"])
    _, model, _ = build(cfg, dataset=make_synthetic(n_arrangements=4))
    model.eval()
    prompts = ["execute: shove the mauve one", "execute: Would you please pull the blue cube"]  # not training's
    kept = len(model._command_states._kept)  # the training commands, met when their statistics were fit
    for left_pad in (False, True):
        text = model.tokenize(prompts, left_pad=left_pad)
        got = model.command_state(None, text)
        hf = model.llm.get_encoder() if model.is_encoder_decoder else model.llm.model
        with torch.no_grad():
            states = hf(input_ids=text.input_ids, attention_mask=text.attention_mask, output_hidden_states=True).hidden_states[1]
        m = text.prompt_mask.unsqueeze(-1).float()
        torch.testing.assert_close(got, (states * m).sum(1) / m.sum(1), atol=1e-5, rtol=1e-4)  # HF's block 1
    assert len(model._command_states._kept) == kept + 2  # each prompt ran once, whatever its padding
    with pytest.raises(ConfigError, match=r"command_layer=9 is out of range .* blocks 1\.\.\d"):
        build(load_config(None, [f"model.llm={tiny_dir(family)}", "data.source=synthetic",
                                 "model.action.decoder=chunk", "model.action.command_pool=mean",
                                 "model.action.command_layer=9"]), dataset=make_synthetic(n_arrangements=4))


def test_a_command_layer_needs_a_pool_without_weights(tiny_dir):
    with pytest.raises(ConfigError, match="action.command_layer needs action.decoder: chunk and action.command_pool"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.decoder=chunk",
                           "model.action.command_pool=attention", "model.action.command_layer=1"])
