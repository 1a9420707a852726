"""The predicted optimal output y* (19) of a table as a ros2 trajectory_msgs/JointTrajectory:
one point per sample with positions, velocities and accelerations per joint (axis) and
time_from_start (t_k - t0, as builtin_interfaces/Duration sec + nanosec), written as CSV and as
YAML (by hand: no YAML library is needed to write it). docs/table-format.md, "Export".

Positions are y*. Velocities and accelerations come from the plant model the tables were
computed for (their plant_model text) where the table's state is that model's state:
y' = D (A x + B u), y'' = D A (A x + B u) + D B u', exact when D B = 0 (the hydraulic joint, the
double integrator: then y', y'' are states or the control); u' (only where D B != 0) and any
table without a usable model use second-order central differences on the grid (np.gradient).
Computed-torque tables hold the arm's tip in task space; their joints are the arm's joint
angles q1, q2, by inverse kinematics of y* and its derivatives.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lqtrack.errors import InputError
from lqtrack.model.arm import joint_motion
from lqtrack.tables import Tables


@dataclass(frozen=True)
class JointTrajectory:
    joint_names: tuple[str, ...]
    nanoseconds: np.ndarray      # (N,) int64, time_from_start
    positions: np.ndarray        # (N, J)
    velocities: np.ndarray
    accelerations: np.ndarray
    derivatives: str             # "model" or "finite differences"


def _fields(text: str) -> dict[str, list[float] | str]:
    out: dict[str, list[float] | str] = {}
    for part in text.split(";"):
        key, _, value = part.partition("=")
        try:
            out[key] = [float(v) for v in value.split(",")]
        except ValueError:
            out[key] = value
    return out


def _matrix(values: list[float] | str, rows: int, cols: int) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    return np.full((rows, cols), v[0]) if v.size == 1 else v.reshape(rows, cols)


def model_matrices(t: Tables) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(A, B, D) of the table's plant model (docs/runtime-config.md, the plant-model text) when
    its state is the table's x (same n); computed torque: each task axis a double integrator."""
    from lqtrack.model import plants

    if t.law == "computed_torque":
        di = plants.double_integrator()
        return di.A, di.B, di.D
    if not t.plant_model:
        return None
    f = _fields(t.plant_model)
    kind = f.get("kind")
    try:
        if kind == "hydraulic":
            pl = plants.hydraulic(f["omega_h"][0], f["zeta"][0], f["K"][0])
        elif kind == "single_integrator":
            pl = plants.single_integrator(f["K"][0])
        elif kind == "double_integrator":
            pl = plants.double_integrator()
        elif kind == "lti":
            n = int(f["states"][0])
            A = _matrix(f["A"], n, n)
            B = _matrix(f["B"], n, t.m)
            D = _matrix(f["D"], t.p, n)
            pl = plants.lti(A, B, D)
        else:
            return None
    except (KeyError, IndexError, ValueError, InputError):
        return None
    if pl.n != t.n or pl.m != t.m or pl.p != t.p:
        return None  # e.g. lq_simplified: the single integrator's state on a hydraulic plant
    return pl.A, pl.B, pl.D


def from_tables(t: Tables, joint_names: Sequence[str] | None = None) -> JointTrajectory:
    """y* of `t` as a joint trajectory (one joint per axis; with p > 1 outputs per axis, one
    joint per axis and output)."""
    if t.y_opt is None or t.x_opt is None or t.u_opt is None:
        raise InputError(f"tables of law {t.law} have no predicted trajectory (x_opt, y_opt, "
                         "u_opt): expected tables of an LQ law (lq, lq_full, lq_simplified, "
                         "computed_torque)")
    N, J, p = t.N, t.J, t.p
    default = [f"joint{j}" if p == 1 else f"joint{j}_{i}" for j in range(J) for i in range(p)]
    names = tuple(joint_names) if joint_names else tuple(default)
    if len(names) != J * p:
        raise InputError(f"--joint-names: {len(names)} names, expected {J * p} (one per axis"
                         f"{' and output' if p > 1 else ''})")
    if len(set(names)) != len(names) or not all(n and "," not in n and '"' not in n
                                                 and "\n" not in n for n in names):
        raise InputError("--joint-names: expected distinct, non-empty names without ',' or '\"'")
    pos = t.y_opt.reshape(N, J * p)
    model = model_matrices(t)
    if model is not None:
        A, B, D = model
        xdot = np.einsum("ab,kjb->kja", A, t.x_opt) + np.einsum("ab,kjb->kja", B, t.u_opt)
        vel = np.einsum("pa,kja->kjp", D, xdot)
        acc = np.einsum("pa,kja->kjp", D @ A, xdot)
        DB = D @ B
        if np.any(DB != 0.0):
            udot = np.gradient(t.u_opt, t.T, axis=0) if N > 1 else np.zeros_like(t.u_opt)
            acc = acc + np.einsum("pm,kjm->kjp", DB, udot)
        vel, acc, how = vel.reshape(N, J * p), acc.reshape(N, J * p), "model"
    else:
        vel = np.gradient(pos, t.T, axis=0) if N > 1 else np.zeros_like(pos)
        acc = np.gradient(vel, t.T, axis=0) if N > 1 else np.zeros_like(pos)
        how = "finite differences"
    if t.law == "computed_torque":  # the arm's joints, not the tip's task axes
        pos, vel, acc = arm_joint_space(t, pos, vel, acc)
    ns = np.rint(np.arange(N) * t.T * 1e9).astype(np.int64)
    return JointTrajectory(names, ns, pos, vel, acc, how)


