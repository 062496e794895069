"""Component parameters are the dataclass fields of the component: list, describe, parse them.

The CLI derives its selector options from these fields, ``conmax3d list --params METHOD``
prints them with their defaults, and ``--set NAME=VALUE`` parses a value the way TOML does,
so that a default lives in exactly one place: the dataclass.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from conmax3d.errors import UsageError


@dataclass(frozen=True)
class Param:
    """One parameter of a component.

    Attributes:
        name: The field name (the keyword argument).
        type: Its annotation as written (``"int | None"``).
        default: Its default value.
        help: Its description from the class docstring ("" when it has none).
    """

    name: str
    type: str
    default: Any
    help: str

    @property
    def flag(self) -> str:
        """The command-line spelling, ``--min-cluster-size``."""
        return "--" + self.name.replace("_", "-")

    @property
    def scalar(self) -> bool:
        """Whether a command-line value can set it (not a dict or list)."""
        return _base_type(self.type) in ("int", "float", "str", "bool")


def _base_type(annotation: str) -> str:
    parts = [p.strip() for p in str(annotation).split("|") if p.strip() != "None"]
    return parts[0] if len(parts) == 1 else str(annotation)


def _docstring_help(cls: type) -> dict[str, str]:
    """``name: text`` entries of a Google-style ``Attributes:`` / ``Args:`` section."""
    out: dict[str, str] = {}
    current = None
    for klass in reversed(cls.__mro__):
        doc = klass.__doc__ or ""
        in_section = False
        for line in doc.splitlines():
            stripped = line.strip()
            if stripped in ("Attributes:", "Args:"):
                in_section = True
                current = None
                continue
            if not in_section:
                continue
            m = re.match(r"^(\w+)(?: \([^)]*\))?: (.*)$", stripped)
            if m and line.startswith(" " * 8) and not line.startswith(" " * 12):
                current = m.group(1)
                out[current] = m.group(2)
            elif stripped and current is not None:
                out[current] += " " + stripped
            elif not stripped:
                current = None
    return out


def parameters(factory: Callable[..., Any]) -> list[Param]:
    """The parameters of a dataclass component, in field order (``name`` left out)."""
    if not (isinstance(factory, type) and dataclasses.is_dataclass(factory)):
        return []
    helps = _docstring_help(factory)
    out = []
    for f in dataclasses.fields(factory):
        if not f.init or f.name == "name" or f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        out.append(Param(f.name, str(f.type), default, helps.get(f.name, "")))
    return out


def describe(name: str, factory: Callable[..., Any]) -> str:
    """A table of ``factory``'s parameters and defaults (``conmax3d list --params``)."""
    params = parameters(factory)
    if not params:
        return f"{name}: no parameters"
    rows = [(p.name, p.type, repr(p.default), p.help) for p in params]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [f"{name} parameters (name, type, default):"]
    for r in rows:
        lines.append(f"  {r[0]:<{w[0]}}  {r[1]:<{w[1]}}  {r[2]:<{w[2]}}  {r[3]}".rstrip())
    return "\n".join(lines)


def parse_value(text: str) -> Any:
    """A command-line value as TOML reads it (``3``, ``0.5``, ``true``), else the string."""
    try:
        import tomllib
    except ImportError:  # Python 3.10: TOML's scalars by hand
        return _parse_scalar(text)
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _parse_scalar(text: str) -> Any:
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    return text


def parse_assignments(items: Iterable[str]) -> dict[str, Any]:
    """``["dims=8", "strata=order"]`` -> ``{"dims": 8, "strata": "order"}``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key.isidentifier():
            raise UsageError(f"invalid --set {item!r}: expected NAME=VALUE")
        out[key] = parse_value(value.strip())
    return out


def cli_parser(annotation: str) -> Callable[[str], Any]:
    """The argparse ``type`` of a scalar annotation."""
    base = _base_type(annotation)
    if base == "bool":
        return _parse_bool
    return {"int": int, "float": float}.get(base, str)


def _parse_bool(text: str) -> bool:
    low = text.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


def union_of_scalars(
    factories: Sequence[tuple[str, Callable[..., Any]]],
) -> list[tuple[Param, list[str]]]:
    """Every scalar parameter of the factories, once, with the names of those that take it."""
    seen: dict[str, tuple[Param, list[str]]] = {}
    for name, factory in factories:
        for p in parameters(factory):
            if not p.scalar:
                continue
            if p.name in seen:
                seen[p.name][1].append(name)
            else:
                seen[p.name] = (p, [name])
    return list(seen.values())
