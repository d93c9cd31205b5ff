"""The split-point contract: how to run a Hugging Face LLM below and above a cut.

A family module (t5.py, llama.py, ...) subclasses :class:`EncoderDecoderAdapter` or
:class:`DecoderOnlyAdapter`, implements a handful of small methods that know where the
family keeps its blocks and how it calls them, and registers itself for the HF
``config.model_type`` values it covers. Everything else (validation, generation, the
hook that injects the CMT during decoding) is shared here.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from contextlib import contextmanager, nullcontext
from typing import Callable, ClassVar, Iterator, Sequence

import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..configuration.registry import Registry
from .budgets import hf_generate
from .drafted import LogitsAt
from .split_states import SplitStates
from .greedy import eos_ids, greedy_generate, plain_greedy

# A labelled batch's upper stack runs packed (one row, no padding) up to this many valid
# tokens. The packed attention is one (N, N) block: a training batch of SmolLM2 has 64-190
# tokens, but past a few thousand the block would cost more than the padding it saves.
PACK_TOKENS = 1024

ADAPTERS: Registry[type["SplitAdapter"]] = Registry(
    "model family",
    "To add one, write a SplitAdapter subclass in crossllm/adapters/<family>.py and decorate it with "
    "@register_adapter('<model_type>') (see docs/extending.md, 'A model family').",
)


def register_adapter(*model_types: str):
    def deco(cls):
        cls.model_types = tuple(model_types)
        return ADAPTERS.register(*model_types)(cls)

    return deco


def adapter_for(llm: nn.Module, split: int | None = None) -> "SplitAdapter":
    model_type = getattr(llm.config, "model_type", None)
    if model_type not in ADAPTERS:
        raise ConfigError(
            f"unsupported architecture {model_type!r} ({type(llm).__name__}); registered families: "
            f"{', '.join(ADAPTERS.names())}. {ADAPTERS.how_to_add}"
        )
    return ADAPTERS.get(model_type)(llm, split)


class SplitAdapter(ABC):
    """Runs a frozen HF model in two halves around ``split``."""

    model_types: ClassVar[tuple[str, ...]] = ()
    is_encoder_decoder: ClassVar[bool]

    def __init__(self, llm: nn.Module, split: int | None = None):
        self.llm = llm
        self.config = llm.config
        lo, hi = self.split_range
        if split is None:
            split = self.default_split
        if not isinstance(split, int) or not lo <= split <= hi:
            raise ConfigError(
                f"split={split!r} is out of range for {self.config.model_type} with {self.num_blocks} "
                f"{'encoder ' if self.is_encoder_decoder else ''}blocks; valid: {lo}..{hi} "
                f"(default {self.default_split})"
            )
        self.split = split

    # --- what a family module provides
    @property
    @abstractmethod
    def blocks(self) -> nn.ModuleList:
        """The block list that ``split`` indexes (the encoder's for encoder-decoder models)."""

    @property
    def num_blocks(self) -> int:
        return len(self.blocks)

    @property
    def hidden_size(self) -> int:
        return int(getattr(self.config, "d_model", None) or self.config.hidden_size)

    @property
    @abstractmethod
    def split_range(self) -> tuple[int, int]: ...

    @property
    @abstractmethod
    def default_split(self) -> int: ...

    @abstractmethod
    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        """Hidden states at the split, (B, L, H)."""

    @abstractmethod
    def states_at(self, input_ids: Tensor, attention_mask: Tensor, layer: int) -> Tensor:
        """Hidden states of the frozen model (no CMT) after its block ``layer`` (1-based; the
        encoder's for an encoder-decoder), (B, L, H). ``lower`` is ``states_at(split)``."""

    @abstractmethod
    def upper_logits(self, hidden: Tensor, attention_mask: Tensor, **kwargs) -> Tensor:
        """Logits of the stack above the split, given the (CMT-modified) hidden states."""

    def query_norm(self, hidden: Tensor) -> Tensor:
        """The hidden states at the split as the model's next block would read them (its
        input norm). The CMT's language query reads this instead of the raw residual
        stream, whose scale varies over positions by two orders of magnitude in decoder-only
        models (SmolLM2 at block 15: |h| ~ 176 per token, ~22,500 at the attention sink).
        Default: unchanged (the split is at an already normalised output)."""
        return hidden

    # LoRA defaults for the baselines: names of the linear layers to adapt, used only where
    # peft has no default for the model type (crossllm.methods.lora.mixin).
    lora_target_modules: ClassVar[tuple[str, ...]] = ()

    # --- family facts the tasks ask for (so no task looks at config.model_type)
    # The translate prompt a base model of the family answers ("{sentence}" is replaced).
    translate_prompt: ClassVar[str] = "Translate English to German: {sentence}\nGerman:"
    # h-vector loss: a prompt whose frozen states make the LLM say "{text}" (T5 echoes it).
    echo_prompt: ClassVar[str] = "{text}"
    # The config field with the size of a learned position table: a longer sequence is an
    # index error deep in torch. None: rotary or relative positions, no hard limit.
    position_table_key: ClassVar[str | None] = None

    def max_positions(self) -> int | None:
        """The longest sequence the position table takes (None: no hard limit)."""
        return getattr(self.config, self.position_table_key, None) if self.position_table_key else None

    def upper_module_prefixes(self) -> list[str]:
        """Qualified-name prefixes of the modules above the split (for CMT + LoRA)."""
        raise NotImplementedError


class EncoderDecoderAdapter(SplitAdapter):
    """``split=k`` cuts after encoder block k; k = n (the default) cuts at the encoder output
    (after the final encoder norm), which is where CrossT5 inserts the CMT."""

    is_encoder_decoder = True

    @property
    def split_range(self) -> tuple[int, int]:
        return 1, self.num_blocks

    @property
    def default_split(self) -> int:
        return self.num_blocks

    @abstractmethod
    def encoder_part(self, hidden: Tensor | None, input_ids: Tensor | None, attention_mask: Tensor,
                     start: int, end: int, finish: bool) -> Tensor:
        """Run encoder blocks [start, end) (embedding first when ``input_ids`` is given,
        the final encoder norm last when ``finish``)."""

    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        return self.states_at(input_ids, attention_mask, self.split)

    def states_at(self, input_ids: Tensor, attention_mask: Tensor, layer: int) -> Tensor:
        """The frozen encoder's states after block ``layer`` (no CMT), (B, L, H)."""
        return self.encoder_part(None, input_ids, attention_mask, 0, layer, finish=layer == self.num_blocks)

    def encoder_output(self, hidden: Tensor, attention_mask: Tensor) -> Tensor:
        """The rest of the encoder above the split (nothing at the boundary)."""
        if self.split == self.num_blocks:
            return hidden
        return self.encoder_part(hidden, None, attention_mask, self.split, self.num_blocks, finish=True)

    def upper_logits(self, hidden: Tensor, attention_mask: Tensor, decoder_input_ids: Tensor | None = None,
                     rows: Tensor | None = None) -> Tensor:
        """Logits (B, L_dec, V), or (N, V) at the N decoder positions where the (B, L_dec) bool
        ``rows`` is set (training reads the head only where a label is, not on padding)."""
        from transformers.modeling_outputs import BaseModelOutput

        enc = BaseModelOutput(last_hidden_state=self.encoder_output(hidden, attention_mask))
        # the head is selected on its input, so whatever the family does before it (T5's
        # d_model**-0.5 rescaling) and after it (BART's final_logits_bias) stays HF's own
        head = self.llm.get_output_embeddings()
        handle = None if rows is None else head.register_forward_pre_hook(lambda _m, args: (args[0][rows],))
        try:
            out = self.llm(encoder_outputs=enc, attention_mask=attention_mask,
                           decoder_input_ids=decoder_input_ids, use_cache=False)
        finally:
            if handle is not None:
                handle.remove()
        return out.logits

    def refills(self, gen_kwargs: dict) -> bool:
        """Whether ``generate`` can give a finished row's slot to a waiting prompt: never here
        (HF's encoder-decoder loop); callers run chunks instead."""
        return False

    def generate(self, hidden: Tensor, attention_mask: Tensor, **gen_kwargs) -> Tensor:
        """Generated ids (decoder side only, after the decoder start token) from the hidden
        states at the split; ``max_new_tokens`` may give one budget per row (``budgets.py``)."""
        from transformers.modeling_outputs import BaseModelOutput

        enc = BaseModelOutput(last_hidden_state=self.encoder_output(hidden, attention_mask))
        return hf_generate(self.llm, offset=1, encoder_outputs=enc, attention_mask=attention_mask, **gen_kwargs)


class DecoderOnlyAdapter(SplitAdapter):
    """``split=k`` cuts after decoder block k (1..n-1), default n // 2."""

    is_encoder_decoder = False

    @property
    def split_range(self) -> tuple[int, int]:
        return 1, self.num_blocks - 1

    @property
    def default_split(self) -> int:
        return max(1, self.num_blocks // 2)

    @abstractmethod
    def embed(self, input_ids: Tensor, position_ids: Tensor) -> Tensor: ...

    @abstractmethod
    def block_context(self, hidden: Tensor, attention_mask: Tensor, position_ids: Tensor) -> dict:
        """Whatever the family's blocks need besides the hidden states (masks, rotary tables)."""

    @abstractmethod
    def run_block(self, index: int, hidden: Tensor, ctx: dict) -> Tensor: ...

    @abstractmethod
    def head(self, hidden: Tensor) -> Tensor:
        """Final norm + LM head."""

    @staticmethod
    def positions(attention_mask: Tensor) -> Tensor:
        """Position ids that skip left padding, as HF generation computes them."""
        pos = attention_mask.long().cumsum(-1) - 1
        return pos.clamp(min=0)

    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        return self.states_at(input_ids, attention_mask, self.split)

    def states_at(self, input_ids: Tensor, attention_mask: Tensor, layer: int) -> Tensor:
        """The frozen stack's states after block ``layer`` (no CMT), (B, L, H)."""
        pos = self.positions(attention_mask)
        hidden = self.embed(input_ids, pos)
        ctx = self.block_context(hidden, attention_mask, pos)
        for i in range(layer):
            hidden = self.run_block(i, hidden, ctx)
        return hidden

    def upper_logits(self, hidden: Tensor, attention_mask: Tensor, rows: Tensor | None = None) -> Tensor:
        """Logits (B, L, V), or (N, V) at the N positions where the (B, L) bool ``rows`` is set:
        the head is the largest matmul of a small decoder-only model (SmolLM2: 49k x 576),
        and training reads it only where a label is. With ``rows``, a padded batch of at most
        ``PACK_TOKENS`` valid tokens runs packed (``_packed_upper``)."""
        pos = self.positions(attention_mask)
        valid = attention_mask.bool()
        if rows is not None and not bool(valid.all()) and int(valid.sum()) <= PACK_TOKENS \
                and not bool((rows & ~valid).any()):
            return self.head(self._packed_upper(hidden[valid][None], pos[valid][None])[0][rows[valid]])
        ctx = self.block_context(hidden, attention_mask, pos)
        for i in range(self.split, self.num_blocks):
            hidden = self.run_block(i, hidden, ctx)
        return self.head(hidden if rows is None else hidden[rows])

    def _packed_upper(self, hidden: Tensor, positions: Tensor) -> Tensor:
        """The blocks above the split on one row holding every sequence's valid tokens back to
        back, (1, N, H). Each sequence's positions start at 0, which is how HF's mask functions
        recognise packed sequences (no 2D mask): attention stays within each sequence, causal
        and, where a block slides, windowed. Nothing is computed for padding, a quarter of a
        describe batch's upper-stack work (docs/history/benchmarks-2026-12.md)."""
        ctx = self.block_context(hidden, None, positions)
        for i in range(self.split, self.num_blocks):
            hidden = self.run_block(i, hidden, ctx)
        return hidden

    @contextmanager
    def inject(self, fn: Callable[[Tensor], Tensor]) -> Iterator[None]:
        """While active, ``fn`` rewrites the hidden states leaving block ``split`` in every
        forward pass of the HF model (used for KV-cached generation with HF's own loop)."""

        def hook(_module, _args, output):
            if isinstance(output, tuple):
                return (fn(output[0]),) + tuple(output[1:])
            return fn(output)

        handle = self.blocks[self.split - 1].register_forward_hook(hook)
        try:
            yield
        finally:
            handle.remove()

    def refills(self, gen_kwargs: dict) -> bool:
        """Whether ``generate(..., slots=n)`` keeps ``n`` rows in flight: plain greedy decoding only."""
        return plain_greedy(self.llm, gen_kwargs)

    def generate(self, input_ids: Tensor, attention_mask: Tensor,
                 on_rows: Callable[[Tensor, Tensor], None] | None = None, slots: int | None = None,
                 on_finish: Callable[[int], None] | None = None,
                 drafts: Sequence[Sequence[int]] | None = None, logits_at: LogitsAt | None = None,
                 split_states: SplitStates | None = None, **gen_kwargs) -> Tensor:
        """New ids only (the prompt is cut off). Plain greedy decoding drops each row from the
        batch once it has ended, or with ``slots`` hands its slot to the next prompt, and
        checks ``drafts`` (guessed new ids per row) before decoding (``greedy.py``; ``on_rows``
        is told which rows are in each pass, ``logits_at`` computes a check's pass); beams,
        sampling and logits processors are HF's ``generate``, on the whole batch (``slots``,
        ``drafts`` and ``split_states`` unused: see ``refills``). ``split_states`` keeps each
        row's states at the split as the loop runs (``split_states.py``)."""
        if self.refills(gen_kwargs):
            with self.inject(split_states.see) if split_states is not None else nullcontext():
                return greedy_generate(self.llm, input_ids, attention_mask, self.positions(attention_mask),
                                       gen_kwargs["max_new_tokens"], gen_kwargs["pad_token_id"],
                                       eos_ids(self.llm, gen_kwargs), on_rows, slots, on_finish, drafts, logits_at,
                                       split_states)
        out = hf_generate(self.llm, offset=input_ids.shape[1], input_ids=input_ids, attention_mask=attention_mask,
                          **gen_kwargs)
        if on_finish is not None:
            on_finish(input_ids.shape[0])
        return out[:, input_ids.shape[1]:]
