"""CrossModel: a frozen Hugging Face LLM, cut at a split point, with PTAE's CMT and
action modules inserted. Only the inserted parts train."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .action import ActionBatch, ActionDecoder, ActionEncoder
from .adapters import adapter_for
from .cmt import ActionMemory, CrossmodalTransformer
from .config import ModelConfig, from_dict
from .loading import ResolvedLLM, load_llm
from .action_io import Normalizers
from .text import IGNORE, TextBatch, encode


@dataclass
class CrossOutput:
    lower: Tensor  # frozen hidden states at the split
    hidden: Tensor  # after the CMT (what the upper stack reads)
    pooled: Tensor  # mean CMT output over the prompt: the action decoder's context
    joints: Tensor | None  # (B, T-1, J) predicted joints at steps 1..T-1
    logits: Tensor | None  # (B, L, V); with ``logits="labelled"``: (N, V), one row per label
    logit_labels: Tensor | None = None  # (N,) the labels of those rows


class _PositionTracker:
    """Positions of the tokens that pass the split during HF's generation loop.

    HF calls the model once with the prompt, then (KV cache) with one token at a time, or
    (no cache) with the whole sequence each time; beams expand the batch.
    """

    def __init__(self, prompt_positions: Tensor):
        self.prompt = prompt_positions
        self.seen = 0

    def __call__(self, hidden: Tensor) -> Tensor:
        b, n = hidden.shape[:2]
        base = self.prompt.repeat_interleave(b // self.prompt.shape[0], dim=0)
        start = 0 if (self.seen == 0 or n > self.seen) else self.seen
        total = start + n
        extra = total - base.shape[1]
        if extra > 0:
            steps = torch.arange(1, extra + 1, device=base.device)
            base = torch.cat([base, base[:, -1:] + steps], dim=1)
        self.seen = total
        return base[:, start:total]


class CrossModel(nn.Module):
    def __init__(self, llm: nn.Module, tokenizer, config: ModelConfig | None = None,
                 resolved: ResolvedLLM | None = None, normalizers: Normalizers | None = None,
                 seed: int | None = 0):
        """``seed``: the new modules' initial weights come from ``torch.manual_seed(seed)`` in
        a forked RNG, so they do not depend on what ran before (None: the global RNG)."""
        super().__init__()
        config = dataclasses.replace(config or ModelConfig())
        self.llm = llm
        llm.requires_grad_(False)
        self.tokenizer = tokenizer
        self.adapter = adapter_for(llm, config.split)
        config.split = self.adapter.split
        self.config = config
        self.resolved = resolved
        self.normalizers = normalizers or Normalizers.identity(config.action.vision_dim, config.action.joint_dim)
        if seed is None:  # draw from (and advance) the global RNG
            self._build_modules()
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self._build_modules()
        self.llm.eval()

    def _build_modules(self) -> None:
        """The trainable parts; subclasses (crossllm.methods) add theirs here."""
        a, c = self.config.action, self.config.cmt
        self.action_encoder = ActionEncoder(a.vision_dim + a.joint_dim, a.hidden, a.encoder_layers)
        self.cmt = CrossmodalTransformer(self.adapter.hidden_size, self.action_encoder.output_size, c.width,
                                         c.layers, c.heads, c.ff, c.dropout, c.residual_init,
                                         self.adapter.query_norm if c.query_norm else None, c.activation)
        self.action_decoder = ActionDecoder(self.cmt.width, a.vision_dim, a.joint_dim, a.hidden, a.decoder_layers)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_pretrained(cls, name_or_path: str, split: int | None = None, **overrides: Any) -> "CrossModel":
        """An HF model id, a local HF directory, a ``.gguf`` file, an alias, or a directory
        written by :meth:`save_pretrained` (which rebuilds the whole model)."""
        from .checkpoint import is_checkpoint, load_checkpoint

        if is_checkpoint(name_or_path):
            return load_checkpoint(name_or_path, split=split, **overrides)
        data = {k: v for k, v in overrides.items() if k not in ("normalizers", "seed")}
        data = {k: (dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v) for k, v in data.items()}
        config = from_dict(ModelConfig, {**data, "llm": name_or_path, "split": split})
        config.validate()
        llm, tok, resolved = load_llm(config.llm, config.revision, config.dtype)
        if cls is CrossModel:  # model.method picks the class (crossllm.methods); a subclass is itself
            from .methods import method_class

            cls = method_class(config.method)
        return cls(llm, tok, config, resolved, overrides.get("normalizers"), seed=overrides.get("seed", 0))

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write the trainable weights (safetensors) and a JSON config naming the base LLM."""
        from .checkpoint import save_checkpoint

        return save_checkpoint(self, directory)

    def train(self, mode: bool = True) -> "CrossModel":
        super().train(mode)
        self.llm.eval()  # the frozen LLM never uses dropout
        return self

    def trainable_state_dict(self) -> dict[str, Tensor]:
        return {k: v for k, v in self.named_parameters() if v.requires_grad} | {
            k: b for k, b in self.named_buffers() if not k.startswith("llm.")}

    @property
    def device(self) -> torch.device:
        return self.cmt.residual.weight.device

    @property
    def config_model_type(self) -> str:
        return self.llm.config.model_type

    @property
    def is_encoder_decoder(self) -> bool:
        return self.adapter.is_encoder_decoder

    # ------------------------------------------------------------------ pieces
    def tokenize(self, prompts: Sequence[str], targets: Sequence[str] | None = None,
                 left_pad: bool = False, max_len: int | None = None) -> TextBatch:
        return encode(self.tokenizer, list(prompts), None if targets is None else list(targets),
                      self.is_encoder_decoder, max_len=max_len, left_pad=left_pad).to(self.device)

    @torch.no_grad()
    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        """The frozen stack below the split (no gradients: nothing below it trains)."""
        return self.adapter.lower(input_ids, attention_mask)

    @torch.no_grad()
    def _lower_by_length(self, input_ids: Tensor, attention_mask: Tensor, chunk: int = 16) -> Tensor:
        """``lower`` of a right-padded batch, run on length-sorted chunks of ``chunk`` rows,
        each cut to its own longest row: a batch of test sentences padded to its longest
        is about half padding, which the frozen stack would otherwise run on."""
        lengths = attention_mask.sum(1)
        out = None
        for rows in lengths.argsort(descending=True).split(chunk):
            n = int(lengths[rows].max())
            h = self.lower(input_ids[rows, :n], attention_mask[rows, :n])
            if out is None:
                out = h.new_zeros(*input_ids.shape, h.shape[-1])
            out[rows, :n] = h
        return out

    def positions(self, attention_mask: Tensor) -> Tensor:
        if self.is_encoder_decoder:
            return torch.arange(attention_mask.shape[1], device=attention_mask.device).expand_as(attention_mask)
        return self.adapter.positions(attention_mask)

    def action_memory(self, action: ActionBatch) -> ActionMemory:
        enc = self.action_encoder(action.features, action.lengths)
        memory = self.cmt.memory(enc, action.mask)
        if self.config.cmt.null_baseline:
            lengths, row = torch.unique(action.lengths, return_inverse=True)  # one row per length
            rest = self.rest_action(len(lengths), steps=int(action.features.shape[1]), lengths=lengths)
            null = self.cmt.memory(self.action_encoder(rest.features, rest.lengths), rest.mask)
            memory.baseline = null.select(row)
        return memory

    def forward(self, text: TextBatch, action: ActionBatch, lower: Tensor | None = None,
                logits: bool | str = True, joints: bool = True) -> CrossOutput:
        """``logits``: True for all positions, False for none, ``"labelled"`` for the rows that
        predict a label only (decoder-only models; training's cross-entropy needs no more)."""
        low = self.lower(text.input_ids, text.attention_mask) if lower is None else lower
        memory = self.action_memory(action)
        hidden, h = self.cmt(low, self.positions(text.attention_mask), memory, text.attention_mask)
        w = text.prompt_mask.unsqueeze(-1).to(h.dtype)
        pooled = (h * w).sum(1) / w.sum(1).clamp(min=1.0)
        traj = None
        if joints:
            steps = int(action.features.shape[1]) - 1
            traj = self.action_decoder(pooled, action.first_joints, action.decoder_vision, steps)
        out_logits = None
        if logits and self.is_encoder_decoder and text.labels is not None:
            # the decoder inputs HF would derive from the labels, without the loss HF would
            # then compute too (a log-softmax over the vocabulary that nothing reads)
            dec_ids = self.llm.prepare_decoder_input_ids_from_labels(labels=text.labels)
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask, decoder_input_ids=dec_ids)
        elif logits == "labelled" and text.labels is not None:  # position t predicts token t+1
            rows = F.pad(text.labels[:, 1:] != IGNORE, (0, 1), value=False)
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask, rows=rows)
            return CrossOutput(low, hidden, pooled, traj, out_logits, text.labels[:, 1:][rows[:, :-1]])
        elif logits and not self.is_encoder_decoder:
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask)
        return CrossOutput(low, hidden, pooled, traj, out_logits)

    # ------------------------------------------------------------------ actions
    def rest_action(self, batch: int, steps: int | None = None, lengths: Tensor | None = None) -> ActionBatch:
        """The "at rest" input: the rest pose repeated, zero vision (PTAE's translate input),
        ``steps`` long (default ``action.rest_steps``), valid for ``lengths`` steps (default all)."""
        a = self.config.action
        steps = steps or a.rest_steps
        joints = self.normalizers.joints.transform(np.asarray(a.rest_pose, dtype=np.float32)[None])[0]
        j = torch.as_tensor(joints, device=self.device).expand(batch, steps, -1)
        v = torch.zeros(batch, steps, a.vision_dim, device=self.device)
        if lengths is None:
            lengths = torch.full((batch,), steps, dtype=torch.long, device=self.device)
        return ActionBatch(torch.cat([v, j], -1), lengths.to(self.device), v, j[:, 0])

    def action_batch(self, actions: ActionBatch | Sequence[tuple[np.ndarray, np.ndarray]]) -> ActionBatch:
        """Accepts an ActionBatch (already normalised) or ``[(joints_deg (T,J), vision (T,V)), ...]``:
        the full observed sequence, as the describe / repeat-action signals use it."""
        if isinstance(actions, ActionBatch):
            return actions.to(self.device)
        from .action_io import make_action_batch

        return make_action_batch(actions, self.normalizers, self.config.action).to(self.device)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def generate_text(self, prompts: Sequence[str], actions=None, max_new_tokens: int = 32,
                      num_beams: int = 1, **gen_kwargs) -> list[str]:
        """Batched, KV-cached generation. The action encoding and the CMT's keys/values are
        computed once per call; with ``actions=None`` the "at rest" input is used."""
        was_training = self.training
        self.eval()
        prompts = list(prompts)
        action = self.rest_action(len(prompts)) if actions is None else self.action_batch(actions)
        memory = self.action_memory(action)
        text = self.tokenize(prompts, left_pad=not self.is_encoder_decoder)
        kw = dict(max_new_tokens=max_new_tokens, num_beams=num_beams, do_sample=False,
                  pad_token_id=self.tokenizer.pad_token_id, **gen_kwargs)
        if self.is_encoder_decoder:
            low = self._lower_by_length(text.input_ids, text.attention_mask)
            hidden, _ = self.cmt(low, self.positions(text.attention_mask), memory, text.attention_mask)
            ids = self.adapter.generate(hidden, text.attention_mask, **kw)
        else:
            tracker = _PositionTracker(self.positions(text.attention_mask))
            with self.adapter.inject(lambda hs: self.cmt(hs, tracker(hs), memory)[0]):
                ids = self.adapter.generate(text.input_ids, text.attention_mask, **kw)
        self.train(was_training)
        return [s.strip() for s in self.tokenizer.batch_decode(ids, skip_special_tokens=True)]

    @torch.no_grad()
    def act(self, prompts: Sequence[str], actions=None, denormalize: bool = True) -> list[np.ndarray]:
        """Joint trajectories from the action decoder, one (T, J) array per prompt (degrees
        when ``denormalize``), starting with the given first frame."""
        was_training = self.training
        self.eval()
        prompts = list(prompts)
        action = self.rest_action(len(prompts)) if actions is None else self.action_batch(actions)
        out = self.forward(self.tokenize(prompts), action, logits=False)
        self.train(was_training)
        traj = torch.cat([action.first_joints[:, None], out.joints], dim=1).float().cpu().numpy()
        result = []
        for row, n in zip(traj, action.lengths.tolist()):
            row = row[:n]
            result.append(self.normalizers.joints.inverse(row) if denormalize else row)
        return result

    # ------------------------------------------------------------------ reporting
    def parameter_report(self) -> dict[str, dict[str, int]]:
        parts = {"llm": self.llm, "cmt": self.cmt, "action_encoder": self.action_encoder,
                 "action_decoder": self.action_decoder}
        report = {}
        for name, module in parts.items():
            params = list(module.parameters())
            report[name] = {"trainable": sum(p.numel() for p in params if p.requires_grad),
                            "frozen": sum(p.numel() for p in params if not p.requires_grad)}
        report["total"] = {k: sum(v[k] for v in report.values()) for k in ("trainable", "frozen")}
        return report
