"""PLANT.toml for one run of a job: the emulated hardware and the controller options
(docs/runtime-config.md has the keys), written from the job's [plant] and [hardware] sections.

The PLANT.toml keys are the runtime's schema (``_runtime.plant_schema()``, one table in
cpp/host/src/plant_schema.cpp): the job's [hardware] keys take their range and default from the
key each maps to (HARDWARE_MAP), and docs/runtime-config.md's key tables are rendered from it
(:func:`render_doc`). :func:`plant_model` is the canonical plant-model text recorded in tables.
"""

from __future__ import annotations

import functools
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lqtrack import _runtime
from lqtrack.errors import InputError

if TYPE_CHECKING:
    from lqtrack.job.jobs import Job, RunSpec

# Job [hardware] key -> the PLANT.toml key (section.name) it writes and takes its range and
# default from. valve_asymmetry is the job's own (a one-sided imperfection, written as the
# runtime's K and asymmetry by valve_gains).
HARDWARE_MAP = {
    "valve_limit": "plant.v_max",
    "torque_limit": "plant.tau_max",
    "sub_rate": "plant.sub_rate",
    "output_limit": "controller.u_max",
    "delay": "controller.delay",
    "at_end": "controller.at_end",
    "dac_limit": "card.dac_max",      # dac_min = -dac_limit
    "dac_bits": "card.dac_bits",
    "quantization": "card.adc_quantum",
    "noise_std": "card.noise_std",
    "seed": "card.seed",
    "disturbance_std": "card.disturbance_std",
}
# [truth] keys of a hydraulic joint beyond (7)-(9), written as the PLANT.toml keys of that name.
TRUTH_PLANT_KEYS = ("dead_time", "friction", "friction_velocity", "omega_2", "zeta_2")
# Limits a job leaves unset (None) by default: the PLANT.toml then has no such key (no limit).
_LIMITS = ("valve_limit", "torque_limit", "output_limit", "dac_limit")


@dataclass(frozen=True)
class HardwareSpec:
    """A job [hardware] key as the runtime's schema defines the PLANT.toml key it maps to."""

    target: str
    type: str                  # "number", "integer", "boolean", "string"
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    allow_inf: bool
    choices: tuple[str, ...]
    default: Any


@functools.cache
def schema() -> tuple[dict[str, Any], ...]:
    """Every PLANT.toml key (the runtime's schema rows)."""
    return tuple(_runtime.plant_schema())


def schema_key(target: str) -> dict[str, Any]:
    section, _, name = target.rpartition(".")
    for row in schema():
        if row["section"] == section and row["name"] == name:
            return row
    raise KeyError(target)


def hardware_specs() -> dict[str, HardwareSpec]:
    """The job's [hardware] keys mapped onto the schema (jobs.py builds its checks from these)."""
    out = {}
    for key, target in HARDWARE_MAP.items():
        row = schema_key(target)
        lo, lo_open = row["lo"], row["lo_open"]
        if key == "dac_limit":  # the D/A range is [-dac_limit, dac_limit], 0 inside it
            lo, lo_open = 0.0, True
        out[key] = HardwareSpec(target, row["type"], lo, row["hi"], lo_open, row["hi_open"],
                                row["allow_inf"], tuple(row["choices"]),
                                None if key in _LIMITS else row["default"])
    return out


def _tiny(x: float) -> bool:
    """Non-zero but below the smallest normal double: a denormal."""
    return x != 0.0 and abs(x) < sys.float_info.min


def check_hardware(path: Path, where: str, hw: dict[str, Any]) -> None:
    """What the runtime derives from the merged [hardware] of one run must be finite and
    normal, as the C++ reader checks it (no NaN or Inf ever reaches the plant)."""
    limit, bits = hw["dac_limit"], hw["dac_bits"]
    if limit is not None and bits:
        step = 2.0 * limit / 2.0 ** bits
        if not math.isfinite(2.0 * limit) or not math.isfinite(step) or _tiny(step):
            raise InputError(
                f"{path}: {where}: hardware.dac_limit = {limit!r} with hardware.dac_bits = {bits}: "
                f"the D/A step 2 * dac_limit / 2^dac_bits = {step!r} is not a finite normal "
                f"number, expected dac_limit <= {sys.float_info.max / 2:.6g}")
    for key in ("quantization", "noise_std"):
        if _tiny(hw[key]):
            raise InputError(f"{path}: {where}: hardware.{key} = {hw[key]!r} is denormal, "
                             "expected 0 or a normal number")
    limit_ok = limit is None or math.isinf(limit)
    q = hw["quantization"]
    if q and not limit_ok and not math.isfinite(limit / q):
        raise InputError(f"{path}: {where}: hardware.quantization = {q!r}: dac_limit / "
                         "quantization overflows, expected a larger quantum")


def _g17(x: float) -> str:
    """x as C's printf("%.17g") prints it (Python's '%.17g' % x, format(x, ".17g"))."""
    return format(x, ".17g")


