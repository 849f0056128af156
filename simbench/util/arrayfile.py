"""One file of named, memory-mappable numpy arrays plus a JSON header, written atomically.

Layout: ``MAGIC`` (8 bytes), header length (8 bytes, little-endian), the UTF-8 JSON header
``{"meta": ..., "arrays": {name: {"dtype", "shape", "offset"}}}``, then each array's bytes at a
64-byte aligned offset. Reading maps the file and returns zero-copy, read-only views.
"""

from __future__ import annotations

import json
import mmap
import os
import struct
from pathlib import Path

import numpy as np

from simbench.util.atomic_files import atomic_path

MAGIC = b"SIMBARR1"
ALIGN = 64


def _aligned(n: int) -> int:
    return (n + ALIGN - 1) // ALIGN * ALIGN


def write_arrays(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write ``arrays`` and the JSON-serialisable ``meta`` to ``path`` atomically (temp file, then rename)."""
    arrays = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    for name, a in arrays.items():
        if a.dtype.hasobject:
            raise TypeError(f"write_arrays: array {name!r} has object dtype; only plain numeric arrays are stored")
    table, offset = {}, 0
    for name, a in arrays.items():
        table[name] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset}
        offset = _aligned(offset + a.nbytes)
    header = json.dumps({"meta": meta, "arrays": table}, separators=(",", ":")).encode()
    data_start = _aligned(16 + len(header))
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as f:
        f.write(MAGIC + struct.pack("<Q", len(header)) + header)
        f.write(b"\0" * (data_start - 16 - len(header)))
        for name, a in arrays.items():
            f.seek(data_start + table[name]["offset"])
            f.write(a.tobytes())
        f.flush()
        os.fsync(f.fileno())


def read_arrays(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Map ``path`` and return ``(arrays, meta)``; arrays are read-only views into the mapping."""
    with open(path, "rb") as f:
        head = f.read(16)
        if len(head) < 16 or head[:8] != MAGIC:
            raise ValueError(f"{path}: not a simbench array file (bad magic {head[:8]!r})")
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    (length,) = struct.unpack("<Q", head[8:16])
    try:
        header = json.loads(bytes(mapped[16 : 16 + length]))
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: corrupt header ({e})") from None
    data_start = _aligned(16 + length)
    arrays = {}
    for name, spec in header["arrays"].items():
        dtype = np.dtype(spec["dtype"])
        count = int(np.prod(spec["shape"], dtype=np.int64))
        start = data_start + spec["offset"]
        if start + count * dtype.itemsize > len(mapped):
            raise ValueError(f"{path}: truncated file (array {name!r} ends past the end of the file)")
        arrays[name] = np.frombuffer(mapped, dtype=dtype, count=count, offset=start).reshape(spec["shape"])
    return arrays, header["meta"]
