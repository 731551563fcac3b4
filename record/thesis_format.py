"""Reader and writer of the thesis' recording files (thesis-system.md §1): `reachN.txt`, `manipN.txt`.

A file is one token per line; an iteration is a line `-` followed by 21 numbers: 13 glove
channels, Δp (x, y, z), a quaternion (x, y, z, w) and a flag (1 on a file's last row). Values
stay in the thesis' own Unity frame here; conversion happens in the importer.

Malformed input (§1.5, §7) never passes silently: a problem that makes a file unusable raises
`ThesisFormatError` naming the file and line; a recoverable oddity is returned as a counted
`FormatNote` (also with file and line), so the importer can report it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .iteration import CHANNELS, N_FEATURES  # the file's columns are the iteration's (record.iteration owns them)

FLAG = N_FEATURES  # the iteration's 20 values, then the flag
N_VALUES = N_FEATURES + 1
FAR_OUTSIDE = 5000.0  # a channel this far outside 0..1000 is reported (the data reach -20216)


class ThesisFormatError(ValueError):
    """A file that cannot be read as the thesis format; the message names file and line."""

    def __init__(self, path: str | Path, line: int, problem: str):
        self.path, self.line, self.problem = str(path), line, problem
        super().__init__(f"{path}:{line}: {problem}")


@dataclass(frozen=True)
class FormatNote:
    """A recoverable oddity, counted and reported by the importer."""

    path: str
    line: int
    kind: str  # 'empty_iteration', 'missing_final_flag', 'channel_far_outside', 'no_leading_zero_row', ...
    message: str


@dataclass
class ThesisFile:
    path: str
    rows: np.ndarray  # (n, 21) float64, exactly the values written
    lines: np.ndarray  # (n,) line number of each iteration's '-'
    notes: list[FormatNote] = field(default_factory=list)


def read_thesis_file(path: str | Path, expect_leading_zero: bool = False) -> ThesisFile:
    """Parse one file; an empty file gives zero rows (a never-grasped demo's manip file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except UnicodeDecodeError as e:
        raise ThesisFormatError(path, text_line(path, e.start), "not ASCII text") from None
    lines = text.splitlines()
    rows: list[list[float]] = []
    starts: list[int] = []
    notes: list[FormatNote] = []
    current: list[float] | None = None
    start = 0

    def close(at_line: int) -> None:
        if current is None:
            return
        if len(current) == 0:
            notes.append(FormatNote(str(path), start, "empty_iteration", "a '-' with no values (skipped)"))
            return
        if len(current) != N_VALUES:
            raise ThesisFormatError(path, start, f"iteration has {len(current)} values, expected {N_VALUES}")
        rows.append(current)
        starts.append(start)

    for i, raw in enumerate(lines, start=1):
        token = raw.strip()
        if token == "":
            continue
        if token == "-":
            close(i)
            current, start = [], i
            continue
        if current is None:
            raise ThesisFormatError(path, i, f"value {token!r} before the first '-'")
        try:
            v = float(token)
        except ValueError:
            raise ThesisFormatError(path, i, f"non-numeric token {token!r}") from None
        if not math.isfinite(v):
            raise ThesisFormatError(path, i, f"non-finite value {token!r}")
        current.append(v)
    close(len(lines))
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, N_VALUES)
    out = ThesisFile(str(path), arr, np.asarray(starts, dtype=np.int64), notes)
    if len(arr):
        flags = arr[:, FLAG]
        if flags[-1] != 1.0:
            notes.append(FormatNote(str(path), int(starts[-1]), "missing_final_flag", "last row has flag != 1"))
        bad = np.flatnonzero(flags[:-1] != 0.0)
        for k in bad:
            notes.append(
                FormatNote(str(path), int(starts[k]), "flag_inside_file", f"flag {flags[k]} before the last row")
            )
        far = np.abs(arr[:, CHANNELS] - 500.0) > FAR_OUTSIDE + 500.0
        for k in np.flatnonzero(far.any(axis=1)):
            notes.append(
                FormatNote(
                    str(path),
                    int(starts[k]),
                    "channel_far_outside",
                    f"channel value {arr[k, CHANNELS][far[k]].tolist()} far outside 0..1000 (kept)",
                )
            )
        if expect_leading_zero and np.any(arr[0] != 0.0):
            notes.append(
                FormatNote(str(path), int(starts[0]), "no_leading_zero_row", "reach file without its zero row")
            )
    return out


def text_line(path: Path, byte_offset: int) -> int:
    return path.read_bytes()[:byte_offset].count(b"\n") + 1


def format_value(v: float) -> str:
    """Shortest text that reads back as the same float32 (the thesis wrote C# floats)."""
    f = np.float32(v)
    if float(f).is_integer() and abs(f) < 1e15:
        return str(int(f))
    return (
        np.format_float_positional(f, unique=True, trim="-")
        if 1e-4 <= abs(f) < 1e15
        else np.format_float_scientific(f, unique=True, trim="-").replace("e", "E")
    )


def write_thesis_file(path: str | Path, rows: np.ndarray) -> None:
    """Write rows (n, 21) in the thesis layout, atomically (temporary file + rename)."""
    path = Path(path)
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, N_VALUES)
    parts = []
    for row in rows:
        parts.append("-")
        parts.extend(format_value(v) for v in row)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(parts), encoding="ascii")
    os.replace(tmp, path)
