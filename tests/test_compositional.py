"""The compositional split tells a model that reads the colour from the scene from one that
memorised which colour goes with which cube position: on its test split the memoriser is
always wrong and the reader always right, on the synthetic set and on CLANT."""
from __future__ import annotations

import collections

import pytest

from crossllm import load_config
from crossllm.data import load_dataset, make_synthetic
from crossllm.data.splits import apply_split_scheme


def _memoriser(train):
    """Describe's colour as the binding training showed most often at the moved cube's position."""
    seen = collections.defaultdict(collections.Counter)
    for s in train:
        seen[s.position][s.colour] += 1
    return lambda s: seen[s.position].most_common(1)[0][0]


def _reader(s):
    """The colour the first frame shows at the moved cube's position (the arrangement)."""
    return s.arrangement[s.position_index]


def _accuracy(describe, samples) -> float:
    return sum(describe(s) == s.colour for s in samples) / len(samples)


@pytest.mark.parametrize("source", ["synthetic", "clant"])
def test_a_memorised_binding_fails_the_compositional_split(source, request):
    base = make_synthetic() if source == "synthetic" else load_dataset(str(request.getfixturevalue("clant_path")))
    published = apply_split_scheme(base, "published")
    comp = apply_split_scheme(base, "compositional")
    assert _accuracy(_reader, comp.test) == 1.0  # the scene has the answer
    assert _accuracy(_memoriser(comp.train), comp.test) == 0.0  # a binding never has it
    # on the published split the same memoriser is often right: it cannot tell the two apart
    assert _accuracy(_memoriser(published.train), published.test) > 0.1
    train_pairs = {(s.colour, s.position) for s in comp.train}
    assert not {(s.colour, s.position) for s in comp.test} & train_pairs


def test_the_compositional_split_is_one_config_switch(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.split_scheme=compositional"])
    assert cfg.data.split_scheme == "compositional"
