"""TOML job files: the plant, the reference, the weights and the control laws of one experiment.

A job is read with :func:`load_job`; every key is checked against the schema below (unknown key,
wrong type or value out of range -> :class:`~lqtrack.errors.InputError` naming the file and the
key; an unknown key or value gets the closest valid one as a suggestion). docs/job-format.md
lists every key. Two hashes go into the provenance of every table made from a job: the job hash
(its canonical JSON form plus the bytes of any CSV it reads) and the run hash, over only what
one run depends on (see run_hash), which `lqtrack run --tables` and `lqtrack report` compare.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lqtrack.errors import InputError
from lqtrack.job.plant_config import check_hardware
from lqtrack.model.references import refuse_lone_cr

LAWS = ("p", "p_velff", "lq_simplified", "lq_full", "lq", "computed_torque", "two_step",
        "lq_estimated")
PLANT_KINDS = ("hydraulic", "single_integrator", "double_integrator", "lti", "two_link_arm",
               "urdf")
LINEAR_KINDS = ("hydraulic", "single_integrator", "double_integrator", "lti")
STARTS = ("on_reference", "origin")
REFERENCE_KINDS = ("sawtooth", "polyline", "line_arc", "csv")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def did_you_mean(word: str, choices: Any) -> str:
    """", did you mean 'x'?" for the valid choice closest to a misspelt `word`, else ""."""
    close = difflib.get_close_matches(word, [str(c) for c in choices], n=1, cutoff=0.6)
    return f", did you mean {close[0]!r}?" if close else ""


# ---- key checkers: each returns the normalised value or raises _Bad(expected) ----------------
class _Bad(Exception):
    pass


def _shown(v: Any) -> str:
    """repr of a value, but a huge TOML integer by its size (repr fails past 4300 digits)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 64:
        try:
            return f"an integer of {len(str(abs(v)))} digits"
        except ValueError:  # past the 4300 digits str() converts
            return f"an integer of about {int(v.bit_length() * math.log10(2)) + 1} digits"
    return repr(v)


