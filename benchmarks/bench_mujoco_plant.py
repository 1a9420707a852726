"""The MuJoCo plant over the I/O link (docs/arms.md): ticks per second of `lqtrack-controller`
running the §5 arm job (examples/arm.toml, run lq) against `lqtrack plant-mujoco` with
examples/arm2.xml, against `lqtrack-plant`, and against the emulator in process (the baseline,
measured in the same run); and the time each tick adds over the baseline.

Wall time, median of --repeats runs of the job's 600 ticks, each against a plant process
already listening (its start is not timed).

    python benchmarks/bench_mujoco_plant.py [--repeats R]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_io_link import timed  # the same median of whole-command wall times
from io_link_support import PlantProcess
from lqtrack.demo import job_path
from lqtrack.job.jobs import load_job
from lqtrack.run.pipeline import run
from lqtrack.run.runner import find_controller

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    exe = find_controller()
    job = load_job(job_path("arm"))
    ticks = round(job.duration / job.T)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        run(job, d, only=["lq"])  # the tables and PLANT.toml, as `lqtrack run` writes them
        plant = d / "arm-lq.plant.toml"
        base = [str(exe), "--tables", str(d / "arm-lq.lqt"), "--plant", str(plant),
                "--duration", repr(job.duration), "--stats-interval", "100000"]
        local = timed(base, a.repeats)
        rows = []
        for name, cmd, extra in (
                ("lqtrack-plant", exe.with_name("lqtrack-plant"), ()),
                ("lqtrack plant-mujoco", [sys.executable, "-m", "lqtrack.cli", "plant-mujoco"],
                 ("--mjcf", str(ROOT / "examples" / "arm2.xml")))):
            server = PlantProcess(cmd, plant, *extra)
            try:
                rows.append((name, timed([*base, "--io", server.url], a.repeats)))
            finally:
                server.stop()
    print(f"§5 arm job, run lq, {ticks} ticks, median of {a.repeats} (wall time)")
    print(f"  emulator in process      {ticks / local:10.0f} ticks/s  (baseline)")
    for name, t in rows:
        print(f"  {name:24s} {ticks / t:10.0f} ticks/s  {t / local:6.1f} x the baseline's time, "
              f"{(t - local) / ticks * 1e6:8.1f} us per tick more")


if __name__ == "__main__":
    main()