def plant_model(job: Job, run: RunSpec, *, axes: int) -> str:
    """The canonical plant-model text of the plant `run` of `job` is computed for (the tables'
    plant_model section; docs/runtime-config.md): the fields in a fixed order, numbers as
    "%.17g", the same text the runtime builds from the PLANT.toml that plant_toml writes."""
    from lqtrack.job.jobs import control_period

    hw = job.run_hardware(run)
    pl = job.plant
    kind = pl["kind"]
    if kind == "lti":
        return lti_model_text(pl["A"], pl["B"], pl["D"], axes=axes, T=job.T,
                              delay=bool(hw["delay"]))
    if kind == "urdf":
        from lqtrack.job.urdf_job import arm_of

        states = 2 * arm_of(job).nv
    else:
        states = {"hydraulic": 3, "single_integrator": 1, "double_integrator": 2,
                  "two_link_arm": 4}[kind]
    fields = [f"kind={kind}", f"axes={axes}", f"states={states}",
              f"T={_g17(control_period(job, run))}", f"delay={1 if hw['delay'] else 0}"]
    if kind == "hydraulic":
        fields += [f"K={_g17(pl['K'])}", f"omega_h={_g17(pl['omega_h'])}",
                   f"zeta={_g17(pl['zeta'])}"]
    elif kind == "single_integrator":
        fields.append(f"K={_g17(pl['K'])}")
    elif kind == "two_link_arm":
        fields += [f"{k}={_g17(pl[k])}" for k in ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1",
                                                   "I2", "g")]
    elif kind == "urdf":
        from lqtrack.job.urdf_job import plant_model_fields

        fields += plant_model_fields(job)
    return ";".join(fields)


def _model_field(name: str, values: Sequence[float]) -> str:
    """`name=v1,v2,...` as the runtime's add_field prints it: one number when all are equal."""
    vals = [float(v) for v in values]
    shown = vals[:1] if all(v == vals[0] for v in vals) else vals
    return f"{name}=" + ",".join(_g17(v) for v in shown)


def lti_model_text(A: Any, B: Any, D: Any, *, axes: int, T: float, delay: bool) -> str:
    """The plant-model text of `kind = "lti"` (every axis x' = A x + B u, y = D x): the
    matrices row-major after the common fields (docs/runtime-config.md)."""
    A_, B_, D_ = (np.asarray(M, dtype=np.float64) for M in (A, B, D))
    head = (f"kind=lti;axes={axes};states={A_.shape[0]};T={_g17(T)};"
            f"delay={1 if delay else 0}")
    return ";".join([head, *(_model_field(k, M.ravel()) for k, M in
                             (("A", A_), ("B", B_), ("D", D_)))])


def linear_x0_lines(x0: Any) -> list[str]:
    """The `x0 = ...` line of a linear plant's PLANT.toml: (n,) for every axis or (J, n)."""
    a = np.asarray(x0, dtype=np.float64)
    return [f"x0 = {_v(a.tolist())}"] if a.size and np.any(a != 0.0) else []


