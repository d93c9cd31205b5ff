"""``lora-early-fusion``: CrossT5's Fig. 1a baseline. No CMT; the action encoding becomes
``lora.soft_prompts`` vectors placed with the language input embeddings (encoder-decoder:
before the encoder input; decoder-only: before the prompt, behind its first token, the
attention sink, see ``_fuse``), and the whole LLM is adapted with LoRA. The action
decoder reads the hidden states at the split layer (the output of block ``split - 1``,
caught by a forward hook), mean-pooled over the soft prompts and the prompt tokens (a
decoder's first token excepted) and layer-normed.

For the h-vector language loss (translate with ``train.loss=mixed``) :meth:`lower` gives
the frozen reference: the same split-layer states of the base LLM (LoRA disabled, no
soft prompts), and ``CrossOutput.hidden`` the adapted model's states at the text
positions, so the loss keeps the soft prompts and the adapted lower stack from changing
what the frozen LLM computes for the text.
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator, Sequence

import torch
from torch import Tensor, nn

from ...action.lstm import ActionBatch, ActionEncoder
from ...adapters.budgets import hf_generate
from ...model.modeling import CrossModel, CrossOutput, generate_in_chunks
from ...model.text import TextBatch
from ..lora.mixin import LoRAMixin


class _StopForward(Exception):
    """Raised by the capture hook when nothing above the split is needed."""


@contextmanager
def _capture(block: nn.Module, stop: bool) -> Iterator[dict]:
    store: dict[str, Tensor] = {}

    def hook(_module, _args, output):
        store["hidden"] = output[0] if isinstance(output, tuple) else output
        if stop:
            raise _StopForward

    handle = block.register_forward_hook(hook)
    try:
        yield store
    except _StopForward:
        pass
    finally:
        handle.remove()


class SoftPrompts(nn.Module):
    """Masked mean of the action encoding -> ``n`` vectors of the LLM's embedding width."""

    def __init__(self, action_size: int, hidden_size: int, n: int, embedding_std: float):
        super().__init__()
        self.n, self.hidden_size = n, hidden_size
        self.proj = nn.Linear(action_size, n * hidden_size)
        self.norm = nn.LayerNorm(hidden_size)
        # start at the scale of real token embeddings (T5's are ~100x Llama's)
        nn.init.constant_(self.norm.weight, embedding_std)

    def forward(self, encoding: Tensor, mask: Tensor) -> Tensor:
        w = mask.unsqueeze(-1).to(encoding.dtype)
        pooled = (encoding * w).sum(1) / w.sum(1).clamp(min=1.0)
        return self.norm(self.proj(pooled).view(-1, self.n, self.hidden_size))


