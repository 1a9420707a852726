"""From a `lqtrack.solve` Solution to what `lqtrack-controller` runs: the tables (then a table
file with lqtrack.tables.write_tables) and the PLANT.toml of the emulated plant they were solved
for. docs/api.md, "From a Solution to the controller", has the runnable route.

The law is the full-state LQ law (13), u_k = G_k x_k + u_ff_k (`lq_continuous` or
`lq_discrete` after the Solution's method; a fixed feedback or accel_ff Solution has the same
form); the plant is written as `kind = "lti"` with the Solution's A, B, D, so the tables'
plant_model text and the one the runtime builds from the PLANT.toml agree.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lqtrack import __version__
from lqtrack.errors import InputError
from lqtrack.tables import Tables


def _one_plant(sol: Any) -> Any:
    """The plant of every axis: the runtime's lti plant takes one A, B, D for all axes."""
    first = sol.plants[0]
    for j, pl in enumerate(sol.plants[1:], start=1):
        if not (np.array_equal(pl.A, first.A) and np.array_equal(pl.B, first.B)
                and np.array_equal(pl.D, first.D)):
            raise InputError(f"solution: axis {j} has another plant than axis 0; the runtime's "
                             "kind = \"lti\" runs one A, B, D on every axis: solve and export "
                             "each plant's axes separately")
    return first


def tables_from_solution(sol: Any, reference: Any, *, delay: bool = False,
                         provenance: dict[str, Any] | None = None) -> Tables:
    """Tables of `sol` (a Solution of `reference`, a lqtrack.references.Reference) for the
    full-state law u_k = G_k x_k + u_ff_k, with the predicted trajectory (19) when `sol` has it
    and the plant_model text of the PLANT.toml that plant_toml(sol, delay=delay) writes.
    `provenance` entries are added to the recorded method, weights and plant."""
    from lqtrack.job.plant_config import lti_model_text

    plant = _one_plant(sol)
    N, J = sol.N, sol.J
    if reference.N != N or reference.J != J:
        raise InputError(f"solution: reference has N = {reference.N}, J = {reference.J}, the "
                         f"solution N = {N}, J = {J}: expected the reference it was solved for")
    if abs(float(reference.t0) - float(sol.t[0])) > 1e-9 * max(1.0, abs(float(sol.t[0]))) or (
            abs(float(reference.T) - float(sol.T)) > 1e-12 * float(sol.T)):
        raise InputError(f"solution: reference grid t0 = {reference.t0:g}, T = {reference.T:g} "
                         f"differs from the solution's t0 = {sol.t[0]:g}, T = {sol.T:g}")
    p, m = plant.p, plant.m
    r = np.asarray(reference.r, dtype=np.float64).reshape(N, J, p)
    prov: dict[str, Any] = {
        "tool": "lqtrack", "version": __version__, "source": "lqtrack.tables.from_solution",
        "method": sol.method, "horizon": sol.horizon, "feedback": bool(sol.feedback),
        "accel_ff": bool(sol.accel_ff), "Q": np.asarray(sol.Q).tolist(),
        "P": np.asarray(sol.P).tolist(), "S": np.asarray(sol.S).tolist(),
        "plant": {"name": plant.name, "A": plant.A.tolist(), "B": plant.B.tolist(),
                  "D": plant.D.tolist()},
        **(provenance or {})}
    return Tables(law="lq_continuous" if sol.method == "continuous" else "lq_discrete",
                  T=float(sol.T), t0=float(sol.t[0]), G=np.asarray(sol.G), F=np.zeros((J, m, p)),
                  Kv=np.zeros((J, m, p)), r=r, u_ff=np.asarray(sol.u_ff), h=np.asarray(sol.h),
                  x_opt=sol.x_opt, y_opt=sol.y_opt, u_opt=sol.u_opt, provenance=prov,
                  plant_model=lti_model_text(plant.A, plant.B, plant.D, axes=J, T=float(sol.T),
                                             delay=delay))


def plant_toml(sol: Any, *, delay: bool = False, x0: Any = None, u_max: float | None = None,
               name: str = "solution") -> str:
    """PLANT.toml text for the tables of tables_from_solution(sol, ..., delay=delay): the
    Solution's plant as `kind = "lti"` on every axis, the state measured (`sense = "state"`),
    starting at `x0` (default: the predicted trajectory's start x_opt[0], else the origin),
    `u_max` the controller's output limit (none by default). docs/runtime-config.md."""
    from lqtrack.job.plant_config import _v, linear_x0_lines

    plant = _one_plant(sol)
    if x0 is None and sol.x_opt is not None:
        x0 = np.asarray(sol.x_opt)[0]
    x0 = np.zeros(plant.n) if x0 is None else np.asarray(x0, dtype=np.float64)
    if x0.shape not in ((plant.n,), (sol.J, plant.n)) or not np.all(np.isfinite(x0)):
        raise InputError(f"plant_toml: x0 must be finite, ({plant.n},) or ({sol.J}, {plant.n}), "
                         f"got shape {x0.shape}")
    if u_max is not None and not (np.isfinite(u_max) and u_max > 0):
        raise InputError(f"plant_toml: u_max = {u_max!r}, expected a finite number > 0")
    lines = [f"# {name}: written by lqtrack from a Solution (lqtrack.solution.runtime_files)", "",
             "[plant]", 'kind = "lti"', f"axes = {sol.J}", 'sense = "state"',
             *(f"{k} = {_v(getattr(plant, k).tolist())}" for k in ("A", "B", "D")),
             *linear_x0_lines(x0), "", "[controller]", f"rate_hz = {_v(1.0 / float(sol.T))}",
             f"delay = {_v(bool(delay))}"]
    if u_max is not None:
        lines.append(f"u_max = {_v(float(u_max))}")
    return "\n".join(lines) + "\n"
