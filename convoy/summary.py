"""A short, bounded description of any value, for error messages about untrusted input.

``repr()`` of a received value is unbounded in time, size and recursion depth (a 1,000-deep nested
list raises ``RecursionError``; a 10,000-character name fills a terminal). :func:`summarize` looks at
most two levels deep and a few items per level, and never returns more than ``limit`` characters.
"""

from __future__ import annotations

from itertools import islice
from typing import Any

_ITEMS = 4  # items shown per container level
_DEPTH = 2  # container levels shown


def _brief(v: Any, depth: int, limit: int) -> str:
    if v is None or isinstance(v, (bool, float)):
        return repr(v)
    if isinstance(v, int):
        return repr(v) if v.bit_length() <= 128 else f"<int of {v.bit_length()} bits>"
    if isinstance(v, (str, bytes, bytearray, memoryview)):
        head = bytes(v[: limit + 1]) if isinstance(v, memoryview) else v[: limit + 1]
        text = repr(head)
        return text if len(v) <= limit else f"{text[:limit]}... ({len(v)} long)"
    if isinstance(v, (list, tuple, dict, set, frozenset)):
        name = type(v).__name__
        if depth >= _DEPTH:
            return f"<{name} of {len(v)}>"
        if isinstance(v, dict):
            parts = [f"{_brief(k, _DEPTH, limit)}: {_brief(x, depth + 1, limit)}" for k, x in islice(v.items(), _ITEMS)]
            open_, close = "{", "}"
        else:
            parts = [_brief(x, depth + 1, limit) for x in islice(v, _ITEMS)]
            open_, close = ("(", ")") if isinstance(v, tuple) else ("[", "]")
        if len(v) > _ITEMS:
            parts.append(f"... {len(v)} items")
        return open_ + ", ".join(parts) + close
    return f"<{type(v).__name__}>"


def summarize(value: Any, limit: int = 60) -> str:
    """At most ``limit`` characters describing ``value``, safe for any value (no recursion, no repr
    of arbitrary objects): ``'aqua-1'``, ``[[<list of 1>]]``, ``'xxxx...'... (10000 long)``."""
    text = _brief(value, 0, limit)
    return text if len(text) <= limit else text[: limit - 3] + "..."
