"""The numeric codebook and the special tokens (WAM-Flow paper §3.2; written from the formulas).

Numbers in [-100, 100] at 0.01 are tokens 0..20000: ``value = NUM_MIN + code * NUM_STEP``, computed as
``(code - 10000) / 100`` so that every code decodes to the float64 nearest its two-decimal value. The
numeric slice is ``[0, NUM_CODES)``; the special tokens (``Special``) follow it.

Encoding rounds to the nearest code, ties away from zero (so ``encode(-v)`` mirrors ``encode(v)``: codes
``c`` and ``NUM_CODES - 1 - c``). Values outside [-100, 100] are clipped to the end codes and counted in
``Encoded.clipped``; NaN and ±inf raise ``TokenizerError`` naming the input and the first bad index.
numpy in gives numpy out (int64 codes, float64 values); torch in gives torch out on the same device (int64
codes, float32 values).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import torch

NUM_MIN, NUM_MAX, NUM_STEP = -100.0, 100.0, 0.01
NUM_CODES = 20001
_ZERO_CODE = 10000  # the code of 0.00
_PER_UNIT = 100  # codes per unit value (1 / NUM_STEP, exact)
TOKENIZER_VERSION = "1"


class Special(IntEnum):
    """Token ids after the numeric slice."""

    PAD = NUM_CODES
    MASK = NUM_CODES + 1
    SEP = NUM_CODES + 2
    CMD_LEFT = NUM_CODES + 3
    CMD_STRAIGHT = NUM_CODES + 4
    CMD_RIGHT = NUM_CODES + 5


VOCAB_SIZE = NUM_CODES + len(Special)
_COMMANDS = (Special.CMD_LEFT, Special.CMD_STRAIGHT, Special.CMD_RIGHT)


class TokenizerError(ValueError):
    """Bad input to the tokenizer: names the input, what was expected and what was given."""


@dataclass(frozen=True)
class Encoded:
    """``codes``: int64 codes, the shape of the input (numpy or torch, as the input).
    ``clipped``: how many values lay outside [NUM_MIN, NUM_MAX] and were clipped to the end codes."""

    codes: np.ndarray | torch.Tensor
    clipped: int


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def _check_finite(values: np.ndarray, name: str) -> None:
    if np.isfinite(values).all():
        return
    for bad, label in ((np.isnan(values), "NaN"), (values == np.inf, "+inf"), (values == -np.inf, "-inf")):
        if bad.any():
            raise TokenizerError(
                f"{name}: expected finite numbers, got {label} at index {_first_index(bad)} ({int(bad.sum())} non-finite in all)"
            )


def _codes_from_values(values: np.ndarray) -> tuple[np.ndarray, int]:
    """float64 values -> (int64 codes, clipped count); round half away from zero in the value."""
    outside = (values < NUM_MIN) | (values > NUM_MAX)
    hundredths = np.clip(values, NUM_MIN, NUM_MAX) * _PER_UNIT
    rounded = np.sign(hundredths) * np.floor(np.abs(hundredths) + 0.5)
    return rounded.astype(np.int64) + _ZERO_CODE, int(outside.sum())


def encode(values, name: str = "values") -> Encoded:
    """Numbers -> nearest numeric codes. numpy array, scalar or sequence in: numpy codes; torch tensor in: torch codes.

    ``name`` labels the input in errors (e.g. ``"ego velocity"``).

    >>> encode(np.array([0.0, 0.014, -0.015, 250.0])).codes.tolist(), encode(np.array([250.0])).clipped
    ([10000, 10001, 9998, 20000], 1)
    """
    if isinstance(values, torch.Tensor):
        if values.is_complex() or values.dtype == torch.bool:
            raise TokenizerError(f"{name}: expected real numbers, got a {values.dtype} tensor")
        array = values.detach().to("cpu", torch.float64).numpy()
        _check_finite(array, name)
        codes, clipped = _codes_from_values(array)
        return Encoded(torch.from_numpy(codes).to(values.device), clipped)
    array = np.asarray(values)
    if array.dtype.kind not in "iuf":
        raise TokenizerError(f"{name}: expected real numbers, got an array of dtype {array.dtype}")
    array = array.astype(np.float64)
    _check_finite(array, name)
    codes, clipped = _codes_from_values(array)
    return Encoded(codes, clipped)


def _check_codes(codes: np.ndarray, name: str) -> None:
    if codes.dtype.kind not in "iu":
        raise TokenizerError(f"{name}: expected integer codes, got dtype {codes.dtype}")
    bad = (codes < 0) | (codes >= NUM_CODES)
    if bad.any():
        index = _first_index(bad)
        raise TokenizerError(
            f"{name}: expected numeric codes in [0, {NUM_CODES}), got {int(codes[index])} at index {index} "
            f"({int(bad.sum())} outside the numeric slice in all)"
        )


def decode(codes, name: str = "codes"):
    """Numeric codes -> values: float64 numpy for numpy input, float32 torch (same device) for torch input.

    >>> decode(np.array([0, 10000, 10001, 20000])).tolist()
    [-100.0, 0.0, 0.01, 100.0]
    """
    if isinstance(codes, torch.Tensor):
        if codes.is_floating_point() or codes.is_complex() or codes.dtype == torch.bool:
            raise TokenizerError(f"{name}: expected integer codes, got a {codes.dtype} tensor")
        array = codes.detach().to("cpu", torch.int64).numpy()
        _check_codes(array, name)
        values = (array - _ZERO_CODE) / _PER_UNIT
        return torch.from_numpy(values.astype(np.float32)).to(codes.device)
    array = np.asarray(codes)
    _check_codes(array, name)
    return (array.astype(np.int64) - _ZERO_CODE) / _PER_UNIT


def command_token(command: int) -> int:
    """simbench ``NavigationCommand`` (LEFT = 0, STRAIGHT = 1, RIGHT = 2) -> its ``Special`` token id."""
    if isinstance(command, bool) or not isinstance(command, (int, np.integer)) or not 0 <= int(command) < len(_COMMANDS):
        raise TokenizerError(f"command: expected a NavigationCommand (0 = LEFT, 1 = STRAIGHT, 2 = RIGHT), got {command!r}")
    return int(_COMMANDS[int(command)])
