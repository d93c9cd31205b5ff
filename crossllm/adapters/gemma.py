"""Gemma 2 and Gemma 3 text decoders (gemma2, gemma3_text: Gemma-2-2B, Gemma-3-270M/1B).

What differs from the Llama family, all of it mirrored from transformers' own forward:

* scaled embeddings: token embeddings times sqrt(hidden_size), the factor rounded to the
  model's dtype (``Gemma*TextScaledWordEmbedding`` does this in the installed transformers;
  older versions multiplied in the model's forward, which the fallback below reproduces);
* per-layer-type attention: ``config.layer_types`` mixes ``sliding_attention`` and
  ``full_attention`` blocks, each with its own mask;
* per-layer-type rotary tables in Gemma 3 (local base 10k for sliding, global 1M for full
  blocks: ``rope_parameters`` keyed by layer type); Gemma 2 has one table;
* the final norm, LM head, then ``final_logit_softcapping`` (Gemma 2: 30) where the config
  sets it: ``cap * tanh(logits / cap)``;
* four norms per block: ``input_layernorm`` is the one the next block reads first, so the
  CMT's query reads the split states through it.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from .base import DecoderOnlyAdapter, register_adapter


@register_adapter("gemma2", "gemma3_text")
class GemmaAdapter(DecoderOnlyAdapter):

    def __init__(self, llm: nn.Module, split: int | None = None):
        if getattr(llm.config, "use_bidirectional_attention", False):
            raise ConfigError(
                f"{llm.config.model_type} with use_bidirectional_attention=True (an embedding model such as "
                f"EmbeddingGemma) is not a causal LM: crossllm splits causal decoders only")
        super().__init__(llm, split)

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.model.layers

    @property
    def layer_types(self) -> list[str]:
        return list(getattr(self.config, "layer_types", None) or ["full_attention"] * self.num_blocks)

    def embed(self, input_ids: Tensor, position_ids: Tensor) -> Tensor:
        emb = self.llm.model.embed_tokens
        hidden = emb(input_ids)
        if not hasattr(emb, "embed_scale"):  # a plain nn.Embedding: scale as HF's forward did
            hidden = hidden * torch.tensor(self.hidden_size ** 0.5, dtype=hidden.dtype)
        return hidden

    def block_context(self, hidden, attention_mask, position_ids) -> dict:
        from transformers.masking_utils import create_causal_mask, create_sliding_window_causal_mask

        kw = dict(config=self.config, inputs_embeds=hidden, attention_mask=attention_mask,
                  cache=None, position_ids=position_ids)
        types = self.layer_types
        masks = {"full_attention": create_causal_mask(**kw)} if "full_attention" in types else {}
        if "sliding_attention" in types:
            masks["sliding_attention"] = create_sliding_window_causal_mask(**kw)
        rotary_emb = self.llm.model.rotary_emb
        rope = getattr(self.config, "rope_parameters", None)
        if isinstance(rope, dict) and all(t in rope for t in set(types)):  # Gemma 3: a table per type
            tables = {t: rotary_emb(hidden, position_ids, t) for t in set(types)}
        else:  # Gemma 2: one table for every block
            table = rotary_emb(hidden, position_ids)
            tables = {t: table for t in set(types)}
        return {"masks": [masks[t] for t in types], "rotary": [tables[t] for t in types],
                "position_ids": position_ids}

    def run_block(self, index, hidden, ctx) -> Tensor:
        out = self.blocks[index](hidden, attention_mask=ctx["masks"][index], position_embeddings=ctx["rotary"][index],
                                 position_ids=ctx["position_ids"], cache=None, use_cache=False)
        return out[0] if isinstance(out, tuple) else out

    def query_norm(self, hidden: Tensor) -> Tensor:
        return self.blocks[self.split].input_layernorm(hidden)

    def head(self, hidden: Tensor) -> Tensor:
        logits = self.llm.lm_head(self.llm.model.norm(hidden))
        cap = getattr(self.config, "final_logit_softcapping", None)
        if cap is not None:
            logits = torch.tanh(logits / cap) * cap
        return logits

    def upper_module_prefixes(self) -> list[str]:
        return [f"model.layers.{i}." for i in range(self.split, self.num_blocks)]
