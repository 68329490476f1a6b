"""The result table of a campaign: one row per point, CSV and Parquet, safe to resume.

``results.csv`` is the record: a row is appended (flushed and fsynced) as its result
arrives, so a crash or a kill loses at most the row being written (a cut last line is
dropped when the table is read again). ``results.parquet`` (pyarrow) is the same table,
written again from the rows at most every PARQUET_PERIOD_S while the campaign runs and
at its end, each time to a new file renamed over the old one (never half written).
At the end both hold the rows in point order.

Columns have a fixed type each (int, float, bool, str; an empty CSV cell is null), so
the CSV reads back to exactly the values written (floats with repr: 17 digits).

Resume: ``load()`` gives the rows already there by key; rows of keys the campaign no
longer has (its file was changed) move to ``results-other.csv`` and out of the table.
"""
from __future__ import annotations

import csv
import io
import math
import os
import time
from pathlib import Path

__all__ = ["Table", "PARQUET_PERIOD_S"]

PARQUET_PERIOD_S = 2.0
_TYPES = ("int", "float", "bool", "str")


def _cell(value, kind: str) -> str:
    if value is None:
        return ""
    if kind == "bool":
        return "true" if value else "false"
    if kind == "float":
        v = float(value)
        return repr(v) if math.isfinite(v) else ""
    if kind == "int":
        return str(int(value))
    return " ".join(str(value).splitlines())       # one line a row


def _parse(text: str, kind: str):
    if text == "":
        return None if kind != "str" else ""
    if kind == "bool":
        return text == "true"
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    return text


class Table:
    """``columns``: [(name, kind)] with kind in int, float, bool, str; ``order``: the
    column that orders the rows at the end (the point index)."""

    def __init__(self, directory: str | Path, columns: list[tuple[str, str]],
                 key: str = "key", order: str = "point"):
        for name, kind in columns:
            if kind not in _TYPES:
                raise ValueError(f"column {name}: type {kind!r}")
        self.dir = Path(directory)
        self.columns = list(columns)
        self.names = [n for n, _ in columns]
        self.kinds = dict(columns)
        self.key, self.order = key, order
        self.csv = self.dir / "results.csv"
        self.parquet = self.dir / "results.parquet"
        self.rows: dict = {}
        self._fh = None
        self._parquet_at = 0.0
        self.other = 0            # rows moved to results-other.csv by load()

    # -- reading ------------------------------------------------------------------------
    def load(self, keys: set | None = None) -> dict:
        """The rows on disk by key (those of ``keys`` when given; the others are moved to
        results-other.csv). A cut last line is dropped from the file."""
        self.rows = {}
        if not self.csv.is_file():
            return self.rows
        raw = self.csv.read_bytes()
        cut = raw.rfind(b"\n") + 1
        if cut != len(raw):
            with open(self.csv, "r+b") as f:
                f.truncate(cut)
            raw = raw[:cut]
        reader = csv.reader(io.StringIO(raw.decode("utf-8")))
        header = next(reader, None)
        rows = [r for r in reader]
        if header != self.names:
            # another campaign's table (its columns differ): kept aside, whole
            self._aside(header or [], rows)
            self.csv.unlink()
            return self.rows
        other = []
        for r in rows:
            if len(r) != len(self.names):
                continue
            row = {n: _parse(v, self.kinds[n]) for n, v in zip(self.names, r)}
            if keys is not None and row[self.key] not in keys:
                other.append(r)
            else:
                self.rows[row[self.key]] = row
        if other:
            self._aside(self.names, other)
            self._rewrite()
        return self.rows

    def _aside(self, header: list, rows: list) -> None:
        path = self.dir / "results-other.csv"
        new = not path.exists()
        with open(path, "a", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            if new:
                w.writerow(header)
            w.writerows(rows)
        self.other += len(rows)

    # -- writing ------------------------------------------------------------------------
    def append(self, row: dict) -> None:
        """One row to the CSV, on disk before this returns; the Parquet file follows.
        The row is kept as it reads back (types of the columns, text on one line)."""
        row = {n: _parse(_cell(row.get(n), k), k) for n, k in self.columns}
        self.rows[row[self.key]] = row
        if self._fh is None:
            new = not self.csv.exists()
            self.dir.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.csv, "a", newline="", encoding="utf-8")
            if new:
                self._fh.write(self._line(None))
        self._fh.write(self._line(row))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        if time.monotonic() - self._parquet_at >= PARQUET_PERIOD_S:
            self.write_parquet()

    def _line(self, row: dict | None) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.names if row is None else
                   [_cell(row.get(n), self.kinds[n]) for n in self.names])
        return buf.getvalue()

    def sorted_rows(self) -> list[dict]:
        return sorted(self.rows.values(), key=lambda r: (r.get(self.order) is None,
                                                          r.get(self.order)))

    def _rewrite(self) -> None:
        """The CSV again, rows in order, renamed over the old one."""
        self.close()
        tmp = self.csv.with_name(self.csv.name + ".tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            f.write(self._line(None))
            for row in self.sorted_rows():
                f.write(self._line(row))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.csv)

    def write_parquet(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
        rows = self.sorted_rows()
        arrays = [pa.array([r.get(n) for r in rows], type=types[k]) for n, k in self.columns]
        table = pa.Table.from_arrays(arrays, names=self.names)
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.parquet.with_name(self.parquet.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.parquet)
        self._parquet_at = time.monotonic()

    def finish(self) -> None:
        """Both files with every row, in point order."""
        self._rewrite()
        self.write_parquet()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
