"""What a run was predicted to do before it ran: its table (the file it ran on, or the same
table solved again from the job) and the predicted output y* and control u* on the
controller grid.

y* is the optimal trajectory (19) where the table holds it (the LQ laws), else the output of
the plant model closed by the table's law from the runtime's initial state
(lqtrack.job.feasibility.predicted_control): what the law does on an exact model, for the P
servo and the two-step baseline.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import TableError
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.tables import Tables


def run_tables(job: Job, spec: RunSpec, reference: Any,
               meta: dict[str, Any] | None = None) -> tuple[Tables, str]:
    """The run's tables and where they came from: the table file the run's side file names
    when it is there, readable and made for this run (its run hash), else solved again from
    the job (the same computation `lqtrack generate` does), saying why."""
    from lqtrack.run.pipeline import tables_for

    name = (meta or {}).get("tables")
    why = "the log names no table file"
    if isinstance(name, str) and name:
        path = Path(name)
        if not os.path.lexists(path):
            why = f"{path.name} is not there any more"
        else:
            from lqtrack.tables import read_tables

            try:
                tab = read_tables(path)
            except TableError as exc:
                why = f"{path.name} is unreadable ({str(exc).splitlines()[0]})"
            else:
                if tab.provenance.get("run_hash") == job.run_hash(spec):
                    return tab, f"table file {path.name}"
                why = f"{path.name} was made for another version of the run"
    return tables_for(job, spec, reference), f"solved again from the job ({why})"


def predicted(job: Job, spec: RunSpec, tables: Tables
              ) -> tuple[np.ndarray, np.ndarray, str]:
    """y* (N, J) of the first output and u* (N, J) of the first input of every axis, and what
    they are (see the module doc)."""
    if tables.y_opt is not None and tables.u_opt is not None:
        return (np.asarray(tables.y_opt, float)[:, :, 0], np.asarray(tables.u_opt, float)[:, :, 0],
                "optimal trajectory y* (19)")
    from lqtrack.job.feasibility import _zoh, predicted_control

    x, u = predicted_control(job, spec, tables)
    D = _zoh(job)[2]
    return (np.einsum("pn,kjn->kjp", D, x)[:, :, 0], np.asarray(u, float)[:, :, 0],
            "model closed by the law")
