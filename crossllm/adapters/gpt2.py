"""GPT-2 family: learned absolute positions added at the embedding, ``transformer.h`` blocks."""
from __future__ import annotations

from torch import Tensor, nn

from .base import DecoderOnlyAdapter, register_adapter


@register_adapter("gpt2")
class GPT2Adapter(DecoderOnlyAdapter):
    position_table_key = "n_positions"

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.transformer.h

    def embed(self, input_ids: Tensor, position_ids: Tensor) -> Tensor:
        tr = self.llm.transformer
        return tr.drop(tr.wte(input_ids) + tr.wpe(position_ids))

    def block_context(self, hidden, attention_mask, position_ids) -> dict:
        from transformers.masking_utils import create_causal_mask

        mask = create_causal_mask(config=self.config, inputs_embeds=hidden, attention_mask=attention_mask,
                                  cache=None, position_ids=position_ids)
        return {"mask": mask, "position_ids": position_ids}

    def run_block(self, index, hidden, ctx) -> Tensor:
        out = self.blocks[index](hidden, None, ctx["mask"], position_ids=ctx["position_ids"], use_cache=False)
        return out[0] if isinstance(out, tuple) else out

    def query_norm(self, hidden: Tensor) -> Tensor:
        return self.blocks[self.split].ln_1(hidden)

    def head(self, hidden: Tensor) -> Tensor:
        return self.llm.lm_head(self.llm.transformer.ln_f(hidden))

    def upper_module_prefixes(self) -> list[str]:
        return [f"transformer.h.{i}." for i in range(self.split, self.num_blocks)]
