"""Training curves: one CSV row per logged step (``OUT/curves.csv``) and their plot (``OUT/curves.png``).

Rows are appended one line at a time and flushed to disk, so a crash loses at most the row being written;
:func:`read_rows` drops a torn last line. A resumed run first drops the rows after its checkpoint
(:func:`truncate_after`), so the file holds exactly one row per logged step.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

CURVES_CSV, CURVES_PNG = "curves.csv", "curves.png"
FIELDS = ("step", "stage", "loss", "ce", "l_num", "lr", "samples_per_s", "val_pdms", "val_l2")


def append_row(path: Path, row: dict) -> None:
    """Append ``row`` (keys from :data:`FIELDS`; missing or None values are left empty) as one CSV line, writing the
    header first when the file is new. Unknown keys are a ValueError naming them."""
    unknown = sorted(set(row) - set(FIELDS))
    if unknown:
        raise ValueError(f"curves row: unknown field(s) {unknown}; known: {list(FIELDS)}")
    path = Path(path)
    lines = "" if path.exists() and path.stat().st_size else ",".join(FIELDS) + "\n"
    lines += _line(row)
    with open(path, "a", encoding="utf-8", newline="") as f:
        f.write(lines)
        f.flush()
        os.fsync(f.fileno())


def read_rows(path: Path) -> list[dict]:
    """The rows of a curves CSV, numbers as float (``step`` as int), empty cells as None; a torn last line (no
    newline: the write a crash interrupted) is dropped. A missing file has no rows."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return [_parse(r) for r in csv.DictReader(io.StringIO(text))]


def truncate_after(path: Path, step: int) -> None:
    """Keep only the rows with ``step`` <= ``step`` (a resume from that checkpoint), rewriting the file atomically."""
    path = Path(path)
    if not path.exists():
        return
    keep = [r for r in read_rows(path) if r["step"] <= step]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(",".join(FIELDS) + "\n" + "".join(_line(r) for r in keep), encoding="utf-8")
    os.replace(tmp, path)


def plot_curves(csv_path: Path, png_path: Path) -> None:
    """Plot the training loss per stage (log scale) and, below it, validation PDMS with the open-loop L2 [m] on a
    second axis, against the step. Uses matplotlib's Agg canvas directly (no pyplot, no global backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = read_rows(csv_path)
    fig = Figure(figsize=(8, 6), dpi=100)  # fixed margins: a layout engine costs seconds per plot
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"left": 0.1, "right": 0.9, "top": 0.97, "bottom": 0.09,
                                                               "hspace": 0.08})
    for stage in dict.fromkeys(r["stage"] for r in rows):
        pts = [(r["step"], r["loss"]) for r in rows if r["stage"] == stage and _finite(r["loss"])]
        if pts:
            top.plot(*zip(*pts), label=f"{stage} loss")
    top.set_yscale("log")
    top.set_ylabel("training loss")
    top.grid(True, alpha=0.3)
    if top.lines:
        top.legend(loc="upper right")
    val = [(r["step"], r["val_pdms"], r["val_l2"]) for r in rows if _finite(r["val_pdms"])]
    if val:
        steps, pdms, l2 = zip(*val)
        bottom.plot(steps, pdms, "o-", color="tab:green", label="val PDMS")
        right = bottom.twinx()
        right.plot(steps, l2, "s--", color="tab:red", label="val L2 [m]")
        right.set_ylabel("open-loop L2 [m]", color="tab:red")
    bottom.set_ylim(0.0, 1.0)
    bottom.set_ylabel("validation PDMS", color="tab:green")
    bottom.set_xlabel("step")
    bottom.grid(True, alpha=0.3)
    tmp = Path(png_path).with_name(Path(png_path).name + ".tmp.png")
    fig.savefig(tmp)
    os.replace(tmp, png_path)


def _line(row: dict) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow([_cell(row.get(k)) for k in FIELDS])
    return out.getvalue()


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # round-trips exactly, so a resumed run's rows compare equal
    return str(value)


def _parse(raw: dict) -> dict:
    row = {}
    for k in FIELDS:
        v = raw.get(k) or ""
        if k == "stage":
            row[k] = v
        elif k == "step":
            row[k] = int(v)
        else:
            row[k] = float(v) if v else None
    return row


def _finite(value) -> bool:
    return value is not None and math.isfinite(value)


__all__ = ["CURVES_CSV", "CURVES_PNG", "FIELDS", "append_row", "plot_curves", "read_rows", "truncate_after"]
