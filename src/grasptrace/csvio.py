"""Reading the numeric CSV tables of a recording bundle (recording.md "Time series files").

The files are read whole and parsed by numpy's C reader; Python only runs over rows to
locate an error once one is known to exist, so a well-formed file never pays for it.
"""

from __future__ import annotations

import io
import pathlib
import re
from collections.abc import Sequence

import numpy as np

from grasptrace.errors import RecordingError

__all__ = ["read_numeric_csv", "MAX_CSV_BYTES"]

MAX_CSV_BYTES = 2 * 1024**3  # larger files are refused before being read (~11 h of glove)
_EMPTY_FIELD = re.compile(rb"(?m)(?:(?<=,)|^)[ \t]*(?=,|\r?$)")
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NONFINITE = re.compile(rb"(?i)(?:^|,)\s*[+-]?(?:nan|inf|infinity)\s*(?=,|\r?$)", re.M)


def _line_of_offset(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, offset) + 1


def _locate_bad_line(body_lines: list[bytes], n_columns: int) -> tuple[int, str]:
    """Find the first malformed data line (0-based index into body_lines) and say why."""
    for i, line in enumerate(body_lines):
        fields = line.rstrip(b"\r").split(b",")
        if len(fields) != n_columns:
            return i, f"expected {n_columns} comma-separated fields, found {len(fields)}"
        for j, f in enumerate(fields):
            f = f.strip()
            if not f:
                continue
            if _NUMBER.fullmatch(f) is None:  # float() is laxer than numpy ("1_000")
                shown = f[:40].decode("utf-8", "replace")
                return i, f"field {j + 1} is not a number: {shown!r}"
    return len(body_lines) - 1, "the table could not be parsed"


_PLAIN = b"0123456789.,+-eE \t\r\n"  # a file of only these bytes needs no closer look


def _fill_empty(body: bytes) -> bytes:
    """Write ``nan`` into every empty field (bytes.replace: fast on large files)."""
    b = body.replace(b",,", b",nan,").replace(b",,", b",nan,")  # twice: ",,," overlaps
    b = b.replace(b"\n,", b"\nnan,").replace(b",\n", b",nan\n").replace(b",\r", b",nan\r")
    if b.startswith(b","):
        b = b"nan" + b
    if b.endswith(b","):
        b += b"nan"
    return b


def _loadtxt(body: bytes) -> np.ndarray:
    return np.loadtxt(io.BytesIO(body), delimiter=",", dtype=float, ndmin=2, encoding="latin-1",
                      comments=None)  # fmt: skip


def _parse_body(body: bytes, n_columns: int, label: str) -> np.ndarray:
    """Parse the data lines with numpy's C reader; on failure, find the bad line and say why.

    A file of plain numeric text (the common case) is handed to the reader directly, then
    retried with its empty fields filled; only a file holding other bytes (letters, NUL,
    non-ASCII) is searched for non-finite literals and binary content first.
    """
    if body.translate(None, _PLAIN):
        if b"\x00" in body:
            raise RecordingError(
                f"file is binary (NUL byte at line {_line_of_offset(body, body.index(0)) + 1}),"
                " expected comma-separated text",
                file=label,
            )
        m = _NONFINITE.search(body)
        if m:
            row = _line_of_offset(body, m.start()) + 1
            raise RecordingError(
                f"non-finite value {m.group(0).strip(b', ').decode()!r}: write a missing value"
                " as an empty field",
                file=label,
                row=row,
            )
        try:
            body.decode("utf-8")
        except UnicodeDecodeError as exc:
            row = _line_of_offset(body, exc.start) + 1
            raise RecordingError("not UTF-8 text", file=label, row=row) from None
    try:
        return _loadtxt(body)
    except ValueError:
        pass
    for fill in (_fill_empty, lambda b: _EMPTY_FIELD.sub(b"nan", b)):  # fast, then thorough
        try:
            return _loadtxt(fill(body))
        except ValueError:
            pass
    else:
        i, why = _locate_bad_line(body.rstrip(b"\r\n \t").split(b"\n"), n_columns)
        raise RecordingError(why, file=label, row=i + 2) from None


