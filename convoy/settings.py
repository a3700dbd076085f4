"""Validated, frozen settings dataclasses built from TOML tables.

Every configurable component declares its settings as a frozen dataclass whose fields are made
with :func:`setting`, which records the allowed range or choices next to the default. The generic
:func:`build` turns a TOML table into such a dataclass, rejecting unknown keys, wrong types and
out-of-range values with a :class:`ConfigError` that names the file, the dotted key, the value and
what would be allowed. Nothing here imports anything heavy, so the shore CLI can load configs.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    The message is one line: ``<file>: <key> <what is wrong>, got <value>``.
    """


class UsageError(ConfigError):
    """A command was used wrongly (bad arguments or input); ``convoy.cli.main`` reports it: ``convoy <cmd>: …``, exit 2."""


@contextmanager
def usage_errors(*kinds: type[Exception]) -> Iterator[None]:
    """Re-raise an exception of one of ``kinds`` raised inside the block as a :class:`UsageError`, same message."""
    try:
        yield
    except kinds as exc:
        raise UsageError(str(exc)) from exc


def setting(
    default: Any = dataclasses.MISSING,
    *,
    ge: float | None = None,
    le: float | None = None,
    gt: float | None = None,
    lt: float | None = None,
    choices: Sequence[Any] | None = None,
    length: int | None = None,
    doc: str = "",
) -> Any:
    """A dataclass field with its allowed range, checked by :func:`build`."""
    meta = {"ge": ge, "le": le, "gt": gt, "lt": lt, "choices": choices, "length": length, "doc": doc}
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple for sequence defaults; settings are immutable")
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return {"str": "a string", "int": "an integer", "float": "a number", "bool": "true or false"}.get(
            tp.__name__, tp.__name__
        )
    return str(tp).replace("typing.", "")


def _describe(value: Any) -> str:
    return repr(value) if not isinstance(value, Mapping) else "a table"


def _coerce(value: Any, tp: Any, where: str, source: str, base: Any = None) -> Any:
    """Check ``value`` against the type annotation ``tp``; return it in the dataclass's form."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where, source, base=base)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0] if errors else ConfigError(f"{source}: {where} must not be empty")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(
                f"{source}: {where} must be one of {', '.join(map(repr, allowed))}, got {_describe(value)}"
            )
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {where} must be a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]", source) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{source}: {where} must have {len(args)} items, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]", source) for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{source}: {where} must be a table, got {_describe(value)}")
        return build(tp, value, source=source, prefix=where, base=base if isinstance(base, tp) else None)
    if tp in (bool, int, str):
        if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):
            raise ConfigError(f"{source}: {where} must be {_type_name(tp)}, got {_describe(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {where} must be a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{source}: {where} must be finite, got {value!r}")
        return float(value)
    if tp is Any:
        return value
    raise ConfigError(f"{source}: {where} has an unsupported type {_type_name(tp)}")


def _check_range(value: Any, meta: Mapping[str, Any], where: str, source: str) -> None:
    if value is None:
        return
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{source}: {where} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    length = meta.get("length")
    if length is not None and len(value) != length:
        raise ConfigError(f"{source}: {where} must have {length} items, got {len(value)}")
    items = value if isinstance(value, tuple) else (value,)
    for item in items:
        if not isinstance(item, (int, float)) or isinstance(item, bool):
            continue
        for key, ok, word in (
            ("ge", lambda a, b: a >= b, "≥"),
            ("le", lambda a, b: a <= b, "≤"),
            ("gt", lambda a, b: a > b, ">"),
            ("lt", lambda a, b: a < b, "<"),
        ):
            bound = meta.get(key)
            if bound is not None and not ok(item, bound):
                raise ConfigError(f"{source}: {where} must be {word} {bound}, got {value!r}")


def build(
    cls: type[T], table: Mapping[str, Any], *, source: str = "<config>", prefix: str = "", base: T | None = None
) -> T:
    """Make the settings dataclass ``cls`` from a TOML table, validating every key.

    ``source`` names the file in messages; ``prefix`` is the dotted path of ``table`` in it. A key
    the table leaves out keeps its value in ``base`` (default: the field's default), also inside a
    sub-table: ``[servo.forward]`` with only ``kp`` keeps the servo's own forward ``ki`` and limits,
    not the bare ``PIDSettings`` defaults.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    if not isinstance(table, Mapping):
        raise ConfigError(f"{source}: {prefix or 'the file'} must be a table, got {_describe(table)}")
    unknown = sorted(set(table) - set(fields))
    if unknown:
        where = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        allowed = ", ".join(sorted(fields))
        raise ConfigError(f"{source}: unknown key {where}; allowed here: {allowed}")
    kwargs = {}
    for name, f in fields.items():
        where = f"{prefix}.{name}" if prefix else name
        if base is not None:
            default = getattr(base, name)
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = f.default
        if name not in table:
            if default is dataclasses.MISSING:
                raise ConfigError(f"{source}: missing key {where}")
            kwargs[name] = default
            continue
        value = _coerce(table[name], hints[name], where, source, base=default)
        _check_range(value, f.metadata, where, source)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: {prefix + ': ' if prefix else ''}{exc}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``section.key=value`` (value in TOML syntax, bare words taken as strings)."""

    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError(f"--set {text!r}: the key is empty")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(table: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of a raw TOML table with ``--set`` overrides applied (validated later)."""

    out = copy.deepcopy(table)
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {text!r}: {part} is not a table")
            node = child
        node[path[-1]] = value
    return out
