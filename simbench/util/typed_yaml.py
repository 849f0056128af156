"""Parsing plain data (YAML, JSON) into frozen dataclasses by their type hints, with errors that name
the file, the field path, what was expected and what was given.

Supported hints: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``, ``X | None``, ``X | Y``, ``tuple[X, ...]``,
``tuple[X, Y]``, ``dict[str, X]`` and nested dataclasses. Unknown keys are rejected, with a suggestion when a
known key is close. A record's ``__post_init__`` may raise :class:`FieldError` (or ``ValueError``) to refuse
a value; every error is a :class:`SpecError`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml


class SpecError(ValueError):
    """Bad input: the message says ``source: field: expected ..., got ...``."""


class FieldError(ValueError):
    """A record's ``__post_init__`` refusing one of its fields; :func:`parse` reports ``source: path.field: message``."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


def show_value(value: Any) -> str:
    """``repr(value)``, cut to 70 characters."""
    text = repr(value)
    return text if len(text) <= 70 else text[:67] + "..."


def _fail(source: str, path: str, expected: str, value: Any) -> SpecError:
    return SpecError(f"{source}: {path or '<top>'}: expected {expected}, got {show_value(value)}")


def read_yaml_mapping(path, what: str = "a mapping at the top level") -> dict:
    """The top-level mapping of a YAML file; a missing file, bad YAML or another top level raises :class:`SpecError`."""
    try:
        text = Path(path).read_bytes()  # bytes: PyYAML decodes (UTF-8/16) and reports bad bytes as YAML errors
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except OSError as e:
        raise SpecError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise SpecError(f"{path}: {yaml_error_text(e)}") from None
    except RecursionError:
        raise SpecError(f"{path}: not valid YAML: nested too deeply") from None
    if not isinstance(raw, dict):
        raise SpecError(f"{path}: expected {what}, got {type(raw).__name__}")
    return raw


def yaml_error_text(error: yaml.YAMLError) -> str:
    """One line: ``line L, column C: not valid YAML: PROBLEM (CONTEXT at line L, column C); the line reads '...'``."""
    mark = getattr(error, "problem_mark", None)
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    if mark is None:  # a reader error (bad bytes) has a position, not a mark
        return f"not valid YAML: {' '.join(str(error).split())}"
    text = f"line {mark.line + 1}, column {mark.column + 1}: not valid YAML: {problem}"
    context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
    if context and context_mark is not None:
        text += f" ({context} at line {context_mark.line + 1}, column {context_mark.column + 1})"
    elif context:
        text += f" ({context})"
    lines = mark.buffer.replace("\0", "").splitlines() if mark.buffer else []  # PyYAML ends its buffer with NUL
    if mark.line < len(lines) and lines[mark.line].strip():
        text += f"; the line reads {show_value(lines[mark.line].strip())}"
    return text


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
                errors.append((arg, e))
        # The one alternative of the value's own shape (a mapping for a record, a list for a tuple) has the precise error.
        fitting = [e for arg, e in errors if _shape_fits(arg, value)]
        if len(errors) == 1 or len(fitting) == 1:
            raise (fitting or [errors[0][1]])[0]
        raise _fail(source, path, " or ".join(_name(a) for a in args), value)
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
        return {
            _convert(key_type, k, source, path): _convert(value_type, v, source, field_path(path, k)) for k, v in value.items()
        }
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
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _fail(source, path, "a number", value)
        try:
            number = float(value)
        except OverflowError:  # an integer beyond float range
            raise _fail(source, path, "a finite number", value) from None
        if not math.isfinite(number):
            raise _fail(source, path, "a finite number", value)
        return number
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
            close = suggestion(str(key), list(fields))
            hint = f" (did you mean {close!r}?)" if close else ""
            where = field_path(path, key)
            raise SpecError(f"{source}: {where}: unknown key {show_value(key)}{hint}; known keys: {', '.join(fields)}")
    kwargs = {}
    for key, f in fields.items():
        where = f"{path}.{key}" if path else key
        if key in value:
            kwargs[f.name] = _convert(hints[f.name], value[key], source, where)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise SpecError(f"{source}: {where}: required field is missing (expected {_name(hints[f.name])})")
    try:
        return cls(**kwargs)
    except FieldError as e:
        raise SpecError(f"{source}: {path + '.' if path else ''}{e.field}: {e}") from None
    except (ValueError, TypeError) as e:
        if isinstance(e, SpecError):
            raise
        raise SpecError(f"{source}: {path or cls.__name__}: {e}") from None


def field_path(path: str, key: Any) -> str:
    """``path.key``; a key that is not a plain name (spaces, newlines, ':', not a string) is written as its repr."""
    plain = isinstance(key, str) and key.isprintable() and key.strip() == key and ":" not in key and key != ""
    text = key if plain else show_value(key)
    return f"{path}.{text}" if path else text


def suggestion(word: str, known: list[str]) -> str | None:
    """The known word ``word`` is probably a typo of: one within a small edit (difflib ratio >= 0.75, e.g.
    ``duraton``), or one it starts with or that starts with it (``lane_count``: ``lane``); else None."""
    close = difflib.get_close_matches(word, known, n=1, cutoff=0.75)
    if close:
        return close[0]
    prefixes = [k for k in known if min(len(k), len(word)) >= 3 and (word.startswith(k) or k.startswith(word))]
    return max(prefixes, key=len) if prefixes else None


def _shape_fits(hint: Any, value: Any) -> bool:
    """Whether ``value`` has the container shape ``hint`` asks for (a mapping for records and dicts, a list for tuples)."""
    if dataclasses.is_dataclass(hint) or get_origin(hint) is dict:
        return isinstance(value, dict)
    if get_origin(hint) is tuple:
        return isinstance(value, (list, tuple))
    return not isinstance(value, (dict, list, tuple))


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
