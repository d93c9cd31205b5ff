"""T5 family (t5, mt5; covers t5-small/base/large and every FLAN-T5 checkpoint)."""
from __future__ import annotations

from torch import Tensor, nn

from .base import EncoderDecoderAdapter, register_adapter


@register_adapter("t5", "mt5")
class T5Adapter(EncoderDecoderAdapter):
    translate_prompt = "translate English to German: {sentence}"  # T5's own task prefix
    echo_prompt = "translate English to English: {text}"

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.encoder.block

    def encoder_part(self, hidden, input_ids, attention_mask, start, end, finish) -> Tensor:
        from transformers.masking_utils import create_bidirectional_mask

        enc = self.llm.encoder
        if input_ids is not None:
            hidden = enc.dropout(enc.embed_tokens(input_ids))
        mask = create_bidirectional_mask(config=enc.config, inputs_embeds=hidden, attention_mask=attention_mask)
        # T5 shares one relative position bias, owned by block 0, across all blocks; a
        # slice that does not start at 0 must get it from there.
        length = hidden.shape[1]
        bias = enc.block[0].layer[0].SelfAttention.compute_bias(length, length, device=hidden.device)
        for block in enc.block[start:end]:
            hidden = block(hidden, mask, bias)[0]
        if finish:
            hidden = enc.dropout(enc.final_layer_norm(hidden))
        return hidden

    def query_norm(self, hidden: Tensor) -> Tensor:
        if self.split == self.num_blocks:  # the encoder output: already normalised
            return hidden
        return self.blocks[self.split].layer[0].layer_norm(hidden)

    def upper_module_prefixes(self) -> list[str]:
        upper = [f"encoder.block.{i}." for i in range(self.split, self.num_blocks)]
        return upper + ["decoder."]
