"""Parsing plain data (YAML, JSON) into frozen dataclasses by their type hints, with errors that name
the file, the field path, what was expected and what was given.

Supported hints: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``, ``X | None``, ``tuple[X, ...]``,
``tuple[X, Y]``, ``dict[str, X]`` and nested dataclasses. Unknown keys are rejected with a suggestion.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml


class SpecError(ValueError):
    """Bad input: the message says ``source: field: expected ..., got ...``."""


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 70 else text[:67] + "..."


def _fail(source: str, path: str, expected: str, value: Any) -> SpecError:
    return SpecError(f"{source}: {path or '<top>'}: expected {expected}, got {_show(value)}")


def read_yaml_mapping(path, what: str = "a mapping at the top level") -> dict:
    """The top-level mapping of a YAML file; a missing file, bad YAML or another top level raises :class:`SpecError`."""
    try:
        with open(path) as f:
            raw = yaml.safe_load(f)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except yaml.YAMLError as e:
        raise SpecError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(raw, dict):
        raise SpecError(f"{path}: expected {what}, got {type(raw).__name__}")
    return raw


def parse(cls: type, data: Any, source: str = "<input>", path: str = "") -> Any:
    """Build ``cls`` (a dataclass) from ``data`` (a mapping)."""
    return _convert(cls, data, source, path)


def _convert(hint: Any, value: Any, source: str, path: str) -> Any:
    origin = get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return _dataclass(hint, value, source, path)
    if origin is Literal:
        options = get_args(hint)
        if value not in options:
            raise _fail(source, path, "one of " + ", ".join(repr(o) for o in options), value)
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(hint)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(arg, value, source, path)
            except SpecError as e:
                errors.append(e)
        raise errors[0] if len(errors) == 1 else _fail(source, path, " or ".join(_name(a) for a in args), value)
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise _fail(source, path, f"a list ({_name(hint)})", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _fail(source, path, f"a list of {len(args)} values ({_name(hint)})", value)
        return tuple(_convert(a, v, source, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        key_type, value_type = get_args(hint)
        if not isinstance(value, dict):
            raise _fail(source, path, "a mapping", value)
        return {_convert(key_type, k, source, path): _convert(value_type, v, source, f"{path}.{k}") for k, v in value.items()}
    if hint is Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise _fail(source, path, "true or false", value)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(source, path, "an integer", value)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _fail(source, path, "a number", value)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise _fail(source, path, "a string", value)
        return value
    raise TypeError(f"typed_yaml: unsupported type hint {hint!r} at {path}")


def _dataclass(cls: type, value: Any, source: str, path: str) -> Any:
    if not isinstance(value, dict):
        raise _fail(source, path, f"a mapping ({cls.__name__})", value)
    hints = get_type_hints(cls)
    # A field named like a Python keyword takes a trailing underscore (``from_``); the key has none.
    fields = {f.name.rstrip("_"): f for f in dataclasses.fields(cls) if f.init}
    for key in value:
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            where = f"{path}.{key}" if path else str(key)
            raise SpecError(f"{source}: {where}: unknown key {key!r}{hint}; known keys: {', '.join(fields)}")
    kwargs = {}
    for key, f in fields.items():
        where = f"{path}.{key}" if path else key
        if key in value:
            kwargs[f.name] = _convert(hints[f.name], value[key], source, where)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise SpecError(f"{source}: {where}: required field is missing (expected {_name(hints[f.name])})")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        if isinstance(e, SpecError):
            raise
        raise SpecError(f"{source}: {path or cls.__name__}: {e}") from None


def _name(hint: Any) -> str:
    if dataclasses.is_dataclass(hint):
        return hint.__name__
    if get_origin(hint) is Literal:
        return " | ".join(repr(a) for a in get_args(hint))
    if get_origin(hint) in (typing.Union, types.UnionType):
        return " | ".join(_name(a) for a in get_args(hint))
    if get_origin(hint) is tuple:
        args = get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_name(args[0])}"
        return "[" + ", ".join(_name(a) for a in args) + "]"
    return getattr(hint, "__name__", str(hint)).replace("NoneType", "null")
