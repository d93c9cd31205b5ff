"""Cache of the frozen stack below the split.

Nothing below the split trains and the training inputs are a finite set of strings
(4 description variants + 1 sentence per sample + the signal prompts), so each distinct
token sequence is run through the lower stack once and reused in every epoch. The key
covers the base model, its revision, the split and the dtype; the optional on-disk copy
lives in a file named by a hash of that key, so changing any of them invalidates it.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor

from .checkpoint import llm_fingerprint
from .text import TextBatch


class LowerCache:
    def __init__(self, model, directory: str | Path | None = None):
        self.model = model
        self.entries: dict[tuple[int, ...], Tensor] = {}
        self.hits = self.misses = 0
        self.path = None
        if directory is not None:
            self.path = Path(directory) / f"lower-{self.key()}.safetensors"
            if self.path.is_file():
                for k, v in load_file(str(self.path)).items():
                    self.entries[tuple(int(t) for t in k.split(","))] = v
        self._saved = len(self.entries)

    def key(self) -> str:
        m = self.model
        ident = {"base": m.config.llm, "revision": m.config.revision, "fingerprint": llm_fingerprint(m.llm),
                 "split": m.adapter.split, "dtype": m.config.dtype}
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]

    def __call__(self, text: TextBatch) -> Tensor:
        lengths = text.attention_mask.sum(1).tolist()
        rows = [tuple(ids[:n]) for ids, n in zip(text.input_ids.tolist(), lengths)]
        missing = list(dict.fromkeys(r for r in rows if r not in self.entries))
        self.misses += len(missing)
        self.hits += len(rows) - len(missing)
        if missing:
            width = max(len(r) for r in missing)
            pad = self.model.tokenizer.pad_token_id
            ids = torch.tensor([list(r) + [pad] * (width - len(r)) for r in missing], device=self.model.device)
            mask = torch.tensor([[1] * len(r) + [0] * (width - len(r)) for r in missing], device=self.model.device)
            hidden = self.model.lower(ids, mask)
            for r, h in zip(missing, hidden):
                self.entries[r] = h[: len(r)].clone()
        h0 = self.entries[rows[0]]
        out = h0.new_zeros(len(rows), text.input_ids.shape[1], h0.shape[-1])
        for i, r in enumerate(rows):
            out[i, : len(r)] = self.entries[r]
        return out

    def save(self) -> None:
        if self.path is None or len(self.entries) == self._saved:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        save_file({",".join(map(str, k)): v.contiguous().cpu() for k, v in self.entries.items()}, str(tmp))
        tmp.replace(self.path)
        self._saved = len(self.entries)
