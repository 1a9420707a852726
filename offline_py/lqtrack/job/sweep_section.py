"""A job's optional [sweep] section: the choices of `lqtrack sweep`'s flags (mode, the errors
and their ranges, samples, points, seed, the runs) kept with the job; a flag given on the
command line overrides its key. docs/job-format.md, "[sweep]"."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lqtrack.errors import InputError

# Errors a sweep can vary: relative ones scale the model's value (machine = model (1 + e));
# the others are the machine's value itself ([truth] keys; valve_asymmetry a [hardware] key).
RELATIVE = ("omega_h", "zeta", "K")
ABSOLUTE = ("dead_time", "friction", "omega_2", "zeta_2", "valve_asymmetry")
INTEGER = ("dead_time",)
MODES = ("monte_carlo", "grid", "single")


def range_error(name: str, lo: float, hi: float) -> str | None:
    """What is wrong with the range lo..hi of error `name`, or None."""
    if name not in RELATIVE + ABSOLUTE:
        return f"unknown error {name!r}, expected one of {', '.join(RELATIVE + ABSOLUTE)}"
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        return "expected LO <= HI, both finite"
    if name in RELATIVE and lo <= -1.0:
        return f"a relative error must be > -1 (the machine's {name} > 0)"
    if name in INTEGER and not (lo == int(lo) and hi == int(hi) and 0 <= lo and hi <= 2):
        return "dead_time is whole ticks in 0..2"
    return None


def parse_sweep(path: Path, raw: Any, run_names: list[str]) -> dict[str, Any]:
    """[sweep], checked: only the keys given (the command fills in the rest)."""
    from lqtrack.job.jobs import _int, _section, _str

    schema = {"mode": (_str(MODES), None), "samples": (_int(1, 10**7), None),
              "points": (_int(1, 10**4), None), "seed": (_int(0, 2**63 - 1), None)}
    body = _section(path, "sweep", raw, schema, extra=("vary", "runs"))
    out: dict[str, Any] = {k: v for k, v in body.items() if k in raw}
    if "runs" in raw:
        names = raw["runs"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str)
                                                                for n in names):
            raise InputError(f"{path}: sweep.runs: expected a non-empty array of run names")
        for n in names:
            if n not in run_names:
                raise InputError(f"{path}: sweep.runs: no [[run]] named {n!r} (runs: "
                                 f"{', '.join(run_names)})")
        out["runs"] = list(dict.fromkeys(names))
    if "vary" in raw:
        vary = raw["vary"]
        if not isinstance(vary, dict) or not vary:
            raise InputError(f"{path}: [sweep.vary] must be a table of NAME = [LO, HI]")
        out["vary"] = {}
        for name, rng in vary.items():
            where = f"{path}: sweep.vary.{name}"
            ok = (isinstance(rng, list) and len(rng) == 2
                  and all(isinstance(x, int | float) and not isinstance(x, bool) for x in rng))
            if not ok:
                raise InputError(f"{where}: expected [LO, HI], two numbers, got {rng!r}")
            lo, hi = float(rng[0]), float(rng[1])
            bad = range_error(name, lo, hi)
            if bad:
                raise InputError(f"{where}: {bad}")
            out["vary"][name] = (lo, hi)
    return out


def with_sweep(data: dict[str, Any], path: Path, parse: Callable[..., Any]) -> Any:
    """The job of `data` without its [sweep] (parse: jobs.parse_job), then [sweep] checked
    against its runs and attached: the job and run hashes are those of the job without it."""
    job = parse({k: v for k, v in data.items() if k != "sweep"}, path)
    return dataclasses.replace(job, sweep=parse_sweep(path, data["sweep"],
                                                      [r.name for r in job.runs]))
