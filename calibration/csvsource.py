"""Streaming CSV source for test-stand files (thesis sec. 5.4): encoding, separator, quoting.

A stand export can be hundreds of megabytes, so the file is never held in
memory as text or as cells: :func:`open_table` reads only the header (and
sniffs the encoding and the separator), and :meth:`Table.extract` streams the
file once, converting only the requested columns into packed float arrays
(8 bytes per value). Everything else in a row is parsed by the C ``csv``
module and dropped at once.

What is understood
------------------
* encodings: UTF-8 with or without a byte-order mark, UTF-16 LE/BE with or
  without a BOM (detected from the NUL-byte pattern), cp1252 (old Windows
  exports: ``µ`` = 0xB5, ``·`` = 0xB7);
* separators: ``,``, ``;`` or tab, sniffed from the header row (or given by Excel's
  ``sep=;`` first line); with ``;`` or
  tab a decimal comma is accepted in numbers (``0,52`` and ``1.234,5``);
* RFC 4180 quoting: ``"..."`` cells holding separators, doubled quotes and
  line breaks (line numbers are then those of the physical file);
* an empty trailing column (the trailing separator of Tyto exports).

Every problem raises :class:`CalibrationInputError` with a one-line message
``FILE:LINE:COLUMN: column 'NAME': problem`` (COLUMN 1-based), including lines
longer than :data:`MAX_LINE_CHARS` and bytes that are not text.
"""
from __future__ import annotations

import codecs
import csv
import io
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from calibration.headers import canonical_header
from companion.errors import SlungloadError

#: Longest physical line accepted [characters]; a stand export's lines are < 1 kB.
MAX_LINE_CHARS = 65536
#: Bytes looked at to sniff the encoding.
SNIFF_BYTES = 1 << 16


class CalibrationInputError(SlungloadError, ValueError):
    """Bad stand file; the message is one line ``FILE:LINE:COLUMN: column 'NAME': problem``.

    ``LINE`` and ``COLUMN`` are omitted when unknown (``FILE: problem``,
    ``FILE:LINE: problem``); ``COLUMN`` is the 1-based CSV column.
    """

    def __init__(self, path: str | Path, line: int | None, message: str, column: str | None = None,
                 column_index: int | None = None):
        self.path, self.line, self.column, self.column_index = str(path), line, column, column_index
        where = str(path)
        if line is not None:
            where += f":{line}"
            if column_index is not None:
                where += f":{column_index + 1}"
        col = f" column '{column}':" if column is not None else ""
        super().__init__(f"{where}:{col} {message}")


# ---------------------------------------------------------------------------
# encoding and separator
# ---------------------------------------------------------------------------
def sniff_encoding(head: bytes) -> str:
    """Codec name for a file starting with ``head`` (BOMs, UTF-16 NUL pattern, UTF-8, cp1252)."""
    if head.startswith(codecs.BOM_UTF8):
        return "utf-8-sig"
    if head.startswith(codecs.BOM_UTF16_LE) or head.startswith(codecs.BOM_UTF16_BE):
        return "utf-16"
    sample = head[: len(head) - len(head) % 2]
    if sample and sample.count(0) >= len(sample) // 4:
        even = sample[0::2].count(0)
        odd = sample[1::2].count(0)
        if odd > 3 * even:
            return "utf-16-le"     # ASCII text: 'R\0P\0M\0'
        if even > 3 * odd:
            return "utf-16-be"
    try:
        codecs.getincrementaldecoder("utf-8")().decode(head, final=False)
        return "utf-8"
    except UnicodeDecodeError:
        return "cp1252"


def _split_outside_quotes(line: str, sep: str) -> int:
    n, quoted = 0, False
    for ch in line:
        if ch == '"':
            quoted = not quoted
        elif ch == sep and not quoted:
            n += 1
    return n


def sniff_separator(header_line: str) -> str:
    """``;`` or tab when the header has more of them (outside quotes) than commas, else ``,``."""
    counts = {sep: _split_outside_quotes(header_line, sep) for sep in (",", ";", "\t")}
    best = max((";", "\t"), key=lambda s: counts[s])
    return best if counts[best] > counts[","] else ","


