"""``cmt``: PTAE's crossmodal transformer at the split, between the frozen lower and upper
stacks, plus the LSTM action encoder/decoder (CrossT5). The LLM itself is untouched."""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from contextlib import contextmanager
from typing import Callable, Iterator, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from ...action.lstm import ActionBatch, ActionEncoder
from ...action.object_token import MOVED, ObjectToken
from ...model.cmt import ActionMemory, CrossmodalTransformer
from ...model.modeling import CrossModel, CrossOutput, generate_in_chunks
from ...model.text import IGNORE, TextBatch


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


class _DecodeState:
    """The action memory and token positions for each forward pass of decoder-only generation.

    crossllm's greedy loop reports the rows left in the batch and their positions before each
    pass (``on_rows``); HF's loop (beams) reports nothing, and the positions are tracked.
    """

    def __init__(self, memory: ActionMemory, prompt_positions: Tensor):
        self.full = self.memory = memory
        self.rows: Tensor | None = None
        self.injecting = True  # False: the CMT's hook passes the split's states on unchanged
        self.tracker = _PositionTracker(prompt_positions)
        self.positions: Tensor | None = None

    def __call__(self, rows: Tensor, positions: Tensor) -> None:
        if self.rows is None or not torch.equal(rows, self.rows):  # rows leave, or take new prompts' slots
            self.memory, self.rows = self.full.select(rows), rows
        self.positions = positions

    def cmt_inputs(self, hidden: Tensor) -> tuple[Tensor, ActionMemory]:
        if self.positions is None:
            return self.tracker(hidden), self.full
        return self.positions, self.memory


# At most this many bytes of action memories kept by ``action_encodings_reused`` (SmolLM2's
# CMT: about 8 MB per evaluation chunk of 48 samples, 60 MB for all 360 of a generation call).
MEMO_BYTES = 1 << 29


def _nbytes(memory: ActionMemory | None) -> int:
    if memory is None:
        return 0
    return sum(t.numel() * t.element_size() for t in memory.keys + memory.values) + _nbytes(memory.baseline)


