"""Typed config parsing, and the config sections every method shares.

``from_dict`` builds a dataclass from a mapping, rejecting unknown keys and wrong types.
:class:`ModelConfig` is the base of each method's config class (``crossllm/methods/<name>/
config.py``); which one a mapping becomes is decided by its ``method`` key, read from the
method registry. This module imports no method, so the model base class can use it.
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from ..errors import ConfigError
from .method_registry import METHODS, method_names, specs

NICO_REST_POSE = [0.0, -20.0, 0.0, -100.0, 0.0, 0.0, 20.0, 0.0, 100.0, 0.0]
DEFAULT_METHOD = "cmt"


def check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


ACTION_DECODERS = ("lstm", "chunk")
COMMAND_POOLS = ("last", "mean", "attention")  # crossllm/action/command_pool.py
CHUNK_CHOICES = ("soft", "argmax")  # crossllm/action/chunk.py
CHUNK_OUTPUTS = ("tanh", "linear")  # crossllm/action/chunk.py


@dataclass
class ActionConfig:
    """PTAE's LSTM action encoder/decoder; NICO: 30 visual + 10 joint values per step."""

    vision_dim: int = 30
    joint_dim: int = 10
    hidden: int = 256
    encoder_layers: int = 2
    decoder_layers: int = 2
    max_steps: int = 85
    rest_pose: list[float] = field(default_factory=lambda: list(NICO_REST_POSE))
    rest_steps: int = 50  # length of the "at rest" action input used when no action is given
    # the scene protocol's trajectory length, first frame included (after the motion the arm
    # holds its final pose); None: the training data's longest action, set when training starts
    # (85 for CLANT), else max_steps
    horizon: Optional[int] = None
    # "lstm": PTAE's step-wise decoder, each step reading that step's vision (the recorded
    # protocol); "chunk": the whole horizon at once from the command and the first frame
    # (crossllm/action/chunk.py; the scene protocol's, docs/recipe.md)
    decoder: str = "lstm"
    chunk_hidden: int = 512
    # what of the CMT the action decoder reads, mean-pooled over the prompt: its "output" x, or
    # (with cmt.null_baseline) the "change" x(action) − x(no action), which drops the part every
    # prompt of a signal shares (docs/recipe.md)
    chunk_context: str = "output"
    # which frozen states of the command the chunk decoder reads: the prompt's "last" token's,
    # the "mean" over its tokens (a rephrased command ends in other words: "push the red
    # cube" ends in "cube", whose state need not say red), or a learned "attention" over them
    # (crossllm/action/command_pool.py; docs/recipe.md)
    command_pool: str = "last"
    # which block's frozen states that pool reads: None, the split's (the states the CMT reads);
    # a block number, the frozen LLM's states after that block, computed once per distinct
    # command and kept (the LLM is frozen). A lower block has mixed the words less: a linear
    # probe names the verb of "shove red" and the other alternative verbs for 97.5 % of test
    # commands after block 2 of SmolLM2, 86.7 % after block 15 (benchmarks/command_probe.py)
    command_layer: Optional[int] = None
    # how many things of the scene a command can name (CLANT: 3 cube positions); > 0: the chunk
    # decoder points at one of them, supervised by the position the demonstration manipulated
    # (train.pointer_weight), and reads the scene through that pointer only (docs/recipe.md)
    chunk_slots: int = 0
    # > 0 (with chunk_slots): the pointer matches the command to the colour read at each slot,
    # one of this many colours (CLANT: 6), supervised by the cube arrangement
    # (train.scene_weight); the colour is read, not bound to a position (docs/recipe.md)
    chunk_colours: int = 0
    # > 0: the chunk reads the command only as one of this many motions (CLANT: 4 verbs),
    # supervised by the verb (train.verb_weight), so that it cannot bind colours to motions
    chunk_verbs: int = 0
    # the action encoder reads the joints only, and the CMT one more token: the colour the
    # chunk decoder's reader sees where the observed joints went (crossllm/action/scene_token.py);
    # describe then names colours at positions training never showed them (docs/recipe.md)
    scene_token: bool = False
    # with scene_token: where the chunk decoder can see an observed motion (describe, repeat
    # action), its pointer and verb also read where the joints went and what they did (the scene
    # token's head), not the CMT's pooled output alone, which learns that slowly (docs/recipe.md)
    observed_readout: bool = False
    # what the chunk reads of its pointer and verb head at inference: their "soft"max weights, or
    # one "argmax" choice each. A less sure head (a rephrased command) then draws the motion it
    # chose, not a blend of two motions, which misses the cube (docs/recipe.md)
    chunk_choice: str = "soft"
    # how the chunk's joints are formed from the first joints and its output: "tanh" of their
    # sum (PTAE's bound), or "linear", their sum, clipped to the data's range at inference only.
    # A tanh whose sum grew large early in training saturates, its gradient vanishes, and that
    # joint of that motion stays at the bound: one of the 12 CLANT motions off the path (docs/recipe.md)
    chunk_output: str = "tanh"
    # true: the chunk decoder reads the CMT's pooled output only where the action input is an
    # observed motion (describe, repeat action), not one frame (the scene protocol's execute).
    # From one frame the CMT's output shows no motion; what varies in it is the phrasing, and
    # added to the command's frozen state it cost the pointer the colour of "Would you please
    # push red" (its success 68.3 -> 93.3 % without it, seed 2; docs/recipe.md, "Reading the command")
    observed_context_only: bool = False

    def output_horizon(self) -> int:
        return self.max_steps if self.horizon is None else self.horizon

    def validate(self) -> None:
        check(self.vision_dim >= 0 and self.joint_dim >= 1, "action.vision_dim >= 0 and action.joint_dim >= 1")
        check(self.hidden >= 1 and self.encoder_layers >= 1 and self.decoder_layers >= 1,
               "action.hidden, action.encoder_layers and action.decoder_layers must be >= 1")
        check(len(self.rest_pose) == self.joint_dim,
               f"action.rest_pose has {len(self.rest_pose)} values, action.joint_dim is {self.joint_dim}")
        check(2 <= self.rest_steps <= self.max_steps, "action.rest_steps must be in [2, action.max_steps]")
        check(self.horizon is None or (isinstance(self.horizon, int) and 2 <= self.horizon <= self.max_steps),
              f"action.horizon must be null or in [2, action.max_steps={self.max_steps}], got {self.horizon!r}")
        check(self.decoder in ACTION_DECODERS,
              f"action.decoder must be one of {', '.join(ACTION_DECODERS)}, got {self.decoder!r}")
        check(self.chunk_hidden >= 1, f"action.chunk_hidden must be >= 1, got {self.chunk_hidden}")
        for key in ("chunk_slots", "chunk_colours", "chunk_verbs"):
            value = getattr(self, key)
            check(isinstance(value, int) and not isinstance(value, bool) and value >= 0,
                  f"action.{key} must be an integer >= 0, got {value!r}")
        check(not self.chunk_colours or self.chunk_slots,
              f"action.chunk_colours = {self.chunk_colours} needs action.chunk_slots > 0 (the slots it reads)")
        check(not self.scene_token or (self.decoder == "chunk" and self.chunk_colours),
              "action.scene_token needs action.decoder: chunk with action.chunk_slots and action.chunk_colours > 0 "
              "(the token reads the chunk decoder's scene reader)")
        check(not self.observed_readout or self.scene_token,
              "action.observed_readout needs action.scene_token: true (its head reads the observed motion)")
        check(self.command_pool in COMMAND_POOLS,
              f"action.command_pool must be one of {', '.join(COMMAND_POOLS)}, got {self.command_pool!r}")
        check(self.command_layer is None or (isinstance(self.command_layer, int)
                                             and not isinstance(self.command_layer, bool) and self.command_layer >= 1),
              f"action.command_layer must be null or a block number >= 1, got {self.command_layer!r}")
        check(self.command_layer is None or (self.decoder == "chunk" and self.command_pool in ("mean", "last")),
              "action.command_layer needs action.decoder: chunk and action.command_pool: mean or last "
              f"(got decoder {self.decoder!r}, command_pool {self.command_pool!r})")
        check(self.chunk_choice in CHUNK_CHOICES,
              f"action.chunk_choice must be one of {', '.join(CHUNK_CHOICES)}, got {self.chunk_choice!r}")
        check(self.chunk_output in CHUNK_OUTPUTS,
              f"action.chunk_output must be one of {', '.join(CHUNK_OUTPUTS)}, got {self.chunk_output!r}")
        check(self.chunk_context in ("output", "change"),
              f"action.chunk_context must be output or change, got {self.chunk_context!r}")


