"""The scene protocol (issue 39): execute sees the command and the first frame, nothing later.

On tiny random models: what reaches the model, the public call, the step-wise policy, and
an evaluation that a command-blind model cannot pass.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from crossllm import ScenePolicy, load_config
from crossllm.action.chunk import ChunkDecoder
from crossllm.data import make_synthetic
from crossllm.errors import ConfigError
from crossllm.evaluation.judge import expected_action
from crossllm.evaluation.sensitivity import command_sensitivity
from crossllm.evaluation.signals_eval import make_judge, reference_trajectories
from crossllm.action.scene import held_to
from crossllm.tasks.signals import signal_action
from crossllm.training.train import build


@pytest.fixture(scope="module", params=["chunk", "lstm"])
def scene(request, tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic",
                             f"model.action.decoder={request.param}"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    model.eval()
    return dataset, model, task


def _later_changed(sample, length: int | None = None, seed: int = 0):
    """The sample with every frame after t = 0 replaced (and, given ``length``, another length)."""
    rng = np.random.default_rng(seed)
    n = length or len(sample.joints)
    joints = np.concatenate([sample.joints[:1], sample.joints[:1] + rng.normal(0, 20, (n - 1, sample.joints.shape[1]))])
    vision = np.concatenate([sample.vision[:1], rng.normal(0, 1, (n - 1, sample.vision.shape[1]))])
    return dataclasses.replace(sample, joints=joints.astype(np.float32), vision=vision.astype(np.float32))


def test_the_default_protocol_is_the_scene_and_the_horizon_the_longest_action(scene):
    dataset, model, task = scene
    assert task.cfg.task.protocol == "scene"
    assert model.config.action.horizon == max(len(s.joints) for s in dataset.split("train")) == 85


def test_nothing_after_the_first_frame_reaches_execute(scene):
    """Later vision, later joints and the recording's length: the output is exactly equal."""
    dataset, model, _ = scene
    samples = dataset.split("test")[:4]
    changed = [_later_changed(s, length=40 if len(s.joints) != 40 else 85, seed=i) for i, s in enumerate(samples)]
    prompts = [f"execute: {s.descriptions[0]}" for s in samples]
    a, target = signal_action(model, "execute", samples, protocol="scene")
    b, _ = signal_action(model, "execute", changed, protocol="scene")
    for name in ("features", "lengths", "decoder_vision", "first_joints", "output_lengths"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert (a.lengths == 1).all() and (a.out_lengths == 85).all()
    out_a, out_b = model.act(prompts, actions=a), model.act(prompts, actions=b)
    for x, y in zip(out_a, out_b):
        assert x.shape == (85, 10)
        np.testing.assert_array_equal(x, y)
    # the target is the recording, held at its final pose to the horizon
    j = model.normalizers.joints.transform(samples[0].joints)
    np.testing.assert_allclose(target[0].numpy(), held_to([j], 85)[0, 1:], atol=1e-6)


def test_the_command_changes_the_trajectory(scene):
    dataset, model, _ = scene
    s = dataset.split("test")[0]
    obs = [(s.joints[0], s.vision[0])] * 2
    push, pull = model.execute(["push red", "pull blue"], obs)
    assert np.abs(push - pull).max() > 1e-4
    np.testing.assert_allclose(push[0], s.joints[0], atol=1e-3)  # it starts where the arm is


def test_execute_is_act_on_the_task_batch(scene):
    """The public call builds exactly the inputs training and evaluation use."""
    dataset, model, task = scene
    idx = [0, 3, 7]
    batch = task.batch("execute", "test", idx, None, variant=0)
    samples = [dataset.split("test")[i] for i in idx]
    commands = [p.split(":", 1)[1].strip() for p in batch.prompts]
    got = model.execute(commands, [{"joints": s.joints[0], "vision": s.vision[0]} for s in samples])
    want = model.act(batch.prompts, actions=batch.action)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-5)
    lerobot = model.execute(commands[:1], [{"observation.state": samples[0].joints[0][None],
                                            "observation.environment_state": samples[0].vision[0]}])
    np.testing.assert_allclose(lerobot[0], got[0], atol=1e-5)


