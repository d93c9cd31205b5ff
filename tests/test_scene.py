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
from crossllm.action.policy_head import PolicyHead
from crossllm.data import make_synthetic
from crossllm.errors import ConfigError
from crossllm.evaluation.judge import expected_action
from crossllm.evaluation.sensitivity import command_sensitivity
from crossllm.evaluation.signals_eval import make_judge, reference_trajectories
from crossllm.action.scene import held_to
from crossllm.tasks.signals import signal_action
from crossllm.training.train import build


@pytest.fixture(scope="module", params=["llama", "t5"])
def scene(request, tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir(request.param)}", "data.source=synthetic"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    with torch.no_grad():  # a new head holds the first pose whatever it reads; as if trained a little
        torch.manual_seed(0)
        model.action_decoder.out.weight.normal_(0.0, 0.05)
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
    for g, w in zip(got, want):  # degrees: float32 rounding of another batch's padding is ~1e-4
        np.testing.assert_allclose(g, w, atol=1e-3)
    lerobot = model.execute(commands[:1], [{"observation.state": samples[0].joints[0][None],
                                            "observation.environment_state": samples[0].vision[0]}])
    np.testing.assert_allclose(lerobot[0], got[0], atol=1e-3)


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


def test_execute_runs_nothing_at_or_above_the_split(scene, monkeypatch):
    """The policy head reads the command's frozen states after a low block and the first frame:
    neither the lower stack to the split, nor the CMT, nor the upper stack runs for execute."""
    dataset, model, _ = scene
    s = dataset.split("test")[0]
    want = model.execute(["push red"], [(s.joints[0], s.vision[0])])[0]

    def forbidden(*args, **kwargs):
        raise AssertionError("the split ran for execute")

    monkeypatch.setattr(model.cmt, "forward", forbidden)
    monkeypatch.setattr(model, "lower", forbidden)
    monkeypatch.setattr(model.adapter, "upper_logits", forbidden)
    model._command_states._kept.clear()  # the command's states are computed again, below the split
    np.testing.assert_allclose(model.execute(["push red"], [(s.joints[0], s.vision[0])])[0], want, atol=1e-3)


def test_decoder_config_errors_name_the_fix(tiny_dir):
    llm = f"model.llm={tiny_dir('llama')}"
    with pytest.raises(ConfigError, match="action.decoder must be one of policy, lstm, got 'gru'"):
        load_config(None, [llm, "model.action.decoder=gru"])
    with pytest.raises(ConfigError, match="task.protocol"):
        load_config(None, [llm, "task.protocol=video"])
    # the scene protocol gives one frame; the LSTM reads the recorded vision of every step
    with pytest.raises(ConfigError, match="set model.action.decoder: policy, or task.protocol: recorded"):
        load_config(None, [llm, "model.action.decoder=lstm"])
    assert load_config(None, [llm, "model.action.decoder=lstm", "task.protocol=recorded"]).model.action.decoder == "lstm"
    # a setting of the decoder not in use is an error, as an unknown key is
    with pytest.raises(ConfigError, match="action.policy_width is a setting of action.decoder: policy"):
        load_config(None, [llm, "model.action.decoder=lstm", "task.protocol=recorded", "model.action.policy_width=64"])
    with pytest.raises(ConfigError, match="action.decoder_layers is a setting of action.decoder: lstm"):
        load_config(None, [llm, "model.action.decoder_layers=1"])
    with pytest.raises(ConfigError, match="execute trains no text at all"):
        load_config(None, [llm, "task.execute_text_share=0.5"])
    # the chunk decoder's keys: dropped at the value that is now behaviour, refused otherwise
    assert load_config(None, [llm, "model.action.chunk_slots=0", "train.teacher_readout=false"])
    with pytest.raises(ConfigError, match=r"model.action.chunk_slots = 3 was removed: the chunk decoder was replaced"):
        load_config(None, [llm, "model.action.chunk_slots=3"])
    with pytest.raises(ConfigError, match=r"train.pointer_weight = 0.5 was removed"):
        load_config(None, [llm, "train.pointer_weight=0.5"])


