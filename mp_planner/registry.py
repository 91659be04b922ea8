"""A registry of named factories (predictors, policies, ...), instead of if/elif chains."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps names to factories of ``T``.

    Args:
        kind: what the registry holds, for error messages ("policy", "predictor", ...).
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._factories: dict[str, Callable[..., T]] = {}

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Decorator adding a factory under ``name``; a second, different one is an error.

        A class registered this way gets its ``name`` attribute set to ``name``.
        """

        def add(factory: Callable[..., T]) -> Callable[..., T]:
            if self._factories.get(name, factory) is not factory:
                raise ValueError(f"{self.kind} name {name!r} is already registered")
            if isinstance(factory, type):
                factory.name = name
            self._factories[name] = factory
            return factory

        return add

    def make(self, name: str, **kwargs) -> T:
        """A new ``T`` from the factory ``name``; ValueError names unknown names and known ones."""
        try:
            factory = self._factories[name]
        except KeyError:
            raise ValueError(
                f"unknown {self.kind} {name!r}; choose one of {', '.join(sorted(self))}"
            ) from None
        return factory(**kwargs)

    def __contains__(self, name: object) -> bool:
        return name in self._factories

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(self._factories))

    def __len__(self) -> int:
        return len(self._factories)

    def __getitem__(self, name: str) -> Callable[..., T]:
        return self._factories[name]
