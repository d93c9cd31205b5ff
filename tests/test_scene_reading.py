"""The scene reading that makes execute and describe compose (issue 41): the pointer matches
the command's colour to the colour read at each position, the chunk reads the command only as
a verb, and describe's colour is the one read where the joints went. Each of these is what
lets a held-out (colour, position) pair work; a decoder that binds colours to positions must
fail the same test."""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from crossllm import load_config
from crossllm.action.chunk import ChunkDecoder
from crossllm.data import make_synthetic
from crossllm.data.normalize import fit_normalizers
from crossllm.data.splits import apply_split_scheme
from crossllm.errors import ConfigError
from crossllm.evaluation.judge import SampleContext
from crossllm.evaluation.signals_eval import make_judge
from crossllm.action.scene_token import SceneToken
from crossllm.tasks.base import masked_mse, readout_losses
from crossllm.tasks.signals import signal_action
from crossllm.training.train import build

HORIZON = 85


def _train_chunk(dataset, steps: int, reader: bool, seed: int = 0) -> float:
    """A chunk decoder alone, its context the command as one-hot verb and colour (what the
    CMT's pooled output stands in for), trained on execute; returns action-right on test."""
    torch.manual_seed(seed)
    norms = fit_normalizers(dataset, vision_scaling="standard", vision_gain=6.0)
    model = SimpleNamespace(normalizers=SimpleNamespace(joints=norms["joints"], vision=norms["vision"]),
                            config=SimpleNamespace(action=SimpleNamespace(output_horizon=lambda: HORIZON)))
    verbs = sorted({s.verb for s in dataset.samples})
    colours = sorted({s.colour for s in dataset.samples})
    palette = sorted({c for s in dataset.samples for c in s.arrangement})

    def contexts(samples):
        c = torch.zeros(len(samples), len(verbs) + len(colours))
        for i, s in enumerate(samples):
            c[i, verbs.index(s.verb)] = c[i, len(verbs) + colours.index(s.colour)] = 1
        return c

    dec = ChunkDecoder(len(verbs) + len(colours), 30, 10, HORIZON, slots=3,
                       colours=len(palette) if reader else 0, verbs=len(verbs) if reader else 0)
    opt = torch.optim.AdamW(dec.parameters(), lr=3e-3, weight_decay=0.0)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1, (s + 1) / 50) * 0.5 * (1 + math.cos(math.pi * s / steps)))
    train, test = dataset.split("train"), dataset.split("test")
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        batch = [train[i] for i in rng.choice(len(train), 16, replace=False)]
        action, target = signal_action(model, "execute", batch, protocol="scene")
        pred, readout = dec(contexts(batch), action.first_joints, action.decoder_vision, action.output_steps,
                            return_readout=True)
        targets = SimpleNamespace(pointer_target=torch.tensor([s.position_index for s in batch]),
                                  scene_target=torch.tensor([[palette.index(c) for c in s.arrangement] for s in batch]),
                                  verb_target=torch.tensor([verbs.index(s.verb) for s in batch]))
        loss = masked_mse(pred, target, action.output_mask[:, 1:])
        for _, part in readout_losses(readout, targets):
            loss = loss + 0.1 * part
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    judge, _ = make_judge(dataset)
    with torch.no_grad():
        action, _ = signal_action(model, "execute", test, protocol="scene")
        pred = dec(contexts(test), action.first_joints, action.decoder_vision, action.output_steps)
        traj = torch.cat([action.first_joints[:, None], pred], 1).numpy()
    return float(np.mean([judge.judge(norms["joints"].inverse(t), SampleContext(s.action)).action_ok
                          for t, s in zip(traj, test)]))


def test_a_colour_reading_pointer_composes_where_a_position_binding_fails():
    comp = apply_split_scheme(make_synthetic(), "compositional")
    assert _train_chunk(comp, 300, reader=True) >= 0.9
    assert _train_chunk(comp, 300, reader=False) <= 0.5  # the same steps, keys read from the scene embedding


def test_the_pointer_keys_are_the_same_map_at_every_position():
    torch.manual_seed(0)
    dec = ChunkDecoder(8, 30, 10, horizon=12, slots=3, colours=6, verbs=4)
    ctx, j0, v = torch.randn(4, 8), torch.rand(4, 10) * 2 - 1, torch.randn(4, 12, 30)
    scene = torch.randn(4, 3, 6) * 3
    dec.read_scene = lambda vision0: scene  # the reader's colours, as given
    _, readout = dec(ctx, j0, v, 11, return_readout=True)
    swapped = scene[:, [2, 1, 0]]
    dec.read_scene = lambda vision0: swapped
    _, moved = dec(ctx, j0, v, 11, return_readout=True)
    # the same colours at other positions: the pointer follows them, there is no position prior
    torch.testing.assert_close(moved.pointer, readout.pointer[:, [2, 1, 0]])


