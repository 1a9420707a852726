"""The designed job as TOML text: the job file's own tables with [design] replaced by what it
chose (the designed run's Kp or Q, P; [time_scaling]; a longer [job] duration), so that the
user can read, diff and version it (`lqtrack design JOB -o DIR`)."""

from __future__ import annotations

import math
import re
import tomllib
from typing import Any

from lqtrack.design.search import Design, _fmt_b

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        out = v.replace("\\", "\\\\").replace('"', '\\"')
        out = "".join(c if c.isprintable() else f"\\u{ord(c):04x}" for c in out)
        return f'"{out}"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _table(lines: list[str], name: str, body: dict[str, Any], array: bool = False) -> None:
    lines.append(f"[[{name}]]" if array else f"[{name}]")
    subs = []
    for k, v in body.items():
        if isinstance(v, dict):
            subs.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in subs:
        _table(lines, f"{name}.{_key(k)}", v)
    lines.append("")


def designed_toml(d: Design, text: str) -> str:
    """The designed job of `d`, from the original job file's text."""
    raw = tomllib.loads(text)
    raw.pop("design", None)
    spec = d.spec
    by_name = {x.spec.run.name: x for x in (d.runs or [d])}
    for rr in raw["run"]:
        x = by_name.get(rr.get("name"))
        if x is not None:
            rr.update(x.spec.family.keys(x.prediction.b))
            if x.q_windows:  # Q(t): the weight times factor in each window
                rr["Q_windows"] = [list(w) for w in x.q_windows]
    ref = raw["reference"]
    if ref.get("kind") == "csv":  # the designed file lives elsewhere: the CSV by its full path
        ref["path"] = str(d.original.csv_path().resolve())
    if raw["plant"].get("urdf") is not None:  # and a URDF arm's file
        raw["plant"]["urdf"] = str((d.original.path.parent / raw["plant"]["urdf"]).resolve())
    if d.job.duration is not None:
        raw["job"]["duration"] = d.job.duration
    if d.windows:
        raw["time_scaling"] = {"windows": [list(w) for w in d.windows]}
    if d.job.constrained is not None:
        raw["constrained"] = dict(d.job.constrained)
    runs = ", ".join(f"run {x.spec.run.name!r} at {_fmt_b(x.spec.family, x.prediction.b)}"
                     for x in by_name.values())
    head = [f"# Designed by `lqtrack design` from {d.original.path.name}: {runs}",
            f"# (tolerance {spec.tolerance:g} {d.job.unit}, timing = {spec.timing!r}, margin "
            f"{100 * spec.margin:g} %); cycle time {d.cycle:.4g} s, as given {d.cycle0:.4g} s.",
            "# [time_scaling] windows: [tau_a, tau_b, rate, ramp] in the reference's own time; "
            "[constrained]: the run's tables are the optimum with |u| <= u_max "
            "(docs/job-format.md).", *_corner_head(d), ""]
    lines: list[str] = []
    order = ["job", "plant", "hardware", "servo", "weights", "reference", "time_scaling",
             "constrained"]
    for name in order + [k for k in raw if k not in order and k != "run"]:
        if name in raw:
            _table(lines, name, raw[name])
    for rr in raw["run"]:
        _table(lines, "run", rr, array=True)
    return "\n".join(head + lines)


def _corner_head(d: Design) -> list[str]:
    """The per-corner lines of the header: each corner's own tolerance and its prediction."""
    if not any(x.q_windows for x in (d.runs or [d])):
        return []
    out = ["# Q_windows: [t_a, t_b, factor, ramp] in controller time: Q times factor on [t_a, "
           "t_b], a raised-cosine ramp over `ramp` s each side (docs/job-format.md)."]
    for x in d.runs or [d]:
        rows = {r["corner"]: r for r in x.rows if "corner" in r}
        for i in sorted(x.corner):
            r = rows.get(i)
            if r is not None:
                out.append(f"#   run {x.spec.run.name!r} corner {i} at {r['t']:.3f} s: tolerance "
                           f"{r['limit']:g} {d.job.unit}, predicted {r['predicted']:.4g}")
    return out
