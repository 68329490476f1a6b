"""Time series of setpoints (the `profile` step, drive cycles): the CSV reader and the
interpolation the executor runs.

Why its own reader: a profile comes from outside the project (a measured cycle, WLTC or
FTP-75 as published, a spreadsheet), so every cell is checked before any frame is sent
and a bad one is ONE line naming the file, its line and the column: a time that does
not increase, an empty or non-numeric cell, a column the step names that the header does
not have. Numbers are plain decimal ASCII (``12``, ``-0.5``, ``1.5e3``); no thousands
separators, no other digits (``float`` would take them).

File format: comma-separated, the first line that is neither empty nor a ``#`` comment
is the header (column names, stripped of blanks), one sample per line after it; columns
the step does not name are ignored. Time is in the file's own origin: the profile starts
at its first sample (elapsed 0 = the first row's time).

    series = read_csv(path, {"t": "time_s", "v_vehicle": "speed_kmh"},
                      {"v_vehicle": 1 / 3.6})
    series.at(elapsed)            # {setpoint: value}, linear between samples
"""
from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

from plant.config import ConfigError, did_you_mean

__all__ = ["Series", "read_csv", "parse_csv", "MAX_ROWS", "MAX_BYTES", "TIME"]

TIME = "t"                   # the key of the time column in `columns:`
MAX_ROWS = 2_000_000         # samples of one profile (a 1 kHz log of 33 minutes)
MAX_BYTES = 200 * 2 ** 20    # bytes of one CSV file
_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")


@dataclass(frozen=True)
class Series:
    """Samples of setpoints over time: ``times`` [s] from 0, strictly increasing;
    ``columns`` setpoint -> values (one per time); ``lines`` the source line of each
    sample (for messages); ``file`` where it came from."""
    times: tuple
    columns: dict
    lines: tuple = ()
    file: str = ""

    @property
    def duration(self) -> float:
        return self.times[-1]

    def row(self, i: int) -> dict:
        return {k: v[i] for k, v in self.columns.items()}

    def where(self, i: int) -> tuple[str, int | None]:
        """(file, line) of sample i, for a message."""
        return self.file, (self.lines[i] if self.lines else None)

    def at(self, elapsed: float) -> dict:
        """Every column at ``elapsed`` [s], linear between samples, held beyond the ends
        (a bisection: for one-off use; the executor walks an index instead)."""
        t = self.times
        if elapsed <= t[0]:
            return self.row(0)
        if elapsed >= t[-1]:
            return self.row(len(t) - 1)
        lo, hi = 0, len(t) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if t[mid] <= elapsed:
                lo = mid
            else:
                hi = mid
        f = (elapsed - t[lo]) / (t[hi] - t[lo])
        return {k: v[lo] + (v[hi] - v[lo]) * f for k, v in self.columns.items()}


_close = did_you_mean


def read_csv(path: str | Path, columns: dict, scale: dict | None = None,
             what: str = "") -> Series:
    """Read ``path`` (see the module docstring); ``columns`` maps each setpoint (and
    ``t``) to its CSV column name, ``scale`` multiplies a column (units: km/h -> m/s is
    0.27778). ``what`` ends every message (the step that reads the file). ConfigError."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(f"{size} bytes: a profile file is at most {MAX_BYTES} bytes"
                              f"{what}", str(path))
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"file not found{what}", str(path)) from None
    except IsADirectoryError:
        raise ConfigError(f"is a directory, not a CSV file{what}", str(path)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start}){what}", str(path)) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}{what}", str(path)) from None
    return parse_csv(text, str(path), columns, scale, what)


def parse_csv(text: str, file: str, columns: dict, scale: dict | None = None,
              what: str = "") -> Series:
    """The CSV ``text`` (named ``file`` in messages) as a Series; see read_csv."""
    scale = dict(scale or {})
    if TIME not in columns:
        raise ConfigError(f"columns: needs '{TIME}: COLUMN' (the time column){what}", file)
    for key in scale:
        if key not in columns:
            raise ConfigError(f"scale.{key}: no such column in 'columns'"
                              f"{_close(key, columns)}{what}", file)
    if "\x00" in text:
        raise ConfigError(f"a NUL character: not a text file{what}", file,
                          text.count("\n", 0, text.index("\x00")) + 1)
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    header, hline = None, None
    keys = list(columns)
    idx: list[int] = []
    times: list[float] = []
    values: dict[str, list[float]] = {k: [] for k in keys if k != TIME}
    lines: list[int] = []
    factor = {k: float(scale.get(k, 1.0)) for k in keys}
    try:
        for row in reader:
            line = reader.line_num
            if header is None:
                if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                    continue
                header, hline = [c.strip() for c in row], line
                for key in keys:
                    name = columns[key]
                    if name not in header:
                        raise ConfigError(f"columns.{key}: column '{name}' is not in the header "
                                          f"({', '.join(header)}){_close(name, header)}{what}",
                                          file, hline)
                idx = [header.index(columns[k]) for k in keys]
                continue
            if not row or (len(row) == 1 and not row[0].strip()):
                continue                      # a blank line
            if len(lines) >= MAX_ROWS:
                raise ConfigError(f"more than {MAX_ROWS} samples{what}", file, line)
            sample = []
            for key, j in zip(keys, idx):
                cell = row[j].strip() if j < len(row) else ""
                col = columns[key]
                if not cell:
                    raise ConfigError(f"column '{col}' ({key}) is empty{what}", file, line)
                if not _NUMBER.match(cell):
                    raise ConfigError(f"column '{col}' ({key}): '{cell[:40]}' is not a "
                                      f"number{what}", file, line)
                value = float(cell) * factor[key]
                if not math.isfinite(value):
                    raise ConfigError(f"column '{col}' ({key}): {cell[:40]} is not a finite "
                                      f"number{what}", file, line)
                sample.append(value)
            t = sample[keys.index(TIME)]
            if times and not t > times[-1]:
                raise ConfigError(f"time {t:g} s does not increase (the sample before is at "
                                  f"{times[-1]:g} s){what}", file, line)
            times.append(t)
            lines.append(line)
            for key, v in zip(keys, sample):
                if key != TIME:
                    values[key].append(v)
    except csv.Error as exc:
        raise ConfigError(f"not valid CSV: {exc}{what}", file, reader.line_num) from None
    if header is None:
        raise ConfigError(f"no header line (column names){what}", file)
    if len(times) < 2:
        raise ConfigError(f"{len(times)} sample{'s' if len(times) != 1 else ''}: a profile "
                          f"needs at least two{what}", file, hline)
    t0 = times[0]
    rel = tuple(t - t0 for t in times)
    for i in range(1, len(rel)):
        if not rel[i] > rel[i - 1]:          # distinct times that round together from t0
            raise ConfigError(f"time {times[i]!r} s is too close to the sample before "
                              f"({times[i - 1]!r} s) to be told apart{what}", file, lines[i])
    return Series(rel, {k: tuple(v) for k, v in values.items()}, tuple(lines), file)