class CMTModel(CrossModel):
    def _build_modules(self) -> None:
        a, c = self.config.action, self.config.cmt
        self.action_encoder = ActionEncoder(a.vision_dim + a.joint_dim, a.hidden, a.encoder_layers)
        self.cmt = CrossmodalTransformer(self.adapter.hidden_size, self.action_encoder.output_size, c.width,
                                         c.layers, c.heads, c.ff, c.dropout, c.residual_init,
                                         self.adapter.query_norm if c.query_norm else None, c.activation)
        self._build_action_decoder(self.cmt.width)
        self.object_token = None  # built with the policy head's object pointer (_objects_labelled)

    def _objects_labelled(self) -> None:
        shape = self.action_decoder.object_shape()
        if shape is not None and self.object_token is None:
            a, p = self.config.action, next(self.action_encoder.parameters())
            self.object_token = ObjectToken(a.vision_dim, a.joint_dim, *shape, self.action_encoder.output_size
                                            ).to(device=p.device, dtype=p.dtype)

    def summary(self) -> str:
        return f"{super().summary()}, CMT width {self.cmt.width}"

    # ------------------------------------------------------------------ pieces
    def positions(self, attention_mask: Tensor) -> Tensor:
        if self.is_encoder_decoder:
            return torch.arange(attention_mask.shape[1], device=attention_mask.device).expand_as(attention_mask)
        return self.adapter.positions(attention_mask)

    @contextmanager
    def action_encodings_reused(self) -> Iterator[None]:
        """Inside, without gradients, an action batch met before gets the memory computed
        then: evaluation runs the same samples' actions under many prompts (execute's 9
        robustness patterns) and the LSTM encoder is a chain of sequential steps. The
        weights must not change inside."""
        self._memo: OrderedDict[bytes, ActionMemory] | None = OrderedDict()
        try:
            yield
        finally:
            self._memo = None

    def action_memory(self, action: ActionBatch) -> ActionMemory:
        memo = getattr(self, "_memo", None)
        if memo is None or torch.is_grad_enabled():
            return self._action_memory(action)
        key = hashlib.blake2b(str(tuple(action.features.shape)).encode()
                              + action.features.detach().cpu().contiguous().numpy().tobytes()
                              + action.lengths.cpu().numpy().tobytes(), digest_size=16).digest()
        if key in memo:
            memo.move_to_end(key)
            return memo[key]
        memory = memo[key] = self._action_memory(action)
        while len(memo) > 1 and sum(_nbytes(m) for m in memo.values()) > MEMO_BYTES:
            memo.popitem(last=False)  # least recently used first
        return memory

    def _encode(self, features: Tensor, lengths: Tensor, mask: Tensor) -> ActionMemory:
        if self.object_token is None:
            return self.cmt.memory(self.action_encoder(features, lengths), mask)
        # the joints through the encoder, the moved object's class as one more step
        encoded = self.action_encoder(self.object_token.blind(features), lengths)
        objects = self.action_decoder.read_objects(features[:, 0, :self.config.action.vision_dim])
        token, _ = self.object_token(features, lengths, objects)
        return self.cmt.memory(torch.cat([encoded, token[:, None].to(encoded.dtype)], 1),
                               torch.cat([mask, mask.new_ones(len(mask), 1)], 1))

    def _action_memory(self, action: ActionBatch) -> ActionMemory:
        if not self.config.cmt.null_baseline:
            return self._encode(action.features, action.lengths, action.mask)
        # the baseline: the "no action" input of each length in the batch, one row per length,
        # encoded in the same call as the batch (an LSTM call is a chain of sequential steps
        # whatever its rows, so a second call would cost as much again)
        lengths, row = torch.unique(action.lengths, return_inverse=True)
        rest = self.rest_action(len(lengths), steps=int(action.features.shape[1]), lengths=lengths)
        b = len(action)
        both = self._encode(torch.cat([action.features, rest.features]), torch.cat([action.lengths, rest.lengths]),
                            torch.cat([action.mask, rest.mask]))
        memory = both.select(torch.arange(b, device=row.device))
        memory.baseline = both.select(row + b)
        return memory

    def forward(self, text: TextBatch, action: ActionBatch, lower: Tensor | None = None,
                logits: bool | str = True, joints: bool = True, hidden: bool = True) -> CrossOutput:
        """``logits``: True for all positions, False for none, ``"labelled"`` for the rows that
        predict a label only (training's cross-entropy needs no more). ``hidden=False`` with
        inputs of one frame and the policy head: the head alone runs (:meth:`policy_output`)."""
        if joints and not hidden and not logits and self.command_only(action):
            return self.policy_output(text, action)
        low = self.lower(text.input_ids, text.attention_mask) if lower is None else lower
        memory = self.action_memory(action)
        # with a null baseline the action decoder reads what the action changes, x(a) − x(none):
        # the part every prompt of a signal shares drops out (docs/recipe.md)
        hidden, h = self.cmt(low, self.positions(text.attention_mask), memory, text.attention_mask,
                             change=self.config.cmt.null_baseline)
        w = text.prompt_mask.unsqueeze(-1).to(h.dtype)
        pooled = (h * w).sum(1) / w.sum(1).clamp(min=1.0)
        traj, aux = self.decode_joints(text, action, pooled) if joints else (None, None)
        if aux is not None and self.object_token is not None and bool((action.lengths > 1).all()):
            aux[MOVED] = self.object_token.moved_logits(action.features, action.lengths)  # its own label
        out_logits = None
        if logits and self.is_encoder_decoder and text.labels is not None:
            # the decoder inputs HF would derive from the labels, without the loss HF would
            # then compute too (a log-softmax over the vocabulary that nothing reads)
            dec_ids = self.llm.prepare_decoder_input_ids_from_labels(labels=text.labels)
            rows = text.labels != IGNORE if logits == "labelled" else None  # decoder position t predicts label t
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask, decoder_input_ids=dec_ids, rows=rows)
            if rows is not None:
                return CrossOutput(low, hidden, pooled, traj, out_logits, text.labels[rows], aux)
        elif logits == "labelled" and text.labels is not None:  # position t predicts token t+1
            rows = F.pad(text.labels[:, 1:] != IGNORE, (0, 1), value=False)
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask, rows=rows)
            return CrossOutput(low, hidden, pooled, traj, out_logits, text.labels[:, 1:][rows[:, :-1]], aux)
        elif logits and not self.is_encoder_decoder:
            out_logits = self.adapter.upper_logits(hidden, text.attention_mask)
        return CrossOutput(low, hidden, pooled, traj, out_logits, None, aux)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def generate_text(self, prompts: Sequence[str], actions=None, max_new_tokens: int | Sequence[int] = 32,
                      num_beams: int = 1, batch_size: int | None = None,
                      on_finish: Callable[[int], None] | None = None,
                      drafts: Sequence[Sequence[int]] | None = None, **gen_kwargs) -> list[str]:
        """Batched, KV-cached generation. The action encoding and the CMT's keys/values are
        computed once per call; with ``actions=None`` the "at rest" input is used. With
        ``batch_size``, decoder-only greedy decoding keeps that many rows in flight and gives a
        finished row's slot to the next prompt; other paths run chunks of ``batch_size``.
        ``max_new_tokens``: one budget, or one per prompt (each row stops at its own).
        ``drafts``: guessed new token ids per prompt, checked in one pass before decoding
        (decoder-only greedy; elsewhere unused): faster where they are right, the same texts
        whatever they are."""
        prompts = list(prompts)
        kw = dict(max_new_tokens=max_new_tokens, num_beams=num_beams, do_sample=False,
                  pad_token_id=self.tokenizer.pad_token_id, **gen_kwargs)
        if batch_size is not None and batch_size < len(prompts) and not self.adapter.refills(kw):
            return generate_in_chunks(self.generate_text, prompts, actions, batch_size, on_finish,
                                      max_new_tokens=max_new_tokens, num_beams=num_beams, **gen_kwargs)
        was_training = self.training
        self.eval()
        action = self.rest_action(len(prompts)) if actions is None else self.action_batch(actions)
        memory = self.action_memory(action)
        text = self.tokenize(prompts, left_pad=not self.is_encoder_decoder)
        if self.is_encoder_decoder:
            low = self.lower_by_length(text.input_ids, text.attention_mask)
            hidden, _ = self.cmt(low, self.positions(text.attention_mask), memory, text.attention_mask)
            ids = self.adapter.generate(hidden, text.attention_mask, **kw)
            if on_finish is not None:
                on_finish(len(prompts))
        else:
            state = _DecodeState(memory, self.positions(text.attention_mask))
            prompt_lengths = text.attention_mask.long().sum(1)

            def draft_logits(ids: Tensor, mask: Tensor, pos: Tensor, rows: Tensor, wanted: Tensor) -> Tensor:
                """A drafted check's pass from the lower stack's states, which the prompt's
                trajectory pass can then reuse (``lower_states_reused``)."""
                state.injecting = False  # the split block's hook stays out of the lower stack
                try:
                    low = self.lower_of_distinct(ids, mask, left_pad=True, prefixes=prompt_lengths[rows].tolist())
                finally:
                    state.injecting = True
                hidden, _ = self.cmt(low, pos, memory.select(rows), mask)
                return self.adapter.upper_logits(hidden, mask, rows=wanted)

            with self.adapter.inject(lambda hs: self.cmt(hs, *state.cmt_inputs(hs))[0] if state.injecting else hs):
                ids = self.adapter.generate(text.input_ids, text.attention_mask, on_rows=state, slots=batch_size,
                                            on_finish=on_finish, drafts=drafts, logits_at=draft_logits, **kw)
        self.train(was_training)
        return [s.strip() for s in self.tokenizer.batch_decode(ids, skip_special_tokens=True)]
