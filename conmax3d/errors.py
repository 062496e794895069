"""User-facing errors and the one parameter-validation message format.

Every error a user can cause (bad input, bad parameter) is a :class:`ConMax3DError`;
the CLI prints its message on one line and exits with status 1 (or 2 for
:class:`UsageError`). Anything else is a bug and keeps its traceback under ``--debug``.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any


class ConMax3DError(Exception):
    """An error caused by the input or the parameters, with a message meant for the user."""


class UsageError(ConMax3DError):
    """A parameter has a value that can never work (exit status 2)."""


class InputError(ConMax3DError):
    """The input (folder, video, scene) cannot be used as given (exit status 1)."""


def _fail(name: str, value: Any, expected: str) -> UsageError:
    return UsageError(f"invalid {name}={value!r}: expected {expected}")


def check_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Validate an integer parameter; the message format is shared by every component."""
    if isinstance(value, bool) or not isinstance(value, int | float) or int(value) != value:
        raise _fail(name, value, "an integer")
    value = int(value)
    if low is not None and value < low:
        raise _fail(name, value, f"an integer >= {low}")
    if high is not None and value > high:
        raise _fail(name, value, f"an integer <= {high}")
    return value


def check_float(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
) -> float:
    """Validate a real parameter (``low_open`` excludes the lower bound)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(name, value, "a number")
    value = float(value)
    if not math.isfinite(value):  # NaN never compares, inf overflows later (--fps inf)
        raise _fail(name, value, "a finite number, not NaN or infinity")
    if low is not None and (value <= low if low_open else value < low):
        raise _fail(name, value, f"a number {'>' if low_open else '>='} {low}")
    if high is not None and value > high:
        raise _fail(name, value, f"a number <= {high}")
    return value


def check_choice(name: str, value: Any, choices: Collection[Any]) -> Any:
    """Validate that ``value`` is one of ``choices``."""
    if value not in choices:
        raise _fail(name, value, "one of " + ", ".join(repr(c) for c in choices))
    return value
