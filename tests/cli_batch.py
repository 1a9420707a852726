"""Run many `lqtrack` command lines in one Python process: one start-up (the imports of
lqtrack, numpy and scipy, about a second of CPU) instead of one per command.

    python cli_batch.py CASES.json RESULTS.json

CASES.json is a list of {"argv": [...], "cwd": DIR, "out": FILE, "err": FILE}. Each command
runs through lqtrack.cli.main with its own working directory and with file descriptors 1 and
2 redirected to its own files, so the output of child processes (the compiled controller) is
captured too. An exception escaping main is printed as the interpreter would print it, so a
test that looks for "Traceback" still sees it. RESULTS.json gets one exit status per command.
"""

from __future__ import annotations

import json
import os
import sys
import traceback

from lqtrack import cli


def run(case: dict) -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(case["out"], "wb") as out, open(case["err"], "wb") as err:
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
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
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def main() -> None:
    sys.argv[0] = "lqtrack"
    with open(sys.argv[1], encoding="utf-8") as f:
        cases = json.load(f)
    status = [run(c) for c in cases]
    with open(sys.argv[2], "w", encoding="utf-8") as f:
        json.dump(status, f)


if __name__ == "__main__":
    main()
