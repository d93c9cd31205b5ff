"""The frozen lower stack's states of token sequences an evaluation has met, kept for reuse.

Below the split nothing trains and nothing is injected, so a sequence's states there depend on
its tokens only: not on the action or the batch. In a decoder-only stack (causal attention) a
token's states depend on the tokens up to it only.

An evaluation runs the same sequences through that stack more than once. Translate's drafted
check runs each prompt followed by its draft, and the trajectory pass then runs the prompt again;
execute's prompts come back in its sensitivity pass. In a decoder-only stack a sequence's states
also serve every sequence it starts with, which the producer names (``put(..., prefixes=)``); an
encoder's attention sees the whole sequence, so there only the sequence itself is looked up.

Reused states are those of another pass, whose batch had another shape; they agree with a fresh
computation to float rounding (tests/test_lower_memo.py), not bit for bit.

``write_states`` / ``read_states`` keep such states on disk (safetensors), beside the frozen LLM's
cached translations (``evaluation/retention.py``): an evaluation that reads those translations from
the cache then also finds the states their decoding computed.
"""
from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor

# At most this many bytes of states are kept (SmolLM2: the 360 test translations' prompts and
# drafts, about 95 tokens each of 576 floats, take 80 MB).
LOWER_MEMO_BYTES = 1 << 29


class LowerMemo:
    """Token sequence -> its (n, H) states at the split. What was used least recently goes
    first: a tensor with every prefix that views it."""

    def __init__(self, max_bytes: int = LOWER_MEMO_BYTES):
        self.max_bytes = max_bytes
        self._states: dict[tuple[int, ...], Tensor] = {}
        self._owner: dict[tuple[int, ...], tuple[int, ...]] = {}  # key -> the key whose tensor it views
        # owner -> its own key and its views' keys, the least recently used owner first
        self._keys: OrderedDict[tuple[int, ...], list[tuple[int, ...]]] = OrderedDict()
        self._bytes = 0
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._states)

    def get(self, tokens: Sequence[int]) -> Tensor | None:
        key = tuple(tokens)
        states = self._states.get(key)
        if states is None:
            self.misses += 1
            return None
        self.hits += 1
        self._keys.move_to_end(self._owner[key])
        return states

    def peek(self, tokens: Sequence[int]) -> Tensor | None:
        """``get`` without counting a hit or a miss and without touching the order of use."""
        return self._states.get(tuple(tokens))

    def put(self, tokens: Sequence[int], states: Tensor, prefixes: Iterable[int] = ()) -> None:
        """Keep ``states`` (len(tokens), H) for ``tokens``, and its first k rows for each k of
        ``prefixes`` (views: no more memory)."""
        key = tuple(tokens)
        if states.shape[0] != len(key):
            raise ValueError(f"{states.shape[0]} states for {len(key)} tokens")
        states = states.detach()
        self._drop(key)
        if key in self._owner:  # a view of another tensor until now
            self._keys[self._owner[key]].remove(key)
        self._states[key], self._owner[key], self._keys[key] = states, key, [key]
        self._bytes += states.numel() * states.element_size()
        for k in prefixes:
            if 0 < k < len(key) and key[:k] not in self._states:
                self._states[key[:k]], self._owner[key[:k]] = states[:k], key
                self._keys[key].append(key[:k])
        while len(self._keys) > 1 and self._bytes > self.max_bytes:
            self._drop(next(iter(self._keys)))

    def _drop(self, owner: tuple[int, ...]) -> None:
        """Forget ``owner``'s tensor and every key that views it."""
        keys = self._keys.pop(owner, None)
        if keys is None:
            return
        self._bytes -= self._states[owner].numel() * self._states[owner].element_size()
        for key in keys:
            del self._states[key], self._owner[key]


def write_states(path: Path, rows: Sequence[tuple[Sequence[int], int, Tensor]]) -> None:
    """Rows of (tokens, the length of the prefix a later pass asks for, their (n, H) states) in one
    safetensors file, written whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_file({"tokens": torch.tensor([t for tokens, _, _ in rows for t in tokens], dtype=torch.long),
               "lengths": torch.tensor([len(tokens) for tokens, _, _ in rows], dtype=torch.long),
               "prefixes": torch.tensor([k for _, k, _ in rows], dtype=torch.long),
               "states": torch.cat([s.detach().cpu() for _, _, s in rows]).contiguous()}, str(tmp))
    tmp.replace(path)


def read_states(path: Path) -> list[tuple[tuple[int, ...], int, Tensor]]:
    """``write_states``'s rows; none if the file is missing or not such a file."""
    try:
        saved = load_file(str(path))
        tokens, lengths, prefixes, states = (saved[k] for k in ("tokens", "lengths", "prefixes", "states"))
    except (OSError, SafetensorError, KeyError):
        return []
    n = lengths.tolist()
    if (states.dim() != 2 or tokens.dim() != 1 or len(prefixes) != len(n) or min(n, default=1) < 1
            or sum(n) != len(tokens) or len(tokens) != states.shape[0]):
        return []
    return [(tuple(t.tolist()), k, s) for t, k, s in zip(tokens.split(n), prefixes.tolist(), states.split(n))]
