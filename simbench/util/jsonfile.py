"""Reading JSON files with errors that say which file and where."""

from __future__ import annotations

import json
import os
from pathlib import Path


def read_json(path: str | os.PathLike, error: type[ValueError] = ValueError):
    """The parsed content of ``path``; a missing file or bad JSON raises ``error`` naming the file (and line)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, expected a JSON file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        where = f"line {e.lineno}, column {e.colno}: {e.msg}" if isinstance(e, json.JSONDecodeError) else str(e)
        raise error(f"{path}: not valid JSON ({where})") from None
