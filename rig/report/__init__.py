"""A run's report: one self-contained HTML file from its log (docs/report.md).

    from rig.report import build_report, write_report
    html, summary = build_report("logs/run.mcap")     # the page, and what it says as a dict
    write_report("logs/run.mcap", "run.html")

The page needs no network: the plots are PNGs inside it (base64), the styles inline. What
it says is also inside it as JSON (``<script type="application/json" id="report-data">``),
for tools and for the tests that check it against the log.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json

from rig import __version__
from rig.errors import UserError
from rig.report.figures import run_summary

__all__ = ["build_report", "write_report", "run_summary", "outcome_word"]

_CSS = """
body{font:14px/1.45 system-ui,-apple-system,'Segoe UI',sans-serif;margin:24px auto;max-width:1180px;
color:#1d2330;padding:0 16px}
h1{font-size:24px;margin:0 0 4px}h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ccd;
padding-bottom:4px}table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #ccd;
padding:3px 8px;text-align:left;vertical-align:top}th{background:#eef1f6}
td.num{text-align:right;font-variant-numeric:tabular-nums}.ok{color:#12702a;font-weight:600}
.bad{color:#a8191c;font-weight:600}.dim{color:#667}img{max-width:100%;border:1px solid #ccd}
pre{background:#f5f6f9;padding:8px;overflow:auto;max-height:420px;font-size:12px}
details{margin:4px 0}summary{cursor:pointer}
"""
_ONLOAD = """addEventListener('load',function(){for(var i of document.images){
i.setAttribute('data-rendered',i.naturalWidth+'x'+i.naturalHeight)}
document.body.setAttribute('data-loaded','1')});"""


def outcome_word(outcome: dict) -> str:
    return {True: "completed", False: "FAILED", None: "no run"}[outcome["ok"]]


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _num(x, fmt: str = ".4g", unit: str = "") -> str:
    if x is None:
        return "&ndash;"
    return f"{x:{fmt}}" + (f" {unit}" if unit else "")


def _png(draw) -> tuple[str | None, str | None]:
    """A figure drawn by ``draw(out)`` as a data URI; (None, why) when it cannot be."""
    buf = io.BytesIO()
    try:
        draw(buf)
    except UserError as exc:
        return None, str(exc)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode(), None


def _table(rows, head=None) -> str:
    out = ["<table>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(c if str(c).startswith("<td") else f"<td>{c}</td>"
                                    for c in r) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _key_rows(fig: dict) -> list:
    rows = []

    def add(name, value, unit, source, key):
        rows.append([_e(name), f'<td class="num" data-key="{_e(key)}">{value}</td>', _e(unit),
                     f'<span class="dim">{_e(source)}</span>'])
    for key, label in (("nu_loaded", "|nu| while loaded"), ("nu_loaded_sim", "|nu| while loaded")):
        d = fig.get(key)
        if d:
            add(f"max {label}", _num(d["max"] and d["max"] * 100, ".3f"), "%", d["source"],
                f"{key}.max")
            add(f"mean {label}", _num(d["mean"] and d["mean"] * 100, ".3f"), "%", d["source"],
                f"{key}.mean")
    for key in ("F_s_running", "F_s_running_sim"):
        d = fig.get(key)
        if d:
            add("mean F_s while RUNNING", _num(d["mean"], ".0f"), "N", d["source"], f"{key}.mean")
            add("max F_s while RUNNING", _num(d["max"], ".0f"), "N", d["source"], f"{key}.max")
    d = fig.get("slip_work")
    if d:
        add("slip work, whole run", _num(d["run_J"], ".3f"), "J", d["source"], "slip_work.run_J")
        add("slip work while RUNNING", _num(d["running_J"], ".3f"), "J", d["source"],
            "slip_work.running_J")
    d = fig.get("r_g_tracking")
    if d:
        add(f"r_g tracking error during shifts, RMS ({d['shift_s']:.2f} s of shifting)",
            _num(d["rms"], ".3g"), "-", d["source"], "r_g_tracking.rms")
        add("r_g tracking error during shifts, max |e|", _num(d["max_abs"], ".3g"), "-",
            d["source"], "r_g_tracking.max_abs")
    d = fig.get("loop")
    if d:
        lat = d["lateness_us"]
        for q in ("p50", "p99", "max"):
            add(f"loop lateness {q}", _num(lat[q], ".1f"), "us", "measured (/rig/timing)",
                f"loop.lateness_us.{q}")
        add("loop overruns", _num(d["overruns"], "d"), "", "measured (/rig/timing)",
            "loop.overruns")
        add("missed cycles", _num(d["missed"], "d"), "", "measured (/rig/timing)", "loop.missed")
    d = fig.get("frames")
    if d and d.get("computed"):
        src = "received frames (/can/rx) through the rig's device layer"
        add("frames received", _num(d["received"], "d"), "", src, "frames.received")
        add("frames lost (alive-counter gaps)", _num(d["lost"], "d"), "", src, "frames.lost")
        add("frames rejected (length, checksum, counter, decode)",
            _num(d["rejected_total"], "d"), "", src + ": " + ", ".join(
                f"{k} {v}" for k, v in d["rejected"].items()), "frames.rejected_total")
    return rows


def build_report(path: str) -> tuple[str, dict]:
    """(the HTML page, the summary it shows) of the log at ``path``."""
    from rig.commands.plot import figure8, figure9
    summary, series = run_summary(path)
    name = summary["run"].get("sequence") or summary["log"].rsplit("/", 1)[-1]
    fig8, why8 = _png(lambda out: figure8(series, out, f"{name}: Figure 8"))
    fig9, why9 = (None, "the log has no /plant/truth (a real rig's log)")
    if "/plant/truth" in series:
        fig9, why9 = _png(lambda out: figure9(series["/plant/truth"], out, f"{name}: Figure 9"))
    out = summary["outcome"]
    run = summary["run"]
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>Run report: {_e(name)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Run report: {_e(name)}</h1>",
             f"<p class='dim'>{_e(summary['log'])}</p>",
             "<h2 id='summary'>Summary</h2>"]
    cls = "ok" if out["ok"] else "bad" if out["ok"] is False else "dim"
    parts.append(_table([
        ["sequence", _e(run.get("sequence", "?"))],
        ["outcome", f"<span class='{cls}'>{outcome_word(out)}</span>"],
        ["reason", _e(out["reason"])],
        ["final state", _e(out["final_state"] or "?")],
        ["faults, warnings", f"{out['faults']}, {out['warnings']}"],
        ["started (UTC)", _e(run.get("started_utc", "?"))],
        ["bus", _e(run.get("bus", "?")) + (" (lockstep)" if run.get("lockstep") == "True" else "")],
        ["software", _e(f"{run.get('software', '?')} {run.get('version', '?')}")
         + f" <span class='dim'>(log written by {_e(summary['library'] or '?')})</span>"],
        ["log complete", "yes" if summary["complete"] else
         "<span class='bad'>no: the file has no footer (cut short)</span>"],
    ]))
    parts.append("<h2 id='steps'>Steps</h2>")
    if summary["steps"]:
        parts.append(_table([[s["step"], _e(s["name"]), f"<td class='num'>{_num(s['start_s'], '.3f')}</td>",
                              f"<td class='num'>{_num(s['duration_s'], '.3f')}</td>", _e(s["status"])]
                             for s in summary["steps"]],
                            ["#", "step", "start [s]", "duration [s]", "status"]))
    else:
        parts.append("<p>No step of a sequence in the log.</p>")
    parts.append("<h2 id='faults'>Faults and warnings</h2>")
    if summary["events"]:
        parts.append(_table([[f"<td class='num'>{_num(e['t'], '.3f')}</td>", _e(e["level"]),
                              _e(e["text"])] for e in summary["events"]],
                            ["t [s]", "level", "event"]))
    else:
        parts.append("<p>None.</p>")
    parts.append("<h2 id='figures'>Key figures</h2>")
    lw = summary["figures"]["loaded_when"]
    parts.append(f"<p class='dim'>Loaded: the rig RUNNING, |omega_p| &ge; "
                 f"{lw['omega_p_min_rad_s']:g} rad/s and |T_in| or |T_ds| &ge; "
                 f"{lw['shaft_torque_min_Nm']:g} N m (rig.yaml limits.nu.omega_min, "
                 f"safe_stop.shaft_torque_zero_Nm).</p>")
    parts.append(_table(_key_rows(summary["figures"]), ["figure", "value", "unit", "source"]))
    parts.append("<h2 id='figure-8'>Figure 8</h2>")
    parts.append(f"<img alt='Figure 8' src='{fig8}'>" if fig8 else f"<p>Not drawn: {_e(why8)}</p>")
    parts.append("<h2 id='figure-9'>Figure 9</h2>")
    parts.append(f"<img alt='Figure 9' src='{fig9}'>" if fig9 else f"<p>Not drawn: {_e(why9)}</p>")
    parts.append("<h2 id='configuration'>Configuration</h2>")
    if summary["attachments"]:
        for n, a in summary["attachments"].items():
            parts.append(f"<details><summary>{_e(n)} <span class='dim'>({_e(a['media_type'])}, "
                         f"{a['bytes']} bytes)</span></summary><pre>{_e(a['text'])}</pre></details>")
    else:
        parts.append("<p>The log carries no configuration files.</p>")
    for n in summary["notes"]:
        parts.append(f"<p class='dim'>note: {_e(n)}</p>")
    parts.append("<h2 id='problems'>Problems reading the log</h2>")
    if summary["problems"]:
        parts.append("<ul>" + "".join(f"<li>{_e(p)}</li>" for p in summary["problems"]) + "</ul>")
    else:
        parts.append("<p>None: every record read.</p>")
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    parts.append(f"<p class='dim'>Report by empact-rig {_e(__version__)} ({now}).</p>")
    data = {k: v for k, v in summary.items() if k != "attachments"}
    data["report_version"] = __version__
    parts.append("<script type='application/json' id='report-data'>"
                 + json.dumps(data, allow_nan=False).replace("</", "<\\/") + "</script>")
    parts.append(f"<script>{_ONLOAD}</script></body></html>")
    return "\n".join(parts), summary


def write_report(path: str, out: str) -> tuple[str, dict]:
    """Write the report of the log ``path`` to ``out``; (out, summary)."""
    page, summary = build_report(path)
    try:
        with open(out, "w", encoding="utf-8") as f:
            f.write(page)
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out, summary