def test_a_recording_is_not_an_observation(scene):
    dataset, model, _ = scene
    s = dataset.split("test")[0]
    with pytest.raises(ValueError, match=r"joints must be one frame of shape \(10,\) or \(1, 10\), got \(60, 10\)"):
        model.execute(["push red"], [(s.joints, s.vision[0])])
    with pytest.raises(ValueError, match="needs the keys 'joints' and 'vision'"):
        model.execute(["push red"], [{"state": s.joints[0]}])
    with pytest.raises(ValueError, match="2 commands but 1 observations"):
        model.execute(["push red", "pull red"], [(s.joints[0], s.vision[0])])
    with pytest.raises(ValueError, match="non-finite"):
        model.execute(["push red"], [(np.full(10, np.nan), s.vision[0])])


def test_policy_replays_the_chunk_and_replans(scene):
    dataset, model, _ = scene
    s = dataset.split("test")[0]
    obs = (s.joints[0], s.vision[0])
    chunk = model.execute(["push red"], [obs])[0]
    policy = ScenePolicy(model, "push red")
    # later observations are not read while the plan lasts
    steps = [policy.select_action((s.joints[min(t, 59)], s.vision[min(t, 59)]) if t else obs) for t in range(90)]
    np.testing.assert_array_equal(np.stack(steps[:84]), chunk[1:])
    np.testing.assert_array_equal(np.stack(steps[84:]), np.repeat(chunk[-1:], 6, 0))  # the final pose, held
    assert policy.plans == 1
    policy.reset()
    assert policy.chunk is None
    replanning = ScenePolicy(model, "push red", replan_every=10)
    steps = [replanning.select_action(obs) for _ in range(25)]
    assert replanning.plans == 3
    np.testing.assert_array_equal(np.stack(steps[:10]), chunk[1:11])
    np.testing.assert_array_equal(np.stack(steps[10:20]), chunk[1:11])  # same scene: the same plan again
    with pytest.raises(ValueError, match="replan_every must be None or an int >= 1"):
        ScenePolicy(model, "push red", replan_every=0)


class _ScriptedModel:
    """A stand-in with ``act``: finds each row's sample by its first frame and returns a
    reference trajectory, either the commanded cube's action in that scene (``follows``)
    or the sample's own action whatever the command (blind)."""

    def __init__(self, model, samples, follows: bool):
        self.model, self.samples, self.follows = model, samples, follows
        self.refs = reference_trajectories(type("D", (), {"samples": samples})())
        self.frames = torch.stack([torch.as_tensor(model.normalizers.vision.transform(s.vision[:1])[0])
                                   for s in samples])

    def __getattr__(self, name):
        return getattr(self.model, name)

    def act(self, prompts, actions=None):
        out = []
        for prompt, frame in zip(prompts, actions.decoder_vision[:, 0]):
            s = self.samples[int(torch.cdist(frame[None], self.frames).argmin())]
            words = prompt.split(":", 1)[1].split()
            code = expected_action("-".join(words[:-1]), words[-1], s.arrangement) if self.follows else s.action
            out.append(held_to([self.refs[code]], 85)[0])
        return out


def test_command_following_fails_a_blind_model(scene):
    dataset, model, task = scene
    judge, why = make_judge(dataset)
    assert judge is not None, why
    test = dataset.split("test")
    idx = list(range(len(test)))
    rng = (-180.0, 180.0)
    follows = command_sensitivity(_ScriptedModel(model, list(test), True), task, "test", idx, 8, rng, judge=judge)
    blind = command_sensitivity(_ScriptedModel(model, list(test), False), task, "test", idx, 8, rng, judge=judge)
    assert follows["n"] == blind["n"] >= len(idx) // 2
    assert follows["command_following"] == 1.0
    assert blind["command_following"] == 0.0


