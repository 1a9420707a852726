"""Errors a user can act on, and the exit codes of both CLIs (docs/exit-codes.md).

The CLI prints an error's message as one line and exits with its ``returncode``."""

EXIT_OK = 0
EXIT_BAD_INPUT = 2  # a file, key, flag or table was refused; nothing ran
EXIT_FAULT = 3      # a run faulted: the controller went to its safe state
EXIT_IO = 4         # an output could not be written (disk full, closed stdout, ...)
EXIT_SIGNAL = 128   # + the signal number (SIGINT 130, SIGTERM 143, SIGHUP 129)


class LqtrackError(Exception):
    """Base class: the message names the file, line or key and what was expected."""

    returncode = EXIT_BAD_INPUT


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
