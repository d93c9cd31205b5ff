"""A tiny name -> object registry with helpful errors.

Used for split adapters (keyed by HF ``config.model_type``), tasks and methods, so
that adding one is a decorator on a class in its own module.
"""
from __future__ import annotations

import importlib
from typing import Callable, Generic, Iterator, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, how_to_add: str = "", builtins: str | None = None):
        """``builtins``: a module whose import registers the built-in entries. It is imported on
        the first lookup (as transformers' auto classes import a model's module on first use),
        so a module that only needs the registry, e.g. ``crossllm.model.modeling``, does not import
        every plug-in with itself, and a lookup still sees all of them."""
        self.kind = kind
        self.how_to_add = how_to_add
        self._items: dict[str, T] = {}
        self._builtins = builtins

    def _load_builtins(self) -> None:
        module, self._builtins = self._builtins, None  # first: the built-ins' own lookups see them
        if module is not None:
            try:
                importlib.import_module(module)
            except BaseException:
                self._builtins = module
                raise

    def register(self, *names: str) -> Callable[[T], T]:
        """Decorator: register the object under each of ``names`` (duplicates rejected)."""

        def deco(obj: T) -> T:
            self._load_builtins()  # the built-ins come first in registration order
            for name in names:
                if name in self._items and self._items[name] is not obj:
                    raise ValueError(f"{self.kind} {name!r} is already registered by {self._items[name]!r}")
                self._items[name] = obj
            return obj

        return deco

    def get(self, name: str) -> T:
        self._load_builtins()
        try:
            return self._items[name]
        except KeyError:
            hint = f" {self.how_to_add}" if self.how_to_add else ""
            raise KeyError(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self._items))}.{hint}") from None

    def __contains__(self, name: str) -> bool:
        self._load_builtins()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        self._load_builtins()
        return iter(sorted(self._items))

    def names(self) -> list[str]:
        self._load_builtins()
        return sorted(self._items)

    def in_order(self) -> list[str]:
        """The names in the order they were registered."""
        self._load_builtins()
        return list(self._items)
