"""What the URDF tests share: the robots by name, the full-preview optimum, and the yardstick
of a compiled run against the tables' optimum."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import InputError


def robot_arm(name: str):
    """A robot of example-robot-data through lqtrack's URDF loader; skipped, with the reason,
    without the arms extra."""
    pytest.importorskip("pinocchio", reason="pinocchio (pip install '.[arms]') is not installed")
    from lqtrack.model import urdf as urdf_mod

    try:
        return urdf_mod.load_arm(robot=name)
    except InputError as exc:
        if "example-robot-data" in str(exc):
            pytest.skip(f"example-robot-data is not installed: {exc}")
        raise


def ur5_arm():
    return robot_arm("ur5")


def ideal(r: np.ndarray, T: float, omega: float, deriv: int = 0) -> np.ndarray:
    """The full-preview LQ optimum K(w) r, K = 1 / (1 + (w / omega)^4), of each axis's double
    integrator (or its `deriv`-th derivative), by FFT (tests/test_paper_arm.py's yardstick)."""
    pad = 4000
    rp = np.vstack([np.repeat(r[:1], pad, 0), r, np.repeat(r[-1:], pad, 0)]) - r[0]
    w = 2 * np.pi * np.fft.rfftfreq(len(rp), T)
    H = 1.0 / (1.0 + (w / omega) ** 4) * (1j * w) ** deriv
    y = np.fft.irfft(np.fft.rfft(rp, axis=0) * H[:, None], n=len(rp), axis=0)
    return y[pad:pad + len(r)] + (r[0] if deriv == 0 else 0.0)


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
