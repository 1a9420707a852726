"""What the URDF job tests share: the yardstick of a compiled run against the tables' optimum."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import InputError


def ur5_arm():
    """The UR5 of example-robot-data through lqtrack's URDF loader; skipped, with the reason,
    without the arms extra."""
    pytest.importorskip("pinocchio", reason="pinocchio (pip install '.[arms]') is not installed")
    from lqtrack.model import urdf as urdf_mod

    try:
        return urdf_mod.load_arm(robot="ur5")
    except InputError as exc:
        if "example-robot-data" in str(exc):
            pytest.skip(f"example-robot-data is not installed: {exc}")
        raise


def within_optimum_bound(out_dir: Path, name: str, *, per_axis: bool = False,
                         omega: float = 10.0) -> tuple:
    """The compiled run's largest |y - y*| over the log (y the true frame position or joint
    angles, y* the table's predicted optimum) and the bound 0.5 omega T max|r - y*| (the
    100 Hz implementation's ZOH and sampled feedback, O(omega T / 2) of the optimum's own
    largest error: tests/test_paper_arm.py). Norms over the axes; with per_axis, one pair of
    arrays (J,) of each axis's own, and the times t (N,) and |y - y*| (N, J) to mask."""
    from lqtrack.run.runner import read_log
    from lqtrack.tables import read_tables

    t = read_tables(out_dir / f"{name}.lqt")
    log = read_log(out_dir / f"{name}.log.csv")
    n, J = len(log["tick"]), t.J
    y = np.stack([log[f"ytrue{j}"] for j in range(J)], -1)
    yo, r = t.y_opt[:n, :, 0], t.r[:n, :, 0]
    if per_axis:
        return (np.asarray(log["t"], float), np.abs(y - yo),
                0.5 * omega * t.T * np.abs(r - yo).max(axis=0))
    return (float(np.linalg.norm(y - yo, axis=1).max()),
            0.5 * omega * t.T * float(np.linalg.norm(r - yo, axis=1).max()))