class EarlyFusionModel(LoRAMixin, CrossModel):
    def _build_modules(self) -> None:  # no CMT: the action enters as soft prompts
        a, h = self.config.action, self.adapter.hidden_size
        self.action_encoder = ActionEncoder(a.vision_dim + a.joint_dim, a.hidden, a.encoder_layers)
        embedding = self.llm.get_input_embeddings().weight
        self.fusion = SoftPrompts(self.action_encoder.output_size, h, self.config.lora.soft_prompts,
                                  float(embedding.detach().float().std()))
        # raw LLM states (norm ~170 in SmolLM2) normalised, as the CMT's pooled output is
        self.pool_norm = nn.LayerNorm(h)
        self._build_action_decoder(h)
        self._attach_lora(self.matching_modules())  # the whole LLM

    # ------------------------------------------------------------------ pieces
    def soft_prompts(self, action: ActionBatch) -> Tensor:
        return self.fusion(self.action_encoder(action.features, action.lengths), action.mask)

    def _fuse(self, text: TextBatch, soft: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Insert the soft prompts into each row (after any left padding): encoder-decoder, before
        the first token; decoder-only, after it. Returns embeddings, attention mask, pooling mask
        (soft prompts + prompt) and the index of each text token in the fused sequence.

        Why after the first token in a decoder: the first position is the model's attention sink
        (the BOS where the tokenizer adds one). SmolLM2-135M's state there at block 15 has norm
        ~23,000 against ~170 elsewhere; soft prompts in front would take it over and leave the first
        text token without it, a difference the h-vector loss sees as MSE ~1e6 at that position and
        cannot train away (docs/baselines.md)."""
        b, n = text.input_ids.shape
        p = soft.shape[1]
        embeds = self.llm.get_input_embeddings()(text.input_ids)
        lead = (text.attention_mask.cumsum(1) == 0).sum(1, keepdim=True)  # left padding per row
        start = lead if self.is_encoder_decoder else lead + 1
        steps = torch.arange(n, device=embeds.device)[None]
        text_at = steps + p * (steps >= start)
        soft_at = start + torch.arange(p, device=embeds.device)[None]
        h = embeds.shape[-1]
        fused = embeds.new_zeros(b, n + p, h).scatter(1, text_at[..., None].expand(-1, -1, h), embeds)
        fused = fused.scatter(1, soft_at[..., None].expand(-1, -1, h), soft.to(embeds.dtype))
        mask = text.attention_mask.new_zeros(b, n + p).scatter(1, text_at, text.attention_mask)
        mask = mask.scatter(1, soft_at, torch.ones_like(soft_at, dtype=mask.dtype))
        pool = text.prompt_mask.new_zeros(b, n + p).scatter(1, text_at, text.prompt_mask)
        pool = pool.scatter(1, soft_at, torch.ones_like(soft_at, dtype=pool.dtype))
        if not self.is_encoder_decoder:  # the sink sees no action and would dominate the mean
            pool = pool.scatter(1, lead, torch.zeros_like(lead, dtype=pool.dtype))
        return fused, mask, pool, text_at

    def _run(self, embeds: Tensor, mask: Tensor, labels: Tensor | None, logits: bool) -> tuple[Tensor, Tensor | None]:
        """(split-layer states, logits or None) of the (adapted) LLM on input embeddings."""
        block = self.adapter.blocks[self.adapter.split - 1]
        with _capture(block, stop=not logits) as store:
            if self.is_encoder_decoder and not logits:
                self.llm.get_encoder()(inputs_embeds=embeds, attention_mask=mask)
            elif self.is_encoder_decoder:
                out = self.llm(inputs_embeds=embeds, attention_mask=mask, labels=labels, use_cache=False).logits
            else:
                out = self.llm(inputs_embeds=embeds, attention_mask=mask, position_ids=self.adapter.positions(mask),
                               use_cache=False).logits
        return store["hidden"], (out if logits else None)

    @torch.no_grad()
    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        """The frozen reference at the split: base LLM (LoRA off), text only."""
        with self.adapter_disabled():
            embeds = self.llm.get_input_embeddings()(input_ids)
            hidden, _ = self._run(embeds, attention_mask, None, logits=False)
        return hidden

    def forward(self, text: TextBatch, action: ActionBatch, lower: Tensor | None = None,
                logits: bool = True, joints: bool = True, hidden: bool = True) -> CrossOutput:
        if joints and not hidden and not logits and self.command_only(action):
            return self.policy_output(text, action)
        low = self.lower(text.input_ids, text.attention_mask) if lower is None else lower
        embeds, mask, pool, text_at = self._fuse(text, self.soft_prompts(action))
        want_logits = logits and (text.labels is not None or not self.is_encoder_decoder)
        labels = text.labels if self.is_encoder_decoder else None
        states, out_logits = self._run(embeds, mask, labels, want_logits)
        if out_logits is not None and not self.is_encoder_decoder:  # back to the text positions
            out_logits = out_logits.gather(1, text_at[..., None].expand(-1, -1, out_logits.shape[-1]))
        hidden = states.gather(1, text_at[..., None].expand(-1, -1, states.shape[-1]))
        w = pool.unsqueeze(-1).to(states.dtype)
        pooled = self.pool_norm((states * w).sum(1) / w.sum(1).clamp(min=1.0))
        traj, aux = self.decode_joints(text, action, pooled) if joints else (None, None)
        return CrossOutput(low, hidden, pooled, traj, out_logits, None, aux)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def generate_text(self, prompts: Sequence[str], actions=None, max_new_tokens: int | Sequence[int] = 32,
                      num_beams: int = 1, batch_size: int | None = None,
                      on_finish: Callable[[int], None] | None = None,
                      drafts: Sequence[Sequence[int]] | None = None, **gen_kwargs) -> list[str]:
        """Batched, KV-cached generation from the fused embeddings (HF's own loop), in chunks
        of ``batch_size`` prompts if given (``drafts`` unused: HF's loop checks none)."""
        prompts = list(prompts)
        if batch_size is not None and batch_size < len(prompts):
            return generate_in_chunks(self.generate_text, prompts, actions, batch_size, on_finish,
                                      max_new_tokens=max_new_tokens, num_beams=num_beams, **gen_kwargs)
        was_training = self.training
        self.eval()
        action = self.rest_action(len(prompts)) if actions is None else self.action_batch(actions)
        text = self.tokenize(prompts, left_pad=not self.is_encoder_decoder)
        embeds, mask, _, _ = self._fuse(text, self.soft_prompts(action))
        # with inputs_embeds only, HF returns just the new tokens for both kinds of model
        # an encoder-decoder's ids start with the decoder start token
        ids = hf_generate(self.llm, max_new_tokens, self.tokenizer.pad_token_id, offset=int(self.is_encoder_decoder),
                          inputs_embeds=embeds, attention_mask=mask, num_beams=num_beams, do_sample=False,
                          **gen_kwargs)
        self.train(was_training)
        if on_finish is not None:
            on_finish(len(prompts))
        return [s.strip() for s in self.tokenizer.batch_decode(ids, skip_special_tokens=True)]