@dataclass
class ModelConfig:
    """What every method reads; a method's config class adds its own sections (``cmt``, ``lora``)."""

    llm: str = "t5-small"  # hub id, local directory, .gguf file or alias
    revision: Optional[str] = None
    split: Optional[int] = None  # None: the family's default
    dtype: str = "float32"  # dtype of the frozen LLM
    method: str = DEFAULT_METHOD
    action: ActionConfig = field(default_factory=ActionConfig)

    def validate(self) -> None:
        check(self.dtype in ("float32", "bfloat16", "float16"),
              f"model.dtype must be float32, bfloat16 or float16, got {self.dtype!r}")
        check(self.method in METHODS and isinstance(self, METHODS.get(self.method).config_cls),
              f"model.method={self.method!r} does not match the config class {type(self).__name__}; "
              f"build the config from a mapping (from_dict) so that model.method picks it")
        if self.split is not None:
            check(isinstance(self.split, int) and self.split >= 1, f"model.split must be >= 1, got {self.split}")
        self.action.validate()

    @classmethod
    def resolve(cls, data: dict[str, Any], where: str) -> tuple[type, dict[str, Any]]:
        """The config class ``data["method"]`` names, and ``data`` without what belongs to other
        methods only: a comparison's shared run config, and checkpoints written before each method
        had its own config, carry every method's sections (checked against their owner, then dropped).
        A key that no method has is kept, so that from_dict rejects it with the valid keys."""
        target = cls._method_class(data, where)
        return target, _without_foreign(target, data, where or "model")[0]

    @classmethod
    def foreign_keys(cls, data: dict[str, Any], where: str = "model") -> dict[str, list[str]]:
        """``{path: the methods that read it}`` for each key of ``data`` that :meth:`resolve` drops."""
        return _without_foreign(cls._method_class(data, where), data, where or "model")[1]

    @classmethod
    def _method_class(cls, data: dict[str, Any], where: str) -> type:
        name = data.get("method", cls.__dataclass_fields__["method"].default)
        if not isinstance(name, str) or name not in METHODS:
            raise ConfigError(f"{where or 'model'}.method must be one of {', '.join(method_names())}, got {name!r}")
        return METHODS.get(name).config_cls