def test_policy_head_sizes_come_from_the_data_and_limits():
    torch.manual_seed(0)
    head = PolicyHead(16, vision_dim=7, joint_dim=5, horizon=12, width=32)
    cmd, mask = torch.randn(3, 4, 16), torch.tensor([[1, 1, 1, 0], [1, 1, 0, 0], [1, 1, 1, 1]]).bool()
    j0, v0 = torch.rand(3, 5) * 2 - 1, torch.randn(3, 7)
    head.eval()
    out = head(cmd, mask, j0, v0)
    assert out.shape == (3, 11, 5) and out.abs().max() <= 1
    torch.testing.assert_close(out, j0[:, None].expand(-1, 11, -1).clamp(-1, 1))  # starts by holding the first pose
    with pytest.raises(ValueError, match=r"predicts 11 steps after the first \(model.action.horizon = 12\)"):
        head(cmd, mask, j0, v0, 12)
    with torch.no_grad():
        head.out.weight.normal_()
    padded = cmd.clone()
    padded[0, 3] = 99.0  # padding is never read
    torch.testing.assert_close(head(padded, mask, j0, v0), head(cmd, mask, j0, v0))
    assert not torch.allclose(head(cmd, mask, j0, v0 + 1), head(cmd, mask, j0, v0))  # it reads the scene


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


def test_auxiliary_labels_train_their_heads_and_a_switch_turns_them_off(tiny_dir, tmp_path):
    from crossllm import CrossModel

    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    train = dataset.split("train")
    batch = task.batch("execute", "train", list(range(6)), torch.Generator().manual_seed(0))
    assert batch.labels["target"].tolist() == [train[i].position_index for i in range(6)]
    assert batch.labels["arrangement"].shape == (6, 3)
    assert task.batch("translate", "train", [0, 1], None).labels is None
    from crossllm.training.train import shard_batch

    half = shard_batch(batch, 1, 2)  # a DDP rank keeps its rows of every label too
    assert all(torch.equal(half.labels[k], batch.labels[k][1::2]) for k in batch.labels)
    total, logs = task.loss(batch)
    assert {"verb", "target", "arrangement"} <= set(logs) and float(total.detach()) > logs["action"]
    total.backward()
    assert model.action_decoder.auxiliary["verb"].proj.weight.grad.abs().sum() > 0
    pointer = model.action_decoder.auxiliary["arrangement"]  # the per-object label's reader and pointer
    assert pointer.reader.weight.grad.abs().sum() > 0 and pointer.key.weight.grad.abs().sum() > 0
    assert model.action_decoder.scene is None  # the flat scene reading is gone
    describe = task.batch("describe", "train", list(range(6)), torch.Generator().manual_seed(0))
    assert describe.labels["moved"].tolist() == [train[i].position_index for i in range(6)]
    model.zero_grad()
    d_total, d_logs = task.loss(describe)
    d_total.backward()  # the observed motion's object: its own loss, and the token into the CMT
    assert "moved" in d_logs and model.object_token.moved[0].weight.grad.abs().sum() > 0
    act = describe.action  # the CMT reads the joints and one more step, the moved object's class
    model.eval()  # no dropout
    memory = model.action_memory(act)
    assert memory.mask.shape[1] == act.features.shape[1] + 1
    later = act.features.clone()
    later[:, 1:, :model.config.action.vision_dim] += 1.0  # vision after the first frame: never read
    same = model.action_memory(dataclasses.replace(act, features=later))
    assert all(torch.allclose(a, b) for a, b in zip(memory.keys, same.keys))
    # a checkpoint keeps the heads (training resumes with them); inference never reads them
    model.eval()
    s = dataset.split("test")[0]
    want = model.execute(["push red"], [(s.joints[0], s.vision[0])])[0]
    loaded = CrossModel.from_pretrained(str(model.save_pretrained(tmp_path / "ckpt")))
    assert set(loaded.action_decoder.auxiliary) == {"verb", "arrangement"}  # the pointer is the target's head
    assert loaded.object_token is not None
    np.testing.assert_allclose(loaded.execute(["push red"], [(s.joints[0], s.vision[0])])[0], want, atol=1e-5)

    off = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic", "task.auxiliary_labels=false"])
    _, model2, task2 = build(off, dataset=dataset)
    assert len(model2.action_decoder.auxiliary) == 0 and model2.object_token is None
    batch2 = task2.batch("execute", "train", list(range(6)), None)
    assert batch2.labels is None and set(task2.loss(batch2)[1]) == {"loss", "language", "action"}
