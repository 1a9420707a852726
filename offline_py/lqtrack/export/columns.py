"""CSV with self-explaining columns: every file starts with `#` comment lines that say what it
holds and how its columns are named, then one header line, then rows; numbers as %.17g (they
round-trip). A column is the section's name, the axis index, then `_i` for each further
index whose dimension is larger than 1, in C order (the table file's order): `r0` (axis 0's
reference), `h1_2` (axis 1, state 2), `G0_2` (axis 0, feedback element 2 when m = 1)."""

from __future__ import annotations

import io
import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from lqtrack.tables import Tables

ARM_MODEL_NAMES = ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g")
PER_SAMPLE = ("r", "u_ff", "h", "x_opt", "y_opt", "u_opt")
# What each index after the axis is, per section (docs/table-format.md, "Sections").
INDEX_NAMES = {"G": ("input", "feedback element"), "F": ("input", "output"),
               "Kv": ("input", "output"), "r": ("output",), "u_ff": ("input",),
               "h": ("state",), "x_opt": ("state",), "y_opt": ("output",),
               "u_opt": ("input",), "est_model": ("row", "column"),
               "est_gain": ("state", "output")}
MEANING = {"G": "feedback gain G (14), u = G x + ...", "F": "reference gain F",
           "Kv": "reference-velocity gain Kv", "r": "reference r",
           "u_ff": "feedforward u_ff = -P^-1 B^T h (13); law constrained: u* - G x*",
           "h": "adjoint vector h (17)",
           "x_opt": "predicted optimal state x* (19)", "y_opt": "predicted optimal output y* (19)",
           "u_opt": "predicted optimal control u* (19)",
           "est_model": "the estimator's sampled model [[Phi, Gamma], [C, 0]] per axis",
           "est_gain": "the steady-state Kalman gain L per axis"}


def names(section: str, axes: int, inner: Sequence[int]) -> list[str]:
    """Column names of a section with `axes` axes and per-axis shape `inner` (C order)."""
    keep = [d for d in inner if d > 1]
    out = []
    for j in range(axes):
        for idx in itertools.product(*(range(d) for d in keep)):
            out.append(f"{section}{j}" + "".join(f"_{i}" for i in idx))
    return out


def pattern(section: str, inner: Sequence[int]) -> str:
    """`r{axis}`, `h{axis}_{state}`: the naming rule of one section, for the comment."""
    kept = [what for what, d in zip(INDEX_NAMES.get(section, ()), inner, strict=False) if d > 1]
    return f"{section}{{axis}}" + "".join(f"_{{{w}}}" for w in kept)


def _g(v: float) -> str:
    return f"{v:.17g}"


def _write(comments: Sequence[str], cols: Sequence[str], rows: np.ndarray,
           lead: Sequence[Sequence[str]] | None = None) -> str:
    buf = io.StringIO()
    for line in comments:
        buf.write(f"# {line}\n")
    buf.write(",".join(cols) + "\n")
    for i, row in enumerate(rows):
        cells = [*(lead[i] if lead is not None else ()), *(_g(v) for v in row)]
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()