def test_the_chunk_reads_the_command_only_as_its_verb():
    torch.manual_seed(0)
    j0, v = torch.rand(2, 10) * 2 - 1, torch.randn(2, 12, 30)
    ctx = torch.randn(2, 8)
    ctx2 = ctx + torch.randn(2, 8)
    blind = ChunkDecoder(8, 30, 10, horizon=12, slots=3, colours=6)
    assert not torch.allclose(blind(ctx, j0, v, 11), blind(ctx2, j0, v, 11))
    dec = ChunkDecoder(8, 30, 10, horizon=12, slots=3, colours=6, verbs=4)
    with torch.no_grad():  # every command names verb 1 and points at no cube in particular
        dec.verb_head.weight.zero_()
        dec.verb_head.bias.copy_(torch.tensor([0.0, 9.0, 0.0, 0.0]))
        dec.slot_query.weight.zero_()
        dec.slot_query.bias.zero_()
    torch.testing.assert_close(dec(ctx, j0, v, 11), dec(ctx2, j0, v, 11))


def test_an_argmax_choice_draws_the_chosen_motion_however_sure_the_heads_are():
    torch.manual_seed(0)
    j0, v = torch.rand(3, 10) * 2 - 1, torch.randn(3, 12, 30)
    ctx = torch.randn(3, 8)
    soft = ChunkDecoder(8, 30, 10, horizon=12, slots=3, colours=6, verbs=4)
    hard = ChunkDecoder(8, 30, 10, horizon=12, slots=3, colours=6, verbs=4, choice="argmax")
    hard.load_state_dict(soft.state_dict())
    soft.eval(), hard.eval()
    _, readout = hard(ctx, j0, v, 11, return_readout=True)
    chosen = (readout.pointer.argmax(-1), readout.verb.argmax(-1))
    # a command the heads are less sure of, with the same choices: the same trajectory
    with torch.no_grad():
        for head in (hard.verb_head, hard.slot_query, soft.verb_head, soft.slot_query):
            head.weight.mul_(0.3), head.bias.mul_(0.3)
    _, unsure = hard(ctx, j0, v, 11, return_readout=True)
    assert torch.equal(unsure.pointer.argmax(-1), chosen[0]) and torch.equal(unsure.verb.argmax(-1), chosen[1])
    taught = hard(ctx, j0, v, 11, teacher=chosen)
    torch.testing.assert_close(hard(ctx, j0, v, 11), taught)
    # the softmax blends the motions of the slots and verbs it is unsure of
    assert (soft(ctx, j0, v, 11) - taught).abs().max() > 1e-3
    # in training both read the softmax (the choice is an inference rule)
    hard.train(), soft.train()
    torch.testing.assert_close(hard(ctx, j0, v, 11), soft(ctx, j0, v, 11))


def test_a_linear_chunk_output_cannot_saturate_and_stays_in_range_at_inference():
    torch.manual_seed(0)
    j0, v, ctx = torch.rand(2, 10) * 2 - 1, torch.randn(2, 12, 30), torch.randn(2, 8)
    grads = {}
    for output in ("tanh", "linear"):
        dec = ChunkDecoder(8, 30, 10, horizon=12, output=output)
        with torch.no_grad():  # a sum grown large early in training: every joint far past its bound
            dec.out.weight.zero_()
            dec.out.bias.fill_(8.0)
        dec(ctx, j0, v, 11).pow(2).mean().backward()  # the target: the middle of the range
        grads[output] = float(dec.out.bias.grad.abs().max())
        if output == "linear":
            with torch.no_grad():
                torch.testing.assert_close(dec(ctx, j0, v, 11), j0[:, None].expand(2, 11, 10) + 8.0)
                dec.eval()
                assert torch.equal(dec(ctx, j0, v, 11), torch.ones(2, 11, 10))  # clipped to the data's range
    # the tanh's gradient has vanished, so that joint stays at its bound; the linear sum's has not
    assert grads["tanh"] < 1e-5 and grads["linear"] > 0.1


def test_the_scene_token_is_the_colour_read_where_the_joints_went():
    torch.manual_seed(0)
    token = SceneToken(vision_dim=3, joint_dim=2, slots=3, colours=4, width=5)
    features = torch.randn(2, 6, 5)
    lengths = torch.tensor([6, 4])
    scene = torch.full((2, 3, 4), -20.0)
    scene[:, :, 0] = 20.0  # colour 0 at every position
    out, moved = token(features, lengths, scene)
    assert moved.shape == (2, 3)
    torch.testing.assert_close(out, token.embed(torch.tensor([[1.0, 0, 0, 0]] * 2)), atol=1e-5, rtol=0)
    later = features.clone()
    later[:, 1:, :3] = torch.randn(2, 5, 3)  # later vision: the moved-cube head reads joints only
    torch.testing.assert_close(token.moved_logits(later, lengths), moved)
    assert torch.equal(token.blind(features)[..., :3], torch.zeros(2, 6, 3))