def test_chunk_decoder_config_and_limits(tiny_dir):
    with pytest.raises(ConfigError, match="action.decoder must be one of lstm, chunk, got 'gru'"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.decoder=gru"])
    with pytest.raises(ConfigError, match="task.protocol"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "task.protocol=video"])
    dec = ChunkDecoder(8, 30, 10, horizon=20)
    ctx, j0, v = torch.randn(2, 8), torch.rand(2, 10) * 2 - 1, torch.randn(2, 20, 30)
    out = dec(ctx, j0, v, 19)
    assert out.shape == (2, 19, 10) and out.abs().max() < 1
    torch.testing.assert_close(dec(ctx, j0, v, 7), out[:, :7])  # fewer steps: a prefix
    v2 = v.clone()
    v2[:, 1:] = torch.randn(2, 19, 30)
    torch.testing.assert_close(dec(ctx, j0, v2, 19), out)  # reads the first frame only
    with pytest.raises(ValueError, match="predicts 19 steps after the first"):
        dec(ctx, j0, v, 20)


def _readme_block(heading_text: str) -> str:
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = text.index(heading_text)
    block = text[text.index("```python\n", start) + len("```python\n"):]
    return block[:block.index("```")]


def test_the_readme_execute_example_runs_as_written(tiny_dir, tmp_path, monkeypatch):
    """The README's execute example, verbatim, on a tiny checkpoint where it expects one."""
    from crossllm.training.train import train

    from pathlib import Path

    quickstart = Path(__file__).resolve().parents[1] / "configs" / "quickstart.yaml"
    cfg = load_config(quickstart, [f"model.llm={tiny_dir('llama')}", "model.split=2", "data.source=synthetic",
                                     "train.max_steps=2", "train.batch_size=4", "train.log_every=1",
                                     f"out={tmp_path / 'runs' / 'quickstart'}"])
    train(cfg, progress=False)
    monkeypatch.chdir(tmp_path)
    code = _readme_block("Executing a command in a scene")
    assert 'CrossModel.from_pretrained("runs/quickstart/final")' in code
    env: dict = {}
    exec(compile(code, "README.md", "exec"), env)
    assert env["trajectory"].shape == (85, 10)
    np.testing.assert_allclose(env["trajectory"][0], env["joints"], atol=1e-3)
    np.testing.assert_array_equal(env["next_joints"], env["trajectory"][1])


def test_the_pointer_is_supervised_by_the_cube_the_demonstration_moved(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic",
                             "model.action.decoder=chunk", "model.action.chunk_slots=3"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    train = dataset.split("train")
    batch = task.batch("execute", "train", list(range(6)), torch.Generator().manual_seed(0))
    assert batch.pointer_target.tolist() == [train[i].position_index for i in range(6)]
    assert task.batch("translate", "train", [0, 1], None).pointer_target is None
    total, logs = task.loss(batch)
    assert logs["pointer"] > 0 and float(total.detach()) > logs["action"]
    total.backward()  # the pointer's cross-entropy reaches its query and keys
    assert model.action_decoder.slot_query.weight.grad.abs().sum() > 0
    assert model.action_decoder.slot_keys.weight.grad.abs().sum() > 0

    few = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic",
                             "model.action.decoder=chunk", "model.action.chunk_slots=2"])
    _, _, task2 = build(few, dataset=dataset)
    right = [i for i, s in enumerate(train) if s.position_index == 2][:2]
    with pytest.raises(ValueError, match=r"scene position 2 \(counting from 0\), but model.action.chunk_slots is 2"):
        task2.loss(task2.batch("execute", "train", right, None))
    with pytest.raises(ConfigError, match="action.chunk_slots must be an integer >= 0"):
        load_config(None, [f"model.llm={tiny_dir('llama')}", "model.action.chunk_slots=-1"])


def test_with_slots_the_scene_reaches_the_chunk_only_through_the_pointer():
    torch.manual_seed(0)
    dec = ChunkDecoder(8, 30, 10, horizon=12, slots=3)
    ctx, j0 = torch.randn(4, 8), torch.rand(4, 10) * 2 - 1
    v, other = torch.randn(4, 12, 30), torch.randn(4, 12, 30)
    out, readout = dec(ctx, j0, v, 11, return_readout=True)
    assert readout.pointer.shape == (4, 3) and readout.scene is None and readout.verb is None
    assert not torch.allclose(dec(ctx, j0, other, 11), out)  # another scene: another cube
    with torch.no_grad():  # a pointer blind to the scene: the chunk is too
        dec.slot_keys.weight.zero_()
        dec.slot_keys.bias.zero_()
    torch.testing.assert_close(dec(ctx, j0, other, 11), dec(ctx, j0, v, 11))
