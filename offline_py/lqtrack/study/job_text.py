"""A job file's text with its [plant] replaced (identified models): the rest of the file, its
comments and key order, unchanged; [truth] then holds the machine the original job described,
so a run of the new job is still on the same emulated machine."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from lqtrack.errors import InputError

_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\-]+)\s*\]\]?\s*(#.*)?$")


def _toml(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml(e) for e in x) + "]"


def _sections(lines: list[str]) -> list[tuple[str, int, int]]:
    """(name, first line, end line) of each top-level table; "" for the lines before any."""
    heads = [(0, "")]
    for i, line in enumerate(lines):
        m = _HEADER.match(line)
        if m:
            heads.append((i, m.group(1)))
    return [(name, start, heads[k + 1][0] if k + 1 < len(heads) else len(lines))
            for k, (start, name) in enumerate(heads)]


def replace_plant(text: str, plant: Mapping[str, Any], truth: Mapping[str, Any],
                  comment: str, runs: str | None = None) -> str:
    """`text` with [plant] = `plant` (under `comment` lines) and [truth] = `truth` (dropped if
    empty); with `runs`, every [[run]] (and its sub-tables) replaced by that text and [sweep]
    dropped; every other section as it was."""
    lines = text.splitlines()
    out: list[str] = []
    seen = False
    for name, a, b in _sections(lines):
        if name == "plant":
            seen = True
            out += ["[plant]", *[f"# {c}" for c in comment.splitlines()]]
            out += [f"{k} = {_toml(v)}" for k, v in plant.items()]
            out.append("")
        elif name == "truth" or (runs is not None and name.split(".")[0] in ("run", "sweep")):
            continue  # new runs: the old ones go, and the [sweep] that names them
        else:
            out += lines[a:b]
    if runs is not None:
        out += ["", *runs.rstrip("\n").splitlines()]
    if not seen:
        raise InputError("job file: no [plant] table header found to replace (a [plant] given "
                         "as dotted keys or inline cannot be rewritten)")
    if truth:
        out += ["", "[truth]  # the emulated machine (the job identified on it)"]
        out += [f"{k} = {_toml(v)}" for k, v in truth.items()]
    return "\n".join(out).rstrip("\n") + "\n"


def rekey(text: str, section: str, keys: Mapping[str, str | None], note: str) -> str:
    """`text` with the keys of [section] renamed (keys[k] a new name) or removed (None), each
    changed line followed by `# note`; a new name already in the section removes the key."""
    lines = text.splitlines()
    out: list[str] = []
    for name, a, b in _sections(lines):
        body = lines[a:b]
        if name == section:
            have = {ln.split("=", 1)[0].strip() for ln in body if "=" in ln}
            kept = []
            for ln in body:
                key = ln.split("=", 1)[0].strip() if "=" in ln else None
                if key in keys:
                    new = keys[key]
                    if new is not None and new not in have:
                        kept.append(f"{new} ={ln.split('=', 1)[1].split('#')[0].rstrip()}"
                                    f"  # {note}")
                    continue
                kept.append(ln)
            body = kept
        out += body
    return "\n".join(out).rstrip("\n") + "\n"
