"""Errors a user can act on, and the exit codes of both CLIs (docs/exit-codes.md).

The CLI prints an error's message as one line and exits with its ``returncode``."""

import copy

EXIT_OK = 0
EXIT_BAD_INPUT = 2  # a file, key, flag or table was refused; nothing ran
EXIT_FAULT = 3      # a run faulted: the controller went to its safe state
EXIT_IO = 4         # an output could not be written (disk full, closed stdout, ...)
EXIT_SIGNAL = 128   # + the signal number (SIGINT 130, SIGTERM 143, SIGHUP 129)


def printable(text: str) -> str:
    """`text` with every control or invisible formatting character written as its repr-style
    escape (\\x1b, \\r, \\u202e): a message that quotes a file's bytes cannot recolour the
    terminal, move its cursor or break into several lines."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class LqtrackError(Exception):
    """Base class: the message names the file, line or key and what was expected. Its text
    goes through printable(), so whatever user text a message quotes, it prints as one line."""

    returncode = EXIT_BAD_INPUT

    def __str__(self) -> str:
        return printable(super().__str__())


def with_context(exc: LqtrackError, *context: str) -> LqtrackError:
    """A copy of `exc` (same type and exit code) whose message starts with `context` ("job.toml",
    "run 'x'"), each part added only where the message does not already start with it: an error
    passed up through several layers names its file and run once."""
    msg = str(exc)
    for part in map(printable, context):  # as str(exc) writes them
        if msg.startswith(f"{part}: "):
            msg = msg[len(part) + 2:]
    out = copy.copy(exc)
    out.args = (": ".join([*context, msg]),)
    return out


class InputError(LqtrackError, ValueError):
    """A user-supplied file, key, flag or array is wrong."""


class SolverError(LqtrackError):
    """The problem cannot be solved as posed (not stabilizable, not detectable, ...)."""


class TableError(LqtrackError):
    """A table file is damaged, of an unknown version, or does not fit its use."""


class OutputError(LqtrackError):
    """An output could not be written."""

    returncode = EXIT_IO


class RuntimeFault(LqtrackError):
    """The compiled controller stopped with a fault (EXIT_FAULT) or refused its input
    (EXIT_BAD_INPUT); ``returncode`` is the controller's own exit code."""

    def __init__(self, message: str, returncode: int = EXIT_FAULT) -> None:
        super().__init__(message)
        self.returncode = returncode
