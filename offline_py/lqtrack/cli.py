"""The `lqtrack` command. Each subcommand lives in lqtrack.commands.<name> and provides
`register(subparsers)`, which adds its parser and sets `func(args) -> int`."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from typing import NoReturn

from lqtrack import __version__
from lqtrack.errors import EXIT_IO, EXIT_SIGNAL, LqtrackError, OutputError, printable

COMMANDS: tuple[str, ...] = ("inspect", "export", "check", "generate", "run", "report", "demo",
                             "design", "sweep", "identify", "plant_mujoco")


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


class Signalled(BaseException):
    """SIGTERM or SIGHUP, raised in the main thread so that every `finally` and the output
    set's cleanup run (an uncaught signal would leave temporary files behind)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_signalled(signum: int, _frame: object) -> None:
    raise Signalled(signum)


class _Stdout:
    """sys.stdout that turns a failed write (a full disk, an I/O error) into OutputError; a
    closed pipe stays BrokenPipeError (the quiet SIGPIPE case)."""

    def __init__(self, stream: object) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)  # type: ignore[attr-defined]
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise OutputError(f"standard output: cannot write: {exc.strerror or exc}") from None

    def flush(self) -> None:
        try:
            self._stream.flush()  # type: ignore[attr-defined]
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise OutputError(f"standard output: cannot write: {exc.strerror or exc}") from None

    def __getattr__(self, name: str) -> object:
        return getattr(self._stream, name)


def _discard_stdout() -> None:
    """Point fd 1 at /dev/null, so that the interpreter's final flush of what is still
    buffered cannot fail again (and print a traceback) after the one-line message."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if sys.stdout is None:  # started with fd 1 closed (`lqtrack inspect T.lqt >&-`)
        print(f"lqtrack {args.command}: error: standard output is closed", file=sys.stderr)
        return EXIT_IO
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            handlers[sig] = signal.signal(sig, _raise_signalled)
    real_stdout = sys.stdout
    sys.stdout = _Stdout(real_stdout)  # type: ignore[assignment]
    try:
        return _run(args)
    finally:
        sys.stdout = real_stdout
        for sig, old in handlers.items():
            signal.signal(sig, old)


def _run(args: argparse.Namespace) -> int:
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe or a full disk shows here, not in the exit
        return status
    except BrokenPipeError:
        # the reader went away (`lqtrack inspect FILE | head`): stop quietly, as a tool killed
        # by SIGPIPE would; stdout goes to /dev/null so that the exit's flush cannot fail again
        _discard_stdout()
        return 128 + signal.SIGPIPE
    except LqtrackError as exc:
        if isinstance(exc, OutputError) and str(exc).startswith("standard output:"):
            _discard_stdout()
        for line in [printable(x) for x in getattr(exc, "lines", ())] or [str(exc)]:
            print(f"lqtrack {args.command}: error: {line}", file=sys.stderr)
        return exc.returncode
    except OSError as exc:
        name = exc.filename2 or exc.filename
        where = f" {printable(str(name))}:" if name else ""
        print(f"lqtrack {args.command}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lqtrack {args.command}: interrupted", file=sys.stderr)
        return EXIT_SIGNAL + signal.SIGINT
    except Signalled as exc:
        print(f"lqtrack {args.command}: terminated by {exc}", file=sys.stderr)
        return EXIT_SIGNAL + exc.signum


if __name__ == "__main__":
    sys.exit(main())
