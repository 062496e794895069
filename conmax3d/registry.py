"""One registry per pluggable role, each a name -> factory dict.

Implementations register themselves with :meth:`Registry.register` when their module is
imported; each role's subpackage ``__init__`` imports its (lightweight) modules, and heavy
dependencies are only imported when a component runs. Callers build components by name
(``SEGMENTERS.create("felzenszwalb", scale=800)``) and never branch on type. A renamed
component keeps its former name as an alias (:meth:`Registry.alias`), so that configs and
records that name it still resolve.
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
        self._aliases: dict[str, str] = {}
        self._loaded = False

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """Decorator registering ``factory`` (usually a dataclass) under ``name``."""

        def wrap(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._aliases or (
                name in self._factories and self._factories[name] is not factory
            ):
                raise ValueError(f"{self.role} {name!r} is already registered")
            self._factories[name] = factory
            return factory

        return wrap

    def alias(self, name: str, target: str) -> None:
        """Make ``name`` another name of the registered ``target``.

        The factory is the one of ``target``, so what it builds reports ``target``'s name;
        :meth:`names` lists ``target`` once and :meth:`aliases` lists ``name``.
        """
        if target not in self._factories:
            raise ValueError(f"{self.role} alias {name!r}: {target!r} is not registered")
        if name in self._factories or self._aliases.get(name, target) != target:
            raise ValueError(f"{self.role} {name!r} is already registered")
        self._aliases[name] = target

    def _load(self) -> None:
        if not self._loaded:
            self._loaded = True
            importlib.import_module(self._package)

    def names(self) -> list[str]:
        """Registered names, in registration order (aliases not included)."""
        self._load()
        return list(self._factories)

    def aliases(self) -> dict[str, str]:
        """Each alias and the name it stands for, in the order they were made."""
        self._load()
        return dict(self._aliases)

    def resolve(self, name: str) -> str:
        """The registered name ``name`` stands for (itself unless it is an alias)."""
        self._load()
        return self._aliases.get(name, name)

    def get(self, name: str) -> Callable[..., T]:
        """The factory registered under ``name`` or an alias of it; a :class:`UsageError`
        lists the choices."""
        try:
            return self._factories[self.resolve(name)]
        except KeyError:
            raise UsageError(
                f"unknown {self.role} {name!r}: expected one of {', '.join(self._factories)}"
            ) from None

    def describe(self, name: str) -> str:
        """One plain-text line about ``name``: the first sentence of its factory's docstring,
        or ``alias of <target>``."""
        if self.resolve(name) != name:
            return f"alias of {self.resolve(name)}"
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
        return name in self._factories or name in self._aliases

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


# Imported here (not in the subpackages) so that there is exactly one place to look. The
# bench's reconstruction backends, an optional extra, have theirs in conmax3d.bench.splat.base.
SOURCES: Registry[Any] = Registry("frame source", "conmax3d.sources")
SEGMENTERS: Registry[Any] = Registry("segmenter", "conmax3d.features.segmenters")
EMBEDDERS: Registry[Any] = Registry("embedder", "conmax3d.features.embedders")
SELECTORS: Registry[Any] = Registry("selector", "conmax3d.selectors")
EXECUTORS: Registry[Any] = Registry("executor", "conmax3d.parallel")
