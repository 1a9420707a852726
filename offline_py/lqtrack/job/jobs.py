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
PLANT_KINDS = ("hydraulic", "single_integrator", "double_integrator", "two_link_arm")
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
}

PLANT_KEYS: dict[str, Schema] = {
    "hydraulic": {
        "omega_h": (_POS, _REQUIRED), "zeta": (_num(0.0, 2.0, lo_open=True), _REQUIRED),
        "K": (_POS, _REQUIRED),
    },
    "single_integrator": {"K": (_POS, 1.0)},
    "double_integrator": {},
    "two_link_arm": {
        "l1": (_POS, _REQUIRED), "l2": (_POS, _REQUIRED), "m1": (_POS, _REQUIRED),
        "m2": (_POS, _REQUIRED), "lc1": (_POS, None), "lc2": (_POS, None),
        "I1": (_NONNEG, None), "I2": (_NONNEG, None), "g": (_NONNEG, 9.81),
        "viscous": (_pair(_NONNEG), [0.0, 0.0]), "coulomb": (_pair(_NONNEG), [0.0, 0.0]),
        "payload": (_NONNEG, 0.0),
        "coulomb_velocity": (_POS, None),  # rad/s: Coulomb friction as c tanh(q'/this)
        "elbow": (_str(("positive", "negative")), "positive"),  # sign of q2 on the path
    },
}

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
    top = {"job", "plant", "hardware", "reference", "weights", "servo", "run"}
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
        _check_run(path, where, spec, plant, servo)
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

    csv_bytes = b""
    if reference["kind"] == "csv":
        p = Path(reference["path"])
        p = p if p.is_absolute() else path.parent / p
        try:
            csv_bytes = p.read_bytes()
        except OSError as exc:
            raise InputError(f"{path}: reference.path: cannot read {p}: "
                             f"{exc.strerror or exc}") from None
    canon = json.dumps({"job": job, "plant": plant, "hardware": hardware, "reference": reference,
                        "weights": weights, "servo": servo,
                        "runs": [_hashed(r.__dict__) for r in runs]}, sort_keys=True)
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
    run_hashes = {r.name: run_hash(depends, r, {**hardware, **r.hardware}) for r in runs}
    return Job(path=path, name=job["name"], description=job["description"], T=job["T"],
               duration=job["duration"], unit=unit, u_unit=u_unit,
               max_table_mb=job["max_table_mb"], plant=plant,
               hardware=hardware, reference=reference, weights=weights, servo=servo,
               runs=tuple(runs), hash=digest, run_hashes=run_hashes)


def _hashed(run: dict[str, Any]) -> dict[str, Any]:
    """A run's keys as the hashes see them: a run without [run.estimator] hashes as it did
    before that key existed."""
    return {k: v for k, v in run.items() if not (k == "estimator" and v is None)}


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
                 "torque_limit": ("two_link_arm",), "sub_rate": ("two_link_arm",)}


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


_LAW_PLANTS = {
    "p": ("hydraulic", "single_integrator"),
    "p_velff": ("hydraulic", "single_integrator"),
    "lq_simplified": ("hydraulic", "single_integrator"),
    "lq_full": ("hydraulic", "single_integrator", "double_integrator"),
    "lq": ("hydraulic", "single_integrator", "double_integrator"),
    "computed_torque": ("two_link_arm",),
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