def section_csv(t: Tables, name: str, a: np.ndarray, source: str = "") -> str:
    """One table section as CSV: per-sample sections have the columns k (sample) and
    t (s, t0 + k T) first; G has k too when it varies (Ng = N)."""
    of = f" of {source}" if source else ""
    if name == "model":
        cols = list(ARM_MODEL_NAMES) if t.law == "computed_torque" else [
            f"model{i}" for i in range(a.size)]
        return _write([f"lqtrack table section model{of}: the controller's model "
                       "parameters"], cols, a.reshape(1, -1))
    if name == "est_period":
        return _write([f"lqtrack table section est_period{of}: the card's sample period Te, s"],
                      ["est_period"], a.reshape(1, -1))
    per_sample = name in PER_SAMPLE or (name == "G" and t.Ng > 1)
    body = a if per_sample else a[np.newaxis]
    inner = body.shape[2:]
    cols = names(name, body.shape[1], inner)
    shape = {"G": "(Ng, J, m, nf)", "F": "(J, m, p)", "Kv": "(J, m, p)", "r": "(N, J, p)",
             "u_ff": "(N, J, m)", "h": "(N, J, n)", "x_opt": "(N, J, n)", "y_opt": "(N, J, p)",
             "u_opt": "(N, J, m)", "est_model": "(J, n + p, n + m)", "est_gain": "(J, n, p)"}[name]
    comments = [f"lqtrack table section {name}{of}: {MEANING[name]}, shape {shape}",
                f"columns: {'k (sample), t (s, t0 + k T), ' if per_sample else ''}"
                f"{pattern(name, inner)}, indices 0-based in C order (dimensions of size 1 "
                "have no index)"]
    rows = body.reshape(body.shape[0], -1)
    if not per_sample:
        return _write(comments, cols, rows)
    k = np.arange(rows.shape[0])
    lead = [(str(int(i)), _g(t.t0 + i * t.T)) for i in k]
    return _write(comments, ["k", "t", *cols], rows, lead)


def trajectory_csv(t: Tables, source: str = "") -> str:
    """The predicted optimal trajectory (19) with its reference, one row per sample:
    t, r{axis}, y_opt{axis}, u_opt{axis}, x_opt{axis}_{state} (as section_csv names them)."""
    assert t.x_opt is not None and t.y_opt is not None and t.u_opt is not None
    parts = [("r", t.r), ("y_opt", t.y_opt), ("u_opt", t.u_opt), ("x_opt", t.x_opt)]
    cols = ["t", *itertools.chain.from_iterable(names(n, a.shape[1], a.shape[2:])
                                                for n, a in parts)]
    rows = np.column_stack([t.t, *(a.reshape(t.N, -1) for _n, a in parts)])
    of = f" of {source}" if source else ""
    comments = [f"lqtrack predicted trajectory{of}: the optimal trajectory (19) the tables were "
                "computed with, and the reference",
                "columns: t (s), " + ", ".join(
                    f"{pattern(n, a.shape[2:])} ({MEANING[n].split(' (')[0]})"
                    for n, a in parts)]
    return _write(comments, cols, rows)


LOG_MEANING = {"tick": "tick count k", "t": "controller time t0 + k T, s",
               "fault_code": "0, or the fault's status code from the fault tick on",
               "reaction": "reaction in effect: 0 none, 1 zero, 2 hold, 3 stop",
               "r": "reference used", "y": "measured output", "ytrue": "true plant output",
               "u": "control written to the card", "uff": "table feedforward used",
               "q": "arm joint angle", "tau": "arm joint torque"}


def log_csv(log: Mapping[str, np.ndarray], source: str = "",
            truncated: str | None = None) -> str:
    """A run log (lqtrack.run.runner.read_log) with a comment naming each kind of column
    (docs/runtime-config.md, "Per-tick log"); a truncated run's marker becomes a comment."""
    cols = list(log)
    seen = []
    for c in cols:
        stem = c.rstrip("0123456789")
        if stem not in seen:
            seen.append(stem)
    key = "; ".join(f"{s}{'{j}' if s not in ('tick', 't', 'fault_code', 'reaction') else ''}"
                    f": {LOG_MEANING.get(s, 'as in the log')}" for s in seen)
    of = f" {source}" if source else ""
    comments = [f"lqtrack run log{of}", f"columns: {key} (j the axis or joint, 0-based)"]
    if truncated:
        comments.append(f"truncated: {truncated}")
    rows = np.column_stack([np.asarray(log[c], dtype=np.float64) for c in cols])
    ints = {"tick", "fault_code", "reaction"}
    lead_cols = [c for c in cols if c in ints]
    if not lead_cols:
        return _write(comments, cols, rows)
    buf = io.StringIO()
    for line in comments:
        buf.write(f"# {line}\n")
    buf.write(",".join(cols) + "\n")
    for row in rows:
        buf.write(",".join(str(int(v)) if c in ints else _g(v) for c, v in zip(cols, row,
                                                                             strict=True)) + "\n")
    return buf.getvalue()
