"""Reading JSON files and the numbers in them, with errors that say which file and where."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np


def read_json(path: str | os.PathLike, error: type[ValueError] = ValueError):
    """The parsed content of ``path``; a missing file or bad JSON raises ``error`` naming the file (and line)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, expected a JSON file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f"line {e.lineno}, column {e.colno}: {e.msg}" if isinstance(e, json.JSONDecodeError) else str(e)
        raise error(f"{path}: not valid JSON ({where})") from None
    except RecursionError:
        raise error(f"{path}: not valid JSON (lists or objects nested too deeply)") from None


class JsonValueError(ValueError):
    """A value inside a parsed JSON document that is not what was expected.

    ``where`` is its index path below the value that was checked (``""`` for that value itself, ``"[3][1]"`` for an element).
    """

    def __init__(self, where: str, expected: str, got):
        super().__init__(f"{where or 'value'}: expected {expected}, got {shown(got)}")
        self.where, self.expected, self.got = where, expected, got


def is_finite_number(value) -> bool:
    """A JSON number (not a bool) that is finite as a float (an integer beyond float range is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # math.isfinite converts ints to float
        return False


def shown(value, limit: int = 80) -> str:
    """``value`` as JSON text for an error message, cut to ``limit`` characters."""
    try:
        text = json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def number_array(value, shape: tuple[int | None, ...], expected: tuple[str, ...]) -> np.ndarray:
    """Nested JSON lists of finite numbers as a float64 array of ``shape`` (None, first axis only: any length).

    ``expected[d]`` says what a value at depth ``d`` should be (``expected[0]`` the whole value, ``expected[1]`` a row);
    a number that is not finite raises "expected a finite number". Bools and strings are not numbers. Raises
    :class:`JsonValueError` at the first value that is wrong.
    """
    _check_numbers(value, shape, expected, 0, "")
    return np.asarray(value, dtype=np.float64).reshape([-1 if s is None else s for s in shape])


def _check_numbers(value, shape: tuple, expected: tuple, depth: int, where: str) -> None:
    if depth == len(shape):
        if not is_finite_number(value):
            raise JsonValueError(where, "a finite number", value)
        return
    if not isinstance(value, list) or (shape[depth] is not None and len(value) != shape[depth]):
        raise JsonValueError(where, expected[depth], value)
    if depth + 1 == len(shape) and all(type(v) is float and math.isfinite(v) for v in value):
        return  # the common case: a row of plain floats
    for i, v in enumerate(value):
        _check_numbers(v, shape, expected, depth + 1, f"{where}[{i}]")