# ---------------------------------------------------------------------------
# physical lines with a length guard
# ---------------------------------------------------------------------------
class _Lines:
    """Iterator over the physical lines of a text stream, refusing overlong lines."""

    def __init__(self, path: str, f: io.TextIOBase, sep: str, header: list[str] | None):
        self.path, self.f, self.sep, self.header = path, f, sep, header
        self.lineno = 0

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        try:
            line = self.f.readline(MAX_LINE_CHARS + 1)
        except UnicodeDecodeError as exc:
            raise CalibrationInputError(self.path, self.lineno + 1,
                                        f"not text in the detected encoding ({exc.encoding}: {exc.reason})") from None
        if not line:
            raise StopIteration
        self.lineno += 1
        if len(line) > MAX_LINE_CHARS and not line.endswith(("\n", "\r")):
            col = _split_outside_quotes(line[:MAX_LINE_CHARS], self.sep)
            name = self.header[col] if self.header is not None and col < len(self.header) else None
            raise CalibrationInputError(self.path, self.lineno, f"line longer than {MAX_LINE_CHARS} characters "
                                        "(not a stand export line; is this the right file?)", name, col)
        return line


# ---------------------------------------------------------------------------
# numbers
# ---------------------------------------------------------------------------
def parse_number(cell: str, decimal_comma: bool) -> float:
    """A cell as float (``ValueError`` if it is not a number); decimal comma when ``decimal_comma``."""
    if decimal_comma and "," in cell:
        cell = cell.replace(".", "").replace(",", ".")
    return float(cell)


@dataclass
class Column:
    """One extracted column: values (NaN where empty or bad) and the first problem found.

    ``error`` is ``(line, message)`` of the first non-numeric or non-finite cell;
    it is raised only if the column is used (:meth:`Table.values`).
    """

    index: int
    name: str
    values: np.ndarray
    n_empty: int = 0
    first_empty_line: int | None = None
    n_filled: int = 0
    error: tuple[int, str] | None = None


@dataclass
class Extract:
    """Result of :meth:`Table.extract`: the 1-based file line of each row and the columns."""

    lines: np.ndarray
    columns: dict[int, Column] = field(default_factory=dict)


@dataclass
class Table:
    """A CSV file's header and dialect; rows are streamed by :meth:`extract`."""

    path: str
    header: list[str]
    header_line: int
    encoding: str
    separator: str
    decimal_comma: bool
    n_columns: int
    notes: list[str] = field(default_factory=list)

    def index(self, name: str) -> int | None:
        """Column index of header ``name`` (exact, then case- and unit-spelling-insensitive)."""
        if name in self.header:
            return self.header.index(name)
        want = canonical_header(name)
        for i, h in enumerate(self.header):
            if canonical_header(h) == want:
                return i
        return None

    def _open(self):
        return open(self.path, encoding=self.encoding, newline="")

    def _reader(self, f, header: list[str] | None):
        lines = _Lines(self.path, f, self.separator, header)
        return lines, csv.reader(lines, delimiter=self.separator, quotechar='"', doublequote=True,
                                 skipinitialspace=False, strict=False)

    def extract(self, cols: Iterator[int] | list[int]) -> Extract:
        """Stream the data rows once; return the requested columns as float arrays.

        Rows whose requested cells are all empty (time stamp / ``App message``
        only) are skipped and counted in ``notes``.

        Raises
        ------
        CalibrationInputError
            Too many cells in a row, an overlong line, undecodable bytes, a CSV
            syntax error, or no data rows.
        """
        cols = sorted(set(int(c) for c in cols))
        bufs = {c: array("d") for c in cols}
        meta = {c: Column(c, self.header[c], np.empty(0)) for c in cols}
        lines = array("l")
        dec = self.decimal_comma
        skipped = 0
        with self._open() as f:
            phys, reader = self._reader(f, self.header)
            prev = 0
            try:
                for row in reader:
                    start, prev = prev + 1, phys.lineno
                    if start <= self.header_line:
                        continue
                    if not row or not any(c.strip() for c in row):
                        continue
                    self._check_row_width(row, start)
                    vals = _row_values(row, cols, meta, start, dec)
                    if vals is None:
                        skipped += 1
                        for c in cols:    # an all-empty row is not an 'empty cell' of these columns
                            meta[c].n_empty -= 1
                        continue
                    for c, v in zip(cols, vals):
                        bufs[c].append(v)
                    lines.append(start)
            except csv.Error as exc:
                raise CalibrationInputError(self.path, phys.lineno, f"CSV syntax error: {exc}") from None
        if len(lines) == 0:
            raise CalibrationInputError(self.path, self.header_line + 1, "no data rows after the header")
        if skipped:
            self.notes.append(f"{skipped} rows with only a time stamp / app message and no readings skipped")
        return _packed_extract(lines, bufs, meta)

    def _check_row_width(self, row: list[str], line: int) -> None:
        """A row with filled cells beyond the header's columns (an unquoted separator) is refused."""
        ncol = self.n_columns
        if len(row) > ncol and any(c.strip() for c in row[ncol:]):
            raise CalibrationInputError(
                self.path, line, f"row has {len(row)} cells but the header has {ncol} columns "
                f"(separator {self.separator!r}; quote cells that contain it)", None, ncol)

    def first_empty_line(self, ex: Extract, c: int) -> int | None:
        """File line of the first empty cell of column ``c`` among the kept rows."""
        v = ex.columns[c].values
        bad = np.flatnonzero(np.isnan(v))
        return int(ex.lines[bad[0]]) if bad.size else None


