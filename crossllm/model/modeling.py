"""CrossModel: the base class of every method: a frozen Hugging Face LLM, cut at a split
point, with trainable modules inserted (which ones is the method's ``_build_modules``; the
CMT's is :class:`crossllm.methods.cmt.CMTModel`). Only the inserted parts train.

The hooks at the end of the class are where methods differ for the code around them
(training, checkpoints, evaluation, ``crossllm info``), so that nothing tests a method by name."""
from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any, Callable, ClassVar, ContextManager, Iterator, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ..action.lstm import ActionBatch, ActionDecoder
from ..action.policy_head import PolicyHead
from ..action.io import Normalizers, make_action_batch
from ..adapters import adapter_for
from ..adapters.budgets import take_budgets
from ..errors import ConfigError
from . import factory
from ..training import hub
from ..training.checkpoint import save_checkpoint
from .loading import ResolvedLLM
from .lower_memo import LowerMemo
from ..configuration.method_registry import spec_of_model
from ..action.scene import execute_prompt, observation_batch
from ..configuration.schema import ModelConfig
from .command_states import CommandStates
from .text import TextBatch, encode


# The frozen lower stack runs on chunks of about this many padded tokens: a batch of CLANT
# translate prompts padded to its longest row is about half padding, and a few rows of
# similar length still make matmuls large enough (translate training batch, SmolLM2: 2.9 s
# as one padded batch, 1.5 s in chunks of 4 rows; docs/history/benchmarks-2026-12.md).
LOWER_CHUNK_TOKENS = 512


@dataclass
class CrossOutput:
    lower: Tensor | None  # frozen hidden states at the split (None: the split was not run)
    hidden: Tensor | None  # after the CMT (what the upper stack reads)
    pooled: Tensor | None  # mean CMT output over the prompt: the action decoder's context
    joints: Tensor | None  # (B, T-1, J) predicted joints at steps 1..T-1
    logits: Tensor | None  # (B, L, V); with ``logits="labelled"``: (N, V), one row per label
    logit_labels: Tensor | None = None  # (N,) the labels of those rows
    auxiliary: dict[str, Tensor] | None = None  # the policy head's auxiliary logits, by label name


