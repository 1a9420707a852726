"""`lqtrack generate` on long multi-axis jobs (issue 16 §1): wall and CPU time, peak RSS measured
from outside (/usr/bin/time, else getrusage of the child) and the table's size, for 6 hydraulic
axes at 1 kHz under lq_full (the P loop with LQ feedforward (47)) over 20 min and 2 h, and, in
the same run, the same 20-min job made whole (the tables materialised, then encode_tables) as
the baseline. Target: peak RSS <= 1 GB whatever the length; 20 min in <= 5 s on an idle
2-core machine.

    python benchmarks/bench_generate.py [--hours 2] [--skip-long]   (the installed lqtrack)
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

JOB = """\
[job]
name = "long"
T = 0.001
max_table_mb = 4000
[plant]
kind = "hydraulic"
omega_h = 62.8
zeta = 0.3
K = 1.0
[servo]
bandwidth = 18.5
[reference]
kind = "polyline"
waypoints = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.8, 0.6, -0.5, 0.4, -0.3],
             [-1.0, -0.8, -0.6, 0.5, -0.4, 0.3], [1.0, 0.8, 0.6, -0.5, 0.4, -0.3],
             [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
speed = {speed}
dwell = 0.5
t_start = 5.0
t_end = {t_end}
[[run]]
name = "lq_full"
law = "lq_full"
method = "discrete"
"""

WHOLE = """\
import sys
from pathlib import Path
from lqtrack.run.pipeline import build_reference, load_job, tables_for
from lqtrack.tables import write_tables
job = load_job(sys.argv[1])
write_tables(Path(sys.argv[2]), tables_for(job, job.runs[0], build_reference(job)))
"""


def measured(cmd: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s of the child, peak RSS MB of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    timer = ["/usr/bin/time", "-f", "%M"] if os.access("/usr/bin/time", os.X_OK) else []
    t = time.perf_counter()
    res = subprocess.run([*timer, *cmd], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{res.stderr}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    rss = (int(res.stderr.strip().splitlines()[-1]) if timer else after.ru_maxrss) / 1024.0
    return wall, cpu, rss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--skip-long", action="store_true")
    args = ap.parse_args()
    lqtrack = str(Path(sys.executable).parent / "lqtrack")
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    cases = [("6 axes x 20 min, 1 kHz, lq_full", 1200.0)]
    if not args.skip_long:
        cases.append((f"6 axes x {args.hours:g} h, 1 kHz, lq_full", 3600.0 * args.hours))
    with tempfile.TemporaryDirectory() as tmp:
        for i, (what, t_end) in enumerate(cases):
            job = Path(tmp) / f"job{i}.toml"
            # 4 legs of length ~1.6, 3.2, 3.2, 1.6 plus 3 dwells of 0.5 s, ending before t_end
            job.write_text(JOB.format(speed=9.65 / (t_end - 10.0), t_end=t_end))
            out = Path(tmp) / f"out{i}"
            wall, cpu, rss = measured([lqtrack, "generate", str(job), "-o", str(out)])
            size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
            print(f"{what}: table {size:.0f} MB, {wall:.1f} s wall, {cpu:.1f} s CPU, "
                  f"peak RSS {rss:.0f} MB (chunked)")
            for p in out.iterdir():
                p.unlink()
            if i == 0:
                whole = Path(tmp) / "whole.lqt"
                wall, cpu, rss = measured([sys.executable, "-c", WHOLE, str(job), str(whole)])
                print(f"{what}: whole arrays (baseline), {wall:.1f} s wall, {cpu:.1f} s CPU, "
                      f"peak RSS {rss:.0f} MB")
                whole.unlink()
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