def _without_foreign(target: type, data: dict[str, Any], where: str) -> tuple[dict[str, Any], dict[str, list[str]]]:
    """``data`` without the keys (and section keys) that only other methods' configs have, and
    ``{path: those methods}`` for what was dropped. A dropped key is type-checked against its
    owner first, so a typo or a wrong type in it still fails."""
    own = typing.get_type_hints(target)
    others = {s.name: typing.get_type_hints(s.config_cls) for s in specs() if s.config_cls is not target}
    kept: dict[str, Any] = {}
    dropped: dict[str, list[str]] = {}
    for key, value in data.items():
        path = f"{where}.{key}"
        sections = [h[key] for h in [own, *others.values()] if key in h]
        if not sections:  # no method has it (a typo): from_dict reports it with the valid keys
            kept[key] = value
            continue
        union = _section_fields(sections) if isinstance(value, dict) else None
        if union is not None:
            retired = {k for t in sections for k in getattr(t, "RETIRED_KEYS", ())}
            value = {k: v for k, v in value.items() if k not in retired}
        if key not in own:  # another method's key or section
            if union is None:
                _coerce(sections[0], value, path)
            else:
                unknown = sorted(set(value) - set(union), key=str)
                if unknown:
                    raise ConfigError(f"{path}: unknown key(s) {unknown}; valid keys: {', '.join(union)}")
                for sub, v in value.items():
                    _coerce(union[sub], v, f"{path}.{sub}")
            dropped[path] = [name for name, hints in others.items() if key in hints]
            continue
        if union is not None and dataclasses.is_dataclass(own[key]):  # own section, maybe with others' keys
            mine = {f.name for f in dataclasses.fields(own[key])}
            theirs = [k for k in value if k not in mine and k in union]
            for sub in theirs:
                _coerce(union[sub], value[sub], f"{path}.{sub}")
                dropped[f"{path}.{sub}"] = [name for name, hints in others.items() if key in hints
                                            and dataclasses.is_dataclass(hints[key])
                                            and sub in {f.name for f in dataclasses.fields(hints[key])}]
            value = {k: v for k, v in value.items() if k not in theirs}
        kept[key] = value
    return kept, dropped


def _section_fields(sections: list) -> dict[str, Any] | None:
    """``{key: type}`` over the same-named sections of several methods (None: not sections)."""
    if not sections or not all(dataclasses.is_dataclass(t) for t in sections):
        return None
    union: dict[str, Any] = {}
    for t in sections:
        hints = typing.get_type_hints(t)
        union.update((f.name, hints[f.name]) for f in dataclasses.fields(t) if f.name not in union)
    return union


# --------------------------------------------------------------------------- parsing

def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` from a dict, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where or 'config'}: expected a mapping, got {type(data).__name__}")
    if hasattr(cls, "resolve"):  # a config whose class depends on the data (ModelConfig: model.method)
        cls, data = cls.resolve(data, where)
    # keys that older versions wrote and that no longer do anything (still in old checkpoints)
    data = {k: v for k, v in data.items() if k not in getattr(cls, "RETIRED_KEYS", ())}
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields), key=str)  # YAML keys may be numbers: sort as text
    if unknown:
        raise ConfigError(f"{where or 'config'}: unknown key(s) {unknown}; valid keys: {', '.join(fields)}")
    kwargs = {name: _coerce(hints[name], value, f"{where}.{name}".lstrip(".")) for name, value in data.items()}
    return cls(**kwargs)


def _coerce(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, where)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where)
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        return [_coerce(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return {str(k): _coerce(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-4" (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{where}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if value is False:  # YAML 1.1 reads a bare no (train.mixed_precision: no) as false
            return "no"
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def to_dict(obj: Any) -> dict[str, Any]:
    return dataclasses.asdict(obj)

