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
from typing import Any, ClassVar, Optional

from ..errors import ConfigError
from .method_registry import METHODS, method_names, specs

NICO_REST_POSE = [0.0, -20.0, 0.0, -100.0, 0.0, 0.0, 20.0, 0.0, 100.0, 0.0]
DEFAULT_METHOD = "cmt"


def check(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


ACTION_DECODERS = ("policy", "lstm")
DEFAULT_COMMAND_LAYER = 2  # the block after which the policy head reads the command (docs/recipe.md)
DEFAULT_POLICY_WIDTH = 128
DEFAULT_LSTM_LAYERS = 2


_CHUNK = ("the chunk decoder was replaced by the policy head (model.action.decoder: policy), which "
          "needs no such setting; a checkpoint trained with it must be retrained")


@dataclass
class ActionConfig:
    """The action side: the LSTM action encoder and the action decoder. NICO: 30 visual + 10
    joint values per step."""

    vision_dim: int = 30  # visual features per step
    joint_dim: int = 10  # joint angles per step
    hidden: int = 256  # the LSTM action encoder's (and the LSTM decoder's) width
    encoder_layers: int = 2  # LSTM layers of the action encoder
    max_steps: int = 85  # the longest action input
    rest_pose: list[float] = field(default_factory=lambda: list(NICO_REST_POSE))  # degrees
    rest_steps: int = 50  # length of the "at rest" action input used when no action is given
    # the trajectory length the policy head draws, first frame included; None: the training
    # data's longest action, set when training starts (85 for CLANT), else max_steps
    horizon: Optional[int] = None
    # "policy": the whole trajectory from the command's frozen states and the first frame
    # (crossllm/action/policy_head.py); "lstm": PTAE's step-wise decoder reading the recorded
    # vision of each step (task.protocol: recorded only)
    decoder: str = "policy"
    policy_width: Optional[int] = None  # policy only: the head's width (None: 128)
    command_layer: Optional[int] = None  # policy only: the frozen block whose states it reads (None: 2)
    decoder_layers: Optional[int] = None  # lstm only: LSTM layers of the decoder (None: 2)

    # keys of earlier versions: dropped where they hold the value that is now behaviour,
    # refused (with the reason) where they asked for something that no longer exists
    RETIRED: ClassVar[dict[str, tuple[Any, str]]] = {
        "chunk_hidden": (512, _CHUNK), "chunk_context": ("output", _CHUNK), "command_pool": ("last", _CHUNK),
        "chunk_slots": (0, _CHUNK), "chunk_colours": (0, _CHUNK), "chunk_verbs": (0, _CHUNK),
        "scene_token": (False, _CHUNK), "observed_readout": (False, _CHUNK), "chunk_choice": ("soft", _CHUNK),
        "chunk_output": ("tanh", _CHUNK), "observed_context_only": (False, _CHUNK)}

    def output_horizon(self) -> int:
        return self.max_steps if self.horizon is None else self.horizon

    def policy_command_layer(self) -> int:
        return DEFAULT_COMMAND_LAYER if self.command_layer is None else self.command_layer

    def policy_head_width(self) -> int:
        return DEFAULT_POLICY_WIDTH if self.policy_width is None else self.policy_width

    def lstm_decoder_layers(self) -> int:
        return DEFAULT_LSTM_LAYERS if self.decoder_layers is None else self.decoder_layers

    def validate(self) -> None:
        check(self.vision_dim >= 0 and self.joint_dim >= 1, "action.vision_dim >= 0 and action.joint_dim >= 1")
        check(self.hidden >= 1 and self.encoder_layers >= 1, "action.hidden and action.encoder_layers must be >= 1")
        check(len(self.rest_pose) == self.joint_dim,
               f"action.rest_pose has {len(self.rest_pose)} values, action.joint_dim is {self.joint_dim}")
        check(2 <= self.rest_steps <= self.max_steps, "action.rest_steps must be in [2, action.max_steps]")
        check(self.horizon is None or (isinstance(self.horizon, int) and 2 <= self.horizon <= self.max_steps),
              f"action.horizon must be null or in [2, action.max_steps={self.max_steps}], got {self.horizon!r}")
        check(self.decoder in ACTION_DECODERS,
              f"action.decoder must be one of {', '.join(ACTION_DECODERS)}, got {self.decoder!r}")
        own = {"policy": ("policy_width", "command_layer"), "lstm": ("decoder_layers",)}
        for decoder, keys in own.items():
            for key in keys:
                value = getattr(self, key)
                check(value is None or decoder == self.decoder,
                      f"action.{key} is a setting of action.decoder: {decoder}, not of the decoder in use "
                      f"({self.decoder}); remove it or set action.decoder: {decoder}")
                check(value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= 1),
                      f"action.{key} must be null or an integer >= 1, got {value!r}")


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
    for key, (kept, reason) in getattr(cls, "RETIRED", {}).items():
        if key in data:
            if data[key] != kept:
                raise ConfigError(f"{where + '.' if where else ''}{key} = {data[key]!r} was removed: {reason}")
            del data[key]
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

