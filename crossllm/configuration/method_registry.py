"""The one list of methods: ``name -> (config class, model class)``.

A method is a folder ``crossllm/methods/<name>/`` whose ``__init__.py`` makes one
:func:`register_method` call. This module imports nothing of crossllm, so the config
parser (which picks the config class by ``model.method``) and the model base class can
both read it without importing any method; the built-in methods are imported on the first
lookup.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .registry import Registry


@dataclass(frozen=True)
class MethodSpec:
    name: str
    config_cls: type  # a crossllm.configuration.schema.ModelConfig subclass: the sections this method reads
    model_cls: type  # a crossllm.model.modeling.CrossModel subclass


METHODS: Registry[MethodSpec] = Registry(
    "method", "To add one, write crossllm/methods/<name>/ (a ModelConfig subclass, a CrossModel subclass) "
              "and call register_method(name, config_cls, model_cls) there (see docs/extending.md, 'A method').",
    builtins="crossllm.methods")


def register_method(name: str, config_cls: type, model_cls: type) -> MethodSpec:
    """Register a method; its config class must default ``method`` to ``name``."""
    default = config_cls.__dataclass_fields__["method"].default
    if default != name:
        raise ValueError(f"{config_cls.__name__}.method defaults to {default!r}, registered as {name!r}")
    spec = MethodSpec(name, config_cls, model_cls)
    METHODS.register(name)(spec)
    return spec


def method_names() -> list[str]:
    """Registered method names, in the order they were registered (the built-ins first)."""
    return METHODS.in_order()


def spec_of_model(model_cls: type) -> MethodSpec:
    """The registration of ``model_cls`` (a method's model class)."""
    for name in method_names():
        if METHODS.get(name).model_cls is model_cls:
            return METHODS.get(name)
    raise KeyError(f"{model_cls.__name__} is not a registered method's model class; registered: "
                   f"{', '.join(method_names())}")


def specs() -> list[MethodSpec]:
    return [METHODS.get(n) for n in method_names()]


def config_class(name: str) -> Any:
    return METHODS.get(name).config_cls
