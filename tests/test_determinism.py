"""The new modules' initial weights depend on the seed only: not on what ran before, not on
the order models are built in, and building a model leaves the global RNG untouched."""
from __future__ import annotations

import pytest
import torch

from crossllm import CrossModel


def _new_weights(model) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.trainable_state_dict().items()}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("method", ["cmt", "cmt-lora", "lora-early-fusion"])
def test_new_modules_depend_on_the_seed_only(method, tiny_dir):
    path = str(tiny_dir("llama"))
    kw = dict(split=2, method=method, cmt={"residual_init": "random"})  # every new weight random
    torch.manual_seed(123)
    first = _new_weights(CrossModel.from_pretrained(path, **kw))
    # another model first (other family, other sizes), and the global RNG consumed in between
    CrossModel.from_pretrained(str(tiny_dir("t5")), cmt={"ff": 48})
    torch.randn(1000)
    torch.manual_seed(7)
    second = _new_weights(CrossModel.from_pretrained(path, **kw))
    assert _same(first, second)
    assert any(".lora_" in k for k in first) == (method != "cmt")  # LoRA's own init is seeded too
    other = _new_weights(CrossModel.from_pretrained(path, seed=1, **kw))
    assert other.keys() == first.keys()
    differ = [k for k in first if first[k].dtype.is_floating_point and first[k].numel() > 1
              and first[k].std() > 0 and not torch.equal(first[k], other[k])]
    same_random = [k for k in first if first[k].dtype.is_floating_point and first[k].numel() > 1
                   and first[k].std() > 0 and k not in differ]
    assert differ and not same_random, same_random  # every randomly initialised tensor changes


def test_build_order_does_not_matter(tiny_dir):
    a, b = str(tiny_dir("t5")), str(tiny_dir("gpt2"))
    t5_first = _new_weights(CrossModel.from_pretrained(a))
    gpt2_second = _new_weights(CrossModel.from_pretrained(b))
    gpt2_first = _new_weights(CrossModel.from_pretrained(b))
    t5_second = _new_weights(CrossModel.from_pretrained(a))
    assert _same(t5_first, t5_second) and _same(gpt2_first, gpt2_second)


def test_building_leaves_the_global_rng_alone_and_seed_none_uses_it(tiny_dir):
    path = str(tiny_dir("t5"))
    torch.manual_seed(5)
    state = torch.get_rng_state()
    CrossModel.from_pretrained(path, seed=3)
    assert torch.equal(torch.get_rng_state(), state)  # a forked RNG: the caller's stream is untouched
    # seed=None: the global RNG, so the weights follow torch.manual_seed instead
    weights = {}
    for seed in (11, 12, 11):
        torch.manual_seed(seed)
        weights.setdefault(seed, []).append(_new_weights(CrossModel.from_pretrained(path, seed=None)))
    assert _same(*weights[11]) and not _same(weights[11][0], weights[12][0])


def test_train_seed_seeds_the_new_modules(tiny_dir, tmp_path):
    from crossllm.configuration.config import load_config
    from crossllm.data import make_synthetic
    from crossllm.training.train import build

    ds = make_synthetic()

    def weights(seed: int) -> dict:
        cfg = load_config(None, [f"model.llm={tiny_dir('t5')}", f"train.seed={seed}", f"out={tmp_path}",
                                 "model.cmt.residual_init=random"])
        torch.randn(100)  # whatever ran before
        return _new_weights(build(cfg, dataset=ds)[1])

    assert _same(weights(4), weights(4)) and not _same(weights(4), weights(5))
    direct = _new_weights(CrossModel.from_pretrained(str(tiny_dir("t5")), seed=4, cmt={"residual_init": "random"}))
    from_cfg = weights(4)  # the same weights as the API's seed=4 (normalisers differ: fitted on the data)
    # what the data fits (normalisers; the policy head's command statistics) is not drawn
    fitted = ("normalizers", "action_decoder.command_")
    assert all(torch.equal(direct[k], from_cfg[k]) for k in direct if k in from_cfg and not k.startswith(fitted))
    # the data's per-object label replaces the flat scene reading by the object pointer
    assert set(direct) - set(from_cfg) == {"action_decoder.scene.weight", "action_decoder.scene.bias"}
