"""One registry per pluggable role, each a name -> factory dict.

Implementations register themselves with :meth:`Registry.register` when their module is
imported; each role's subpackage ``__init__`` imports its (lightweight) modules, and heavy
dependencies are only imported when a component runs. Callers build components by name
(``SEGMENTERS.create("felzenszwalb", scale=800)``) and never branch on type.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

from conmax3d.errors import UsageError

T = TypeVar("T")


def plain_text(text: str) -> str:
    """Docstring text for a terminal: RST roles and double backticks removed."""
    return re.sub(r":\w+:`~?([^`]+)`", r"\1", text).replace("``", "")


class Registry(Generic[T]):
    """A named collection of component factories for one role.

    Args:
        role: Human-readable role name, used in error messages ("segmenter").
        package: Subpackage whose import registers the built-in implementations.
    """

    def __init__(self, role: str, package: str) -> None:
        self.role = role
        self._package = package
        self._factories: dict[str, Callable[..., T]] = {}
        self._loaded = False

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Decorator registering ``factory`` (usually a dataclass) under ``name``."""

        def wrap(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._factories and self._factories[name] is not factory:
                raise ValueError(f"{self.role} {name!r} is already registered")
            self._factories[name] = factory
            return factory

        return wrap

    def _load(self) -> None:
        if not self._loaded:
            self._loaded = True
            importlib.import_module(self._package)

    def names(self) -> list[str]:
        """Registered names, in registration order."""
        self._load()
        return list(self._factories)

    def get(self, name: str) -> Callable[..., T]:
        """The factory registered under ``name``; a :class:`UsageError` lists the choices."""
        self._load()
        try:
            return self._factories[name]
        except KeyError:
            raise UsageError(
                f"unknown {self.role} {name!r}: expected one of {', '.join(self._factories)}"
            ) from None

    def describe(self, name: str) -> str:
        """One plain-text line about ``name``: the first sentence of its factory's docstring."""
        doc = (self.get(name).__doc__ or "").strip().split("\n\n")[0]
        text = " ".join(doc.split())
        text = re.sub(r"\s*\(see the module docstring\)", "", text)
        text = plain_text(text)
        m = re.search(r"\.(\s|$)", text)
        return text[: m.start()] if m else text

    def create(self, name: str, **params: Any) -> T:
        """Build the component ``name`` with keyword parameters."""
        factory = self.get(name)
        try:
            return factory(**params)
        except TypeError as exc:
            raise UsageError(f"bad parameters for {self.role} {name!r}: {exc}") from None

    def __contains__(self, name: object) -> bool:
        self._load()
        return name in self._factories

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


# Imported here (not in the subpackages) so that there is exactly one place to look. The
# bench's reconstruction backends, an optional extra, have theirs in conmax3d.bench.splat.base.
SOURCES: Registry[Any] = Registry("frame source", "conmax3d.sources")
SEGMENTERS: Registry[Any] = Registry("segmenter", "conmax3d.features.segmenters")
EMBEDDERS: Registry[Any] = Registry("embedder", "conmax3d.features.embedders")
SELECTORS: Registry[Any] = Registry("selector", "conmax3d.selectors")
EXECUTORS: Registry[Any] = Registry("executor", "conmax3d.parallel")
