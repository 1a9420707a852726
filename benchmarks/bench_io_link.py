"""The I/O link over loopback (docs/io-protocol.md): ticks per second of `lqtrack-controller`
driving `lqtrack-plant` in lockstep, against the same run with the plant in process (the
baseline, measured in the same run), and the round trip each tick adds.

Wall time (a round trip waits on the other process; CPU time would hide it), median of
--repeats runs of --ticks ticks of the 6-joint hydraulic robot under the P law.

    python benchmarks/bench_io_link.py [--ticks N] [--repeats R]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from io_link_support import PlantProcess
from lqtrack.run.runner import find_controller
from runtime_support import hydraulic_toml, p_tables, write


def timed(cmd: list[str], repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        samples.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
    return statistics.median(samples)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    exe = find_controller()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        t = np.arange(a.ticks) * 0.01
        r = np.stack([0.2 * np.sin(t + j) for j in range(6)], axis=1)
        tables = write(d / "run.lqt", p_tables(r, Kp=18.5, Kv=1.0))
        plant = d / "plant.toml"
        plant.write_text(hydraulic_toml(axes=6))
        base = [str(exe), "--tables", str(tables), "--plant", str(plant), "--stats-interval",
                "1000"]
        local = timed(base, a.repeats)
        server = PlantProcess(exe.with_name("lqtrack-plant"), plant)
        try:
            remote = timed([*base, "--io", server.url], a.repeats)
        finally:
            server.stop()
    print(f"6-joint P law, {a.ticks} ticks, median of {a.repeats} (wall time)")
    print(f"  plant in process    {a.ticks / local:12.0f} ticks/s  (baseline)")
    print(f"  plant over UDP      {a.ticks / remote:12.0f} ticks/s  "
          f"{remote / local:6.1f} x the baseline's time")
    print(f"  round trip per tick {(remote - local) / a.ticks * 1e6:10.1f} us "
          "(controller -> plant -> controller, loopback)")


if __name__ == "__main__":
    main()
