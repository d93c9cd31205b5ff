"""The object pointer composes: a (colour, position) pair that no training command named is
found, where the flat scene reading moves the cube training showed with that colour.

A toy scene protocol: 3 slots, 6 colours, every arrangement; the vision a fixed random linear
map of the arrangement; the command one token, the named colour; the trajectory depends on
the slot only. Six (colour, slot) pairs are never commanded in training (their scenes are
there, with other cubes commanded), the compositional split's design.
"""
from __future__ import annotations

import itertools

import pytest
import torch
import torch.nn.functional as F

from crossllm.action.policy_head import TARGET, PolicyHead, auxiliary_loss

COLOURS, SLOTS, VISION, JOINTS, STEPS, WORDS = 6, 3, 30, 4, 12, 16
HELD = {(0, 0), (1, 1), (2, 2), (3, 0), (4, 1), (5, 2)}


def _toy():
    g = torch.Generator().manual_seed(0)
    vision_map, words = torch.randn(SLOTS * COLOURS, VISION, generator=g), torch.randn(COLOURS, WORDS, generator=g)
    motions = torch.randn(SLOTS, STEPS, JOINTS, generator=g) * 0.5

    def rows(keep):
        picked = [(a, k) for a in itertools.permutations(range(COLOURS), SLOTS) for k in range(SLOTS)
                  if keep((a[k], k) in HELD)]
        scene = torch.zeros(len(picked), SLOTS * COLOURS)
        for i, (a, _) in enumerate(picked):
            scene[i, [s * COLOURS + c for s, c in enumerate(a)]] = 1.0
        return dict(vision=scene @ vision_map, command=torch.stack([words[a[k]] for a, k in picked])[:, None],
                    arrangement=torch.tensor([a for a, _ in picked]), target=torch.tensor([k for _, k in picked]))

    return rows(lambda held: not held), rows(lambda held: held), motions


def _train_and_score(pointer: bool, steps: int = 400) -> float:
    train, test, motions = _toy()
    torch.manual_seed(0)
    head = PolicyHead(WORDS, VISION, JOINTS, STEPS + 1, width=32)
    if pointer:
        head.add_auxiliary(TARGET, (), SLOTS)  # before the per-object label: the pointer takes its place
        head.add_auxiliary("arrangement", (SLOTS,), COLOURS)
        assert set(head.auxiliary) == {"arrangement"} and head.scene is None
    opt = torch.optim.Adam(head.parameters(), 2e-3)
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        i = torch.randint(len(train["vision"]), (32,), generator=g)
        out, aux = head(train["command"][i], torch.ones(32, 1), torch.zeros(32, JOINTS), train["vision"][i],
                        STEPS, return_auxiliary=True)
        labels = {k: train[k][i] for k in ("arrangement", TARGET)}
        loss = F.mse_loss(out, motions[train[TARGET][i]]) + 0.1 * sum(auxiliary_loss(aux, labels).values(), 0.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    head.eval()
    with torch.no_grad():
        out = head(test["command"], torch.ones(len(test["vision"]), 1), torch.zeros(len(test["vision"]), JOINTS),
                   test["vision"], STEPS)
    nearest = ((out[:, None] - motions[None]) ** 2).mean((2, 3)).argmin(1)
    return float((nearest == test[TARGET]).float().mean())


@pytest.mark.parametrize("pointer", [True, False])
def test_held_out_colour_position_pairs(pointer):
    got = _train_and_score(pointer)
    if pointer:
        assert got >= 0.9, got
    else:  # the flat reading: the slot training showed with the colour, never the held-out one
        assert got <= 0.3, got


def test_a_checkpoint_from_before_the_pointer_is_refused_with_what_to_do():
    from crossllm.errors import CheckpointError

    old = {"action_decoder.auxiliary.arrangement.spec": torch.tensor([COLOURS, SLOTS]),
           "action_decoder.auxiliary.arrangement.proj.weight": torch.zeros(SLOTS * COLOURS, 32)}
    with pytest.raises(CheckpointError, match="train the model again"):
        PolicyHead(WORDS, VISION, JOINTS, STEPS + 1, width=32).add_auxiliary_from_state(old, "action_decoder.")
    new = PolicyHead(WORDS, VISION, JOINTS, STEPS + 1, width=32)
    new.add_auxiliary("arrangement", (SLOTS,), COLOURS)
    rebuilt = PolicyHead(WORDS, VISION, JOINTS, STEPS + 1, width=32)
    rebuilt.add_auxiliary_from_state({f"action_decoder.{k}": v for k, v in new.state_dict().items()}, "action_decoder.")
    assert rebuilt.state_dict().keys() == new.state_dict().keys()