def arm_joint_space(t: Tables, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip position, velocity, acceleration (N, 2) of the planar arm -> joint angles q and
    their rates by inverse kinematics on the table's arm (l1, l2; the elbow branch from the
    provenance's plant, default positive): q' = J^-1 p', q'' = J^-1 (p'' - J' q')."""
    elbow = (t.provenance.get("plant") or {}).get("elbow", "positive")
    return joint_motion(float(t.model[0]), float(t.model[1]), elbow, p, pd, pdd)


def _f(v: float) -> str:
    """A float YAML 1.1 and 1.2 readers both take as a float: %.17g with a '.' in it."""
    s = f"{v:.17g}"
    mant, e, exp = s.partition("e")
    if "." not in mant:
        mant += ".0"
    return mant + (e + exp if e else "")


def to_csv(jt: JointTrajectory, source: str = "") -> str:
    """One row per point: time_from_start.sec, time_from_start.nanosec, then positions.<joint>,
    velocities.<joint>, accelerations.<joint> for every joint (the message's field order)."""
    buf = io.StringIO()
    of = f" of {source}" if source else ""
    buf.write(f"# lqtrack joint_trajectory{of}: trajectory_msgs/JointTrajectory points of the "
              "predicted optimal output y* (19)\n")
    buf.write("# columns: time_from_start.sec, time_from_start.nanosec (from the first sample), "
              "then positions.<joint>, velocities.<joint>, accelerations.<joint>; derivatives "
              f"from the {jt.derivatives}\n")
    cols = ["time_from_start.sec", "time_from_start.nanosec"]
    for field in ("positions", "velocities", "accelerations"):
        cols += [f"{field}.{n}" for n in jt.joint_names]
    buf.write(",".join(cols) + "\n")
    for k in range(len(jt.nanoseconds)):
        sec, nsec = divmod(int(jt.nanoseconds[k]), 10**9)
        cells = [str(sec), str(nsec), *(f"{v:.17g}" for a in (jt.positions, jt.velocities,
                                                             jt.accelerations) for v in a[k])]
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()


def to_yaml(jt: JointTrajectory, source: str = "") -> str:
    """The message as YAML, in the layout `ros2 topic echo` prints a JointTrajectory."""
    buf = io.StringIO()
    of = f" of {source}" if source else ""
    buf.write(f"# lqtrack joint_trajectory{of}: the predicted optimal output y* (19); "
              f"derivatives from the {jt.derivatives}\n")
    buf.write("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: ''\n")
    buf.write("joint_names:\n" + "".join(f"- '{n}'\n" for n in
                                         (x.replace("'", "''") for x in jt.joint_names)))
    buf.write("points:\n")
    for k in range(len(jt.nanoseconds)):
        sec, nsec = divmod(int(jt.nanoseconds[k]), 10**9)
        for i, (field, a) in enumerate((("positions", jt.positions),
                                        ("velocities", jt.velocities),
                                        ("accelerations", jt.accelerations))):
            lead = "- " if i == 0 else "  "
            buf.write(f"{lead}{field}: [" + ", ".join(_f(v) for v in a[k]) + "]\n")
        buf.write("  effort: []\n")
        buf.write(f"  time_from_start:\n    sec: {sec}\n    nanosec: {nsec}\n")
    return buf.getvalue()
