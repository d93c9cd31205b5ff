"""A tiny name -> object registry with helpful errors.

Used for split adapters (keyed by HF ``config.model_type``), tasks and methods, so
that adding one is a decorator on a class in its own module.
"""
from __future__ import annotations

from typing import Callable, Generic, Iterator, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(self, kind: str, how_to_add: str = ""):
        self.kind = kind
        self.how_to_add = how_to_add
        self._items: dict[str, T] = {}

    def register(self, *names: str) -> Callable[[T], T]:
        """Decorator: register the object under each of ``names`` (duplicates rejected)."""

        def deco(obj: T) -> T:
            for name in names:
                if name in self._items and self._items[name] is not obj:
                    raise ValueError(f"{self.kind} {name!r} is already registered by {self._items[name]!r}")
                self._items[name] = obj
            return obj

        return deco

    def get(self, name: str) -> T:
        try:
            return self._items[name]
        except KeyError:
            hint = f" {self.how_to_add}" if self.how_to_add else ""
            raise KeyError(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self._items))}.{hint}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(self._items))

    def names(self) -> list[str]:
        return sorted(self._items)

    def in_order(self) -> list[str]:
        """The names in the order they were registered."""
        return list(self._items)
