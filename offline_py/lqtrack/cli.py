"""The `lqtrack` command. Each subcommand lives in lqtrack.commands.<name> and provides
`register(subparsers)`, which adds its parser and sets `func(args) -> int`."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from typing import NoReturn

from . import __version__
from .errors import LqtrackError

COMMANDS: tuple[str, ...] = ("inspect", "export", "check", "generate", "run", "report", "demo")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (like every other refusal), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="lqtrack",
        description="Linear-quadratic optimal tracking: generate controller tables off-line, "
        "run them on the emulated 100 Hz controller, report the results.",
    )
    parser.add_argument("--version", action="version", version=f"lqtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"lqtrack.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return status
    except BrokenPipeError:
        # the reader went away (`lqtrack inspect FILE | head`): stop quietly, as a tool killed
        # by SIGPIPE would; stdout goes to /dev/null so that the exit's flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except LqtrackError as exc:
        print(f"lqtrack {args.command}: error: {exc}", file=sys.stderr)
        return exc.returncode
    except OSError as exc:
        # os.replace(tmp, dest) of an atomic write: name the destination, not the temp file
        name = exc.filename2 or exc.filename
        where = f" {name}:" if name else ""
        print(f"lqtrack {args.command}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lqtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
