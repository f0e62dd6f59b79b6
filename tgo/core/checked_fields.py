"""Config dataclass fields that carry their own check, and :func:`check_fields`, which runs them.

A field declared with :func:`count`, :func:`number`, :func:`flag` or :func:`choice` keeps its
default and stores its check in the field's metadata. ``check_fields(self, "what")`` in the
dataclass's ``__post_init__`` runs the checks in field order, raises ``ValueError("what:
expected ...")`` at the first bad value and stores the normalized values (an integral float
becomes an int, a string becomes its Enum member). Frozen dataclasses work too.

Example::

    import dataclasses
    from tgo.core.checked_fields import check_fields, count, number

    @dataclasses.dataclass
    class Search:
        iterations: int = count(200)                   # an integer >= 0
        step: float = number(1.0, gt=0)                # a finite number > 0
        shrink: float = number(0.5, gt=0, lt=1)        # 0 < shrink < 1

        def __post_init__(self):
            check_fields(self, "search")

    Search(step=-1.0)  # ValueError: search: expected step > 0, got -1.0
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Any, Callable

__all__ = ["count", "number", "flag", "choice", "check_fields", "field_type", "field_range"]

_CHECK = "tgo.check"  # metadata key: the check, (name, value) -> normalized value
_TYPE = "tgo.type"  # metadata key: the value's type (int, float, bool or the Enum)
_RANGE = "tgo.range"  # metadata key of a number: its bounds (gt, ge, lt, le), each None where absent


def _field(default, check: Callable[[str, Any], Any], kind: type, **extra):
    return dataclasses.field(default=default, metadata={_CHECK: check, _TYPE: kind, **extra})


def _shown(value) -> str:
    return str(value) if isinstance(value, numbers.Real) and not isinstance(value, bool) else repr(value)


def count(default: int | None, low: int = 0, optional: bool = False):
    """An integer field >= ``low`` (an integral float is accepted and stored as an int; None too
    if ``optional``)."""

    def check(name, value):
        if value is None and optional:
            return None
        if (isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value)
                or float(value) != int(value) or int(value) < low):
            raise ValueError(f"expected {name} to be an integer >= {low}, got {_shown(value)}")
        return int(value)

    return _field(default, check, int)


def number(default: float, gt: float | None = None, ge: float | None = None, lt: float | None = None,
           le: float | None = None):
    """A finite real field, bounded below by ``gt`` (>) or ``ge`` (>=) and above by ``lt`` (<)
    or ``le`` (<=), each optional. The value is stored as given."""
    lower = f"{gt} < " if gt is not None else f"{ge} <= " if ge is not None else ""
    upper = f" < {lt}" if lt is not None else f" <= {le}" if le is not None else ""

    def check(name, value):
        if lower and upper:
            expected = f"{lower}{name}{upper}"
        elif lower:  # "name > 0" reads better than "0 < name"
            expected = f"{name} {'>' if gt is not None else '>='} {gt if gt is not None else ge}"
        else:
            expected = f"{name}{upper}"
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise ValueError(f"expected {expected} (a finite number), got {_shown(value)}")
        ok = ((gt is None or value > gt) and (ge is None or value >= ge) and (lt is None or value < lt)
              and (le is None or value <= le))
        if not ok:
            raise ValueError(f"expected {expected}, got {_shown(value)}")
        return value

    return _field(default, check, float, **{_RANGE: (gt, ge, lt, le)})


def flag(default: bool):
    """A bool field (true or false, nothing else)."""

    def check(name, value):
        if not isinstance(value, bool):
            raise ValueError(f"expected {name} to be true or false, got {value!r}")
        return value

    return _field(default, check, bool)


def choice(default: str, enum_type):
    """A field resolved through ``enum_type.resolve`` (a string mode; its error lists the
    choices). The default stays a string; :func:`check_fields` stores the member."""
    return _field(default, lambda name, value: enum_type.resolve(value), enum_type)


def field_type(f: dataclasses.Field):
    """The value type a checked field declares (int, float, bool or its Enum; None for others)."""
    return f.metadata.get(_TYPE)


def field_range(f: dataclasses.Field) -> tuple[float | None, float | None, float | None, float | None]:
    """The bounds (gt, ge, lt, le) of a :func:`number` field (each None where it has none; all
    None for other fields)."""
    return f.metadata.get(_RANGE, (None, None, None, None))


def check_fields(obj, what: str) -> None:
    """Run the check of every checked field of the dataclass ``obj`` in field order and store
    the normalized values; a failure raises ``ValueError`` prefixed with ``what``."""
    for f in dataclasses.fields(obj):
        check = f.metadata.get(_CHECK)
        if check is None:
            continue
        try:
            value = check(f.name, getattr(obj, f.name))
        except ValueError as exc:
            raise ValueError(f"{what}: {exc}") from None
        object.__setattr__(obj, f.name, value)
