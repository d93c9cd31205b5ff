"""Add a model family: a split adapter for GPT-NeoX (Pythia), checked, trained and evaluated.

    python examples/custom_family.py                          # EleutherAI/pythia-70m (hub or HF cache)
    CROSSLLM_EXAMPLE_TINY=1 python examples/custom_family.py  # seconds: tiny random GPT-NeoX, synthetic data

An adapter tells crossllm where a family keeps its blocks and how to call them: embeddings,
whatever the blocks need besides the hidden states (mask, rotary tables), one block, and the
head. It registers itself for the Hugging Face ``config.model_type`` values it covers.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from crossllm import CrossModel, load_config
from crossllm.adapters import ADAPTERS, DecoderOnlyAdapter, register_adapter
from crossllm.evaluation.runner import evaluate_command
from crossllm.training.train import train

from _tiny import TINY, tiny_overrides, workdir  # the seconds-long smoke-test mode (CROSSLLM_EXAMPLE_TINY=1)


class GPTNeoXAdapter(DecoderOnlyAdapter):
    # The LoRA baselines take peft's targets for gpt_neox (query_key_value); a family peft does
    # not map would name them here: lora_target_modules = (...).

    @property
    def blocks(self) -> nn.ModuleList:
        return self.llm.gpt_neox.layers

    def embed(self, input_ids: Tensor, position_ids: Tensor) -> Tensor:
        m = self.llm.gpt_neox
        return m.emb_dropout(m.embed_in(input_ids))  # rotary positions: nothing added here

    def block_context(self, hidden, attention_mask, position_ids) -> dict:
        from transformers.masking_utils import create_causal_mask

        mask = create_causal_mask(config=self.config, inputs_embeds=hidden, attention_mask=attention_mask,
                                  cache=None, position_ids=position_ids)
        rotary = self.llm.gpt_neox.rotary_emb(hidden, position_ids=position_ids)
        return {"mask": mask, "rotary": rotary, "position_ids": position_ids}

    def run_block(self, index, hidden, ctx) -> Tensor:
        out = self.blocks[index](hidden, attention_mask=ctx["mask"], position_ids=ctx["position_ids"],
                                 position_embeddings=ctx["rotary"], use_cache=False)
        return out[0] if isinstance(out, tuple) else out

    def head(self, hidden: Tensor) -> Tensor:
        return self.llm.lm_head(self.llm.gpt_neox.final_layer_norm(hidden))

    def upper_module_prefixes(self) -> list[str]:
        return [f"gpt_neox.layers.{i}." for i in range(self.split, self.num_blocks)]


if "gpt_neox" not in ADAPTERS:  # a later crossllm may ship one; the registry rejects duplicates
    register_adapter("gpt_neox")(GPTNeoXAdapter)


def tiny_gpt_neox(directory: Path) -> Path:
    """A 4-block random GPT-NeoX with crossllm's tiny test tokenizer."""
    from transformers import GPTNeoXConfig, GPTNeoXForCausalLM

    from crossllm.testing import build_tokenizer

    tok = build_tokenizer(encoder_decoder=False)
    cfg = GPTNeoXConfig(vocab_size=len(tok), hidden_size=32, num_hidden_layers=4, num_attention_heads=4,
                        intermediate_size=64, max_position_embeddings=128, pad_token_id=0, eos_token_id=1,
                        bos_token_id=3, hidden_dropout=0.0, attention_dropout=0.0)
    torch.manual_seed(0)
    GPTNeoXForCausalLM(cfg).save_pretrained(directory)
    tok.save_pretrained(directory)
    return directory


def main() -> None:
    llm = str(tiny_gpt_neox(workdir() / "llm")) if TINY else "EleutherAI/pythia-70m"

    # The contract every family must meet: a fresh CrossModel (zero-initialised residual) is
    # exactly the unsplit LLM. Compare next-token logits on a prompt.
    model = CrossModel.from_pretrained(llm, split=2 if TINY else 3).eval()
    text = model.tokenize(["execute: push the red cube"])
    with torch.no_grad():
        ours = model(text, model.rest_action(1)).logits
        theirs = model.llm(input_ids=text.input_ids, attention_mask=text.attention_mask).logits
    print(f"split {model.adapter.split} of {model.adapter.num_blocks}: max |logit difference| "
          f"{(ours - theirs).abs().max().item():.2e}")

    overrides = tiny_overrides("gpt_neox", llm=llm) if TINY else [
        f"model.llm={llm}", "model.split=3", "data.source=auto", "train.max_steps=300", "train.lr=1e-3",
        "out=runs/pythia-70m"]
    cfg = load_config(None, overrides)
    train(cfg, progress=not TINY)
    out = evaluate_command(str(cfg.out), signals=["describe", "execute"], limit=4 if TINY else 120,
                           progress=not TINY)
    print(f"wrote {out / 'report.md'}")


if __name__ == "__main__":
    main()
