"""Llama-style decoders (llama, mistral, qwen2: SmolLM2, TinyLlama, Qwen2.5, Mistral):
``model.layers`` with rotary positions, optionally sliding-window layers."""
from __future__ import annotations

from torch import Tensor, nn

from .base import DecoderOnlyAdapter, register_adapter


@register_adapter("llama", "mistral", "qwen2")
class LlamaAdapter(DecoderOnlyAdapter):

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.model.layers

    def embed(self, input_ids: Tensor, position_ids: Tensor) -> Tensor:
        return self.llm.model.embed_tokens(input_ids)

    def block_context(self, hidden, attention_mask, position_ids) -> dict:
        from transformers.masking_utils import create_causal_mask, create_sliding_window_causal_mask

        kw = dict(config=self.config, inputs_embeds=hidden, attention_mask=attention_mask,
                  cache=None, position_ids=position_ids)
        masks = {"full_attention": create_causal_mask(**kw)}
        layer_types = getattr(self.config, "layer_types", None)
        if not layer_types:  # mistral has no layer_types: with a window set, every block slides (as in HF)
            kind = "sliding_attention" if getattr(self.config, "sliding_window", None) else "full_attention"
            layer_types = [kind] * self.num_blocks
        if "sliding_attention" in layer_types:
            masks["sliding_attention"] = create_sliding_window_causal_mask(**kw)
        rotary = self.llm.model.rotary_emb(hidden, position_ids=position_ids)
        return {"masks": [masks[t] for t in layer_types], "rotary": rotary, "position_ids": position_ids}

    def run_block(self, index, hidden, ctx) -> Tensor:
        out = self.blocks[index](hidden, attention_mask=ctx["masks"][index], position_embeddings=ctx["rotary"],
                                 position_ids=ctx["position_ids"], cache=None, use_cache=False)
        return out[0] if isinstance(out, tuple) else out

    def query_norm(self, hidden: Tensor) -> Tensor:
        return self.blocks[self.split].input_layernorm(hidden)

    def head(self, hidden: Tensor) -> Tensor:
        return self.llm.lm_head(self.llm.model.norm(hidden))

    def upper_module_prefixes(self) -> list[str]:
        return [f"model.layers.{i}." for i in range(self.split, self.num_blocks)]
