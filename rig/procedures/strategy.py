"""Shift strategies for drive cycles: the target ratio r_g over vehicle speed and demanded
power (configs/strategies/*.yaml), or the ratio of best efficiency from a map's table.

    name: economy
    speeds: [0, 5, 10, ...]          # m/s, increasing
    powers: [-20000, 0, 5000, ...]   # W at the wheels, increasing
    r_g:    [[...], ...]             # one row per speed, one value per power

``TableStrategy.ratio(v, P, omega_s)`` is bilinear between the grid points and held at
its edges. Every value must lie within the rig's ratio range (limits.r_g), checked when
the file is read, so a strategy cannot ask for a ratio the rig refuses.

``BestEfficiency`` reads the window table of a map (`rig analyze --map`: windows.csv,
its valid rows): for each of the map's ratios the demand is the point omega_p =
omega_s / r_g, T_in = P / omega_p, the efficiency there is interpolated linearly over
that ratio's measured (omega_p, T_in) points, and the ratio with the highest one wins.
Where no ratio's points surround the demand (standstill, coasting, beyond the map), the
ratio whose measured point lies nearest (speed and torque scaled by the map's ranges).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from pathlib import Path

from plant.config import config_path, ConfigError, Section, load_yaml

__all__ = ["TableStrategy", "BestEfficiency", "load_strategy", "load_best_efficiency",
           "strategy_dir"]

def strategy_dir() -> Path:
    """The shipped strategies: strategies/ of the configuration directory (plant.config)."""
    return config_path("strategies")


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

    def ratio(self, v: float, P: float, omega_s: float = 0.0) -> float:
        """r_g [-] at vehicle speed v [m/s] and demanded power P [W] (omega_s unused)."""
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


class BestEfficiency:
    """The ratio of best measured efficiency at the demand (module docstring)."""

    def __init__(self, name: str, points: dict):
        from scipy.interpolate import LinearNDInterpolator
        import numpy as np
        self.name = name
        self.ratios = tuple(sorted(points))
        allp = np.array([p[:2] for r in self.ratios for p in points[r]])
        self._scale = np.ptp(allp, axis=0)
        self._scale[self._scale == 0] = 1.0
        self._near = [(r, np.array([p[:2] for p in points[r]])) for r in self.ratios]
        self._eta = []
        for r in self.ratios:
            pts = np.array(points[r])
            try:
                self._eta.append((r, LinearNDInterpolator(pts[:, :2], pts[:, 2])))
            except Exception:        # noqa: BLE001 - fewer than 3 points, or collinear (QhullError)
                continue

    def ratio(self, v: float, P: float, omega_s: float) -> float:
        import numpy as np
        best, best_eta = None, -1.0
        if P > 0.0 and omega_s > 0.0:
            for r, f in self._eta:
                w_p = omega_s / r
                eta = float(f(w_p, P / w_p))
                if eta == eta and eta > best_eta:
                    best, best_eta = r, eta
        if best is not None:
            return best
        T = max(P, 0.0) / (omega_s / self.ratios[0]) if omega_s > 0 else 0.0
        best_d = None
        for r, pts in self._near:
            w_p = omega_s / r
            q = np.array([w_p, max(P, 0.0) / w_p if w_p > 0 else T])
            d = float(np.min(np.sum(((pts - q) / self._scale) ** 2, axis=1)))
            if best_d is None or d < best_d:
                best, best_d = r, d
        return best


def load_best_efficiency(path: str | Path, r_g_min: float, r_g_max: float) -> BestEfficiency:
    """A map's window table (rig analyze --map: windows.csv) as a strategy; its valid rows
    with a ratio within [r_g_min, r_g_max]. ConfigError naming the file and line."""
    import csv
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("file not found (a map's windows.csv from rig analyze --map)",
                          str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", str(path)) from None
    reader = csv.DictReader(text.splitlines())
    need = ("r_g_set", "omega_p_set", "T_in", "efficiency", "valid")
    missing = [k for k in need if k not in (reader.fieldnames or ())]
    if missing:
        raise ConfigError(f"not a map table: no column '{missing[0]}' (rig analyze --map "
                          "writes windows.csv)", str(path), 1)
    points: dict = {}
    for line, row in enumerate(reader, start=2):
        if row["valid"] != "True":
            continue
        try:
            r, w, T, eta = (float(row[k]) for k in ("r_g_set", "omega_p_set", "T_in",
                                                    "efficiency"))
        except ValueError:
            raise ConfigError("a valid row with a value that is not a number", str(path),
                              line) from None
        if not all(math.isfinite(x) for x in (r, w, T, eta)):
            raise ConfigError("a valid row with a value that is not finite", str(path), line)
        if not r_g_min <= r <= r_g_max:
            raise ConfigError(f"r_g_set = {r:g} outside the rig's ratio range limits.r_g "
                              f"{r_g_min:g} .. {r_g_max:g}", str(path), line)
        points.setdefault(r, []).append((w, T, eta))
    if not points:
        raise ConfigError("no valid map point (every row flagged, or none)", str(path))
    return BestEfficiency(path.name, points)
