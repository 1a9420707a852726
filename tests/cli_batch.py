"""Many `lqtrack` command lines in one Python process: one start-up (the imports of lqtrack,
numpy and scipy, about a second of CPU) instead of one per command.

run_many(commands, scratch) runs each (argv, cwd) through lqtrack.cli.main, the function the
installed executable calls, with its own working directory and with file descriptors 0, 1 and
2 on /dev/null and its own files, so the output of child processes (the compiled controller)
is captured too. An exception escaping main is printed as the interpreter would print it, so
a test that looks for "Traceback" still sees it. The commands are shared among `workers`
processes; each result is a subprocess.CompletedProcess as subprocess.run would give.

    python cli_batch.py CASES.json RESULTS.json      (the worker: what run_many starts)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import traceback
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def run_many(commands: list[tuple[list[str], Path]], scratch: Path, workers: int = 2,
             timeout: float = 60.0) -> list[subprocess.CompletedProcess]:
    """commands: (argv without the program name, working directory); scratch: an empty
    directory for the workers' files; timeout: seconds per command (a hang fails the
    worker's share)."""
    scratch.mkdir(parents=True, exist_ok=True)
    jobs = [{"argv": list(argv), "cwd": str(cwd), "out": str(scratch / f"{i}.out"),
             "err": str(scratch / f"{i}.err")} for i, (argv, cwd) in enumerate(commands)]

    def worker(w: int) -> None:
        spec, res = scratch / f"worker{w}.json", scratch / f"worker{w}.status.json"
        spec.write_text(json.dumps(jobs[w::workers]))
        subprocess.run([sys.executable, __file__, str(spec), str(res)], check=True,
                       timeout=timeout * len(jobs[w::workers]), stdin=subprocess.DEVNULL)
        for job, rc in zip(jobs[w::workers], json.loads(res.read_text()), strict=True):
            job["rc"] = rc

    with ThreadPoolExecutor(max_workers=workers) as pool:
        list(pool.map(worker, range(min(workers, len(jobs)))))
    read = lambda p: Path(p).read_text(errors="replace")  # noqa: E731
    return [subprocess.CompletedProcess(["lqtrack", *j["argv"]], j["rc"], read(j["out"]),
                                        read(j["err"])) for j in jobs]


def _run(case: dict) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in (0, 1, 2)]
    with open(os.devnull, "rb") as null, open(case["out"], "wb") as out, \
            open(case["err"], "wb") as err:
        for f, fd in ((null, 0), (out, 1), (err, 2)):
            os.dup2(f.fileno(), fd)
        try:
            os.chdir(case["cwd"])
            return cli.main(case["argv"])
        except SystemExit as exc:  # argparse's own exits
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # printed as the interpreter would, then judged by the test
            traceback.print_exc()
            return 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, old in enumerate(saved):
                os.dup2(old, fd)
                os.close(old)


if __name__ == "__main__":
    from lqtrack import cli

    sys.argv[0] = "lqtrack"
    with open(sys.argv[1], encoding="utf-8") as f:
        cases = json.load(f)
    status = [_run(c) for c in cases]
    with open(sys.argv[2], "w", encoding="utf-8") as f:
        json.dump(status, f)