def _v(x: Any) -> str:
    """A TOML value: repr of floats round-trips exactly; inf as TOML's inf."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, Sequence):
        return "[" + ", ".join(_v(e) for e in x) + "]"
    raise TypeError(f"no TOML form for {x!r}")


def valve_gains(K: float, a: float) -> tuple[float, float]:
    """Runtime valve (K', a') for a one-sided imperfection: gain K(1+a) for v > 0, K for v < 0.

    The runtime's valve has gain K'(1+a') for v > 0 and K'(1-a') for v < 0, so
    a' = a / (2 + a) and K' = K / (1 - a').
    """
    a_rt = a / (2.0 + a)
    return K / (1.0 - a_rt), a_rt


def plant_toml(job: Job, run: RunSpec, *, axes: int, sense: str = "outputs",
               q0: Sequence[float] | None = None, x0: Any = None) -> str:
    """PLANT.toml text for `run` of `job` with `axes` axes; `sense` "outputs" (P laws) or
    "state" (full-state LQ laws); `q0` the arm's initial joint angles, `x0` a linear plant's
    initial state ((n,) or (axes, n); None or zeros: at rest at the origin)."""
    from lqtrack.job.jobs import control_period

    hw = job.run_hardware(run)
    truth = getattr(job, "truth", {})
    pl = {**job.plant, **truth}  # the emulated machine: [truth] where it differs from the model
    kind = pl["kind"]
    lines = [f"# {job.name} / {run.name}: written by lqtrack from {job.path.name}",
             f"# job hash {job.hash}", "", "[plant]", f"kind = {_v(kind)}"]
    if truth:  # the tables' model is not this machine: said explicitly, recorded in the log
        lines += [f"# [truth] {', '.join(sorted(truth))}: the machine is not the tables' model",
                  "model_mismatch = true"]
    if kind == "two_link_arm":
        for key in ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g", "viscous",
                    "coulomb", "payload"):
            lines.append(f"{key} = {_v(pl[key])}")
        if pl["coulomb_velocity"] is not None:
            lines.append(f"coulomb_velocity = {_v(pl['coulomb_velocity'])}")
        if hw["torque_limit"] is not None:
            lines.append(f"tau_max = {_v(hw['torque_limit'])}")
        lines.append(f"sub_rate = {_v(hw['sub_rate'])}")
        lines.append(f"q0 = {_v([float(q) for q in (q0 if q0 is not None else (0.0, 0.0))])}")
        lines.append("qd0 = [0.0, 0.0]")
    elif kind == "urdf":
        from lqtrack.job.urdf_job import plant_toml_lines

        lines += plant_toml_lines(job, hw, axes, q0)
    else:
        lines += [f"axes = {axes}", f"sense = {_v(sense)}"]
        if kind == "hydraulic":
            K, a = valve_gains(pl["K"], hw["valve_asymmetry"])
            lines += [f"omega_h = {_v(pl['omega_h'])}", f"zeta = {_v(pl['zeta'])}",
                      f"K = {_v(K)}", f"asymmetry = {_v(a)}"]
            if hw["valve_limit"] is not None:
                lines.append(f"v_max = {_v(hw['valve_limit'])}")
            lines += [f"{key} = {_v(pl[key])}" for key in TRUTH_PLANT_KEYS if key in pl]
        elif kind == "single_integrator":
            lines.append(f"K = {_v(pl['K'])}")
        elif kind == "lti":
            lines += [f"{k} = {_v(pl[k])}" for k in ("A", "B", "D")]
        if x0 is not None:
            lines += linear_x0_lines(x0)
    lines += ["", "[card]", f"adc_quantum = {_v(hw['quantization'])}",
              f"noise_std = {_v(hw['noise_std'])}", f"seed = {hw['seed']}"]
    if hw["disturbance_std"]:
        lines.append(f"disturbance_std = {_v(hw['disturbance_std'])}")
    if run.estimator is not None:  # the card samples at the estimator's rate
        lines.append(f"rate_hz = {_v(float(run.estimator['rate']))}")
    if hw["dac_limit"] is not None:
        lines += [f"dac_min = {_v(-hw['dac_limit'])}", f"dac_max = {_v(hw['dac_limit'])}",
                  f"dac_bits = {hw['dac_bits']}"]
    lines += ["", "[controller]", f"rate_hz = {_v(1.0 / control_period(job, run))}",
              f"delay = {_v(hw['delay'])}",
              f"at_end = {_v(hw['at_end'])}"]
    if hw["output_limit"] is not None:
        lines.append(f"u_max = {_v(hw['output_limit'])}")
    return "\n".join(lines) + "\n"


# ---- docs/runtime-config.md's key tables, rendered from the schema --------------------------

_MARK = re.compile(r"(<!-- schema (?P<what>[a-z_. ]+) -->\n)(.*?)(<!-- /schema -->)", re.S)


def _range_text(row: dict[str, Any]) -> str:
    t = row["type"]
    if t in ("boolean", "matrix", "tables"):
        return {"boolean": "true or false", "matrix": row["expected"],
                "tables": row["expected"]}[t]
    if t == "string":
        return ", ".join(f'`"{c}"`' for c in row["choices"])
    return row["expected"].replace("|", "\\|")


def schema_markdown(section: str, kind: str = "") -> str:
    """The markdown table of the schema keys of `section` (the [plant] keys of one `kind`, or
    those of every kind when kind is "")."""
    lines = ["| key | type | range | default | unit | meaning |", "|---|---|---|---|---|---|"]
    for row in schema():
        if row["section"] != section:
            continue
        if section == "plant":  # keys of every (linear) kind in the common table
            common = not row["kinds"] or len(row["kinds"]) > 2
            if not ((not common and kind in row["kinds"]) if kind else common):
                continue
        shape = {"one": "", "per_axis": "per-axis ", "per_input": "per-input-channel ",
                 "per_output": "per-output-channel ", "per_joint": "per-joint ",
                 "pair": "array of 2, ", "state": "", "matrix": "", "events": "",
                 "joints": "per-joint array, ", "values": "array, "}[row["shape"]]
        typ = shape + row["type"] + (", required" if row["required"] else "")
        lines.append(f"| `{row['name']}` | {typ} | {_range_text(row)} | {row['default_text']} | "
                     f"{row['unit']} | {row['doc']} |")
    return "\n".join(lines) + "\n"


def render_doc(text: str) -> str:
    """`text` with every block between `<!-- schema SECTION [KIND] -->` and `<!-- /schema -->`
    replaced by the rendering of the schema (the committed doc must equal its rendering)."""
    def block(m: re.Match[str]) -> str:
        section, _, kind = m["what"].strip().partition(" ")
        return m.group(1) + schema_markdown(section, kind.strip()) + m.group(4)
    return _MARK.sub(block, text)


if __name__ == "__main__":  # python -m lqtrack.job.plant_config docs/runtime-config.md
    doc = Path(sys.argv[1])
    doc.write_text(render_doc(doc.read_text(encoding="utf-8")), encoding="utf-8")
