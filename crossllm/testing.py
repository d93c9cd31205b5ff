"""Tiny models and tokenizers built in code, for tests, examples and CI (no hub needed).

``build_tiny_llm(family, directory)`` writes an HF model directory (config, random
weights, a byte-level BPE tokenizer trained on a small corpus) that ``from_pretrained``
loads like any downloaded checkpoint.
"""
from __future__ import annotations

from pathlib import Path

import torch

TINY_FAMILIES = ("t5", "mt5", "bart", "mbart", "gpt2", "llama", "mistral", "qwen2", "gemma2", "gemma3_text")

# Sliding-window attention in the tiny models: a window of 4 tokens, so that it changes the
# output on the tests' prompts (10+ tokens). Gemma gets 6 blocks mixing sliding and full
# attention, so that splits 2..4 have both kinds on both sides.
TINY_SLIDING_WINDOW = 4
TINY_LAYERS = {"gemma2": 6, "gemma3_text": 6}


def tiny_layer_types(layers: int) -> list[str]:
    """sliding, full, sliding, sliding, full, sliding, ... (every third block full)."""
    return ["full_attention" if i % 3 == 1 else "sliding_attention" for i in range(layers)]

_CORPUS = [
    "describe: execute: repeat action: repeat language: translate English to German:",
    "push pull slide to left slide to right move up move down move left move right",
    "red green blue yellow purple orange scarlet lime azure blonde violet amber",
    "The robot pushes the red cube. Der Roboter schiebt den roten Wuerfel.",
    "European Commission announcement press release today the council agreed",
    "Please push the red cube now. Would you please pull the green cube? Shove blue.",
    "0123456789 , . ; : ! ? - ' \" ( )",
]


def build_tokenizer(encoder_decoder: bool, vocab_size: int = 320):
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    specials = ["<pad>", "</s>", "<unk>", "<s>"]
    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=specials,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(_CORPUS * 4, trainer=trainer)
    if encoder_decoder:  # like T5: inputs and targets end with EOS
        tok.post_processor = processors.TemplateProcessing(single="$A </s>", special_tokens=[("</s>", 1)])
    else:  # like Llama: a BOS first
        tok.post_processor = processors.TemplateProcessing(single="<s> $A", special_tokens=[("<s>", 3)])
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", eos_token="</s>",
                                   unk_token="<unk>", bos_token="<s>")


def tiny_config(family: str, vocab_size: int, hidden: int = 32, layers: int | None = None):
    import transformers as tf

    layers = layers or TINY_LAYERS.get(family, 4)
    common = dict(vocab_size=vocab_size, pad_token_id=0, eos_token_id=1, bos_token_id=3)
    if family in ("t5", "mt5"):
        cls = tf.T5Config if family == "t5" else tf.MT5Config
        return cls(d_model=hidden, d_ff=2 * hidden, d_kv=8, num_heads=4, num_layers=layers,
                   num_decoder_layers=layers, decoder_start_token_id=0, dropout_rate=0.0, **common)
    if family in ("bart", "mbart"):
        cls = tf.BartConfig if family == "bart" else tf.MBartConfig
        return cls(d_model=hidden, encoder_layers=layers, decoder_layers=layers, encoder_attention_heads=4,
                   decoder_attention_heads=4, encoder_ffn_dim=2 * hidden, decoder_ffn_dim=2 * hidden,
                   max_position_embeddings=128, decoder_start_token_id=1, forced_eos_token_id=None,
                   dropout=0.0, attention_dropout=0.0, **common)
    if family == "gpt2":
        return tf.GPT2Config(n_embd=hidden, n_layer=layers, n_head=4, n_positions=128, resid_pdrop=0.0,
                             embd_pdrop=0.0, attn_pdrop=0.0, **common)
    if family in ("gemma2", "gemma3_text"):
        cls = tf.Gemma2Config if family == "gemma2" else tf.Gemma3TextConfig
        # gemma2: keep its attention and final-logit softcapping (HF's defaults, 50 and 30)
        extra = {} if family == "gemma2" else dict(rope_parameters={
            "full_attention": {"rope_type": "default", "rope_theta": 10_000.0},
            "sliding_attention": {"rope_type": "default", "rope_theta": 100.0}})  # two tables that differ
        return cls(hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers, num_attention_heads=4,
                   num_key_value_heads=2, head_dim=hidden // 4, query_pre_attn_scalar=hidden // 4,
                   max_position_embeddings=128, sliding_window=TINY_SLIDING_WINDOW,
                   layer_types=tiny_layer_types(layers), tie_word_embeddings=True, **extra, **common)
    cls = {"llama": tf.LlamaConfig, "mistral": tf.MistralConfig, "qwen2": tf.Qwen2Config}[family]
    extra = {}
    if family == "mistral":  # every block slides
        extra = {"sliding_window": TINY_SLIDING_WINDOW}
    elif family == "qwen2":  # sliding and full blocks mixed
        extra = {"use_sliding_window": True, "sliding_window": TINY_SLIDING_WINDOW,
                 "layer_types": tiny_layer_types(layers)}
    return cls(hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers, num_attention_heads=4,
               num_key_value_heads=2, max_position_embeddings=128, tie_word_embeddings=True, **extra, **common)


def build_tiny_llm(family: str, directory: str | Path, hidden: int = 32, layers: int | None = None,
                   seed: int = 0) -> Path:
    """Write a tiny random-weight model of ``family`` to ``directory`` and return the path
    (``layers``: 4 blocks per stack, 6 for Gemma, unless given)."""
    import transformers as tf

    if family not in TINY_FAMILIES:
        raise ValueError(f"unknown tiny family {family!r}; valid: {', '.join(TINY_FAMILIES)}")
    encoder_decoder = family in ("t5", "mt5", "bart", "mbart")
    tokenizer = build_tokenizer(encoder_decoder)
    config = tiny_config(family, len(tokenizer), hidden, layers)
    torch.manual_seed(seed)
    cls = tf.AutoModelForSeq2SeqLM if encoder_decoder else tf.AutoModelForCausalLM
    model = cls.from_config(config)
    directory = Path(directory)
    model.save_pretrained(directory)
    tokenizer.save_pretrained(directory)
    return directory