def _row_values(row: list[str], cols: list[int], meta: dict[int, Column], line: int,
                decimal_comma: bool) -> list[float] | None:
    """The requested cells of one row as floats (NaN where empty, non-numeric or non-finite), or None
    when all of them are empty. Each column counts its empty cells and keeps its first bad one."""
    nan = math.nan
    vals = []
    anyval = False
    for c in cols:
        cell = row[c].strip() if c < len(row) else ""
        if cell == "":
            m = meta[c]
            m.n_empty += 1
            if m.first_empty_line is None:
                m.first_empty_line = line
            vals.append(nan)
            continue
        anyval = True
        try:
            v = parse_number(cell, decimal_comma)
        except ValueError:
            m = meta[c]
            if m.error is None:
                m.error = (line, f"non-numeric cell {cell[:40]!r}")
            vals.append(nan)
            continue
        if not math.isfinite(v):
            m = meta[c]
            if m.error is None:
                m.error = (line, f"non-finite value {cell[:40]!r}")
            v = nan
        vals.append(v)
    return vals if anyval else None


def _packed_extract(lines: array, bufs: dict[int, array], meta: dict[int, Column]) -> Extract:
    """The streamed lines and columns as numpy arrays (no copy of the packed buffers)."""
    n_rows = len(lines)
    out = Extract(np.frombuffer(lines, dtype=np.int_).astype(np.int64) if lines.itemsize != 8
                  else np.frombuffer(lines, dtype=np.int64))
    for c, m in meta.items():
        m.values = np.frombuffer(bufs[c], dtype=np.float64)
        m.n_filled = n_rows - m.n_empty
        if m.first_empty_line is not None and m.n_empty == 0:
            m.first_empty_line = None
        out.columns[c] = m
    return out


def open_table(path: str | Path) -> Table:
    """Open a CSV file: sniff encoding and separator, read the header row.

    Raises
    ------
    CalibrationInputError
        File missing or unreadable, not text, empty, header only.
    """
    shown = str(path)
    p = Path(path)
    try:
        with open(p, "rb") as fb:
            head = fb.read(SNIFF_BYTES)
    except FileNotFoundError:
        raise CalibrationInputError(shown, None, "file not found") from None
    except IsADirectoryError:
        raise CalibrationInputError(shown, None, "is a directory, not a CSV file") from None
    except OSError as exc:
        raise CalibrationInputError(shown, None, f"cannot read: {exc.strerror}") from None
    enc = sniff_encoding(head)
    t = Table(shown, [], 1, enc, ",", False, 0)
    with t._open() as f:
        phys = _Lines(shown, f, ",", None)
        first = None
        for raw in phys:
            if raw.strip().strip("\ufeff"):
                first = raw.lstrip("\ufeff")
                break
        if first is None:
            raise CalibrationInputError(shown, 1, "empty file (no header row)")
        if "\x00" in first:
            raise CalibrationInputError(shown, phys.lineno, "binary data (NUL bytes), not a CSV text file")
        hint = first.strip()
        if len(hint) == 5 and hint.lower().startswith("sep="):   # Excel's separator line, e.g. 'sep=;'
            sep = hint[4]
            first = None
            for raw in phys:
                if raw.strip():
                    first = raw
                    break
            if first is None:
                raise CalibrationInputError(shown, phys.lineno, "no header row after the 'sep=' line")
        else:
            sep = sniff_separator(first)
        t.separator, t.header_line = sep, phys.lineno
        try:
            header = next(csv.reader([first], delimiter=sep, quotechar='"'))
        except (csv.Error, StopIteration) as exc:
            raise CalibrationInputError(shown, phys.lineno, f"CSV syntax error in the header: {exc}") from None
        header = [h.strip() for h in header]
        while header and header[-1] == "":
            header.pop()                   # trailing separator: empty last column
        if not header:
            raise CalibrationInputError(shown, phys.lineno, "empty header row")
        # is there a data row at all?
        data = False
        for raw in phys:
            if raw.strip():
                data = True
                break
        if not data:
            raise CalibrationInputError(shown, t.header_line + 1, "no data rows after the header")
    t.header, t.n_columns = header, len(header)
    t.decimal_comma = sep != ","
    if enc not in ("utf-8", "utf-8-sig"):
        t.notes.append(f"read as {enc}")
    if sep != ",":
        t.notes.append(f"separator {sep!r}, decimal comma accepted")
    return t
