"""What the lowest supported Python (3.10) lacks and the project uses: ``enum.StrEnum``
(Python 3.11). On 3.11 and later this is the standard library's own."""

from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    from enum import StrEnum
else:  # pragma: no cover - exercised by the suite under Python 3.10
    from enum import Enum

    class StrEnum(str, Enum):
        """Python 3.11's ``enum.StrEnum``: every member is a ``str`` equal to its value,
        and ``str()``, ``format()`` and f-strings give the value (not ``Class.MEMBER``)."""

        def __str__(self) -> str:
            return str.__str__(self)

        def __format__(self, format_spec: str) -> str:
            return str.__format__(self, format_spec)

        @staticmethod
        def _generate_next_value_(name: str, start: int, count: int,
                                  last_values: list[str]) -> str:
            return name.lower()


__all__ = ["StrEnum"]