@pytest.fixture(scope="module")
def reading(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "model.action.decoder=chunk",
                             "model.action.chunk_slots=3", "model.action.chunk_colours=6",
                             "model.action.chunk_verbs=4", "model.action.scene_token=true",
                             "task.describe_action=trajectory", "model.cmt.residual_init=random"])
    return build(cfg, dataset=make_synthetic(n_arrangements=4))


def test_each_readout_is_supervised_by_the_data(reading):
    dataset, model, task = reading
    train = dataset.split("train")
    palette = sorted({c for s in dataset.samples for c in s.arrangement})
    ex = task.batch("execute", "train", list(range(4)), torch.Generator().manual_seed(0))
    assert ex.scene_target.tolist() == [[palette.index(c) for c in train[i].arrangement] for i in range(4)]
    assert ex.moved_target is None  # one frame: nothing has moved yet
    de = task.batch("describe", "train", list(range(4)), torch.Generator().manual_seed(0))
    assert de.moved_target.tolist() == [train[i].position_index for i in range(4)]
    for batch, parts in ((ex, {"pointer", "scene", "verb"}), (de, {"pointer", "scene", "verb", "moved"})):
        total, logs = task.loss(batch)
        assert parts <= set(logs) and all(logs[p] > 0 for p in parts)
        model.zero_grad()
        total.backward()
        assert model.action_decoder.reader.weight.grad.abs().sum() > 0
    assert model.scene_token.moved[0].weight.grad.abs().sum() > 0  # describe's "which cube moved"


def test_with_a_scene_token_describe_reads_vision_at_the_first_frame_only(reading):
    dataset, model, task = reading
    model.eval()
    sample = dataset.split("test")[0]
    batch = task.batch("describe", "test", [0], None)
    text = model.tokenize(batch.prompts)
    with torch.no_grad():
        base = model(text, batch.action, logits=True, joints=False).logits
        later = batch.action.features.clone()
        later[:, 1:, :30] += torch.randn_like(later[:, 1:, :30])
        moved = model(text, dataclasses.replace(batch.action, features=later), logits=True, joints=False).logits
        torch.testing.assert_close(moved, base)  # the encoder is blind to vision
        first = batch.action.features.clone()
        first[:, 0, :30] = torch.randn(30) * 5
        other = model(text, dataclasses.replace(batch.action, features=first), logits=True, joints=False).logits
    assert not torch.allclose(other, base)  # the first frame's colours reach it through the token
    assert len(sample.arrangement) == 3


def test_scene_reading_config_is_checked(tiny_dir):
    with pytest.raises(ConfigError, match="action.chunk_colours = 6 needs action.chunk_slots > 0"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.chunk_colours=6"])
    with pytest.raises(ConfigError, match="action.scene_token needs action.decoder: chunk"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.scene_token=true"])
    with pytest.raises(ConfigError, match="action.chunk_choice must be one of soft, argmax, got 'max'"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.chunk_choice=max"])
    with pytest.raises(ConfigError, match="action.chunk_output must be one of tanh, linear, got 'relu'"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.chunk_output=relu"])
    with pytest.raises(ConfigError, match="action.chunk_verbs must be an integer >= 0"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.chunk_verbs=-2"])


def test_with_observed_context_only_one_frame_reaches_the_chunk_without_the_cmt(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "model.action.decoder=chunk",
                             "model.action.chunk_slots=3", "model.action.chunk_colours=6", "model.action.chunk_verbs=4",
                             "model.action.command_pool=mean", "model.action.chunk_context=change",
                             "model.cmt.null_baseline=true", "model.action.observed_context_only=true",
                             "model.cmt.residual_init=random"])
    _, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    model.eval()
    batches = {s: task.batch(s, "test", [0, 1], None) for s in ("execute", "repeat_action")}

    def trajectories():
        with torch.no_grad():
            return {s: model(model.tokenize(b.prompts), b.action, logits=False).joints for s, b in batches.items()}

    base = trajectories()
    with torch.no_grad():
        for p in model.cmt.parameters():
            p.add_(torch.randn_like(p))
    other = trajectories()
    torch.testing.assert_close(other["execute"], base["execute"])  # one frame: the command's state alone
    assert not torch.allclose(other["repeat_action"], base["repeat_action"])  # an observed motion: the CMT too
    changed = dataclasses.replace(batches["execute"], prompts=["execute: push the violet cube"] * 2)
    with torch.no_grad():
        said = model(model.tokenize(changed.prompts), changed.action, logits=False).joints
    assert not torch.allclose(said, base["execute"])  # and the command still decides
