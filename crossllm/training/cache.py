"""Cache of the frozen stack below the split.

Nothing below the split trains and the training inputs are a finite set of strings
(4 description variants + 1 sentence per sample + the signal prompts), so each distinct
token sequence is run through the lower stack once and reused in every epoch. Keys are
token ids, so the cached states are exact for any tokenizer.

The optional on-disk copy lives in a file named by a hash of everything the states depend
on: the base model's name, revision and architecture, the split, the dtype and the bytes
of the frozen weights (so a model rebuilt at the same path with other weights does not
reuse a stale file). Changing any of them selects another file.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor
from torch.nn.utils.rnn import pad_sequence

from .checkpoint import llm_fingerprint
from ..model.text import TextBatch


def weights_digest(module: torch.nn.Module) -> str:
    """A hash of every tensor's name, dtype, shape and bytes (about 1 s per GB; a tensor
    shared under several names, like tied embeddings, is read once)."""
    h = hashlib.blake2b(digest_size=16)
    seen: dict[tuple[int, tuple[int, ...]], str] = {}
    for name, p in module.state_dict().items():
        h.update(f"{name}:{p.dtype}:{tuple(p.shape)}".encode())
        ident = (p.data_ptr(), tuple(p.shape))
        if ident in seen:
            h.update(seen[ident].encode())
            continue
        seen[ident] = name
        h.update(p.detach().contiguous().cpu().reshape(-1).view(torch.uint8).numpy())
    return h.hexdigest()


class LowerCache:
    def __init__(self, model, directory: str | Path | None = None):
        self.model = model
        self.entries: dict[tuple[int, ...], Tensor] = {}
        self.hits = self.misses = 0
        self.path = None
        if directory is not None:
            self.path = Path(directory) / f"lower-{self.key()}.safetensors"
            if self.path.is_file():
                device = self.model.device
                for k, v in load_file(str(self.path)).items():
                    self.entries[tuple(int(t) for t in k.split(","))] = v.to(device)
        self._saved = len(self.entries)

    def key(self) -> str:
        m = self.model
        ident = {"base": m.config.llm, "revision": m.config.revision, "fingerprint": llm_fingerprint(m.llm),
                 "split": m.adapter.split, "dtype": m.config.dtype, "weights": weights_digest(m.llm)}
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]

    def __call__(self, text: TextBatch) -> Tensor:
        """The lower-stack states of a right-padded batch, (B, L, H), zeros at padding."""
        mask = text.attention_mask
        lengths = mask.sum(1)
        if not torch.equal(mask.cumprod(1).sum(1), lengths):
            raise ValueError("LowerCache needs right-padded batches (every row's tokens first, then padding); "
                             "tokenize with left_pad=False")
        rows = [tuple(ids[:n]) for ids, n in zip(text.input_ids.tolist(), lengths.tolist())]
        missing = list(dict.fromkeys(r for r in rows if r not in self.entries))
        self.misses += len(missing)
        self.hits += len(rows) - len(missing)
        if missing:
            width = max(len(r) for r in missing)
            pad = self.model.tokenizer.pad_token_id
            ids = torch.tensor([list(r) + [pad] * (width - len(r)) for r in missing], device=self.model.device)
            mask = torch.tensor([[1] * len(r) + [0] * (width - len(r)) for r in missing], device=self.model.device)
            hidden = self.model.lower_by_length(ids, mask)
            for r, h in zip(missing, hidden):
                self.entries[r] = h[: len(r)].clone()
        out = pad_sequence([self.entries[r] for r in rows], batch_first=True)  # one copy, no per-row loop
        return torch.nn.functional.pad(out, (0, 0, 0, text.input_ids.shape[1] - out.shape[1]))

    def save(self) -> None:
        if self.path is None or len(self.entries) == self._saved:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        save_file({",".join(map(str, k)): v.contiguous().cpu() for k, v in self.entries.items()}, str(tmp))
        tmp.replace(self.path)
        self._saved = len(self.entries)
