"""Shift strategies for drive cycles: the target ratio r_g over vehicle speed and demanded
power (configs/strategies/*.yaml).

    name: economy
    speeds: [0, 5, 10, ...]          # m/s, increasing
    powers: [-20000, 0, 5000, ...]   # W at the wheels, increasing
    r_g:    [[...], ...]             # one row per speed, one value per power

``TableStrategy.ratio(v, P)`` is bilinear between the grid points and held at its edges.
Every value must lie within the rig's ratio range (limits.r_g), checked when the file is
read, so a strategy cannot ask for a ratio the rig refuses.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

from plant.config import ConfigError, Section, load_yaml

__all__ = ["TableStrategy", "load_strategy", "STRATEGY_DIR"]

STRATEGY_DIR = Path(__file__).resolve().parents[2] / "configs" / "strategies"


@dataclass(frozen=True)
class TableStrategy:
    name: str
    speeds: tuple          # m/s
    powers: tuple          # W
    table: tuple           # r_g[i_speed][i_power]

    @staticmethod
    def _cell(grid: tuple, x: float) -> tuple[int, float]:
        if x <= grid[0]:
            return 0, 0.0
        if x >= grid[-1]:
            return len(grid) - 2, 1.0
        i = bisect.bisect_right(grid, x) - 1
        return i, (x - grid[i]) / (grid[i + 1] - grid[i])

    def ratio(self, v: float, P: float) -> float:
        """r_g [-] at vehicle speed v [m/s] and demanded power P [W]."""
        i, fv = self._cell(self.speeds, v)
        j, fp = self._cell(self.powers, P)
        t = self.table
        a = t[i][j] + (t[i][j + 1] - t[i][j]) * fp
        b = t[i + 1][j] + (t[i + 1][j + 1] - t[i + 1][j]) * fp
        return a + (b - a) * fv


def _increasing(sec: Section, key: str, unit: str) -> tuple:
    items = sec.items(key)
    if len(items) < 2:
        raise sec.error(key, f"needs at least two values [{unit}]")
    out = []
    for i, v, line in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{key}[{i}]: expected a finite number {unit}, got {v!r}",
                              sec.file, line)
        if out and not v > out[-1]:
            raise ConfigError(f"{key}[{i}] = {v:g} does not increase (the one before is "
                              f"{out[-1]:g})", sec.file, line)
        out.append(float(v))
    return tuple(out)


def load_strategy(path: str | Path, r_g_min: float, r_g_max: float) -> TableStrategy:
    """A strategy file; every r_g within [r_g_min, r_g_max]. ConfigError FILE:LINE."""
    path = Path(path)
    root = Section(load_yaml(path), str(path))
    name = root.string("name")
    root.string("description", default="")
    speeds = _increasing(root, "speeds", "m/s")
    powers = _increasing(root, "powers", "W")
    rows = root.items("r_g")
    if len(rows) != len(speeds):
        raise root.error("r_g", f"{len(rows)} rows, one per speed expected ({len(speeds)})")
    table = []
    for i, row, line in rows:
        if not isinstance(row, list) or len(row) != len(powers):
            raise ConfigError(f"r_g[{i}]: a list of {len(powers)} ratios (one per power) "
                              "expected", str(path), line)
        vals = []
        for j, r in enumerate(row):
            if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r):
                raise ConfigError(f"r_g[{i}][{j}]: expected a ratio, got {r!r}", str(path), line)
            if not r_g_min <= r <= r_g_max:
                raise ConfigError(f"r_g[{i}][{j}] = {r:g} outside the rig's ratio range "
                                  f"limits.r_g {r_g_min:g} .. {r_g_max:g}", str(path), line)
            vals.append(float(r))
        table.append(tuple(vals))
    root.done()
    return TableStrategy(name, speeds, powers, tuple(table))