class CrossModel(nn.Module):
    """A method's model: subclass it, build the trainable parts in :meth:`_build_modules`,
    implement :meth:`forward` and :meth:`generate_text`, and register the class with its config
    (``crossllm.configuration.method_registry.register_method``)."""

    # DDP must look for parameters without a gradient when some signal leaves some trainable
    # parameters out of the loss (LoRA above the split and the translate h-vector loss)
    ddp_find_unused_parameters: ClassVar[bool] = False
    # parts a method builds only where the data's labels allow (the CMT's object token):
    # train.lr_scale may name them for every data set
    data_built_parts: ClassVar[tuple[str, ...]] = ("object_token",)

    def __init__(self, llm: nn.Module, tokenizer, config: ModelConfig | None = None,
                 resolved: ResolvedLLM | None = None, normalizers: Normalizers | None = None,
                 seed: int | None = 0):
        """``seed``: the new modules' initial weights come from ``torch.manual_seed(seed)`` in
        a forked RNG, so they do not depend on what ran before (None: the global RNG)."""
        super().__init__()
        config = dataclasses.replace(config) if config is not None else spec_of_model(type(self)).config_cls()
        self.llm = llm
        llm.requires_grad_(False)
        self.tokenizer = tokenizer
        self.adapter = adapter_for(llm, config.split)
        config.split = self.adapter.split
        self.config = config
        self.resolved = resolved
        self.normalizers = normalizers or Normalizers.identity(config.action.vision_dim, config.action.joint_dim)
        if seed is None:  # draw from (and advance) the global RNG
            self._build_modules()
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self._build_modules()
        self.llm.eval()

    def _build_modules(self) -> None:
        """The trainable parts of the method."""
        raise NotImplementedError(f"{type(self).__name__} must build its modules in _build_modules")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_pretrained(cls, name_or_path: str, split: int | None = None, **overrides: Any) -> "CrossModel":
        """An HF model id, a local HF directory, a ``.gguf`` file, an alias, or a checkpoint
        written by :meth:`save_pretrained` or pushed by :meth:`push_to_hub` (its directory or its
        Hub repo id; either rebuilds the whole model). On ``CrossModel``
        ``model.method`` picks the class; on a method's class, that method."""
        return factory.from_pretrained(name_or_path, split=split, model_cls=None if cls is CrossModel else cls, **overrides)

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write the trainable weights (safetensors), a JSON config naming the base LLM and a
        model card (``README.md``, ``crossllm/training/card.py``)."""
        return save_checkpoint(self, directory)

    def push_to_hub(self, repo_id: str, *, token: str | None = None, private: bool | None = None,
                    revision: str | None = None, commit_message: str = "Upload crossllm checkpoint") -> str:
        """Save the trainable weights and upload them with their card to the Hugging Face Hub
        repo ``repo_id`` (created if needed); ``from_pretrained(repo_id)`` loads them back.
        Offline it fails at once, naming the cause."""
        with tempfile.TemporaryDirectory() as tmp:
            path = self.save_pretrained(Path(tmp) / "checkpoint")
            return hub.push_to_hub(path, repo_id, token=token, private=private, revision=revision,
                                   commit_message=commit_message)

    def train(self, mode: bool = True) -> "CrossModel":
        super().train(mode)
        self.llm.eval()  # the frozen LLM never uses dropout
        return self

    def trainable_state_dict(self) -> dict[str, Tensor]:
        return {k: v for k, v in self.named_parameters() if v.requires_grad} | {
            k: b for k, b in self.named_buffers() if not k.startswith("llm.")}

    @property
    def device(self) -> torch.device:
        return self.llm.get_input_embeddings().weight.device  # where the token ids go

    @property
    def config_model_type(self) -> str:
        return self.llm.config.model_type

    @property
    def is_encoder_decoder(self) -> bool:
        return self.adapter.is_encoder_decoder

    # ------------------------------------------------------------------ pieces
    def tokenize(self, prompts: Sequence[str], targets: Sequence[str] | None = None,
                 left_pad: bool = False, max_len: int | None = None) -> TextBatch:
        return encode(self.tokenizer, list(prompts), None if targets is None else list(targets),
                      self.is_encoder_decoder, max_len=max_len, left_pad=left_pad).to(self.device)

    @torch.no_grad()
    def lower(self, input_ids: Tensor, attention_mask: Tensor) -> Tensor:
        """The frozen stack below the split (no gradients: nothing below it trains)."""
        return self.adapter.lower(input_ids, attention_mask)

    @torch.no_grad()
    def lower_by_length(self, input_ids: Tensor, attention_mask: Tensor,
                        max_tokens: int = LOWER_CHUNK_TOKENS) -> Tensor:
        """:meth:`lower` of a right-padded batch, run on length-sorted chunks of at most
        ``max_tokens`` padded tokens (at least one row), each cut to its own longest row;
        zeros at padding. Each row's states are its own (attention never crosses rows)."""
        lengths = attention_mask.sum(1)
        order = lengths.argsort(descending=True).tolist()
        out = None
        start = 0
        while start < len(order):
            n = int(lengths[order[start]])  # the chunk's longest row: rows are sorted
            rows = order[start:start + max(1, max_tokens // max(n, 1))]
            start += len(rows)
            idx = torch.tensor(rows, device=input_ids.device)
            h = self.lower(input_ids[idx, :n], attention_mask[idx, :n])
            if out is None:
                out = h.new_zeros(*input_ids.shape, h.shape[-1])
            out[idx, :n] = h * attention_mask[idx, :n, None].to(h.dtype)
        return out

    @torch.no_grad()
    def lower_of_distinct(self, input_ids: Tensor, attention_mask: Tensor, left_pad: bool = False,
                          prefixes: Sequence[int] | None = None) -> Tensor:
        """:meth:`lower_by_length` of a padded batch (``left_pad``: padding in front) that runs
        each distinct row once: evaluation batches repeat prompts (describe's is the same for
        every sample). Inside :meth:`lower_states_reused`, a row met before is not run again;
        ``prefixes``: per row, the length of its leading part that a later pass asks for on
        its own (a prompt that runs here with its draft; causal stacks only). Zeros at padding."""
        width = input_ids.shape[1]
        lengths = attention_mask.long().sum(1).tolist()
        keys = [tuple(row[width - n:] if left_pad else row[:n]) for row, n in zip(input_ids.tolist(), lengths)]
        memo = getattr(self, "_lower_memo", None)
        found = {k: None if memo is None else memo.get(k) for k in dict.fromkeys(keys)}
        missing = [k for k, states in found.items() if states is None]
        if missing:  # right-padded, as lower_by_length takes them
            ids = input_ids.new_zeros((len(missing), max(map(len, missing))))
            mask = attention_mask.new_zeros(ids.shape)
            for i, k in enumerate(missing):
                ids[i, :len(k)] = torch.as_tensor(k, dtype=ids.dtype)
                mask[i, :len(k)] = 1
            hidden = self.lower_by_length(ids, mask)
            cut = dict(zip(keys, prefixes or ()))
            for i, k in enumerate(missing):
                found[k] = hidden[i, :len(k)]
                if memo is not None:
                    memo.put(k, found[k].clone(), prefixes=[cut[k]] if k in cut else ())
        first = next(iter(found.values()))
        out = first.new_zeros(*input_ids.shape, first.shape[-1])
        for r, (k, n) in enumerate(zip(keys, lengths)):
            if left_pad:
                out[r, width - n:] = found[k]
            else:
                out[r, :n] = found[k]
        return out

    @contextmanager
    def lower_states_reused(self) -> Iterator[None]:
        """Inside, :meth:`lower_of_distinct` keeps the frozen lower stack's states of each token
        sequence it runs and reuses them (``lower_memo.py``): evaluation runs a translate
        prompt with its draft and then again for its trajectory, and execute's prompts again
        for its sensitivity. Nothing below the split may change inside."""
        self._lower_memo = LowerMemo()
        try:
            yield
        finally:
            self._lower_memo = None

    def forward(self, text: TextBatch, action: ActionBatch, lower: Tensor | None = None,
                logits: bool | str = True, joints: bool = True, hidden: bool = True) -> "CrossOutput":
        """``logits``: True for all positions, False for none, ``"labelled"`` for the rows that
        predict a label only (a method may return all of them instead). ``hidden=False``: only
        the joints are wanted; where :meth:`command_only` holds, nothing at or above the split
        runs (:meth:`policy_output`)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ the action decoder
    def _build_action_decoder(self, context_size: int) -> None:
        """``model.action.decoder``: the policy head (crossllm/action/policy_head.py), reading the
        command's frozen states after block ``command_layer`` and the first frame, plus the
        method's pooled ``context_size`` output where the input is an observed motion; or PTAE's
        step-wise LSTM, reading the context and each step's recorded vision."""
        a = self.config.action
        if a.decoder == "lstm":
            self.action_decoder = ActionDecoder(context_size, a.vision_dim, a.joint_dim, a.hidden,
                                                a.lstm_decoder_layers())
            return
        layer = a.policy_command_layer()
        if not 1 <= layer <= self.adapter.num_blocks:
            raise ConfigError(f"model.action.command_layer={layer} is out of range for {self.config.llm!r}: "
                              f"its frozen stack has blocks 1..{self.adapter.num_blocks}")
        self.action_decoder = PolicyHead(self.adapter.hidden_size, a.vision_dim, a.joint_dim, a.output_horizon(),
                                         a.policy_head_width(), context_size=context_size)
        self._command_states = CommandStates(lambda ids, mask: self._frozen_states(ids, mask, layer))

    @torch.no_grad()
    def _frozen_states(self, input_ids: Tensor, attention_mask: Tensor, layer: int) -> Tensor:
        with self.adapter_disabled():
            return self.adapter.states_at(input_ids, attention_mask, layer)

    def command_only(self, action: ActionBatch) -> bool:
        """True where the joints need nothing at or above the split: the policy head on inputs of
        one frame (execute from the scene), where no observed motion is there to read."""
        return self.config.action.decoder == "policy" and not bool((action.lengths > 1).any())

    def decode_joints(self, text: TextBatch, action: ActionBatch,
                      pooled: Tensor | None) -> tuple[Tensor, dict[str, Tensor] | None]:
        """(B, T-1, J) joints and the policy head's auxiliary logits (None for the LSTM)."""
        if self.config.action.decoder == "lstm":
            return self.action_decoder(pooled, action.first_joints, action.decoder_vision, action.output_steps,
                                       action.out_lengths - 1), None
        command, mask = self._command_states(text.input_ids, text.prompt_mask)
        observed = (action.lengths > 1).to(command.device)
        return self.action_decoder(command, mask, action.first_joints, action.decoder_vision[:, 0],
                                   action.output_steps, context=pooled if bool(observed.any()) else None,
                                   context_mask=observed, return_auxiliary=True)

    def policy_output(self, text: TextBatch, action: ActionBatch) -> "CrossOutput":
        """The joints of the policy head alone (:meth:`command_only` inputs)."""
        joints, aux = self.decode_joints(text, action, None)
        return CrossOutput(None, None, None, joints, None, None, aux)

    @torch.no_grad()
    def fit_command_statistics(self, prompts: Sequence[str]) -> None:
        """Standardise the policy head's command input on these (training) prompts."""
        if self.config.action.decoder != "policy" or not prompts:
            return
        text = self.tokenize(list(prompts))
        states, mask = self._command_states(text.input_ids, text.prompt_mask)
        self.action_decoder.fit_command_statistics(states, mask)

    def add_auxiliary(self, name: str, shape: tuple[int, ...], classes: int) -> None:
        """A task's label for the policy head (:meth:`PolicyHead.add_auxiliary`); none for the LSTM."""
        if isinstance(getattr(self, "action_decoder", None), PolicyHead):
            self.action_decoder.add_auxiliary(name, shape, classes)
            self._objects_labelled()

    def _objects_labelled(self) -> None:
        """Where the policy head reads the scene as objects, a method may build on its reader
        (the CMT: :class:`crossllm.action.object_token.ObjectToken`)."""

    def prepare_state(self, state: dict[str, Tensor]) -> None:
        """Before a saved state loads: build the parts it holds that the data made (the policy
        head's auxiliary heads, sized by the task's labels, and what a method built on them)."""
        if isinstance(getattr(self, "action_decoder", None), PolicyHead):
            self.action_decoder.add_auxiliary_from_state(state, "action_decoder.")
            self._objects_labelled()

    # ------------------------------------------------------------------ actions
    def rest_action(self, batch: int, steps: int | None = None, lengths: Tensor | None = None) -> ActionBatch:
        """The "at rest" input: the rest pose repeated, zero vision (PTAE's translate input),
        ``steps`` long (default ``action.rest_steps``), valid for ``lengths`` steps (default all)."""
        a = self.config.action
        steps = steps or a.rest_steps
        joints = self.normalizers.joints.transform(np.asarray(a.rest_pose, dtype=np.float32)[None])[0]
        j = torch.as_tensor(joints, device=self.device).expand(batch, steps, -1)
        v = torch.zeros(batch, steps, a.vision_dim, device=self.device)
        if lengths is None:
            lengths = torch.full((batch,), steps, dtype=torch.long, device=self.device)
        return ActionBatch(torch.cat([v, j], -1), lengths.to(self.device), v, j[:, 0])

    def action_batch(self, actions: ActionBatch | Sequence[tuple[np.ndarray, np.ndarray]]) -> ActionBatch:
        """Accepts an ActionBatch (already normalised) or ``[(joints_deg (T,J), vision (T,V)), ...]``:
        the full observed sequence, as the describe / repeat-action signals use it."""
        if isinstance(actions, ActionBatch):
            return actions.to(self.device)
        return make_action_batch(actions, self.normalizers, self.config.action).to(self.device)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def generate_text(self, prompts: Sequence[str], actions=None, max_new_tokens: int | Sequence[int] = 32,
                      num_beams: int = 1, batch_size: int | None = None,
                      on_finish: Callable[[int], None] | None = None,
                      drafts: Sequence[Sequence[int]] | None = None, **gen_kwargs) -> list[str]:
        """Batched greedy/beam generation; with ``actions=None`` the "at rest" input is used.
        ``batch_size``: at most this many prompts per forward pass (default: all at once);
        ``max_new_tokens``: one budget, or one per prompt (each row stops at its own);
        ``on_finish(n)`` is told as ``n`` more prompts are done (progress bars); ``drafts``:
        guessed new token ids per prompt, which a method may check in one pass instead of
        decoding them (never changing the texts) or ignore."""
        raise NotImplementedError

    @torch.no_grad()
    def act(self, prompts: Sequence[str], actions=None, denormalize: bool = True) -> list[np.ndarray]:
        """Joint trajectories from the action decoder, one (T, J) array per prompt (degrees
        when ``denormalize``), starting with the given first frame."""
        was_training = self.training
        self.eval()
        prompts = list(prompts)
        action = self.rest_action(len(prompts)) if actions is None else self.action_batch(actions)
        text = self.tokenize(prompts)
        lower = None if self.command_only(action) else self.lower_of_distinct(text.input_ids, text.attention_mask)
        out = self.forward(text, action, lower=lower, logits=False, hidden=False)
        self.train(was_training)
        traj = torch.cat([action.first_joints[:, None], out.joints], dim=1).float().cpu().numpy()
        result = []
        for row, n in zip(traj, action.out_lengths.tolist()):
            row = row[:n]
            result.append(self.normalizers.joints.inverse(row) if denormalize else row)
        return result

    @torch.no_grad()
    def execute(self, commands: Sequence[str], observations: Sequence[Any]) -> list[np.ndarray]:
        """Carry out ``commands`` in the scenes ``observations``: one (horizon, J) joint
        trajectory in degrees per command, starting at the observed joints.

        ``observations``: per command, the robot's current frame only, ``(joints_deg (J,),
        vision (V,))`` or a mapping with ``joints``/``vision`` (lerobot's ``observation.state``/
        ``observation.environment_state`` too). Nothing recorded later is read: this is the
        scene protocol (``crossllm/action/scene.py``), what a robot has when it is told what to do.
        ``commands``: "push red" or "execute: push red"."""
        commands = [commands] if isinstance(commands, str) else list(commands)
        if len(commands) != len(observations):
            raise ValueError(f"{len(commands)} commands but {len(observations)} observations: give one scene each")
        action = observation_batch(observations, self.normalizers, self.config.action)
        return self.act([execute_prompt(c) for c in commands], actions=action)

    # ------------------------------------------------------------------ method hooks
    def adapter_disabled(self) -> ContextManager[None]:
        """Inside, ``self.llm`` computes exactly the base LLM (the "unsplit" reference). Methods
        that adapt the LLM's own weights switch that off here; the others leave it untouched."""
        return nullcontext()

    def action_encodings_reused(self) -> ContextManager[None]:
        """Inside, a method may keep the encodings of action batches it has met (evaluation
        runs the same actions under many prompts; the weights do not change meanwhile)."""
        return nullcontext()

    def save_extra_files(self, directory: Path) -> None:
        """Files besides ``model.safetensors`` a checkpoint of this method holds (e.g. peft's)."""

    def load_extra_files(self, directory: Path) -> None:
        """Read (and check) what :meth:`save_extra_files` wrote, before the weights are loaded."""

    def summary(self) -> str:
        """Method-specific facts for ``crossllm info`` (e.g. the CMT's width)."""
        return f"method {self.config.method}"

    def parameter_report(self) -> dict[str, dict[str, int]]:
        """Trainable and frozen parameter counts: the LLM, each inserted module, the total."""
        groups = {"llm": list(self.llm.parameters())}
        groups.update((name, list(child.parameters())) for name, child in self.named_children() if name != "llm")
        return count_parameters(groups)


def count_parameters(groups: dict[str, list]) -> dict[str, dict[str, int]]:
    report = {name: {"trainable": sum(p.numel() for p in ps if p.requires_grad),
                     "frozen": sum(p.numel() for p in ps if not p.requires_grad)} for name, ps in groups.items()}
    report["total"] = {k: sum(v[k] for v in report.values()) for k in ("trainable", "frozen")}
    return report


def generate_in_chunks(generate: Callable[..., list[str]], prompts: Sequence[str], actions, batch_size: int,
                       on_finish: Callable[[int], None] | None, **kwargs) -> list[str]:
    """``generate(prompts, actions, **kwargs)`` on consecutive chunks of ``batch_size`` prompts,
    for the generation paths that cannot refill a finished row's slot (beams, HF's loop). A
    ``max_new_tokens`` of one budget per prompt is split with the prompts."""
    prompts = list(prompts)
    out: list[str] = []
    for start in range(0, len(prompts), batch_size):
        rows = range(start, min(len(prompts), start + batch_size))
        if actions is None or isinstance(actions, ActionBatch):
            part = actions if actions is None else actions.take(rows)
        else:
            part = [actions[r] for r in rows]
        chunk = dict(kwargs)
        if "max_new_tokens" in kwargs:
            chunk["max_new_tokens"] = take_budgets(kwargs["max_new_tokens"], rows)
        out += generate([prompts[r] for r in rows], part, **chunk)
        if on_finish is not None:
            on_finish(len(rows))
    return out
