"""Field ranges of the law's records, from their ``FIELDS`` tuples.

The law (``firmware/law``) declares ``LawInputs``, ``LawState`` and
``LawOutputs`` once, each with a ``FIELDS`` tuple of ``(name, c_type)`` pairs
and a byte image (``to_bytes`` / ``from_bytes``) equal to the avr-gcc layout
of the C struct that ``python3 -m firmware.design --c-header`` generates from
the same tuples. This module only adds what vector generation needs: each
field's C range. It receives the classes and never imports ``firmware``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: C type -> (minimum, maximum)
C_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
}


class LayoutError(ValueError):
    """A record whose ``FIELDS`` cannot be used."""


@dataclass(frozen=True)
class FieldRange:
    """One record field: name, C type and the range of that type."""

    name: str
    c_type: str
    lo: int
    hi: int


def field_ranges(cls: Any) -> tuple[FieldRange, ...]:
    """The fields of a law record class, in ``FIELDS`` order, with their C ranges."""
    raw = getattr(cls, "FIELDS", None)
    if not raw:
        raise LayoutError(f"{getattr(cls, '__name__', cls)!r} has no FIELDS tuple")
    out = []
    for name, c_type in raw:
        if c_type not in C_RANGES:
            raise LayoutError(f"{cls.__name__}.{name}: C type {c_type!r} is not supported")
        lo, hi = C_RANGES[c_type]
        out.append(FieldRange(name, c_type, lo, hi))
    return tuple(out)
