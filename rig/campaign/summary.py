"""A campaign's summary: summary.md and a self-contained summary.html, with the plots.

What it shows: how many points passed, failed (a criterion did not hold), erred (the run
raised) or were lost (their workers died); the criteria; the worst points (those that
fail, then those closest to failing, by the margin of each single comparison
``METRIC OP NUMBER``: (bound - value) / |bound| for < and <=, the other way for > and >=);
min / median / max of each numeric metric; and the plots (plots/*.png, embedded in the
HTML as data): for each varied parameter one figure of every numeric metric against it
(passed points o, failed x), and for each pair of numeric parameters a pass/fail map
(without parameters, the metrics against the point index: a replay campaign's logs).
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import itertools
import math
import re
from pathlib import Path

__all__ = ["write_summary", "margin", "MAX_PAIRS", "WORST"]

MAX_PAIRS = 6      # pass/fail maps at most
WORST = 10         # rows of the worst-points table
_SIMPLE = re.compile(r"^\s*(abs\(\s*)?([A-Za-z_]\w*)\s*\)?\s*(<=|>=|==|<|>)\s*"
                     r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


def margin(criterion: str, row: dict) -> float | None:
    """How far ``row`` is inside (> 0) or outside (< 0) a criterion of the form METRIC
    OP NUMBER, relative to the number; None for any other form."""
    m = _SIMPLE.match(criterion)
    if not m:
        return None
    use_abs, name, op, num = m.group(1), m.group(2), m.group(3), float(m.group(4))
    x = row.get(name)
    if x is None or isinstance(x, str):
        return -math.inf
    x = abs(float(x)) if use_abs else float(x)
    scale = abs(num) if num else 1.0
    if op in ("<", "<="):
        return (num - x) / scale
    if op in (">", ">="):
        return (x - num) / scale
    return math.inf if x == num else -abs(x - num) / scale     # held or not: no degree


def _status(row: dict) -> str:
    if row.get("error") and str(row["error"]).startswith("lost:"):
        return "lost"
    if row.get("error") and not row.get("pass"):
        return "error"
    return "passed" if row.get("pass") else "failed"


def _fmt(v) -> str:
    if v is None or v == "":
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _numeric(rows: list, name: str) -> bool:
    vals = [r.get(name) for r in rows if r.get(name) is not None]
    return bool(vals) and all(isinstance(v, (int, float)) for v in vals)


def write_summary(directory: str | Path, title: str, rows: list[dict], params: list[str],
                  metrics: list[tuple[str, str]], criteria: list[str],
                  notes: list[str] = (), label: str = "point") -> dict:
    """Write summary.md, summary.html and plots/*.png into ``directory``; returns the
    counts ({points, passed, failed, error, lost}) and the file paths."""
    d = Path(directory)
    (d / "plots").mkdir(parents=True, exist_ok=True)
    counts = {"points": len(rows), "passed": 0, "failed": 0, "error": 0, "lost": 0}
    for r in rows:
        counts[_status(r)] += 1
    plots = _plots(d / "plots", rows, params, metrics, label)
    worst = _worst(rows, criteria)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    head = (f"{counts['points']} {label}s: {counts['passed']} passed, {counts['failed']} "
            f"failed, {counts['error']} with an error, {counts['lost']} lost")

    md = [f"# {title}", "", f"Written {stamp}. {head}.", ""]
    md += [f"- {n}" for n in notes] + ([""] if notes else [])
    if criteria:
        md += ["Pass criteria (all must hold):", ""] + [f"- `{c}`" for c in criteria] + [""]
    shown = [(m, u) for m, u in metrics if _numeric(rows, m)][:6]
    cols = [label] + list(params) + ["status", "failed / error"] + [m for m, _ in shown]
    md += [f"## Worst {label}s", "", "| " + " | ".join(cols) + " |",
           "|" + "---|" * len(cols)]
    for r in worst:
        cells = [_fmt(r.get(label, r.get("point")))] + [_fmt(r.get(p)) for p in params] + [
            _status(r), _fmt(r.get("failed") or r.get("error"))] + [
            _fmt(r.get(m)) for m, _ in shown]
        md.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    md += ["", "## Metrics", "", "| metric | unit | min | median | max |", "|---|---|---|---|---|"]
    stats = []
    for m, unit in metrics:
        if not _numeric(rows, m):
            continue
        v = sorted(float(r[m]) for r in rows if r.get(m) is not None)
        med = v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2])
        stats.append((m, unit, v[0], med, v[-1]))
        md.append(f"| {m} | {unit} | {v[0]:.4g} | {med:.4g} | {v[-1]:.4g} |")
    md += ["", "## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots] + [""]
    (d / "summary.md").write_text("\n".join(md), encoding="utf-8")

    e = html.escape
    h = ["<!doctype html><html><head><meta charset='utf-8'>",
         f"<title>{e(title)}</title><style>body{{font-family:sans-serif;margin:2em;"
         "max-width:80em}table{border-collapse:collapse;font-size:90%}td,th{border:1px "
         "solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}.failed,.error,"
         ".lost{color:#b00}.passed{color:#070}img{max-width:100%}</style></head><body>",
         f"<h1>{e(title)}</h1><p>Written {e(stamp)}. {e(head)}.</p>"]
    if notes:
        h.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    if criteria:
        h.append("<p>Pass criteria (all must hold):</p><ul>" +
                 "".join(f"<li><code>{e(c)}</code></li>" for c in criteria) + "</ul>")
    h.append(f"<h2>Worst {e(label)}s</h2><table><tr>" + "".join(f"<th>{e(c)}</th>" for c in cols)
             + "</tr>")
    for r in worst:
        st = _status(r)
        cells = [_fmt(r.get(label, r.get("point")))] + [_fmt(r.get(p)) for p in params] + [
            st, _fmt(r.get("failed") or r.get("error"))] + [_fmt(r.get(m)) for m, _ in shown]
        h.append("<tr>" + "".join(f"<td class='{st if i == len(params) + 1 else ''}'>{e(c)}</td>"
                                  for i, c in enumerate(cells)) + "</tr>")
    h.append("</table><h2>Metrics</h2><table><tr><th>metric</th><th>unit</th><th>min</th>"
             "<th>median</th><th>max</th></tr>")
    for m, unit, lo, med, hi in stats:
        h.append(f"<tr><td>{e(m)}</td><td>{e(unit)}</td><td>{lo:.4g}</td><td>{med:.4g}</td>"
                 f"<td>{hi:.4g}</td></tr>")
    h.append("</table><h2>Plots</h2>")
    for p in plots:
        data = base64.b64encode(p.read_bytes()).decode()
        h.append(f"<p><img alt='{e(p.stem)}' src='data:image/png;base64,{data}'></p>")
    h.append("</body></html>")
    (d / "summary.html").write_text("\n".join(h), encoding="utf-8")
    return {**counts, "markdown": str(d / "summary.md"), "html": str(d / "summary.html"),
            "plots": [str(p) for p in plots]}


def _worst(rows: list, criteria: list) -> list:
    def score(r):
        ms = [margin(c, r) for c in criteria]
        ms = [m for m in ms if m is not None]
        bad = {"passed": 0, "failed": 1, "error": 2, "lost": 2}[_status(r)]
        return (-bad, min(ms) if ms else math.inf, r.get("point", 0) or 0)
    return sorted(rows, key=score)[:WORST]


def _plots(d: Path, rows: list, params: list, metrics: list, label: str) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for old in d.glob("*.png"):
        old.unlink()
    names = [(m, u) for m, u in metrics if _numeric(rows, m)]
    out: list[Path] = []
    if not rows or not names:
        return out
    ok = [bool(r.get("pass")) for r in rows]
    xs = params or [None]
    for p in xs:
        n = len(names)
        cols = min(3, n)
        nrows = math.ceil(n / cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.0 * nrows), squeeze=False)
        for ax, (m, unit) in zip(axes.flat, names):
            x = [r.get(p) if p else r.get("point", i) for i, r in enumerate(rows)]
            x = [str(v) if isinstance(v, (str, bool)) else v for v in x]
            y = [float(r[m]) if r.get(m) is not None else math.nan for r in rows]
            for good, mark, col in ((True, "o", "tab:green"), (False, "x", "tab:red")):
                sel = [i for i, g in enumerate(ok) if g == good]
                if sel:
                    ax.plot([x[i] for i in sel], [y[i] for i in sel], mark, color=col,
                            ms=4, label="passed" if good else "failed")
            ax.set_title(f"{m}" + (f" [{unit}]" if unit not in ("-", "") else ""), fontsize=9)
            ax.set_xlabel(p or f"{label} (index)", fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=7)
        fig.tight_layout()
        path = d / (f"metrics_vs_{_safe(p)}.png" if p else f"metrics_by_{label}.png")
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append(path)
    nums = [p for p in params if _numeric(rows, p)]
    for a, b in list(itertools.combinations(nums, 2))[:MAX_PAIRS]:
        fig, ax = plt.subplots(figsize=(5, 4))
        for good, mark, col in ((True, "o", "tab:green"), (False, "x", "tab:red")):
            sel = [r for r, g in zip(rows, ok) if g == good]
            if sel:
                ax.plot([r[a] for r in sel], [r[b] for r in sel], mark, color=col, ms=6,
                        label="passed" if good else "failed")
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.set_title(f"pass/fail: {a} x {b}", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = d / f"passfail_{_safe(a)}_{_safe(b)}.png"
        fig.savefig(path, dpi=80)
        plt.close(fig)
        out.append(path)
    return out


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
