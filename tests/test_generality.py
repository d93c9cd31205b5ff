"""Execute follows the command, on tiny random LLMs of both kinds and on a data set of another
shape: the recipe, as shipped, with nothing sized to CLANT.

Each training scene is recorded with every action, so a model that ignores the command draws
one motion per scene and matches at most one of a scene's commands (about 1/12 here). The test
commands each scene's own object and another one, and each trajectory must be nearest to the
commanded object's recorded motion far more often than that. (Held-out scenes need far more
steps than a unit test affords on these tiny models; the shipped configs are measured there,
docs/results.md.)
"""
from __future__ import annotations

import pytest

from crossllm import load_config
from crossllm.data import make_shaped_synthetic, make_synthetic, shaped_action_overrides
from crossllm.evaluation.nearest import nearest_action, nearest_command_following, same_verb_at
from crossllm.training.train import Trainer


def _train(tiny_dir, family: str, dataset, steps: int, tmp_path, extra=()):
    """The recipe on ``dataset``, ``steps`` steps."""
    cfg = load_config("recipe", [f"model.llm={tiny_dir(family)}", f"train.max_steps={steps}", f"out={tmp_path}",
                                 "train.save_every=0", "train.probe_size=0", "train.log_every=50", *extra])
    trainer = Trainer(cfg, dataset=dataset, progress=False)
    trainer.fit()
    return trainer.model.eval()


@pytest.mark.slow
@pytest.mark.parametrize("family", ["t5", "llama"])
def test_the_recipe_executes_the_command_on_a_tiny_llm(tiny_dir, tmp_path, family):
    dataset = make_synthetic(n_arrangements=8)
    got = nearest_command_following(_train(tiny_dir, family, dataset, 600, tmp_path), dataset, "train")
    assert got["own"] >= 0.6 and got["other"] >= 0.45, got  # a command-blind model: <= 1/9 own


@pytest.mark.slow
def test_a_data_set_of_another_shape_without_its_labels(tiny_dir, tmp_path):
    """7 joints, 4 objects, 5 colours, 50 steps; no auxiliary labels: trajectories alone."""
    dataset = make_shaped_synthetic(joints=7, objects=4, colours=5, verbs=3, horizon=50, vision_dim=24)
    s = dataset.split("train")[0]
    assert s.joints.shape[1] == 7 and s.vision.shape[1] == 24 and len(s.arrangement) == 4
    model = _train(tiny_dir, "llama", dataset, 600, tmp_path,
                   ["task.auxiliary_labels=false", *shaped_action_overrides(dataset)])
    assert model.config.action.horizon == 50 and len(model.action_decoder.auxiliary) == 0
    got = nearest_command_following(model, dataset, "train")
    assert got["own"] >= 0.25 and got["other"] >= 0.2, got  # a command-blind model: <= 1/9 own


def test_the_nearest_recorded_motion_names_each_action():
    dataset = make_shaped_synthetic(joints=3, objects=2, colours=3, verbs=2, horizon=20, vision_dim=4, scenes=8)
    references = {s.action: s.joints for s in dataset.split("train")}
    assert len(references) == 4
    for code, ref in references.items():
        assert nearest_action(ref, references) == code
        assert nearest_action(ref + 0.5, references) == code  # a little off: still that motion
    assert same_verb_at("LIFT-0", 1) == "LIFT-1" and same_verb_at("SLIDE-L-R", 2) == "SLIDE-R-R"