def read_numeric_csv(
    path: pathlib.Path,
    columns: Sequence[str],
    *,
    label: str,
    allow_missing: bool = True,
    max_bytes: int = MAX_CSV_BYTES,
) -> np.ndarray:
    """Read a comma-separated numeric table with a fixed header.

    Parameters
    ----------
    path : pathlib.Path
        The file.
    columns : sequence of str
        The exact header expected, in order (first column ``t``).
    label : str
        How to name the file in messages (its path relative to the bundle).
    allow_missing : bool
        Empty fields are missing values (returned as NaN) when True, an error otherwise.
        The time column may never be empty.
    max_bytes : int
        Files larger than this are refused without being read.

    Returns
    -------
    (rows, len(columns)) float
        The values; NaN only where a field was empty. Time stamps are finite and strictly
        increasing.

    Raises
    ------
    RecordingError
        Naming the file, the line and the column of the first problem found.
    """
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise RecordingError(f"cannot read the file: {exc.strerror}", file=label) from None
    if size > max_bytes:
        raise RecordingError(
            f"file is {size} bytes, more than the limit of {max_bytes} bytes", file=label
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"cannot read the file: {exc.strerror}", file=label) from None
    if not data[:4096].strip() and not data.strip():  # (strip copies: look at the head first)
        raise RecordingError("file is empty: expected a header row and samples", file=label)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    header_end = data.find(b"\n")
    header_raw = data if header_end < 0 else data[:header_end]
    if b"\x00" in header_raw:
        raise RecordingError(
            "file is binary (NUL byte at line 1), expected comma-separated text", file=label
        )
    try:
        header = [h.strip() for h in header_raw.decode("utf-8").strip().split(",")]
    except UnicodeDecodeError:
        raise RecordingError("header row is not UTF-8 text", file=label, row=1) from None
    expected = list(columns)
    if header != expected:
        for k, (h, e) in enumerate(zip(header, expected, strict=False)):
            if h != e:
                raise RecordingError(
                    f"column {k + 1} of the header is {h!r}, expected {e!r}"
                    f" (expected header: {','.join(expected)})",
                    file=label,
                    row=1,
                )
        raise RecordingError(
            f"header has {len(header)} columns, expected {len(expected)}: {','.join(expected)}",
            file=label,
            row=1,
        )
    body = b"" if header_end < 0 else data[header_end + 1 :]
    del data
    if not body[:4096].strip() and not body.strip():
        raise RecordingError("file has a header row but no samples", file=label)
    table = _parse_body(body, len(expected), label)
    if table.shape[1] != len(expected):
        raise RecordingError(
            f"expected {len(expected)} columns, found {table.shape[1]}", file=label, row=2
        )
    if table.shape[0] == 0:
        raise RecordingError("file has a header row but no samples", file=label)
    t = table[:, 0]
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        raise RecordingError(
            "time stamp is empty", file=label, row=int(np.argmax(bad_t)) + 2, key="t"
        )
    step = np.diff(t)
    if (step <= 0).any():
        i = int(np.argmax(step <= 0))
        kind = "repeated" if step[i] == 0 else "goes backwards"
        raise RecordingError(
            f"time stamp {kind}: {float(t[i + 1])!r} s after {float(t[i])!r} s"
            " (time stamps must increase)",
            file=label,
            row=i + 3,
            key="t",
        )
    if not allow_missing and np.isnan(table).any():
        r, c = np.argwhere(np.isnan(table))[0]
        raise RecordingError("empty field", file=label, row=int(r) + 2, key=expected[c])
    big = np.abs(np.nan_to_num(table[:, 1:])) > 1e9
    if big.any():
        r, c = np.argwhere(big)[0]
        raise RecordingError(
            f"value {float(table[r, c + 1])!r} is out of any plausible range (|v| > 1e9)",
            file=label,
            row=int(r) + 2,
            key=expected[c + 1],
        )
    return table
