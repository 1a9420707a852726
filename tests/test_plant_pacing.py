"""Plant-side pacing (docs/io-protocol.md, "Plant-side pacing"): `lqtrack-plant --realtime`
sends the sample of tick k no earlier than k periods after tick 0 by its own monotonic clock.
A lockstep controller then takes the plant's pace: 100 ticks at 100 Hz last at least 0.99 s
(tick 99's sample leaves 99 periods after tick 0's), and the log is the lockstep log."""

from __future__ import annotations

import subprocess
import time

import numpy as np

from io_link_support import PlantProcess, counters
from lqtrack.run.runner import find_controller
from runtime_support import p_tables, plant_file, single_integrator_toml, write

CONTROLLER = find_controller()
PLANT = CONTROLLER.with_name("lqtrack-plant")
N = 100


def _run(tmp_path, name, *plant_flags):
    t = np.arange(N) * 0.01
    tables = write(tmp_path / "run.lqt", p_tables(0.1 * np.sin(2 * np.pi * t)[:, None], Kp=20.0))
    plant = plant_file(tmp_path / "plant.toml", single_integrator_toml(card="noise_std = 1e-3\n"))
    server = PlantProcess(PLANT, plant, "--sessions", "1", *plant_flags)
    start = time.monotonic()
    proc = subprocess.run([str(CONTROLLER), "--tables", str(tables), "--plant", str(plant),
                           "--log", str(tmp_path / name), "--io", server.url],
                          capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - start
    rc, err = server.finish()
    assert proc.returncode == 0, proc.stderr
    assert rc == 0, err
    assert counters(proc.stderr, "controller")["accepted"] == N
    return elapsed, (tmp_path / name).read_bytes()


def test_paced_plant_takes_n_periods_and_gives_the_lockstep_log(tmp_path):
    _, lockstep = _run(tmp_path, "lockstep.csv")
    elapsed, paced = _run(tmp_path, "paced.csv", "--realtime")
    assert elapsed >= (N - 1) * 0.01
    assert paced == lockstep


def test_realtime_is_in_the_help():
    out = subprocess.run([str(PLANT), "--help"], capture_output=True, text=True, timeout=10)
    assert out.returncode == 0 and "--realtime" in out.stdout