def _num(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
         hi_open: bool = False) -> Callable[[Any], float]:
    def check(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise _Bad(f"a number, got {type(v).__name__} {v!r}")
        try:
            x = float(v)
        except OverflowError:  # an integer beyond the double range (a 400-digit T)
            x = math.inf
        if not math.isfinite(x):
            raise _Bad(f"a finite number, got {_shown(v)}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise _Bad(f"a number {'>' if lo_open else '>='} {lo:g}, got {_shown(v)}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            raise _Bad(f"a number {'<' if hi_open else '<='} {hi:g}, got {_shown(v)}")
        return x
    return check


def _int(lo: int, hi: int) -> Callable[[Any], int]:
    def check(v: Any) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise _Bad(f"an integer, got {type(v).__name__} {v!r}")
        if not lo <= v <= hi:
            raise _Bad(f"an integer in [{lo}, {hi}], got {_shown(v)}")
        return int(v)
    return check


def _str(choices: tuple[str, ...] | None = None, pattern: re.Pattern[str] | None = None
         ) -> Callable[[Any], str]:
    def check(v: Any) -> str:
        if not isinstance(v, str):
            raise _Bad(f"a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            raise _Bad(f"one of {', '.join(choices)}; got {v!r}{did_you_mean(v, choices)}")
        if pattern is not None and not pattern.match(v):
            raise _Bad(f"a name of letters, digits, '_', '-', '.' (at most 64), got {v!r}")
        return v
    return check


def _names(v: Any) -> list[str]:
    if not isinstance(v, list) or not all(isinstance(e, str) for e in v):
        raise _Bad(f"an array of joint names, got {_shown(v)}")
    return list(v)


def _numbers(v: Any) -> list[float]:
    ok = isinstance(v, list) and 1 <= len(v) <= 8 and all(
        isinstance(e, int | float) and not isinstance(e, bool) and math.isfinite(e) for e in v)
    if not ok:
        raise _Bad(f"an array of 1..8 finite numbers, got {_shown(v)}")
    return [float(e) for e in v]


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _Bad(f"true or false, got {type(v).__name__} {v!r}")
    return v


def _points(dim_lo: int = 1, dim_hi: int = 8, min_points: int = 2
            ) -> Callable[[Any], list[list[float]]]:
    def check(v: Any) -> list[list[float]]:
        if not isinstance(v, list) or len(v) < min_points:
            raise _Bad(f"an array of at least {min_points} points [[x, y, ...], ...]")
        out = []
        for i, p in enumerate(v):
            if not isinstance(p, list) or not dim_lo <= len(p) <= dim_hi:
                raise _Bad(f"point {i} to be an array of {dim_lo}..{dim_hi} numbers, got {p!r}")
            try:
                out.append([_num()(c) for c in p])
            except _Bad as exc:
                raise _Bad(f"point {i}: {exc}") from None
        if len({len(p) for p in out}) != 1:
            raise _Bad("every point to have the same number of coordinates")
        return out
    return check


def _nonzero(check1: Callable[[Any], float]) -> Callable[[Any], float]:
    def check(v: Any) -> float:
        x = check1(v)
        if x == 0.0:
            raise _Bad("a non-zero angle, got 0")
        return x
    return check


def _pair(check1: Callable[[Any], float]) -> Callable[[Any], list[float]]:
    def check(v: Any) -> list[float]:
        if not isinstance(v, list) or len(v) != 2:
            raise _Bad(f"an array of 2 numbers, got {v!r}")
        return [check1(c) for c in v]
    return check


def _matrix(v: Any) -> list[list[float]]:
    """A matrix as an array of rows of numbers, every row as long (the API's plants.lti checks
    the shapes against each other)."""
    if not isinstance(v, list) or not v or not all(isinstance(row, list) and row for row in v):
        raise _Bad(f"a matrix: an array of rows, each an array of numbers, got {v!r}")
    out = []
    for i, row in enumerate(v):
        try:
            out.append([_num()(c) for c in row])
        except _Bad as exc:
            raise _Bad(f"row {i}: {exc}") from None
    if len({len(row) for row in out}) != 1:
        raise _Bad(f"every row to have the same length, got lengths {[len(r) for r in out]}")
    return out


def _state(v: Any) -> list[float] | list[list[float]]:
    """x0: n numbers (every axis), or one array of n numbers per axis."""
    if isinstance(v, list) and v and all(isinstance(row, list) for row in v):
        return _matrix(v)
    if not isinstance(v, list) or not v:
        raise _Bad(f"an array of n numbers, or one such array per axis, got {v!r}")
    try:
        return [_num()(c) for c in v]
    except _Bad as exc:
        raise _Bad(f"an array of numbers: {exc}") from None


_POS = _num(0.0, lo_open=True)
_NONNEG = _num(0.0)
_ANY = _num()

# Schema: section -> key -> (checker, default); default _REQUIRED marks a required key.
_REQUIRED = object()
Schema = dict[str, tuple[Callable[[Any], Any], Any]]

JOB_KEYS: Schema = {
    "name": (_str(pattern=_NAME), _REQUIRED),
    "description": (_str(), ""),
    "T": (_num(1e-5, 1.0), 0.01),
    "duration": (_POS, None),  # s of controller time per run (default: the table length)
    "unit": (_str(), None),    # of the reference and outputs, for tables and figures
    "u_unit": (_str(), None),  # of the control u
    "max_table_mb": (_POS, 256.0),  # MB (10^6 bytes) per table file, checked before solving
    # samples per block when the tables are made and written (memory bounded by a block)
    "chunk_samples": (_int(256, 1 << 24), 1 << 16),
}

PLANT_KEYS: dict[str, Schema] = {
    "hydraulic": {
        "omega_h": (_POS, _REQUIRED), "zeta": (_num(0.0, 2.0, lo_open=True), _REQUIRED),
        "K": (_POS, _REQUIRED),
    },
    "single_integrator": {"K": (_POS, 1.0)},
    "double_integrator": {},
    "lti": {"A": (_matrix, _REQUIRED), "B": (_matrix, _REQUIRED), "D": (_matrix, _REQUIRED)},
    "two_link_arm": {
        "l1": (_POS, _REQUIRED), "l2": (_POS, _REQUIRED), "m1": (_POS, _REQUIRED),
        "m2": (_POS, _REQUIRED), "lc1": (_POS, None), "lc2": (_POS, None),
        "I1": (_NONNEG, None), "I2": (_NONNEG, None), "g": (_NONNEG, 9.81),
        "viscous": (_pair(_NONNEG), [0.0, 0.0]), "coulomb": (_pair(_NONNEG), [0.0, 0.0]),
        "payload": (_NONNEG, 0.0),
        "coulomb_velocity": (_POS, None),  # rad/s: Coulomb friction as c tanh(q'/this)
        "elbow": (_str(("positive", "negative")), "positive"),  # sign of q2 on the path
    },
    # a serial arm from its URDF (lqtrack.job.urdf_job, docs/arms.md)
    "urdf": {
        "urdf": (_str(), None), "robot": (_str(("ur5", "panda")), None),
        "frame": (_str(), None), "locked": (_names, None),
        "q0": (_numbers, None),  # rad (m): the pose the inverse kinematics starts from
        "plane": (_str(("xy", "xz", "yz")), None),  # the base plane of a 2-axis path ("xz")
        "manipulability_min": (_POS, 1e-3),
        "null_kp": (_NONNEG, None), "null_kd": (_NONNEG, None),  # the null-space term
        "coulomb_velocity": (_POS, None),
    },
}

# Where a linear plant starts (the emulated plant's PLANT.toml x0 and the predicted
# trajectory alike): at rest on the reference's first point, at the origin, or at x0.
for _kind in LINEAR_KINDS:
    PLANT_KEYS[_kind]["start"] = (_str(STARTS), None)
    PLANT_KEYS[_kind]["x0"] = (_state, None)


# [truth]: the emulated machine where it differs from the controller's model [plant] (any
# subset of the plant's keys) and, for a hydraulic joint, what the model (7)-(9) leaves out.
# Written into PLANT.toml (plant_config.plant_toml) with plant.model_mismatch = true.
TRUTH_EXTRA_KEYS: dict[str, Schema] = {
    "hydraulic": {
        "dead_time": (_int(0, 2), None),            # ticks of pure delay of the valve signal
        "friction": (_NONNEG, None),                 # Coulomb friction, valve units
        "friction_velocity": (_POS, None),           # rad/s, its regularisation
        "omega_2": (_POS, None),                     # rad/s, unmodelled second resonance
        "zeta_2": (_POS, None),                      # its damping
    },
}


def truth_keys(kind: str) -> Schema:
    """The keys [truth] takes for a plant kind: the [plant] keys and the mismatch keys, each
    optional (an absent key: the machine is the model there)."""
    own = {k: (check, None) for k, (check, _) in PLANT_KEYS[kind].items()
           if k not in ("elbow", "start", "x0")}  # where the machine starts is the job's
    return {**own, **TRUTH_EXTRA_KEYS.get(kind, {})}


def parse_truth(path: Path, raw: Any, kind: str) -> dict[str, Any]:
    """The given [truth] keys, checked; {} when the section is absent."""
    if kind == "urdf":  # the emulated arm is the job's own URDF: no second machine to describe
        raise InputError(f"{path}: [truth]: not for plant.kind = \"urdf\" (the emulated arm is "
                         "the URDF's; give the other arm its own URDF job)")
    body = _section(path, "truth", raw, truth_keys(kind))
    out = {k: v for k, v in body.items() if k in raw}
    if "zeta_2" in out and "omega_2" not in out:
        raise InputError(f"{path}: truth.zeta_2: needs truth.omega_2 (the second resonance)")
    if "friction_velocity" in out and "friction" not in out:
        raise InputError(f"{path}: truth.friction_velocity: needs truth.friction")
    return out


def _or_inf(check: Callable[[Any], float]) -> Callable[[Any], float]:
    def check_inf(v: Any) -> float:
        if isinstance(v, float) and math.isinf(v) and v > 0:
            return v
        return check(v)
    return check_inf


def _hardware_keys() -> Schema:
    """The emulated hardware and controller options, written into PLANT.toml: each key takes
    its range and default from the PLANT.toml key it maps to (plant_config.HARDWARE_MAP, from
    the runtime's schema); valve_asymmetry is the job's own."""
    from lqtrack.job.plant_config import hardware_specs

    out: Schema = {}
    for key, spec in hardware_specs().items():
        check: Callable[[Any], Any]
        if spec.type == "boolean":
            check = _bool
        elif spec.type == "string":
            check = _str(spec.choices)
        elif spec.type == "integer":
            check = _int(int(spec.lo), min(int(spec.hi), 2**63 - 1))
        else:
            check = _num(spec.lo if math.isfinite(spec.lo) else None,
                         spec.hi if math.isfinite(spec.hi) else None,
                         lo_open=spec.lo_open, hi_open=spec.hi_open)
            if spec.allow_inf and math.isinf(spec.hi):
                check = _or_inf(check)
        out[key] = (check, spec.default)
    # one-sided valve imperfection: flow gain K(1+a) for v > 0, K for v < 0 (plant_config)
    out["valve_asymmetry"] = (_num(-0.5, 0.5), 0.0)
    return out


HARDWARE_KEYS: Schema = _hardware_keys()

REFERENCE_KEYS: dict[str, Schema] = {
    "sawtooth": {
        "amplitude": (_POS, _REQUIRED), "velocity": (_POS, _REQUIRED),
        "periods": (_int(1, 10000), _REQUIRED), "t_start": (_NONNEG, 1.0),
        "offset": (_ANY, 0.0),
        "t_end": (_POS, None),
    },
    "polyline": {
        "waypoints": (_points(1, 8, 2), _REQUIRED), "speed": (_POS, _REQUIRED),
        "dwell": (_NONNEG, 0.0), "t_start": (_NONNEG, 0.0), "t_end": (_POS, None),
    },
    "line_arc": {  # angles in degrees
        "start": (_pair(_ANY), [0.0, 0.0]), "heading": (_num(-360.0, 360.0), 0.0),
        "first": (_POS, 0.5), "corner": (_num(-179.0, 179.0), 90.0), "second": (_POS, 0.5),
        "R": (_POS, 0.5), "arc": (_nonzero(_num(-359.0, 359.0)), 90.0), "third": (_NONNEG, 0.5),
        "speed": (_POS, 1.0), "t_start": (_NONNEG, 1.0), "t_end": (_POS, None),
    },
    "csv": {"path": (_str(), _REQUIRED)},
}

WEIGHT_KEYS: Schema = {"Q": (_NONNEG, None), "P": (_POS, None), "S": (_NONNEG, None)}
SERVO_KEYS: Schema = {"bandwidth": (_POS, _REQUIRED)}


def _q_windows(v: Any) -> list[list[float]]:
    """Q(t) windows [[t_a, t_b, factor, ramp], ...] in controller time (docs/job-format.md)."""
    if not isinstance(v, list):
        raise _Bad(f"an array of windows [[t_a, t_b, factor, ramp], ...], got {v!r}")
    out = []
    for i, w in enumerate(v):
        if not isinstance(w, list) or len(w) != 4:
            raise _Bad(f"window {i} to be [t_a, t_b, factor, ramp], got {w!r}")
        try:
            a, b, f, ramp = _ANY(w[0]), _ANY(w[1]), _POS(w[2]), _NONNEG(w[3])
        except _Bad as exc:
            raise _Bad(f"window {i}: {exc}") from None
        if b < a:
            raise _Bad(f"window {i}: t_b >= t_a, got [{a:g}, {b:g}]")
        out.append([a, b, f, ramp])
    return out


RUN_KEYS: Schema = {
    "name": (_str(pattern=_NAME), _REQUIRED),
    "law": (_str(LAWS), _REQUIRED),
    "title": (_str(), ""),
    "label": (_str(), ""),   # short name in legends (default: the run name)
    "Kp": (_POS, None),
    "Q": (_NONNEG, None), "P": (_POS, None), "S": (_NONNEG, None),
    "method": (_str(("continuous", "discrete")), "discrete"),
    "horizon": (_str(("finite", "infinite")), "infinite"),
    "blend": (_POS, None),
    "feedforward": (_str(("velocity", "velocity_accel")), "velocity_accel"),
    "Q_windows": (_q_windows, None),  # Q(t): the per-corner windows of a design
}

# [run.estimator]: the card rate and the noise model the steady-state Kalman filter is designed
# for (lqtrack.solution.estimator). A P-servo law with it becomes p_estimated; lq_estimated
# always has one (these defaults when the table is absent).
ESTIMATOR_KEYS: Schema = {
    "rate": (_num(1.0, 1e6), 1000.0),           # Hz, card and filter rate
    "process_noise": (_POS, None),              # sigma_w, valve units per card sample
    "measurement_noise": (_POS, None),          # sigma_v, output units
}
# Laws whose tables carry the full model's n states (p, p_velff: h = 0), as the filter needs;
# lq_simplified's are the single integrator's one state.
ESTIMATOR_LAWS = ("p", "p_velff", "lq_full", "lq_estimated")


def _axis_values(v: Any) -> list[float]:
    """A limit: one number > 0 for every axis, or an array of one per axis."""
    items = v if isinstance(v, list) else [v]
    if not 1 <= len(items) <= 8:
        raise _Bad(f"a number > 0 or an array of 1..8 of them (one per axis), got {v!r}")
    return [_POS(x) for x in items]


def _windows(v: Any) -> list[list[float]]:
    """Time-scaling windows [[tau_a, tau_b, rate, ramp], ...] (docs/job-format.md)."""
    if not isinstance(v, list):
        raise _Bad(f"an array of windows [[tau_a, tau_b, rate, ramp], ...], got {v!r}")
    out = []
    for i, w in enumerate(v):
        if not isinstance(w, list) or len(w) != 4:
            raise _Bad(f"window {i} to be [tau_a, tau_b, rate, ramp], got {w!r}")
        try:
            a, b = _ANY(w[0]), _ANY(w[1])
            rate, ramp = _num(0.0, 1.0, lo_open=True)(w[2]), _POS(w[3])
        except _Bad as exc:
            raise _Bad(f"window {i}: {exc}") from None
        if b < a:
            raise _Bad(f"window {i}: tau_b >= tau_a, got [{a:g}, {b:g}]")
        out.append([a, b, rate, ramp])
    return out


def _corner_tolerance(v: Any) -> list[float] | dict[int, float]:
    """Per-corner tolerances: an array with one per corner of the reference, or a table keyed
    by corner index ({ 2 = 0.005 }); corners not named keep `tolerance`."""
    if isinstance(v, list):
        items = list(enumerate(v))
    elif isinstance(v, dict):
        items = []
        for k, x in v.items():
            if not k.isdigit():
                raise _Bad(f"corner indices 0, 1, ... as keys, got {k!r}")
            items.append((int(k), x))
    else:
        raise _Bad(f"an array of one tolerance per corner, or a table {{ index = tolerance }}, "
                   f"got {v!r}")
    out = {}
    for i, x in items:
        try:
            out[i] = _POS(x)
        except _Bad as exc:
            raise _Bad(f"corner {i}: {exc}") from None
    return list(out.values()) if isinstance(v, list) else dict(sorted(out.items()))


# [design]: the job is designed to these requirements whenever it is generated (lqtrack.design)
DESIGN_KEYS: Schema = {
    "run": (_str(pattern=_NAME), None),   # the run designed (default: the first designable)
    "tolerance": (_POS, _REQUIRED),       # largest deviation from the path, output units
    "corner_tolerance": (_corner_tolerance, None),  # per corner, where tighter or looser
    "u_max": (_axis_values, None),        # default: the tightest configured hardware limit
    "v_max": (_axis_values, None),        # of the output, per axis
    "a_max": (_axis_values, None),
    "timing": (_str(("slow_where_needed", "keep")), "slow_where_needed"),
    "margin": (_num(0.0, 0.5, hi_open=True), 0.05),  # on the limits
    # the limit on u by time scaling (§3), or by the constrained optimum, the timing kept (§4)
    "limits": (_str(("time_scaling", "constrained")), "time_scaling"),
}
# [time_scaling]: the path parameter of the reference slowed in windows (written by design)
TIME_SCALING_KEYS: Schema = {"windows": (_windows, _REQUIRED)}
# [constrained]: the run whose tables are the constrained optimum |u| <= u_max (law 7; written
# by design with limits = "constrained")
CONSTRAINED_KEYS: Schema = {"run": (_str(pattern=_NAME), _REQUIRED),
                            "u_max": (_axis_values, _REQUIRED)}


@dataclass(frozen=True)
class RunSpec:
    """One control law on the job's reference: becomes one table file and one run log."""

    name: str
    law: str
    title: str
    label: str
    Kp: float | None
    Q: float | None
    P: float | None
    S: float | None
    method: str
    horizon: str
    blend: float | None
    feedforward: str
    hardware: dict[str, Any]
    # [run.estimator] with defaults filled in; None without one (law lq_estimated: always set)
    estimator: dict[str, Any] | None = None
    Q_windows: list[list[float]] | None = None  # Q(t) = Q prod factor^bump (lqtrack.design)


@dataclass(frozen=True)
class Job:
    """A validated job file. Sections are plain dicts with every default filled in."""

    path: Path
    name: str
    description: str
    T: float
    duration: float | None
    unit: str
    u_unit: str
    max_table_mb: float
    plant: dict[str, Any]
    hardware: dict[str, Any]
    reference: dict[str, Any]
    weights: dict[str, Any]
    servo: dict[str, Any] | None
    runs: tuple[RunSpec, ...]
    hash: str = field(repr=False)
    run_hashes: dict[str, str] = field(repr=False, default_factory=dict)
    design: dict[str, Any] | None = None        # [design], when given
    time_scaling: dict[str, Any] | None = None  # [time_scaling], when given
    constrained: dict[str, Any] | None = None   # [constrained], when given
    truth: dict[str, Any] = field(default_factory=dict)  # [truth]: the machine, where not [plant]
    chunk_samples: int = 1 << 16
    sweep: dict[str, Any] | None = None  # [sweep], the keys given: `lqtrack sweep`'s defaults

    def run(self, name: str) -> RunSpec:
        for r in self.runs:
            if r.name == name:
                return r
        names = [r.name for r in self.runs]
        raise InputError(f"{self.path}: no [[run]] named {name!r}{did_you_mean(name, names)} "
                         f"(have {', '.join(names)})")

    def run_hash(self, run: RunSpec) -> str:
        """The run hash of `run` (see run_hash): what its table and log were made from."""
        return self.run_hashes[run.name]

    def run_hardware(self, run: RunSpec) -> dict[str, Any]:
        """The [hardware] section with the run's own [run.hardware] overrides applied."""
        return {**self.hardware, **run.hardware}

    def csv_path(self) -> Path | None:
        if self.reference["kind"] != "csv":
            return None
        p = Path(self.reference["path"])
        return p if p.is_absolute() else (self.path.parent / p)


def _section(path: Path, where: str, raw: Any, schema: Schema,
             extra: tuple[str, ...] = ()) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise InputError(f"{path}: [{where}] must be a table, got {type(raw).__name__}")
    for key in raw:
        if key not in schema and key not in extra:
            valid = sorted([*schema, *extra])
            known = f"known: {', '.join(valid)}" if valid else "this section takes no keys"
            raise InputError(f"{path}: {where}.{key}: unknown key{did_you_mean(key, valid)} "
                             f"({known})")
    out: dict[str, Any] = {}
    for key, (check, default) in schema.items():
        if key not in raw:
            if default is _REQUIRED:
                raise InputError(f"{path}: {where}.{key}: required key missing")
            out[key] = default
            continue
        try:
            out[key] = check(raw[key])
        except _Bad as exc:
            raise InputError(f"{path}: {where}.{key}: expected {exc}") from None
    return out


def _kind_section(path: Path, where: str, raw: Any, kind_key: str,
                  schemas: dict[str, Schema]) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise InputError(f"{path}: [{where}] must be a table")
    if kind_key not in raw:
        raise InputError(f"{path}: {where}.{kind_key}: required key missing "
                         f"(one of {', '.join(schemas)})")
    try:
        kind = _str(tuple(schemas))(raw[kind_key])
    except _Bad as exc:
        raise InputError(f"{path}: {where}.{kind_key}: expected {exc}") from None
    body = _section(path, where, {k: v for k, v in raw.items() if k != kind_key}, schemas[kind])
    return {kind_key: kind, **body}


def parse_job(data: dict[str, Any], path: Path) -> Job:
    """Validate parsed TOML `data` (from `path`, used in messages and for relative paths)."""
    if "sweep" in data:  # `lqtrack sweep`'s defaults: no run depends on them, nor the hash
        from lqtrack.job.sweep_section import with_sweep

        return with_sweep(data, path, parse_job)
    top = {"job", "plant", "hardware", "reference", "weights", "servo", "run", "truth"}
    top |= {"design", "time_scaling", "constrained"}
    for key in data:
        if key not in top:
            raise InputError(f"{path}: [{key}]: unknown section{did_you_mean(key, sorted(top))} "
                             f"(known: {', '.join(sorted(top))})")
    for req in ("job", "plant", "reference", "run"):
        if req not in data:
            raise InputError(f"{path}: [{req}]: required section missing")
    job = _section(path, "job", data["job"], JOB_KEYS)
    plant = _kind_section(path, "plant", data["plant"], "kind", PLANT_KEYS)
    _arm_defaults(plant)
    _linear_plant(path, plant)
    _urdf_plant(path, plant)
    truth = parse_truth(path, data["truth"], plant["kind"]) if "truth" in data else {}
    hardware = _section(path, "hardware", data.get("hardware", {}), HARDWARE_KEYS)
    _hardware_fits(path, "hardware", data.get("hardware", {}), plant["kind"])
    reference = _kind_section(path, "reference", data["reference"], "kind", REFERENCE_KEYS)
    weights = _section(path, "weights", data.get("weights", {}), WEIGHT_KEYS)
    servo = _section(path, "servo", data["servo"], SERVO_KEYS) if "servo" in data else None

    raw_runs = data["run"]
    if not isinstance(raw_runs, list) or not raw_runs:
        raise InputError(f"{path}: [[run]]: expected at least one [[run]] table")
    runs: list[RunSpec] = []
    for i, rr in enumerate(raw_runs):
        where = f"run[{i}]"
        if not isinstance(rr, dict):
            raise InputError(f"{path}: {where}: expected a table")
        body = _section(path, where, rr, RUN_KEYS, extra=("hardware", "estimator"))
        hw = _section(path, f"{where}.hardware", rr.get("hardware", {}), HARDWARE_KEYS)
        hw = {k: v for k, v in hw.items() if k in rr.get("hardware", {})}  # overrides only
        _hardware_fits(path, f"{where}.hardware", hw, plant["kind"])
        est = None
        if "estimator" in rr or body["law"] == "lq_estimated":
            est = _section(path, f"{where}.estimator", rr.get("estimator", {}), ESTIMATOR_KEYS)
        spec = RunSpec(hardware=hw, estimator=est, **body)
        if spec.Q_windows is not None and spec.law not in ("lq", "computed_torque"):
            raise InputError(f"{path}: {where}.Q_windows: a time-varying Q needs law 'lq' or "
                             f"'computed_torque' (a full-state LQ gain), got {spec.law!r}")
        # with [design] the design chooses Kp: neither Kp nor [servo] is needed
        _check_run(path, where, spec, plant, servo if "design" not in data else (servo or {}))
        if est is not None and spec.law != "lq_estimated":
            steps = est["rate"] * job["T"]  # card samples per control period
            if abs(steps - round(steps)) > 1e-9 * steps or not 1 <= round(steps) <= 1000:
                raise InputError(f"{path}: {where}.estimator.rate: expected an integer "
                                 f"multiple (1..1000) of 1 / job.T = {1 / job['T']:g} Hz, got "
                                 f"{est['rate']:g}")
        merged = {**hardware, **hw}
        if merged["dac_bits"] and merged["dac_limit"] is None:
            raise InputError(f"{path}: {where}: hardware.dac_bits = {merged['dac_bits']} needs "
                             "hardware.dac_limit (a finite D/A range)")
        check_hardware(path, where, merged)
        if any(r.name == spec.name for r in runs):
            raise InputError(f"{path}: {where}.name: duplicate run name {spec.name!r}")
        runs.append(spec)

    design = _section(path, "design", data["design"], DESIGN_KEYS) if "design" in data else None
    scaling = (_section(path, "time_scaling", data["time_scaling"], TIME_SCALING_KEYS)
               if "time_scaling" in data else None)
    if design is not None and scaling is not None:
        raise InputError(f"{path}: [time_scaling]: a job with [design] has its timing chosen by "
                         "the design; remove one of the two sections")
    constrained = (_constrained(path, data["constrained"], runs)
                   if "constrained" in data else None)
    if design is not None and constrained is not None:
        raise InputError(f"{path}: [constrained]: a job with [design] has its limits chosen by "
                         "the design; remove one of the two sections")
    csv_bytes = b""
    if reference["kind"] == "csv":
        p = Path(reference["path"])
        p = p if p.is_absolute() else path.parent / p
        try:
            csv_bytes = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{path}: reference.path: cannot read {p}: "
                             f"{exc.strerror or exc}") from None
    whole = {"job": job, "plant": plant, "hardware": hardware, "reference": reference,
             "weights": weights, "servo": servo, "runs": [_hashed(r.__dict__) for r in runs]}
    urdf_sha = None
    if plant["kind"] == "urdf":  # the arm's file, as a CSV reference's bytes
        from lqtrack.job.urdf_job import urdf_sha256

        urdf_sha = whole["urdf_sha256"] = urdf_sha256(path, plant)
    # only when given: the hashes of jobs without them stay as they were
    for key, value in (("design", design), ("time_scaling", scaling),
                       ("constrained", constrained)):
        if value is not None:
            whole[key] = value
    if truth:
        whole["truth"] = truth
    canon = json.dumps(whole, sort_keys=True)
    digest = hashlib.sha256(canon.encode() + hashlib.sha256(csv_bytes).digest()).hexdigest()
    arm = plant["kind"] == "two_link_arm"
    unit = job["unit"] or ("m" if arm else "rad")
    u_unit = job["u_unit"] or ("m/s²" if arm else "valve units"
                               if plant["kind"] == "hydraulic" else "")
    # [job] as the run uses it: not `description`; the units with their defaults applied
    depends = {"job": {"name": job["name"], "T": job["T"], "duration": job["duration"],
                       "unit": unit, "u_unit": u_unit},
               "plant": plant, "reference": reference, "weights": weights, "servo": servo,
               "csv_sha256": (hashlib.sha256(csv_bytes).hexdigest()
                              if reference["kind"] == "csv" else None)}
    if urdf_sha is not None:
        depends["urdf_sha256"] = urdf_sha
    for key, value in (("design", design), ("time_scaling", scaling),
                       ("constrained", constrained)):
        if value is not None:  # what the run's reference and weights are made from
            depends[key] = value
    if truth:  # what the run's log depends on, not its tables
        depends["truth"] = truth
    run_hashes = {r.name: run_hash(depends, r, {**hardware, **r.hardware}) for r in runs}
    return Job(path=path, name=job["name"], description=job["description"], T=job["T"],
               duration=job["duration"], unit=unit, u_unit=u_unit,
               max_table_mb=job["max_table_mb"], plant=plant,
               hardware=hardware, reference=reference, weights=weights, servo=servo,
               runs=tuple(runs), hash=digest, run_hashes=run_hashes, design=design,
               time_scaling=scaling, constrained=constrained, truth=truth,
               chunk_samples=job["chunk_samples"])


def _constrained(path: Path, raw: Any, runs: list[RunSpec]) -> dict[str, Any]:
    """[constrained]: its run must be a discrete full-state LQ run (the QP is that law's)."""
    sec = _section(path, "constrained", raw, CONSTRAINED_KEYS)
    names = [r.name for r in runs]
    if sec["run"] not in names:
        raise InputError(f"{path}: constrained.run: no [[run]] named {sec['run']!r}"
                         f"{did_you_mean(sec['run'], names)} (have {', '.join(names)})")
    run = runs[names.index(sec["run"])]
    if run.law != "lq" or run.method != "discrete" or run.estimator is not None:
        raise InputError(f"{path}: constrained.run: run {run.name!r} has law {run.law!r}, method "
                         f"{run.method!r}: the constrained optimum needs law 'lq' with method "
                         "'discrete' (the ZOH plant's LQ tracker) and no [run.estimator]")
    return sec


def _hashed(run: dict[str, Any]) -> dict[str, Any]:
    """A run's keys as the hashes see them: a run without [run.estimator] hashes as it did
    before that key existed."""
    return {k: v for k, v in run.items()
            if not (k in ("estimator", "Q_windows") and v is None)}


def run_hash(depends: dict[str, Any], run: RunSpec, hardware: dict[str, Any]) -> str:
    """SHA-256 of what one run depends on, as canonical JSON of the validated values (defaults
    filled in, so comments, key order, number spelling and the other [[run]]s do not change it):
    `depends` (the [job] keys a run uses, [plant], [reference], the SHA-256 of a CSV reference's
    bytes, [weights], [servo]), the run's own section, and its [hardware] with the run's
    overrides applied. docs/job-format.md defines it for users."""
    own = _hashed({k: v for k, v in run.__dict__.items() if k != "hardware"})
    # an unlimited hardware limit (inf) is written Infinity: the text is hashed, never parsed
    canon = json.dumps({**depends, "run": own, "hardware": hardware}, sort_keys=True,
                       ensure_ascii=True, allow_nan=True, separators=(",", ":"))
    return hashlib.sha256(b"lqtrack run hash 1\n" + canon.encode("ascii")).hexdigest()


def check_made_for(job: Job, run: RunSpec, recorded: Any, what: Path | str, why: str,
                   fix: str) -> None:
    """Refuse `what` (a table or a log made for `run`) unless the run hash it records is the
    run's hash in `job` now. `why` says what changed ("the job changed since the run"), `fix`
    what to do about it."""
    now = job.run_hash(run)
    if recorded == now:
        return
    if not isinstance(recorded, str) or not recorded:
        raise InputError(f"{what}: records no run hash for run {run.name!r} of {job.path} (made "
                         f"before lqtrack recorded one, or not from this job): {fix}")
    raise InputError(f"{what}: made for run {run.name!r} with run hash {recorded[:12]}, but in "
                     f"{job.path} that run now hashes to {now[:12]} ({why}): {fix}")


_HARDWARE_FOR = {"valve_limit": ("hydraulic",), "valve_asymmetry": ("hydraulic",),
                 "torque_limit": ("two_link_arm", "urdf"),
                 "sub_rate": ("two_link_arm", "urdf")}


def _hardware_fits(path: Path, where: str, given: dict[str, Any], kind: str) -> None:
    for key in given:
        if key in _HARDWARE_FOR and kind not in _HARDWARE_FOR[key]:
            raise InputError(f"{path}: {where}.{key}: only for plant.kind = "
                             f"{' or '.join(_HARDWARE_FOR[key])}, this plant is {kind!r}")


def _arm_defaults(plant: dict[str, Any]) -> None:
    """Uniform slender links unless told otherwise: lc = l/2, I = m l^2 / 12."""
    if plant["kind"] != "two_link_arm":
        return
    for i in ("1", "2"):
        if plant["lc" + i] is None:
            plant["lc" + i] = plant["l" + i] / 2
        if plant["I" + i] is None:
            plant["I" + i] = plant["m" + i] * plant["l" + i] ** 2 / 12


def _urdf_plant(path: Path, plant: dict[str, Any]) -> None:
    """kind urdf: exactly one of urdf and robot (the arm itself is read where it is used)."""
    if plant["kind"] != "urdf":
        return
    if (plant["urdf"] is None) == (plant["robot"] is None):
        raise InputError(f"{path}: plant.urdf: give exactly one of plant.urdf = PATH and "
                         "plant.robot = \"ur5\" or \"panda\"")


def plant_states(plant: dict[str, Any]) -> int:
    """n, the states per axis of a validated linear [plant]."""
    if plant["kind"] == "lti":
        return len(plant["A"])
    return {"hydraulic": 3, "single_integrator": 1, "double_integrator": 2}[plant["kind"]]


def _linear_plant(path: Path, plant: dict[str, Any]) -> None:
    """`lti`: the matrices through the API's own checks (lqtrack.model.plants), the message
    naming the key; then the runtime's limits. `start` / `x0`: one or the other, x0 of n."""
    kind = plant["kind"]
    if kind not in LINEAR_KINDS:
        return
    if kind == "lti":
        from lqtrack.model.plants import lti

        try:
            model = lti(plant["A"], plant["B"], plant["D"])
        except InputError as exc:
            m = re.search(r"\b([ABD]) must", str(exc))
            key = m.group(1) if m else "A"
            why = str(exc).split(": ", 1)[-1]
            raise InputError(f"{path}: plant.{key}: {why}") from None
        from lqtrack.tables import MAX_STATES

        if model.n > MAX_STATES:
            raise InputError(f"{path}: plant.A: {model.n} states, expected at most {MAX_STATES} "
                             "(the controller's limit)")
        if model.m != 1:
            raise InputError(f"{path}: plant.B: {model.m} columns, expected 1 (one input per "
                             "axis in a job; lqtrack.solve takes any m)")
        if model.p != 1:
            raise InputError(f"{path}: plant.D: {model.p} rows, expected 1 (one output per axis: "
                             "each reference coordinate is an axis; lqtrack.solve takes any p)")
    if plant["x0"] is not None and plant["start"] is not None:
        raise InputError(f"{path}: plant.x0: give plant.x0 or plant.start, not both "
                         f"(start = {plant['start']!r})")
    if plant["x0"] is None and plant["start"] is None:
        plant["start"] = "on_reference"
    x0 = plant["x0"]
    if x0 is not None:
        n = plant_states(plant)
        rows = x0 if isinstance(x0[0], list) else [x0]
        for row in rows:
            if len(row) != n:
                raise InputError(f"{path}: plant.x0: expected {n} numbers (the states of "
                                 f"plant.kind = {kind!r}) per axis, got {len(row)}")


_LAW_PLANTS = {
    "p": ("hydraulic", "single_integrator"),
    "p_velff": ("hydraulic", "single_integrator"),
    "lq_simplified": ("hydraulic", "single_integrator"),
    "lq_full": ("hydraulic", "single_integrator", "double_integrator"),
    "lq": ("hydraulic", "single_integrator", "double_integrator", "lti"),
    "computed_torque": ("two_link_arm", "urdf"),
    "two_step": ("hydraulic", "single_integrator", "two_link_arm"),
    "lq_estimated": ("hydraulic", "single_integrator", "double_integrator"),
}


def _check_run(path: Path, where: str, run: RunSpec, plant: dict[str, Any],
               servo: dict[str, Any] | None) -> None:
    model = plant["kind"]
    if model not in _LAW_PLANTS[run.law]:
        raise InputError(f"{path}: {where}.law: {run.law!r} needs plant.kind in "
                         f"{', '.join(_LAW_PLANTS[run.law])}, got {model!r}")
    needs_kp = run.law in ("p", "p_velff", "lq_simplified", "lq_full") or (
        run.law == "two_step" and model != "two_link_arm")
    if needs_kp and run.Kp is None and servo is None:
        raise InputError(f"{path}: {where}.Kp: law {run.law!r} needs Kp or [servo] bandwidth")
    if run.law == "two_step" and run.blend is None:
        raise InputError(f"{path}: {where}.blend: law 'two_step' needs the corner blend time, s")
    if run.law != "two_step" and run.blend is not None:
        raise InputError(f"{path}: {where}.blend: only law 'two_step' takes a blend time")
    if run.estimator is not None:
        if run.law not in ESTIMATOR_LAWS:
            raise InputError(f"{path}: {where}.estimator: law {run.law!r} takes no estimator "
                             f"(laws {', '.join(ESTIMATOR_LAWS)} do)")


def load_job(path: str | Path) -> Job:
    """Read and validate a job file; raises InputError naming the file and key on bad input."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read job file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")  # a BOM, as editors on Windows write it, is not TOML
    except UnicodeDecodeError:
        raise InputError(f"{p}: job file is not UTF-8 text") from None
    refuse_lone_cr(p, text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: {_toml_error(str(exc), text)}") from None
    except RecursionError:
        raise InputError(f"{p}: invalid TOML: arrays or tables nested too deeply") from None
    except ValueError:  # an integer literal past Python's 4300-digit conversion limit
        raise InputError(f"{p}: invalid TOML: an integer of more than 4300 digits") from None
    return parse_job(data, p)


_TOML_AT = re.compile(r"^(.*) \((?:at line (\d+), column (\d+)|at end of document)\)$", re.S)


def _toml_error(msg: str, text: str) -> str:
    """tomllib's message with the position first: "line 3, column 5: invalid TOML: ..."."""
    m = _TOML_AT.match(msg)
    if m is None:
        return f"invalid TOML: {msg}"
    if m.group(2) is None:  # at the end: the position after the last character
        line = text.count("\n") + 1
        column = len(text) - (text.rfind("\n") + 1) + 1
    else:
        line, column = int(m.group(2)), int(m.group(3))
    return f"line {line}, column {column}: invalid TOML: {m.group(1)}"


def control_period(job: Job, run: RunSpec) -> float:
    """The run's table period: 1 / estimator rate for lq_estimated (the law runs at the card
    rate), else job.T."""
    if run.law == "lq_estimated" and run.estimator is not None:
        return 1.0 / run.estimator["rate"]
    return job.T


def servo_gain(job: Job, run: RunSpec) -> float:
    """Kp of the P loop (44): the run's Kp, else [servo] bandwidth K*Kp divided by K."""
    if run.Kp is not None:
        return run.Kp
    if job.servo is None:
        raise InputError(f"{job.path}: run {run.name!r}: no Kp and no [servo] bandwidth")
    K = job.plant.get("K", 1.0)
    return job.servo["bandwidth"] / K
