"""report.html: one self-contained page beside metrics.json (docs/job-format.md, "Report").

Everything is inside the file: the style, the metrics table, every figure as a PNG data URI
(the PNG files stay beside it, and each figure links to its file), per-run details (law,
weights, loop poles and bandwidth, predicted y*, faults, contour per corner), the provenance of
each job and table, and each job's text. No script, no server, no network: it opens from the
file system in any browser.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from typing import Any

_STYLE = """
body{font:14px/1.45 system-ui,sans-serif;margin:1.5em auto;max-width:1200px;color:#222;
padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.25em;border-bottom:1px solid #ccc;margin-top:1.6em}
h3{font-size:1.05em;margin-bottom:.3em}
table{border-collapse:collapse;margin:.4em 0 1em}td,th{border:1px solid #ccc;padding:2px 7px}
th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;
font-size:12px;border:1px solid #e3e3e3}.fault{color:#a00;font-weight:bold}.note{color:#555}
"""


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(v: Any, scale: float = 1.0, fmt: str = "{:.4g}") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int | float):
        return fmt.format(v * scale)
    return _e(v)


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], numeric_from: int = 1) -> str:
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(
            f"<td class=n>{c}</td>" if i >= numeric_from else f"<td>{c}</td>"
            for i, c in enumerate(row)) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _figure(name: str, images: Mapping[str, bytes]) -> str:
    data = images.get(name)
    src = (f"data:image/png;base64,{base64.b64encode(data).decode('ascii')}" if data is not None
           else _e(name))  # not captured (not drawn in this report): the file beside it
    return (f'<figure><a href="{_e(name)}"><img src="{src}" alt="{_e(name)}"></a>'
            f"<figcaption>{_e(name)}</figcaption></figure>")


def _milli(m: Mapping[str, Any]) -> tuple[float, str]:
    unit = m.get("unit") or ""
    return (1e3, f"m{unit}") if unit in ("rad", "m") else (1.0, unit or "output units")


def _loops(law: Mapping[str, Any]) -> str:
    rows = []
    for lp in law["loops"]:
        for p in lp["poles"]:
            s = p["s"]
            rows.append([_e(",".join(str(a) for a in lp["axes"])),
                         _e(f"{p['z'][0]:.6g} {p['z'][1]:+.6g}j"),
                         "-" if s is None else _e(f"{s[0]:.5g} {s[1]:+.5g}j"),
                         _num(p["omega_n"]), _num(p["zeta"], fmt="{:.3f}"),
                         _num(lp["bandwidth_hz"]), _num(lp["max_abs_z"], fmt="{:.6f}")])
    return _table(["axes", "pole z", "s = ln(z)/T [1/s]", "omega_n [rad/s]", "zeta",
                   "bandwidth [Hz]", "max |z|"], rows)


def _corners(m: Mapping[str, Any], scale: float, unit: str) -> str:
    ce = m.get("contour_error")
    if not ce or not ce["corners"]:
        return ""
    pred = (m.get("predicted") or {}).get("corner_contour") or []
    rows = []
    for i, c in enumerate(ce["corners"]):
        rows.append([str(i + 1), _e(", ".join(f"{v:.4g}" for v in c["point"])),
                     _num(c["turn"], fmt="{:.1f}"), _num(c["t"], fmt="{:.3f}"),
                     _num(c["deviation"], scale), _num(pred[i] if i < len(pred) else None,
                                                       scale)])
    return ("<h3>Contour deviation per corner</h3>" + _table(
        ["corner", "point", "turn [deg]", "t of max [s]", f"deviation [{unit}]",
         f"predicted [{unit}]"], rows))


def _run(key: str, m: Mapping[str, Any], images: Mapping[str, bytes]) -> str:
    scale, unit = _milli(m)
    parts = [f'<h2 id="{_e(key)}">{_e(key)}</h2>']
    if m.get("title"):
        parts.append(f"<p>{_e(m['title'])}</p>")
    info = [("law", m.get("law")), ("log", m.get("log")), ("samples", m.get("samples")),
            ("T [s]", m.get("T"))]
    law = m.get("law_info")
    if law:
        info += [(k, v) for k, v in law["parameters"].items()]
        info.append(("time-varying gain", law["time_varying_gain"]))
    tab = m.get("table")
    if tab:
        info.append(("table", tab["source"]))
    parts.append(_table(["", ""], [[_e(k), _num(v)] for k, v in info]))
    if m.get("faulted") or m.get("fault") or m.get("truncated"):
        fl = m.get("fault_log")
        txt = m.get("fault") or (f"fault {fl['name']} (status {fl['code']}) at tick "
                                 f"{fl['tick']}, t = {fl['t']:g} s, reaction {fl['reaction']}"
                                 if fl else "")
        if m.get("truncated"):
            txt += f" truncated: {m['truncated']}"
        parts.append(f'<p class="fault">Fault: {_e(txt)}</p>')
    else:
        parts.append("<p>No fault.</p>")
    if law:
        parts.append("<h3>Closed-loop poles and bandwidth</h3>" + _loops(law))
    pr = m.get("predicted")
    if pr:
        parts.append("<h3>Predicted</h3>" + _table(["", f"[{unit}]"], [
            ["source", _e(pr["source"])], ["max |r - y*|", _num(pr["max_error"], scale)],
            ["rms |r - y*|", _num(pr["rms_error"], scale)],
            ["max |y - y*| (measured against predicted)",
             _num(pr["max_output_minus_predicted"], scale)],
            *([["max contour error of y*", _num(pr["contour_max"], scale)]]
              if "contour_max" in pr else [])]))
    parts.append(_corners(m, scale, unit))
    for x in m.get("missing") or ():
        parts.append(f'<p class="note">Not measured: {_e(x["metrics"])} ({_e(x["why"])})</p>')
    parts += [_figure(f, images) for f in m.get("figures") or ()]
    if tab and tab.get("provenance"):
        parts.append("<h3>Table provenance</h3><pre>"
                     + _e(json.dumps(tab["provenance"], indent=1, sort_keys=True)) + "</pre>")
    return "\n".join(parts)


def render(doc: Mapping[str, Any], table: tuple[list[str], list[list[str]]],
           jobs: Sequence[Mapping[str, Any]], images: Mapping[str, bytes]) -> str:
    """The page: `doc` is metrics.json's content, `table` the metrics table (head, rows, as
    the terminal prints it), `jobs` per job its name, file, hash, CSV and text, `images` the
    PNG bytes by file name."""
    head, rows = table
    body = [f"<h1>lqtrack report</h1><p class=note>lqtrack {_e(doc['version'])}; "
            f"{len(doc['runs'])} run(s). Metrics: metrics.json beside this file.</p>",
            "<h2>Metrics</h2>",
            _table(head, [[_e(c) for c in r] for r in rows], numeric_from=2),
            "<ul>" + "".join(f'<li><a href="#{_e(k)}">{_e(k)}</a></li>'
                             for k in doc["runs"]) + "</ul>"]
    if doc.get("figures"):
        body.append("<h2>Every law compared</h2>")
        body += [_figure(f, images) for f in doc["figures"]]
    for key, m in doc["runs"].items():
        body.append(_run(key, m, images))
    for jb in jobs:
        body.append(f"<h2>Job {_e(jb['name'])}</h2>")
        rows = [["file", _e(jb["file"])], ["job hash", _e(jb["hash"])]]
        rows += [[f"run hash {_e(k)}", _e(v)] for k, v in jb["run_hashes"].items()]
        if jb.get("csv"):
            rows.append(["reference CSV", _e(jb["csv"])])
        body.append(_table(["", ""], rows))
        body.append(f"<pre>{_e(jb['text'])}</pre>")
    return ("<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
            "<title>lqtrack report</title><style>" + _STYLE + "</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
