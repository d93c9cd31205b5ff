"""BART family (bart, mbart). mBART adds a final encoder LayerNorm; BART has none."""
from __future__ import annotations

from torch import Tensor, nn

from .base import EncoderDecoderAdapter, register_adapter


@register_adapter("bart", "mbart")
class BartAdapter(EncoderDecoderAdapter):
    lora_target_modules = ("q_proj", "v_proj")  # peft's default for bart; peft has none for mbart
    position_table_key = "max_position_embeddings"

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.model.encoder.layers

    def encoder_part(self, hidden, input_ids, attention_mask, start, end, finish) -> Tensor:
        from transformers.masking_utils import create_bidirectional_mask

        enc = self.llm.model.encoder
        if input_ids is not None:
            embeds = enc.embed_tokens(input_ids)
            hidden = embeds + enc.embed_positions(embeds[:, :, -1]).to(embeds.device)
            hidden = enc.layernorm_embedding(hidden)
            hidden = nn.functional.dropout(hidden, p=enc.dropout, training=enc.training)
        mask = create_bidirectional_mask(config=enc.config, inputs_embeds=hidden, attention_mask=attention_mask)
        for layer in enc.layers[start:end]:
            out = layer(hidden, mask)
            hidden = out[0] if isinstance(out, tuple) else out
        if finish and getattr(enc, "layer_norm", None) is not None:
            hidden = enc.layer_norm(hidden)
        return hidden

    def upper_module_prefixes(self) -> list[str]:
        upper = [f"model.encoder.layers.{i}." for i in range(self.split, self.num_blocks)]
        return upper + ["model.encoder.layer_norm", "model.decoder."]
