"""File IO of the benchmark harness: the per-episode CSV (its columns, reading and atomic
writing), :func:`write_atomic` for every output file, and the figure format of a path."""

from __future__ import annotations

import csv
import math
import os
import secrets
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

from benchmarks.metrics import BOOL_METRICS, METRIC_FIELDS

KEY_FIELDS = ("policy", "env_id", "seed", "train_seed", "config_hash")
"""The columns that identify an episode (the cache key)."""
ROW_FIELDS = [*KEY_FIELDS, *METRIC_FIELDS, "wall_time_s", "cpu_time_s", "version", "code_hash", "platform"]
"""Column order of the per-episode CSV."""
TIMING_FIELDS = ("planning_time_median_s", "planning_time_p99_s", "wall_time_s", "cpu_time_s")
"""Wall-clock columns: the only ones that differ between two runs of the same episode."""
BOOL_FIELDS = BOOL_METRICS
INT_FIELDS = ("seed", "steps")
OPTIONAL_INT_FIELDS = ("train_seed",)
"""Integer columns that are empty (None) where they do not apply."""
OPTIONAL_FIELDS = (*OPTIONAL_INT_FIELDS, "platform")
"""Columns a complete row may lack: ``train_seed`` where it does not apply, ``platform`` in rows of
code that did not record it (their results are valid; only where they ran is unknown)."""
STR_FIELDS = ("policy", "env_id", "config_hash", "outcome", "version", "code_hash", "platform")
REQUIRED_FIELDS = (*(k for k in KEY_FIELDS if k != "train_seed"), "outcome", "success", "collision", "steps")
"""Columns every leaderboard CSV has had; any other column a CSV lacks (written by older code) is
read as None, and such a row is recomputed on resume (see :func:`row_is_complete`)."""

__all__ = [
    "KEY_FIELDS",
    "ROW_FIELDS",
    "TIMING_FIELDS",
    "image_format",
    "read_rows",
    "row_is_complete",
    "write_atomic",
    "write_rows_atomic",
]


def _parse(field_name: str, text: str) -> Any:
    if field_name in STR_FIELDS:
        return text
    if field_name in BOOL_FIELDS:
        if text == "":
            return None  # a row kept from older code that lacked the column
        if text not in ("True", "False"):
            raise ValueError(f"column {field_name!r} must be True or False, got {text!r}")
        return text == "True"
    if field_name in INT_FIELDS:
        return int(text)
    if field_name in OPTIONAL_INT_FIELDS:
        return int(text) if text != "" else None
    return float(text) if text != "" else math.nan


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a per-episode CSV written by :func:`write_rows_atomic` ([] if the file is absent);
    columns the file lacks (it was written before they existed) read as None."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        columns = set(reader.fieldnames or [])
        missing = set(REQUIRED_FIELDS) - columns
        if missing:
            raise ValueError(f"{path} is not a leaderboard CSV: missing columns {sorted(missing)}")
        return [{k: _parse(k, r[k]) if k in columns else None for k in ROW_FIELDS} for r in reader]


def row_is_complete(row: dict[str, Any]) -> bool:
    """Whether a row has every column of :data:`ROW_FIELDS` (None only where a column may be empty)."""
    return all(row.get(k) is not None for k in ROW_FIELDS if k not in OPTIONAL_FIELDS)


def write_atomic(path: str | Path, write: Callable[[IO], None], binary: bool = False) -> Path:
    """Call ``write(fh)`` on a temp file in ``path``'s folder, then ``os.replace`` it onto ``path``:
    readers see the old file or the whole new one, never a half-written one (the temp file is
    removed if ``write`` fails). The file gets the permissions of the one it replaces, else those
    of a plain ``open`` (0o666 minus the umask; ``tempfile.mkstemp`` would give 0o600)."""
    path = Path(os.path.realpath(path))  # through a symlink: replace its target, keep the link
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the kernel applies the umask
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.chmod(tmp, os.stat(path).st_mode & 0o7777)
        except FileNotFoundError:
            pass  # a new file: open's permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def image_format(path: str | Path) -> str:
    """The matplotlib format a figure saved to ``path`` should have: its suffix (``png`` if none)."""
    return Path(path).suffix.lstrip(".").lower() or "png"


def write_rows_atomic(path: str | Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write rows as CSV through :func:`write_atomic` (never half-written)."""
    def write(fh: IO) -> None:
        writer = csv.DictWriter(fh, fieldnames=ROW_FIELDS, extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})

    write_atomic(path, write)
